"""`slipcli estimate`: read -> align -> estimate -> metrics -> report files."""

from __future__ import annotations

import dataclasses
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from slipcli.data import Aligned
from slipcli.errors import ConfigError
from slipcli.estimation.run import Estimate, Method, estimate
from slipcli.evaluation import tracks
from slipcli.evaluation.health import Health, check_health
from slipcli.evaluation.metrics import (
    baseline_tracks,
    compute_metrics,
    split_vo,
    truth_on_grid,
    vo_interval_errors,
)
from slipcli.evaluation.planar import planar_metrics, planar_tracks, planar_truth
from slipcli.logs import open_log
from slipcli.logs.align import align
from slipcli.logs.mcap_files import mcap_sources
from slipcli.logs.options import DEFAULT_OPTIONS, ReadOptions
from slipcli.pipeline.common import (
    Progress,
    _check_extras,
    _quiet,
    default_out_dir,
    provenance,
)
from slipcli.report import export
from slipcli.report.background import in_background
from slipcli.report.files import atomic_dir, atomic_file, to_json, write_csv_parts, write_table
from slipcli.report.markdown import report_markdown
from slipcli.report.plots import overview_figure, path_figure
from slipcli.robot import Robot, load_robot, render_robot, with_overrides


@dataclass(frozen=True)
class EstimateRun:
    report: dict[str, Any]
    estimate: Estimate
    aligned: Aligned
    out_dir: Path


TRAJECTORY_FORMATS = ("csv", "parquet")
TURNING_RAD = 0.1  # a run whose heading spans more than this also gets path.png


def trajectory_columns(
    est: Estimate,
    truth: dict[str, np.ndarray],
    start_ns: int = 0,
    rows: slice = slice(None),
) -> dict[str, np.ndarray]:
    """trajectory.csv: estimate, wheel odometry, truth and errors; rounded to 1 us, 1 um, 1e-6.

    `t` is the log's own time (its first stamp `start_ns` plus the estimator's time).
    Rounding happens here, once, so CSV and Parquet hold the same numbers. est: the
    estimate; truth: truth signals on its time base; rows: only these rows (every value is
    made from its own row, so the parts of a table are the whole table's rows).
    """
    cols = {
        "t": est.time_s[rows] + start_ns * 1e-9,
        "x": est.x_m[rows],
        "v": est.v_mps[rows],
        "slip_l": est.slip_l[rows],
        "slip_r": est.slip_r[rows],
        "fdr": est.fdr_n[rows],
        "x_wo": est.x_wo_m[rows],
        "v_wo": est.v_wo_mps[rows],
    }
    for name in ("x_std_m", "v_std_mps"):  # the Kalman methods' 1-sigma
        values = getattr(est, name, None)
        if values is not None:
            cols[name.rsplit("_", 1)[0]] = values[rows]
    if "x_m" in truth:
        gt_x = truth["x_m"][rows]
        cols.update(gt_x=gt_x, err_x=cols["x"] - gt_x, err_x_wo=cols["x_wo"] - gt_x)
    if "v_mps" in truth:
        cols.update(gt_v=truth["v_mps"][rows], err_v=cols["v"] - truth["v_mps"][rows])
    if est.planar is not None:
        # x, y, yaw: the planar pose (estimation.planar); s: the distance along the path that
        # the longitudinal methods estimate (and err_x, gt_x score). Straight runs: x == s.
        p = est.planar
        cols.update(x=p.x_m[rows], y=p.y_m[rows], yaw=p.yaw_rad[rows], s=est.x_m[rows])
        if p.y_std_m is not None:  # the Kalman methods' 1-sigma of y and yaw
            cols.update(y_std=p.y_std_m[rows], yaw_std=p.yaw_std_rad[rows])
    out = {k: _round_micro(v) for k, v in cols.items()}
    out["moving"] = est.moving[rows].astype(np.int8)
    return _order(out)


def _round_micro(values: np.ndarray) -> np.ndarray:
    """`np.round(values, 6) + 0.0` (+ 0.0: no "-0.0" cells) in one new array: numpy's round
    is this multiply, rint and divide, each into a new array of the one-hour log's 29 MB."""
    out = np.multiply(values, 1e6)
    np.rint(out, out=out)
    out /= 1e6
    out += 0.0
    return out


