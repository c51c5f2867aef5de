"""One library function per command: read -> align -> estimate -> metrics -> report files.

The CLI calls these and prints; they compute, and raise SlipError for what a user can fix.
"""

from __future__ import annotations

import dataclasses
import datetime
import hashlib
import numbers
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from slipcli import __version__
from slipcli.data import Aligned
from slipcli.errors import ConfigError, OutputError
from slipcli.estimation.run import Estimate, Method, estimate
from slipcli.evaluation import tracks
from slipcli.evaluation.health import check_health
from slipcli.evaluation.metrics import (
    baseline_tracks,
    compute_metrics,
    split_vo,
    truth_on_grid,
    vo_interval_errors,
)
from slipcli.evaluation.planar import planar_metrics, planar_tracks, planar_truth
from slipcli.logs import SUPPORTED, open_log
from slipcli.logs.align import align
from slipcli.logs.mcap_files import mcap_sources
from slipcli.logs.mcap_records import DEFAULT_OPTIONS, ReadOptions
from slipcli.report import export
from slipcli.report.files import (
    TABLE_FORMATS,
    atomic_dir,
    atomic_file,
    check_target,
    to_json,
    write_table,
)
from slipcli.report.markdown import report_markdown
from slipcli.report.plots import overview_figure, path_figure
from slipcli.robot import (
    Plant,
    Robot,
    load_robot,
    render_robot,
    set_plant_values,
    with_overrides,
)
from slipcli.sim.names import SCENARIOS
from slipcli.sim.planar import PlanarScenario, simulate_planar
from slipcli.sim.plant import TERRAINS, SimConfig, simulate
from slipcli.sim.ros2_log import write_log_mcap
from slipcli.sim.scenarios import scenario

Progress = Callable[[str], None]


def _quiet(_: str) -> None:
    pass


def log_stem(path: Path) -> str:
    name = path.name
    for suffix in sorted(SUPPORTED, key=len, reverse=True):
        if name.lower().endswith(suffix):
            return name[: -len(suffix)]
    return path.stem


def input_sha256(path: Path) -> str:
    """SHA-256 of a log file, or of a bag folder's files (names and contents, sorted)."""
    digest = hashlib.sha256()
    files = sorted(p for p in path.rglob("*") if p.is_file()) if path.is_dir() else [path]
    for file in files:
        if path.is_dir():
            digest.update(file.relative_to(path).as_posix().encode() + b"\0")
        with open(file, "rb") as f:
            while block := f.read(1 << 20):
                digest.update(block)
    return digest.hexdigest()


def provenance(log_path: Path, robot: Robot) -> dict[str, Any]:
    """What made a report: slipcli's version, when, from which input and robot file."""
    return {
        "slipcli_version": __version__,
        "created_utc": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "input_sha256": input_sha256(log_path),
        "robot_file": robot.source,
    }


def default_out_dir(log_path: Path) -> Path:
    """Results go next to the log, named after it: run.csv -> run.slipcli/."""
    return log_path.parent / f"{log_stem(log_path)}.slipcli"


def _check_extras(out: Path, extras: list[Path], force: bool, inputs: list[Path]) -> None:
    """Single-file outputs beside a result folder: never an input, never inside the folder
    (it is replaced as a whole), never two outputs on one file."""
    seen: list[Path] = []
    for extra in extras:
        check_target(extra, force, inputs)
        real = extra.resolve()
        if real.is_relative_to(out.resolve()):
            raise OutputError(f"{extra}: lies inside the output folder {out}; write it elsewhere")
        if real in seen:
            raise OutputError(f"{extra}: named for two outputs; give each its own file")
        seen.append(real)


@dataclass(frozen=True)
class EstimateRun:
    report: dict[str, Any]
    estimate: Estimate
    aligned: Aligned
    out_dir: Path


TRAJECTORY_FORMATS = ("csv", "parquet")
TURNING_RAD = 0.1  # a run whose heading spans more than this also gets path.png


