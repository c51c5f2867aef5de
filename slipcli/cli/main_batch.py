"""`slipcli batch`."""

from __future__ import annotations

import sys
from pathlib import Path

import click

from slipcli.cli.common import (
    _Failure,
    force_option,
    json_option,
    out_option,
    robot_option,
    skip_damaged_option,
)
from slipcli.estimation.methods import BATCH_METHODS


@click.command(short_help="Estimate every log under FOLDER and gate the results (CI).")
@click.argument("folder", type=click.Path(path_type=Path))
@robot_option
@click.option(
    "--method",
    type=click.Choice(list(BATCH_METHODS)),
    default="B",
    show_default=True,
    help="A, B, kalman or smoothed; both: A and B; all: every method (B is skipped for runs"
    " without VO).",
)
@out_option("FOLDER/slipcli-batch")
@click.option(
    "--jobs",
    type=click.IntRange(min=1),
    default=None,
    help="Parallel processes. Default: all cores.",
)
@click.option(
    "--junit",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="Write JUnit XML: one testcase per run.",
)
@click.option(
    "--fail-if",
    "gates",
    multiple=True,
    metavar="EXPR",
    help="Gate on a summary metric, e.g. 'rmse_m > 0.05'. Repeatable.",
)
@click.option(
    "--baseline",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="A previous summary.json: flag runs whose rmse regressed.",
)
@click.option(
    "--tolerance",
    type=float,
    default=0.1,
    show_default=True,
    help="Relative regression allowed against --baseline.",
)
@click.option(
    "--scheduler",
    default=None,
    metavar="ADDRESS",
    help="Run on an existing Dask distributed cluster (pip install 'slipcli[dask]').",
)
@click.option(
    "--timeout",
    "timeout_s",
    type=float,
    default=None,
    metavar="SECONDS",
    help="Stop a run that takes longer; it becomes an error row. Default: no limit.",
)
@force_option
@json_option("the summary")
@skip_damaged_option
def batch(
    folder,
    robot_path,
    method,
    out_dir,
    jobs,
    junit,
    gates,
    baseline,
    tolerance,
    scheduler,
    timeout_s,
    force,
    as_json,
    read_options,
) -> None:
    """Estimate every log under FOLDER and gate the results, e.g. in CI.

    Finds CSV, CSV.gz, Parquet and MCAP files and ROS 2 bag folders; a `run.yaml` beside
    `run.mcap`, or a `robot.yaml` in its folder, overrides --robot for that run. Exit code:
    0 all runs pass, 1 a gate failed or a run errored, 2 bad usage.

    Example:

        slipcli batch runs/ --fail-if 'rmse_m > 0.05' --junit report.xml
    """
    from slipcli.batch import run_batch
    from slipcli.report.files import to_json

    bar = None

    def progress(total: int):
        nonlocal bar
        if not sys.stderr.isatty():
            return lambda n: None
        bar = click.progressbar(length=total, label="slipcli batch", file=sys.stderr)
        bar.__enter__()
        return bar.update

    try:
        result = run_batch(
            folder,
            robot_path,
            method=method,
            out_dir=out_dir,
            jobs=jobs,
            gates=gates,
            baseline=baseline,
            tolerance=tolerance,
            junit=junit,
            scheduler=scheduler,
            force=force,
            timeout_s=timeout_s,
            progress=progress,
            read_options=read_options,
        )
    finally:
        if bar is not None:
            bar.__exit__(None, None, None)
    if as_json:
        click.echo(to_json({"runs": result.rows, "aggregates": result.aggregates}), nl=False)
    else:
        click.echo(_batch_summary(result))
    if not result.passed:
        raise _Failure("some runs failed a gate or errored (see above)", 1)


def _batch_summary(result) -> str:
    def num(v):
        return "n/a" if v is None else f"{v:.4g}"

    lines = [
        f"{'run':<36} {'method':<8} {'status':<7} {'rmse_m':>9} {'baseline':>14}"
        f" {'its rmse_m':>10} {'improve':>8} {'drift%':>8}"
    ]
    for r in [*result.rows, *result.aggregates]:
        lines.append(
            f"{r['run']:<36} {r['method']:<8} {r['status']:<7} {num(r['rmse_m']):>9}"
            f" {r['best_baseline'] or '':>14} {num(r['baseline_rmse_m']):>10}"
            f" {num(r['improvement']):>8} {num(r['drift_pct']):>8}"
        )
        if r.get("message"):
            lines.append(f"    {r['message']}")
    lines += _robot_files(result.rows)
    lines.append(
        f"wrote {result.out_dir}/ (summary.csv, summary.json, summary.md, summary.png, one"
        " folder per run)"
    )
    return "\n".join(lines)


def _robot_files(rows: list[dict]) -> list[str]:
    """Which robot file each run used (a folder's robot.yaml overrides --robot)."""
    used: dict[str, list[str]] = {}
    for r in rows:
        runs = used.setdefault(r.get("robot_file") or "<built-in>", [])
        if r["run"] not in runs:
            runs.append(r["run"])
    if len(used) == 1:
        return [f"robot file: {next(iter(used))} (every run)"]
    return ["robot files:"] + [f"  {file}: {', '.join(runs)}" for file, runs in used.items()]