def _order(cols: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The README's column order: t, x, v, slip_l, slip_r, fdr, x_wo, v_wo, moving, the rest."""
    head = ("t", "x", "v", "slip_l", "slip_r", "fdr", "x_wo", "v_wo", "moving")
    return {**{k: cols[k] for k in head}, **{k: v for k, v in cols.items() if k not in head}}


# trajectory.csv is made and written this many rows at a time: made whole, an hour's 17
# rounded columns are 0.5 GB of fresh memory, and on the one-hour log their page faults
# cost more CPU than the rounding (one part: 9 MB, its memory reused by the next).
CSV_PART_ROWS = 1 << 16


def _write_trajectory(
    est: Estimate,
    truth: dict[str, np.ndarray],
    start_ns: int,
    path: Path,
    stop: threading.Event | None = None,
) -> None:
    """trajectory.csv or .parquet at `path` (trajectory_columns of est, truth, start_ns);
    the CSV in parts of CSV_PART_ROWS rows, the same text as written whole. stop: as for
    write_csv_parts."""
    if path.suffix == ".parquet":
        write_table(trajectory_columns(est, truth, start_ns), path)
        return
    n = est.time_s.size
    starts = range(0, max(n, 1), CSV_PART_ROWS)  # an empty estimate: the header alone
    parts = (trajectory_columns(est, truth, start_ns, slice(i, i + CSV_PART_ROWS)) for i in starts)
    write_csv_parts(parts, path, stop)


def _plots(
    est: Estimate,
    aligned: Aligned,
    robot: Robot,
    truth: dict[str, np.ndarray],
    health: Health,
    folder: Path,
) -> None:
    """overview.png, and path.png for a run that turns, into `folder`: the estimate `est` of
    the log `aligned` (`robot`'s) with `truth` on est's time base and the `health` check."""
    intervals = vo_interval_errors(est, aligned)
    note = None if health.ok else f"Health check failed: {health.summary()}"
    overview_figure(est, aligned, truth, intervals, folder / "overview.png", note)
    if est.planar is not None and np.ptp(est.planar.yaw_rad) > TURNING_RAD:
        wheels = planar_tracks(est, aligned, robot)[1]
        path_figure(
            est, aligned, planar_truth(est, aligned), (wheels.x_m, wheels.y_m), folder / "path.png"
        )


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

    log_path: the log; robot_path: its robot file (None: built-in); method: the method
    (None: B with VO, else A); fdr_n: F_dr_hat overriding the robot file; out_dir: the
    output folder (None: next to the log), replaced only with `force`; progress(stage) is
    called as stages start; read_options: as for reading (`--skip-damaged`).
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
        log = open_log(log_path, robot, read_options)
        aligned = align(log, robot)
        if holdout_vo is not None and (aligned.vo is None or aligned.vo.time_s.size < 2):
            raise ConfigError(f"{log_path}: --holdout-vo needs VO poses and the log has none")
        fused, withheld = split_vo(aligned.vo, holdout_vo)
        aligned = dataclasses.replace(aligned, vo=fused)
        progress("estimating")
        est = estimate(aligned, robot, None if method is None else Method(method))
        progress("evaluating")
        truth = truth_on_grid(est, aligned)  # once: 0.3 s of interpolation on an hour's log
        trajectory = tmp / f"trajectory.{trajectory_format}"
        start_ns, on_grid = aligned.start_ns, dict(truth)  # what the writer reads, fixed now

        def write_trajectory(stop: threading.Event) -> None:
            _write_trajectory(est, on_grid, start_ns, trajectory, stop)

        # trajectory.csv is written on a thread while the scoring, reports and plots run:
        # formatting its numbers is most of a long log's writing and leaves the GIL free
        with in_background(write_trajectory):
            baselines = baseline_tracks(est, aligned, robot)
            report = compute_metrics(est, aligned, baselines, withheld, truth)
            if "holdout" in report:
                report["holdout"]["every"] = holdout_vo
                report["holdout"]["withheld_time_s"] = withheld.time_s.tolist()
            health = check_health(est, aligned, robot, truth)
            planar = planar_metrics(est, aligned, robot)
            if planar is not None:
                report["planar"] = planar
            report = {
                "log": str(log_path),
                "start_time_s": aligned.start_ns * 1e-9,
                **provenance(log_path, robot, log.sha256),
                **report,
                "warnings": list(aligned.warnings) + list(health.warnings),
                "health": health.to_dict(),
                "rates": aligned.rates,
            }
            if est.noise:  # kalman / smoothed: the levels used (the IMU's where the log has one)
                report["noise_levels"] = {  # inf: the log's IMU left out (fusion.MIN_FIT_POSES)
                    k: float(v) if np.isfinite(v) else "off" for k, v in est.noise.items()
                }
            along = tracks.along_tracks(est, aligned, baselines, truth)
            turning = est.planar is not None and np.ptp(est.planar.yaw_rad) > TURNING_RAD
            two_d = planar is not None or turning  # --tum-all writes 2-D poses
            planar_files = tracks.planar_tum_tracks(est, aligned, robot) if two_d else None
            report["tum"] = tracks.tum_block(est, along, planar_files)
            report["robot_yaml"] = render_robot(robot)
            progress("writing")
            (tmp / "report.json").write_text(to_json(report), encoding="utf-8")
            markdown = report_markdown(report)  # a log name not in UTF-8: backslash escapes
            (tmp / "report.md").write_text(markdown, encoding="utf-8", errors="backslashreplace")
            progress("plotting")
            _plots(est, aligned, robot, truth, health, tmp)
        # the exports only once trajectory.csv is written: a failed run leaves none of them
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