def trajectory_columns(
    est: Estimate, truth: dict[str, np.ndarray], start_ns: int = 0
) -> dict[str, np.ndarray]:
    """trajectory.csv: estimate, wheel odometry, truth and errors; rounded to 1 us, 1 um, 1e-6.

    `t` is the log's own time (its first stamp plus the estimator's time). Rounding happens
    here, once, so CSV and Parquet hold the same numbers.
    """
    cols = {
        "t": est.time_s + start_ns * 1e-9,
        "x": est.x_m,
        "v": est.v_mps,
        "slip_l": est.slip_l,
        "slip_r": est.slip_r,
        "fdr": est.fdr_n,
        "x_wo": est.x_wo_m,
        "v_wo": est.v_wo_mps,
    }
    for name in ("x_std_m", "v_std_mps"):  # the Kalman methods' 1-sigma
        values = getattr(est, name, None)
        if values is not None:
            cols[name.rsplit("_", 1)[0]] = values
    if "x_m" in truth:
        cols.update(
            gt_x=truth["x_m"], err_x=est.x_m - truth["x_m"], err_x_wo=est.x_wo_m - truth["x_m"]
        )
    if "v_mps" in truth:
        cols.update(gt_v=truth["v_mps"], err_v=est.v_mps - truth["v_mps"])
    if est.planar is not None:
        # x, y, yaw: the planar pose (estimation.planar); s: the distance along the path that
        # the longitudinal methods estimate (and err_x, gt_x score). Straight runs: x == s.
        cols.update(x=est.planar.x_m, y=est.planar.y_m, yaw=est.planar.yaw_rad, s=est.x_m)
    out = {k: np.round(v, 6) + 0.0 for k, v in cols.items()}  # + 0.0: no "-0.0" cells
    out["moving"] = est.moving.astype(np.int8)
    return _order(out)


