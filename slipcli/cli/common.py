"""What every command shares: the `slipcli` group, the one place where a SlipError becomes
`Error: ...` and an exit code (2 for usage and configuration, 1 for data; `--debug` shows the
traceback instead), signal handling, and the common options.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import click

from slipcli import __version__
from slipcli.errors import SlipError, printable
from slipcli.report import ledger as files

# Everything else is imported inside the command that needs it: `slipcli --help` and tab
# completion must not load numpy, numba, pandas or matplotlib (seconds on a busy machine).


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
        """Run the command of `ctx` with the signal handlers; a SlipError becomes `Error: ...` and
        its exit code (a traceback with --debug), any other exception one line too.
        """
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
    from slipcli.logs.options import ReadOptions

    return ReadOptions(skip_damaged=skip_damaged)


def json_option(what: str) -> Callable:
    """The `--json` flag: print `what` (e.g. "the report") as JSON."""
    return click.option("--json", "as_json", is_flag=True, help=f"Print {what} as JSON.")


def out_option(default_help: str) -> Callable:
    """The `--out` folder option, its default described by `default_help`."""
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
