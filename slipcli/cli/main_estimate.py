"""`slipcli estimate`."""

from __future__ import annotations

import contextlib
import sys
from pathlib import Path
from typing import Any

import click

from slipcli.cli.common import (
    _warn,
    force_option,
    json_option,
    out_option,
    robot_option,
    skip_damaged_option,
)
from slipcli.estimation.methods import Method

LONG_LOG_BYTES = 20_000_000  # show a progress bar for logs bigger than this (on a terminal)


@contextlib.contextmanager
def _progress(log_path: Path):
    """A stage progress bar on a terminal for long logs; silent otherwise."""
    stages = ["reading", "estimating", "evaluating", "writing", "plotting"]
    big = log_path.is_file() and log_path.stat().st_size > LONG_LOG_BYTES
    if not (big and sys.stderr.isatty()):
        yield lambda stage: None
        return
    with click.progressbar(length=len(stages), label="slipcli", file=sys.stderr) as bar:
        started = []

        def stage_started(stage: str) -> None:
            bar.label = stage  # the bar counts finished stages
            bar.update(1 if started else 0)
            started.append(stage)

        yield stage_started


def _summary(report: dict[str, Any], out_dir: Path, *also: Path | None) -> str:
    """The screen summary, what was written into `out_dir`, and `also` (the --mcap-out,
    --tum and --tum-all outputs given)."""
    from slipcli.report.markdown import summary_text

    written = ", ".join(sorted(p.name for p in out_dir.iterdir() if not p.name.startswith(".")))
    text = summary_text(report) + f"\n  wrote {out_dir}/ ({written})"
    extra = [f"{p}/" if Path(p).is_dir() else str(p) for p in also if p is not None]
    return text + (f" and {', '.join(extra)}" if extra else "")


@click.command()
@click.argument("log", type=click.Path(path_type=Path))
@robot_option
@click.option(
    "--method",
    type=click.Choice([m.value for m in Method]),
    default=None,
    help="A: constant F_dr; B: with VO updates (the paper's); kalman: Kalman filter of the same"
    " model with wheel speed and VO; smoothed: its RTS smoother (offline)."
    " Default: B if the log has VO, else A.",
)
@click.option(
    "--fdr",
    "fdr_n",
    type=float,
    default=None,
    help="Driving resistance F_dr_hat [N] (initial value for B); overrides the robot file.",
)
@out_option("next to the log, LOG_NAME.slipcli/")
@force_option
@click.option(
    "--mcap-out",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="Also write the result as MCAP (Foxglove: pose and state time series).",
)
@click.option(
    "--mcap-out-with-input",
    "mcap_with_input",
    is_flag=True,
    help="--mcap-out also holds a copy of every topic of the input MCAP file or ROS 2 bag.",
)
@click.option(
    "--tum",
    "tum_out",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="Also write the trajectory in TUM format (t x y z qx qy qz qw), e.g. for evo"
    " (B: its continuous track, report.json 'tum').",
)
@click.option(
    "--tum-all",
    "tum_all",
    type=click.Path(file_okay=False, path_type=Path),
    default=None,
    metavar="DIR",
    help="Also write a folder of TUM files: estimate, wheel_odometry, each VO baseline, vo and"
    " truth (when the log has it), for e.g. 'evo_ape tum truth.tum estimate.tum'.",
)
@click.option(
    "--holdout-vo",
    type=click.IntRange(min=2),
    default=None,
    metavar="K",
    help="Withhold every K-th VO pose from fusion and score every method and baseline on them.",
)
@click.option(
    "--format",
    "trajectory_format",
    type=click.Choice(["csv", "parquet"]),
    default="csv",
    show_default=True,
    help="trajectory file type; Parquet is about 20x faster to write and 5x smaller.",
)
@json_option("the report")
@skip_damaged_option
def estimate(
    log: Path,
    robot_path,
    method,
    fdr_n,
    out_dir,
    force,
    mcap_out,
    mcap_with_input,
    tum_out,
    tum_all,
    holdout_vo,
    trajectory_format,
    as_json,
    read_options,
) -> None:
    """Estimate position, velocity, slip and F_dr from LOG and write a report.

    LOG is a CSV, CSV.gz, Parquet or MCAP file, or a ROS 2 bag folder. Writes
    trajectory.csv, report.json, report.md and overview.png into the output folder.

    Example:

        slipcli estimate sample_logs/paper.csv --method B --fdr 14
    """
    from slipcli.memory import keep_freed_memory
    from slipcli.pipeline import run_estimate
    from slipcli.report.files import to_json

    keep_freed_memory()  # a long log's arrays reuse freed pages (slipcli.memory)
    with _progress(log) as progress:
        run = run_estimate(
            log,
            robot_path,
            method=method,
            fdr_n=fdr_n,
            out_dir=out_dir,
            force=force,
            mcap_out=mcap_out,
            mcap_with_input=mcap_with_input,
            tum_out=tum_out,
            tum_all=tum_all,
            holdout_vo=holdout_vo,
            trajectory_format=trajectory_format,
            progress=progress,
            read_options=read_options,
        )
    _warn(run.report["warnings"])
    click.echo(
        to_json(run.report)
        if as_json
        else _summary(run.report, run.out_dir, mcap_out, tum_out, tum_all),
        nl=not as_json,
    )