def _order(cols: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The README's column order: t, x, v, slip_l, slip_r, fdr, x_wo, v_wo, moving, the rest."""
    head = ("t", "x", "v", "slip_l", "slip_r", "fdr", "x_wo", "v_wo", "moving")
    return {**{k: cols[k] for k in head}, **{k: v for k, v in cols.items() if k not in head}}


def run_estimate(
    log_path: str | Path,
    robot_path: str | Path | None = None,
    *,
    method: Method | str | None = None,
    fdr_n: float | None = None,
    out_dir: str | Path | None = None,
    force: bool = False,
    mcap_out: str | Path | None = None,
    mcap_with_input: bool = False,
    tum_out: str | Path | None = None,
    tum_all: str | Path | None = None,
    holdout_vo: int | None = None,
    trajectory_format: str = "csv",
    progress: Progress = _quiet,
    read_options: ReadOptions = DEFAULT_OPTIONS,
) -> EstimateRun:
    """`slipcli estimate`: estimate a log and write trajectory, reports and plots into a folder.

    `mcap_out` and `tum_out` also write the result as MCAP (for Foxglove; `mcap_with_input`:
    beside a copy of the input MCAP's or bag's topics) and TUM (for evo);
    `tum_all` a folder of TUM files, one per track the report scores; --tum is its
    estimate.tum (`tum_block` says which track and space that is).
    `holdout_vo` K withholds every K-th VO pose from fusion and scores every track on them.
    `trajectory_format` csv or parquet (20x faster to write, 5x smaller).
    """
    if trajectory_format not in TRAJECTORY_FORMATS:
        raise ConfigError(
            f"--format must be one of {', '.join(TRAJECTORY_FORMATS)}, got '{trajectory_format}'"
        )
    if holdout_vo is not None and holdout_vo < 2:
        raise ConfigError(f"--holdout-vo must be an integer >= 2, got {holdout_vo}")
    log_path = Path(log_path)
    robot = with_overrides(load_robot(robot_path), driving_resistance_n=fdr_n)
    out = Path(out_dir) if out_dir is not None else default_out_dir(log_path)
    inputs = [log_path] + ([Path(robot_path)] if robot_path is not None else [])
    _check_extras(out, [Path(p) for p in (mcap_out, tum_out) if p is not None], force, inputs)
    sources = mcap_sources(log_path, mcap_with_input, mcap_out)
    if tum_all is not None:
        extras = [Path(p) for p in (mcap_out, tum_out) if p is not None]
        export.check_tum_all(out, Path(tum_all), extras, force, inputs)
    with atomic_dir(out, force, inputs) as tmp:
        progress("reading")
        aligned = align(open_log(log_path, robot, read_options), robot)
        if holdout_vo is not None and (aligned.vo is None or aligned.vo.time_s.size < 2):
            raise ConfigError(f"{log_path}: --holdout-vo needs VO poses and the log has none")
        fused, withheld = split_vo(aligned.vo, holdout_vo)
        aligned = dataclasses.replace(aligned, vo=fused)
        progress("estimating")
        est = estimate(aligned, robot, None if method is None else Method(method))
        progress("evaluating")
        baselines = baseline_tracks(est, aligned, robot)
        report = compute_metrics(est, aligned, baselines, withheld)
        if "holdout" in report:
            report["holdout"]["every"] = holdout_vo
            report["holdout"]["withheld_time_s"] = withheld.time_s.tolist()
        health = check_health(est, aligned, robot)
        planar = planar_metrics(est, aligned, robot)
        if planar is not None:
            report["planar"] = planar
        report = {
            "log": str(log_path),
            "start_time_s": aligned.start_ns * 1e-9,
            **provenance(log_path, robot),
            **report,
            "warnings": list(aligned.warnings) + list(health.warnings),
            "health": health.to_dict(),
            "rates": aligned.rates,
        }
        along = tracks.along_tracks(est, aligned, baselines)
        turning = est.planar is not None and np.ptp(est.planar.yaw_rad) > TURNING_RAD
        two_d = planar is not None or turning  # --tum-all writes 2-D poses
        planar_files = tracks.planar_tum_tracks(est, aligned, robot) if two_d else None
        report["tum"] = tracks.tum_block(est, along, planar_files)
        report["robot_yaml"] = render_robot(robot)
        truth = truth_on_grid(est, aligned)
        progress("writing")
        write_table(
            trajectory_columns(est, truth, aligned.start_ns),
            tmp / f"trajectory.{trajectory_format}",
        )
        (tmp / "report.json").write_text(to_json(report), encoding="utf-8")
        markdown = report_markdown(report)  # a log name that is not UTF-8: backslash escapes
        (tmp / "report.md").write_text(markdown, encoding="utf-8", errors="backslashreplace")
        progress("plotting")
        intervals = vo_interval_errors(est, aligned)
        note = None if health.ok else f"Health check failed: {health.summary()}"
        overview_figure(est, aligned, truth, intervals, tmp / "overview.png", note)
        if est.planar is not None and np.ptp(est.planar.yaw_rad) > TURNING_RAD:
            wheels = planar_tracks(est, aligned, robot)[1]
            path_figure(
                est, aligned, planar_truth(est, aligned), (wheels.x_m, wheels.y_m), tmp / "path.png"
            )
        if mcap_out is not None:
            with atomic_file(Path(mcap_out), force, inputs) as part:
                export.write_mcap(est, part, aligned.start_ns, copy_from=sources)
        if tum_out is not None:
            with atomic_file(Path(tum_out), force, inputs) as part:
                export.write_tum_track(part, *(planar_files or along)["estimate"], aligned.start_ns)
        if tum_all is not None:
            with atomic_dir(Path(tum_all), force, inputs) as folder:
                export.write_tum_all(folder, planar_files, along, aligned.start_ns)
    return EstimateRun(report, est, aligned, out)


MAX_SEED = 2**32 - 1
MIN_VO_RATE_HZ = 1e-3
# option -> (SimulateOptions field, low, high, unit); both ends allowed. The simulator
# runs 4,500-7,500 samples/s, so 3600 s takes 8-13 minutes; VO comes at most once a sample.
SIM_RANGES: dict[str, tuple[str, float, float, str]] = {
    "--fdr": ("fdr_n", 0.0, 1e4, "N"),
    "--fdr-amplitude": ("fdr_amplitude_n", 0.0, 1e4, "N"),
    "--fdr-speed-coeff": ("fdr_speed_coeff_ns_per_m", 0.0, 1e4, "N s/m"),
    "--duration": ("duration_s", 15.0, 3600.0, "s"),
    "--vo-rate": ("vo_rate_hz", 0.0, 1000.0, "Hz"),
    "--vo-noise": ("vo_noise_m", 0.0, 10.0, "m"),
}


@dataclass(frozen=True)
class SimulateOptions:
    scenario: str = "paper"
    seed: int = 0
    terrain: str = "alumina"
    fdr_n: float = 16.0
    fdr_amplitude_n: float = 0.5
    fdr_speed_coeff_ns_per_m: float = 0.0
    duration_s: float | None = None
    vo_rate_hz: float = 1.0
    vo_noise_m: float = 0.003
    vo_dropout: float = 0.0

    def check(self) -> None:
        """Refuse options the simulator cannot honour (named as on the command line).

        Ranges: SIM_RANGES; NaN and infinity fail every range.
        """
        if self.scenario not in SCENARIOS:
            raise ConfigError(f"--scenario '{self.scenario}' is not one of: {', '.join(SCENARIOS)}")
        if self.terrain not in TERRAINS:
            raise ConfigError(f"--terrain '{self.terrain}' is not one of: {', '.join(TERRAINS)}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, numbers.Integral):
            raise ConfigError(f"--seed must be a whole number, got {self.seed!r}")
        if not 0 <= self.seed <= MAX_SEED:
            raise ConfigError(f"--seed must be between 0 and {MAX_SEED}, got {self.seed}")
        for option, (field, low, high, unit) in SIM_RANGES.items():
            value = getattr(self, field)
            if value is None:
                continue
            if not low <= value <= high:
                raise ConfigError(
                    f"{option} must be between {low:g} and {high:g} {unit}, got {value:g}"
                )
        if not 0 <= self.vo_dropout < 1:
            raise ConfigError(f"--vo-dropout must be in [0, 1), got {self.vo_dropout:g}")
        if 0 < self.vo_rate_hz < MIN_VO_RATE_HZ:
            raise ConfigError(
                f"--vo-rate must be 0 (no VO) or at least {MIN_VO_RATE_HZ:g} Hz,"
                f" got {self.vo_rate_hz:g}"
            )
        if self.duration_s is not None and self.scenario != "long":
            raise ConfigError(
                f"--duration applies to --scenario long only ({self.scenario} has a fixed length)"
            )
        if self.fdr_amplitude_n > self.fdr_n:
            raise ConfigError(
                f"--fdr-amplitude {self.fdr_amplitude_n:g} N is larger than --fdr"
                f" {self.fdr_n:g} N, so F_dr would turn negative; lower --fdr-amplitude"
            )


def simulate_columns(
    opts: SimulateOptions,
    plant: Plant | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> dict[str, np.ndarray]:
    """Simulate a scenario; returns the log's columns (canonical names, with truth).

    `progress(done, total)` is called every few thousand samples.
    """
    sc = scenario(opts.scenario, opts.seed, opts.duration_s)
    cfg = SimConfig(
        plant=plant or Plant(),
        terrain=TERRAINS[opts.terrain],
        speed_ref_mps=sc.speed_ref(),
        duration_s=sc.duration_s,
        fdr_mean_n=opts.fdr_n,
        fdr_amplitude_n=opts.fdr_amplitude_n,
        fdr_speed_coeff_ns_per_m=opts.fdr_speed_coeff_ns_per_m,
        vo_rate_hz=opts.vo_rate_hz,
        vo_noise_m=opts.vo_noise_m,
        vo_dropout=opts.vo_dropout,
        seed=opts.seed,
    )
    if isinstance(sc, PlanarScenario):
        return simulate_planar(cfg, sc)
    return simulate(cfg, progress)


def run_simulate(
    out_path: str | Path,
    opts: SimulateOptions,
    robot: Robot | None = None,
    force: bool = False,
    progress: Callable[[int, int], None] | None = None,
    inputs: Sequence[str | Path] = (),
) -> dict[str, np.ndarray]:
    """`slipcli simulate`: write a simulated log with truth (CSV, CSV.gz, Parquet or MCAP).

    `inputs` (the robot file) are never written over."""
    out_path = Path(out_path)
    as_mcap = out_path.name.lower().endswith(".mcap")
    if not as_mcap and not out_path.name.lower().endswith(TABLE_FORMATS):
        raise OutputError(
            f"{out_path}: unknown log type; use one of {', '.join(TABLE_FORMATS)}, .mcap"
        )
    opts.check()
    plant = robot.plant if robot else Plant()
    with atomic_file(out_path, force, [Path(p) for p in inputs]) as tmp:
        cols = simulate_columns(opts, plant, progress)
        if as_mcap:
            write_log_mcap(cols, tmp, plant.gear_ratio)
        else:
            write_table(cols, tmp)
    return cols


@dataclass(frozen=True)
class TuneRun:
    report: dict[str, Any]
    out_dir: Path
    written: Path | None


def run_tune(
    log_paths: list[str | Path],
    robot_path: str | Path | None = None,
    *,
    reference: str | None = None,
    model: str = "constant",
    method: Method | str = Method.A,
    torque_scale: bool = False,
    write: str | Path | None = None,
    out_dir: str | Path | None = None,
    force: bool = False,
    progress: Progress = _quiet,
    read_options: ReadOptions = DEFAULT_OPTIONS,
) -> TuneRun:
    """`slipcli tune-fdr`: fit F_dr (or a + b|V|), and with `torque_scale` the torque gain,
    for the estimator `method`, to logs with a position reference."""
    from slipcli.evaluation import tune
    from slipcli.report.plots import tune_figure

    if not log_paths:
        raise ConfigError("tune-fdr needs at least one log")
    if model not in ("constant", "linear"):
        raise ConfigError(f"--model must be constant or linear, got '{model}'")
    try:
        method = Method(method)
    except ValueError:
        raise ConfigError(f"--method: unknown method '{method}'") from None
    paths = [Path(p) for p in log_paths]
    robot = load_robot(robot_path)
    out = Path(out_dir) if out_dir else default_out_dir(paths[0]).with_suffix(".tune.slipcli")
    inputs = paths + ([Path(robot_path)] if robot_path is not None else [])
    _check_extras(out, [Path(write)] if write is not None else [], force, inputs)
    plant = robot.plant
    names = (tune.FDR,) + ((tune.SPEED,) if model == "linear" else ())
    names += (tune.SCALE,) if torque_scale else ()
    initial = {
        tune.FDR: plant.driving_resistance_n,
        tune.SPEED: plant.driving_resistance_speed_ns_per_m,
        tune.SCALE: plant.torque_scale,
    }
    start = np.array([initial[n] for n in names])
    with atomic_dir(out, force, inputs) as tmp:
        progress("reading")
        aligned = [align(open_log(p, robot, read_options), robot) for p in paths]
        runs = [
            tune.prepare(str(p), a, robot, reference, method)
            for p, a in zip(paths, aligned, strict=True)
        ]
        progress("fitting")
        together = tune.fit(runs, names, start)
        per_run = [tune.fit([r], names, start) for r in runs] if len(runs) > 1 else [together]
        fitted = dict(zip(names, together.params, strict=True))
        tuned = tune.robot_with(robot, fitted)
        cross = []
        for a in aligned:
            if a.vo is not None and a.vo.time_s.size >= 3:
                b = estimate(a, tuned, Method.B)
                full = b.update_full
                cross.append(float(np.mean(b.update_fdr_n[full])) if full.any() else None)
            else:
                cross.append(None)
        report = {
            "logs": [str(p) for p in paths],
            "model": model,
            "method": method.value,
            "reference": {"absolute": "truth"}.get(runs[0].kind, "vo"),
            "fit": {
                n: {
                    "value": float(together.params[i]),
                    "low_95": float(together.low[i]),
                    "high_95": float(together.high[i]),
                }
                for i, n in enumerate(names)
            },
            "correlation": {
                f"{a}/{b}": float(together.correlation[i, j])
                for i, a in enumerate(names)
                for j, b in enumerate(names)
                if j > i
            },
            "initial": {n: float(start[i]) for i, n in enumerate(names)},
            "rmse_start_m": together.rmse_start_m,
            "rmse_fit_m": together.rmse_fit_m,
            "warnings": list(together.warnings),
            "runs": [
                {
                    "log": r.name,
                    "fit": {n: float(f.params[i]) for i, n in enumerate(names)},
                    "low_95": {n: float(f.low[i]) for i, n in enumerate(names)},
                    "high_95": {n: float(f.high[i]) for i, n in enumerate(names)},
                    "warnings": list(f.warnings),
                    "rmse_before_m": together.rmse_before_m[k],
                    "rmse_after_m": together.rmse_after_m[k],
                    "estimation_b_mean_fdr_n": cross[k],
                }
                for k, (r, f) in enumerate(zip(runs, per_run, strict=True))
            ],
            "evaluations": together.evaluations,
        }
        progress("plotting")
        surface = tune.error_surface(runs, together)
        errors = [(r.time_s, r.residual(fitted), r.name) for r in runs]
        tune_figure(surface, together, errors, tmp / "tune.png")
        (tmp / "tune.json").write_text(to_json(report), encoding="utf-8")
        written = None
        if write is not None:
            text = (
                Path(robot_path).read_text(encoding="utf-8") if robot_path else render_robot(robot)
            )
            keys = {
                tune.FDR: "driving_resistance_n",
                tune.SPEED: "driving_resistance_speed_ns_per_m",
                tune.SCALE: "torque_scale",
            }
            values = {keys[n]: v for n, v in fitted.items()}
            with atomic_file(Path(write), force, inputs) as part:
                part.write_text(set_plant_values(text, values, str(write)), encoding="utf-8")
            written = Path(write)
    return TuneRun(report, out, written)
