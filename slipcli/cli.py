"""The command line: a thin click layer over `slipcli.pipeline`.

This is the one place where a SlipError becomes `Error: ...` and an exit code
(2 for usage and configuration, 1 for data); `--debug` shows the traceback instead.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import click

from slipcli import __version__
from slipcli.errors import SlipError, printable
from slipcli.estimation.methods import BATCH_METHODS, Method
from slipcli.report import ledger as files
from slipcli.sim.names import SCENARIOS, TERRAINS

# Everything else is imported inside the command that needs it: `slipcli --help` and tab
# completion must not load numpy, numba, pandas or matplotlib (seconds on a busy machine).

LONG_LOG_BYTES = 20_000_000  # show a progress bar for logs bigger than this (on a terminal)


class _Failure(click.ClickException):
    def __init__(self, message: str, exit_code: int):
        super().__init__(message)
        self.exit_code = exit_code


class _Terminated(BaseException):
    """SIGTERM, raised like KeyboardInterrupt so every `finally` and temp-folder cleanup runs."""


def _stop(signum: int, _frame: Any) -> None:
    # Stop once; a second signal while cleaning up would leave temporary folders behind.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    raise KeyboardInterrupt if signum == signal.SIGINT else _Terminated


@contextlib.contextmanager
def _signal_handlers() -> Iterator[None]:
    """SIGINT and SIGTERM raise in the main thread for the command's duration."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    before = {s: signal.signal(s, _stop) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, handler in before.items():
            signal.signal(s, handler)


def _left_after_interrupt() -> str:
    """The truth about outputs after an interrupt, from what report.files recorded."""
    text = "unfinished outputs were removed, earlier outputs kept"
    if files.LEFT_BEHIND:
        text = "could not remove " + ", ".join(map(str, files.LEFT_BEHIND))
    if files.COMPLETED:
        return f"{text}; finished before the interrupt: {', '.join(map(str, files.COMPLETED))}"
    return f"{text}; nothing new was written"


class SlipGroup(click.Group):
    """Turns library errors into one-line messages with the documented exit codes."""

    def invoke(self, ctx: click.Context) -> Any:
        debug = bool(ctx.params.get("debug"))
        files.COMPLETED.clear()
        files.LEFT_BEHIND.clear()
        try:
            with _signal_handlers():
                return super().invoke(ctx)
        except SlipError as exc:
            if debug:
                raise
            raise _Failure(printable(str(exc)), exc.exit_code) from None
        except (click.ClickException, click.exceptions.Exit, click.Abort):
            raise
        except KeyboardInterrupt:
            raise _Failure(f"interrupted (SIGINT); {_left_after_interrupt()}", 130) from None
        except _Terminated:
            raise _Failure(f"terminated (SIGTERM); {_left_after_interrupt()}", 143) from None
        except Exception as exc:
            if debug:
                raise
            raise _Failure(
                f"internal error: {type(exc).__name__}: {exc} (rerun with --debug for details)", 1
            ) from None


force_option = click.option("--force", is_flag=True, help="Replace existing outputs.")
skip_damaged_option = click.option(
    "--skip-damaged",
    "read_options",
    is_flag=True,
    # not while completing a Tab: ReadOptions would import the readers (seconds)
    callback=lambda ctx, param, value: None if ctx.resilient_parsing else _read_options(value),
    help="Read past damaged MCAP chunks (bad CRC, size or records) with a warning counting"
    " what was lost, instead of failing.",
)


def _read_options(skip_damaged: bool) -> Any:
    from slipcli.logs.mcap_records import ReadOptions

    return ReadOptions(skip_damaged=skip_damaged)


def json_option(what: str) -> Callable:
    return click.option("--json", "as_json", is_flag=True, help=f"Print {what} as JSON.")


def out_option(default_help: str) -> Callable:
    return click.option(
        "--out",
        "out_dir",
        type=click.Path(file_okay=False, path_type=Path),
        default=None,
        help=f"Output folder. Default: {default_help}.",
    )


def version_line() -> str:
    """slipcli's version and its main dependencies', from the installed package metadata
    (nothing heavy is imported)."""
    import platform
    from importlib import metadata

    def version(name: str) -> str:
        try:
            return metadata.version(name)
        except metadata.PackageNotFoundError:
            return "not installed"

    deps = ", ".join(f"{name} {version(name)}" for name in ("numpy", "numba", "mcap"))
    return f"slipcli {__version__} (Python {platform.python_version()}, {deps})"


def _print_version(ctx: click.Context) -> None:
    if ctx.resilient_parsing:  # tab completion
        return
    click.echo(version_line())
    ctx.exit()


robot_option = click.option(
    "--robot",
    "robot_path",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="Robot file (YAML). Default: the built-in paper robot (Table I).",
)


