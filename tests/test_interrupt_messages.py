"""What the command line says when a command is interrupted (SIGINT, SIGTERM) or fails
inside, run in this process: the subprocess tests that send real signals end with
os._exit, so coverage never sees these lines (house, issue 18)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys

import pytest
from click.testing import CliRunner

import slipcli.pipeline
from slipcli.cli import cli
from slipcli.errors import LogFormatError
from slipcli.report import ledger


@pytest.fixture(autouse=True)
def _gc_threshold_kept():
    """main() sets the collector's threshold for the process: put it back after each test."""
    import gc

    before = gc.get_threshold()
    yield
    gc.set_threshold(*before)


def _estimate_that(monkeypatch, tmp_path, action):
    """`slipcli estimate LOG` whose pipeline runs `action` instead (a real log file)."""
    log = tmp_path / "run.csv"
    log.write_text("t\n0\n")
    monkeypatch.setattr(slipcli.pipeline, "run_estimate", lambda *a, **k: action())
    return log


@pytest.mark.parametrize(
    ("signum", "code", "said"),
    [(signal.SIGINT, 130, "interrupted (SIGINT)"), (signal.SIGTERM, 143, "terminated (SIGTERM)")],
)
def test_a_signal_mid_command_is_one_line_and_its_exit_code(monkeypatch, tmp_path, signum,
                                                           code, said):  # fmt: skip
    before = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    log = _estimate_that(monkeypatch, tmp_path, lambda: os.kill(os.getpid(), signum))
    result = CliRunner().invoke(cli, ["estimate", str(log)])
    assert result.exit_code == code
    assert result.output == (
        f"Error: {said}; unfinished outputs were removed, earlier outputs kept;"
        " nothing new was written\n"
    )
    assert {s: signal.getsignal(s) for s in before} == before  # handlers put back


def test_an_interrupt_names_what_was_finished_and_what_could_not_be_removed(monkeypatch, tmp_path):
    def partly_done():
        ledger.COMPLETED.append(tmp_path / "a.slipcli")
        ledger.LEFT_BEHIND.append(tmp_path / ".b.tmp")
        raise KeyboardInterrupt

    log = _estimate_that(monkeypatch, tmp_path, partly_done)
    result = CliRunner().invoke(cli, ["estimate", str(log)])
    assert result.exit_code == 130
    assert result.output == (
        f"Error: interrupted (SIGINT); could not remove {tmp_path / '.b.tmp'}; finished before"
        f" the interrupt: {tmp_path / 'a.slipcli'}\n"
    )


def test_debug_shows_the_error_itself(monkeypatch, tmp_path):
    def fails():
        raise LogFormatError("run.csv: row 3: not a number")

    log = _estimate_that(monkeypatch, tmp_path, fails)
    plain = CliRunner().invoke(cli, ["estimate", str(log)])
    assert plain.exit_code == LogFormatError.exit_code
    assert plain.output == "Error: run.csv: row 3: not a number\n"
    debug = CliRunner().invoke(cli, ["--debug", "estimate", str(log)])
    assert isinstance(debug.exception, LogFormatError)  # raised, with its traceback


def test_a_bug_is_one_line_and_debug_raises_it(monkeypatch, tmp_path):
    def bug():
        raise ZeroDivisionError("float division by zero")

    log = _estimate_that(monkeypatch, tmp_path, bug)
    plain = CliRunner().invoke(cli, ["estimate", str(log)])
    assert plain.exit_code == 1
    assert plain.output == (
        "Error: internal error: ZeroDivisionError: float division by zero (rerun with --debug"
        " for details)\n"
    )
    debug = CliRunner().invoke(cli, ["--debug", "estimate", str(log)])
    assert isinstance(debug.exception, ZeroDivisionError)


@pytest.mark.parametrize(
    ("code", "status", "handlers_run"),
    [(130, 130, False), (143, 143, False), (2, 2, True), (1, 1, True), (0, 0, True),
     (None, 0, True)],
)  # fmt: skip
def test_the_console_script_skips_teardown_after_every_command(monkeypatch, code, status,
                                                               handlers_run):  # fmt: skip
    """main(): after SIGINT/SIGTERM (130, 143) it leaves through os._exit at once; after any
    other exit it runs the exit handlers (atexit) first, then os._exit with the command's
    code (no interpreter teardown: 0.3-0.5 s of CPU after an estimate)."""
    import slipcli.cli as cli_package

    class Exited(Exception):
        pass

    calls = []

    def fake_exit(status):
        raise Exited(status)

    def command(prog_name):
        raise SystemExit(code)

    monkeypatch.setattr(cli_package, "cli", command)
    monkeypatch.setattr(cli_package.os, "_exit", fake_exit)
    monkeypatch.setattr(cli_package.atexit, "_run_exitfuncs", lambda: calls.append("atexit"))
    # only this thread, as in the console script (earlier tests may leave threads in pytest)
    monkeypatch.setattr(cli_package.threading, "active_count", lambda: 1)
    with pytest.raises(Exited) as info:
        cli_package.main()
    assert info.value.args[0] == status
    assert calls == (["atexit"] if handlers_run else [])


def test_the_console_script_exits_the_ordinary_way_beside_a_running_thread(monkeypatch):
    """A thread still running when the command ends is joined as Python would (SystemExit
    propagates), not cut off by os._exit."""
    import threading

    import slipcli.cli as cli_package

    def command(prog_name):
        raise SystemExit(0)

    def no_exit(status):
        raise AssertionError("os._exit with a thread running")

    monkeypatch.setattr(cli_package, "cli", command)
    monkeypatch.setattr(cli_package.os, "_exit", no_exit)
    stop = threading.Event()
    thread = threading.Thread(target=stop.wait)
    thread.start()
    try:
        with pytest.raises(SystemExit) as info:
            cli_package.main()
    finally:
        stop.set()
        thread.join()
    assert info.value.code == 0


def test_the_console_script_collects_garbage_less_often_and_the_library_as_python_does(
    monkeypatch,
):
    """main() sets the young generation's threshold to GC_YOUNG_THRESHOLD (0.2 s of
    collections less in a short estimate); importing slipcli.cli changes nothing."""
    import gc

    import slipcli.cli as cli_package

    code = "import gc; a = gc.get_threshold(); import slipcli.cli; print(a == gc.get_threshold())"
    fresh = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert fresh.stdout.strip() == "True"  # importing slipcli.cli leaves the threshold alone
    before = gc.get_threshold()
    seen = []

    def command(prog_name):
        seen.append(gc.get_threshold())
        raise SystemExit(3)

    monkeypatch.setattr(cli_package, "cli", command)
    monkeypatch.setattr(cli_package.threading, "active_count", lambda: 2)  # exits by raising
    with pytest.raises(SystemExit):
        cli_package.main()
    assert seen == [(cli_package.GC_YOUNG_THRESHOLD, *before[1:])]
