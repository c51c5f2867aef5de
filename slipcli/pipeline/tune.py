"""`slipcli tune-fdr`: fit the driving resistance (and the torque gain) to logs with a
position reference.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from slipcli.choices import TUNE_MODELS, TUNE_REFERENCES, TuneModel, TuneReference
from slipcli.errors import ConfigError
from slipcli.estimation.run import Method, estimate
from slipcli.logs import open_log
from slipcli.logs.align import align
from slipcli.logs.options import DEFAULT_OPTIONS, ReadOptions
from slipcli.pipeline.common import Progress, _check_extras, _quiet, default_out_dir
from slipcli.report.files import atomic_dir, atomic_file, to_json
from slipcli.robot import load_robot, render_robot, set_plant_values

if TYPE_CHECKING:
    from slipcli.evaluation.tune_turning import ChiFit


@dataclass(frozen=True)
class TuneRun:
    report: dict[str, Any]
    out_dir: Path
    written: Path | None


def run_tune(
    log_paths: list[str | Path],
    robot_path: str | Path | None = None,
    *,
    reference: TuneReference | None = None,
    model: TuneModel = "constant",
    method: Method | str = Method.A,
    torque_scale: bool = False,
    turning: bool = False,
    write: str | Path | None = None,
    out_dir: str | Path | None = None,
    force: bool = False,
    progress: Progress = _quiet,
    read_options: ReadOptions = DEFAULT_OPTIONS,
) -> TuneRun:
    """`slipcli tune-fdr`: fit F_dr (or a + b|V|), and with `torque_scale` the torque gain,
    for the estimator `method`, to logs with a position reference; with `turning` the
    track width factor (from the heading) and the turning resistance too (tune_turning).

    log_paths: the logs; robot_path: their robot file (None: built-in); model: constant or
    linear (a + b|V|); write: a robot file to write with the fitted values; out_dir: the
    output folder (None: FIRST_LOG.tune.slipcli/), replaced only with `force`;
    progress(stage) is called as stages start; read_options: as for reading.
    """
    from slipcli.evaluation import tune
    from slipcli.evaluation.tune_turning import robot_with_chi
    from slipcli.report.plots import tune_figure

    if not log_paths:
        raise ConfigError("tune-fdr needs at least one log")
    if model not in TUNE_MODELS:
        raise ConfigError(f"--model must be one of {', '.join(TUNE_MODELS)}, got '{model}'")
    if reference is not None and reference not in TUNE_REFERENCES:
        refs = ", ".join(TUNE_REFERENCES)
        raise ConfigError(f"--reference must be one of {refs}, got '{reference}'")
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
    names += (tune.TURN,) if turning else ()
    initial = {
        tune.FDR: plant.driving_resistance_n,
        tune.SPEED: plant.driving_resistance_speed_ns_per_m,
        tune.SCALE: plant.torque_scale,
        tune.TURN: plant.turning_resistance_ns_per_rad,
    }
    start = np.array([initial[n] for n in names])
    with atomic_dir(out, force, inputs) as tmp:
        progress("reading")
        aligned = [align(open_log(p, robot, read_options), robot) for p in paths]
        chi = None
        if turning:
            chi = _fit_chi(paths, aligned, robot, reference)
            robot = robot_with_chi(robot, chi.value)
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
            }
            | _chi_report(chi),
            "correlation": {
                f"{a}/{b}": float(together.correlation[i, j])
                for i, a in enumerate(names)
                for j, b in enumerate(names)
                if j > i
            },
            "separability": {
                f"{a}/{b}": float(together.separability[i, j])
                for i, a in enumerate(names)
                for j, b in enumerate(names)
                if j > i and together.separability is not None
            },
            "initial": {n: float(start[i]) for i, n in enumerate(names)}
            | ({"track_width_factor": plant.track_width_factor} if chi is not None else {}),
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
                tune.TURN: "turning_resistance_ns_per_rad",
            }
            values = {keys[n]: v for n, v in fitted.items()}
            if chi is not None:
                values["track_width_factor"] = chi.value
            with atomic_file(Path(write), force, inputs) as part:
                part.write_text(set_plant_values(text, values, str(write)), encoding="utf-8")
            written = Path(write)
    return TuneRun(report, out, written)


def _fit_chi(paths: list[Path], aligned, robot, reference: TuneReference | None) -> ChiFit:
    """track_width_factor from the heading: against truth yaw when every log has it (or
    --reference truth), else VO yaw."""
    from slipcli.evaluation.tune_turning import fit_track_width_factor

    has_yaw = all(a.truth is not None and a.truth.yaw_rad is not None for a in aligned)
    ref = reference or ("truth" if has_yaw else "vo")
    return fit_track_width_factor(
        [(str(p), a) for p, a in zip(paths, aligned, strict=True)], robot, ref
    )


def _chi_report(chi: ChiFit | None) -> dict[str, dict[str, float]]:
    if chi is None:
        return {}
    return {
        "track_width_factor": {
            "value": chi.value,
            "low_95": chi.low,
            "high_95": chi.high,
            "intervals": chi.intervals,
        }
    }