@click.group(cls=SlipGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.option("--debug", is_flag=True, help="Show tracebacks instead of one-line errors.")
@click.option(
    "--version",
    is_flag=True,
    expose_value=False,
    is_eager=True,
    callback=lambda ctx, _param, value: _print_version(ctx) if value else None,
    help="Show slipcli's version and those of Python, numpy, numba and mcap, and exit.",
)
def cli(debug: bool) -> None:
    """Localize wheeled robots from motor torque and encoder logs by slip ratio estimation."""


def _warn(lines) -> None:
    for line in lines:
        click.echo(f"Warning: {printable(line)}", err=True)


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


LONG_SIM_SAMPLES = 60_000  # show simulate's progress bar beyond 60 s simulated (~8 s)


@contextlib.contextmanager
def _sim_progress():
    """`simulate`'s progress(done, total) callback: a bar on a terminal for long runs."""
    bar = None

    def progress(done: int, total: int) -> None:
        nonlocal bar
        if bar is None and total >= LONG_SIM_SAMPLES:
            bar = click.progressbar(length=total, label="simulating", file=sys.stderr)
            bar.__enter__()
        if bar is not None:
            bar.update(done - bar.pos)

    try:
        yield progress if sys.stderr.isatty() else None
    finally:
        if bar is not None:
            bar.__exit__(None, None, None)


def _summary(report: dict[str, Any], out_dir: Path) -> str:
    from slipcli.report.markdown import summary_text

    written = ", ".join(sorted(p.name for p in out_dir.iterdir() if not p.name.startswith(".")))
    return summary_text(report) + f"\n  wrote {out_dir}/ ({written})"


@cli.command()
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
    from slipcli.pipeline import run_estimate
    from slipcli.report.files import to_json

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
        to_json(run.report) if as_json else _summary(run.report, run.out_dir), nl=not as_json
    )


@cli.command()
@click.argument("out", type=click.Path(dir_okay=False, path_type=Path))
@click.option(
    "--scenario",
    type=click.Choice(SCENARIOS),
    default="paper",
    show_default=True,
    help="paper: Sec. V run; stop_and_go: five drive-stop cycles; long: random drive.",
)
@click.option(
    "--seed",
    type=int,
    default=0,
    show_default=True,
    help="Random seed (VO noise, profile), 0 to 2^32-1.",
)
@click.option(
    "--terrain", type=click.Choice(sorted(TERRAINS)), default="alumina", show_default=True
)
@click.option(
    "--fdr",
    "fdr_n",
    type=float,
    default=16.0,
    show_default=True,
    help="Mean driving resistance [N].",
)
@click.option(
    "--fdr-amplitude",
    "fdr_amplitude_n",
    type=float,
    default=0.5,
    show_default=True,
    help="Amplitude of F_dr's slow variation around its mean [N].",
)
@click.option(
    "--fdr-speed-coeff",
    "fdr_speed_coeff_ns_per_m",
    type=float,
    default=0.0,
    show_default=True,
    help="Speed-dependent resistance: F_dr += coeff * |V| [N s/m].",
)
@click.option(
    "--duration",
    "duration_s",
    type=float,
    default=None,
    help="Duration of the long scenario, 15 to 3600 s. Default: 300.",
)
@click.option(
    "--vo-rate",
    "vo_rate_hz",
    type=float,
    default=1.0,
    show_default=True,
    help="VO poses per second, 0 (none) to 1000.",
)
@click.option(
    "--vo-noise", "vo_noise_m", type=float, default=0.003, show_default=True, help="VO noise [m]."
)
@click.option(
    "--vo-dropout",
    type=float,
    default=0.0,
    show_default=True,
    help="Probability that a VO pose is missing.",
)
@robot_option
@force_option
def simulate(out: Path, robot_path, force, **options) -> None:
    """Simulate a log with known truth (the plant of eqs. (1)-(5)) into OUT.

    OUT ends in .csv, .csv.gz or .parquet (truth columns gt_x, gt_v, gt_slip_l, gt_slip_r,
    gt_fdr), or .mcap (ROS 2: /joint_states, /vo/odom, truth on /ground_truth/odom).

    Example:

        slipcli simulate run.csv --scenario paper --seed 1
    """
    from slipcli.pipeline import SimulateOptions, run_simulate
    from slipcli.robot import load_robot

    robot = load_robot(robot_path) if robot_path else None
    inputs = [robot_path] if robot_path else []
    with _sim_progress() as progress:
        cols = run_simulate(
            out, SimulateOptions(**options), robot, force, progress=progress, inputs=inputs
        )
    seconds = cols["t"][-1] - cols["t"][0]
    click.echo(f"wrote {out}: {cols['t'].size} samples, {seconds:.1f} s, {options['scenario']}")


@cli.command()
@click.argument("log", type=click.Path(path_type=Path))
@robot_option
@json_option("the description")
@skip_damaged_option
def info(log: Path, robot_path, as_json, read_options) -> None:
    """Describe LOG: duration, topics or columns, and what feeds each slipcli input.

    For MCAP files and ROS 2 bags this reads only the summary (instant on large files).

    Example:

        slipcli info run.mcap --robot my_robot.yaml
    """
    from slipcli.logs.info import format_info, log_info
    from slipcli.report.files import to_json
    from slipcli.robot import load_robot

    described = log_info(log, load_robot(robot_path), read_options)
    click.echo(to_json(described) if as_json else format_info(described), nl=not as_json)


@cli.command()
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
    lines.append(
        f"wrote {result.out_dir}/ (summary.csv, summary.json, summary.md, one folder per run)"
    )
    return "\n".join(lines)


@cli.command("tune-fdr")
@click.argument("logs", nargs=-1, required=True, type=click.Path(path_type=Path))
@robot_option
@click.option(
    "--reference",
    type=click.Choice(["truth", "vo"]),
    default=None,
    help="Position reference. Default: truth columns if present, else VO poses.",
)
@click.option(
    "--model",
    type=click.Choice(["constant", "linear"]),
    default="constant",
    show_default=True,
    help="linear: F_dr = a + b |V|.",
)
@click.option(
    "--method",
    type=click.Choice([m.value for m in Method]),
    default="A",
    show_default=True,
    help="Estimator whose error is minimised (the one you will run).",
)
@click.option(
    "--torque-scale",
    is_flag=True,
    help="Also fit a gain on the torque input (needs logs with acceleration and braking).",
)
@click.option(
    "--write",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="Write a robot file with the fitted value (keeps your file's comments).",
)
@out_option("FIRST_LOG.tune.slipcli/ (tune.json, tune.png)")
@force_option
@json_option("the result")
@skip_damaged_option
def tune_fdr(
    logs,
    robot_path,
    reference,
    model,
    method,
    torque_scale,
    write,
    out_dir,
    force,
    as_json,
    read_options,
) -> None:
    """Fit the driving resistance F_dr for Estimation A from logs with a position reference.

    Several logs are fitted together (one terrain, one robot) and one by one.

    Example:

        slipcli tune-fdr run1.csv run2.mcap --robot my_robot.yaml --write tuned.yaml
    """
    from slipcli.pipeline import run_tune
    from slipcli.report.files import to_json

    result = run_tune(
        list(logs),
        robot_path,
        reference=reference,
        model=model,
        method=method,
        torque_scale=torque_scale,
        write=write,
        out_dir=out_dir,
        force=force,
        read_options=read_options,
    )
    if as_json:
        click.echo(to_json(result.report), nl=False)
        return
    r = result.report
    lines = [
        f"F_dr fit ({r['model']}, Estimation {r['method']}) against {r['reference']},"
        f" {len(r['runs'])} run(s): rmse {r['rmse_start_m']:.4g} -> {r['rmse_fit_m']:.4g} m"
    ]
    for name, f in r["fit"].items():
        lines.append(
            f"  {name} = {f['value']:.4g}  (95 % {f['low_95']:.4g} .. {f['high_95']:.4g};"
            f" started from {r['initial'][name]:.4g})"
        )
    for pair, c in r["correlation"].items():
        lines.append(f"  correlation {pair}: {c:.3f}")
    for note in r["warnings"]:
        lines.append(f"  note: {note}")
    for run_ in r["runs"]:
        cross = run_["estimation_b_mean_fdr_n"]
        lines.append(
            f"  {run_['log']}: fit {', '.join(f'{v:.4g}' for v in run_['fit'].values())};"
            f" rmse {run_['rmse_before_m']:.4g} -> {run_['rmse_after_m']:.4g} m"
            + (f"; Estimation B settles at {cross:.4g} N" if cross is not None else "")
        )
    lines.append(
        f"  wrote {result.out_dir}/ (tune.json, tune.png)"
        + (f" and {result.written}" if result.written else "")
    )
    click.echo("\n".join(lines))


@cli.group()
def robot() -> None:
    """Robot files: show the effective parameters, check a file."""


@robot.command("show")
@robot_option
def robot_show(robot_path) -> None:
    """Print the effective robot file (defaults filled in) as YAML.

    Example:

        slipcli robot show > my_robot.yaml
    """
    from slipcli.robot import load_robot, render_robot

    click.echo(render_robot(load_robot(robot_path)), nl=False)


@robot.command("check")
@click.argument("file", type=click.Path(path_type=Path))
def robot_check(file: Path) -> None:
    """Validate a robot file; prints OK or every problem, each with its line.

    Example:

        slipcli robot check my_robot.yaml
    """
    from slipcli.robot import RobotFileError, load_robot

    try:
        loaded = load_robot(file)
    except RobotFileError as exc:
        for problem in exc.problems[:-1]:
            click.echo(f"Error: {problem}", err=True)
        raise _Failure(exc.problems[-1], exc.exit_code) from None
    click.echo(f"{file}: OK ({loaded.name})")


def main() -> None:
    try:
        cli(prog_name="slipcli")
    except SystemExit as exc:
        if exc.code in (130, 143):
            # Interrupted: outputs are cleaned up and the message printed; skip the
            # interpreter's teardown of numba, pandas and matplotlib (0.5-2 s on a busy machine).
            sys.stdout.flush()
            sys.stderr.flush()
            os._exit(exc.code)
        raise
