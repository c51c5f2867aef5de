"""Batch workers, in this process: what a worker does with its tasks and how a lost run is
worded (slipcli/workers.py), and how run_job turns every failure into a summary row
(batch/run.py). The batch tests run these in forked workers, which coverage cannot follow
(they are killed when the batch ends), so they are also exercised here directly.
"""

from __future__ import annotations

import multiprocessing
import signal

import pytest
from conftest import simulated

from slipcli.batch import Job
from slipcli.batch import run as batch_run
from slipcli.report.files import write_table
from slipcli.workers import _death, _serve


@pytest.fixture
def handlers():
    """_serve installs its own SIGINT/SIGTERM handlers: put the test process's back."""
    before = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    yield
    for s, handler in before.items():
        signal.signal(s, handler)


def test_a_worker_answers_each_task_in_order_and_stops_when_told(handlers):
    here, there = multiprocessing.Pipe()
    for task in (1, 2, 3):
        here.send(task)
    here.send(None)
    _serve(lambda n: {"n": n, "square": n * n}, there)  # returns: it was told to stop
    assert [here.recv() for _ in range(3)] == [{"n": n, "square": n * n} for n in (1, 2, 3)]
    assert not here.poll()
    assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN  # the parent decides


def test_a_worker_stops_when_the_parent_is_gone(handlers):
    """An idle worker whose parent died (its end of the pipe closed) exits, not hangs."""
    here, there = multiprocessing.Pipe()
    here.close()
    done = []
    _serve(lambda n: done.append(n) or {}, there)  # returns on the EOF
    assert done == []


@pytest.mark.parametrize(
    ("exitcode", "message"),
    [
        (-signal.SIGKILL, "worker died (SIGKILL); the run was lost"),
        (-signal.SIGSEGV, "worker died (SIGSEGV); the run was lost"),
        (-200, "worker died (signal 200); the run was lost"),
        (3, "worker exited with code 3 before reporting; the run was lost"),
        (None, "worker exited with code None before reporting; the run was lost"),
    ],
)
def test_a_lost_run_says_how_its_worker_ended(exitcode, message):
    assert _death(exitcode) == message


def _job(tmp_path, log, method="B", optional=False) -> Job:
    return Job(str(log), log.name, None, method, str(tmp_path / "out" / log.stem), optional)


@pytest.fixture
def no_vo_log(tmp_path):
    cols = {k: v[:3000] for k, v in simulated(scenario="paper", seed=1).items()}
    cols = {k: v for k, v in cols.items() if not k.startswith("vo_")}
    path = tmp_path / "novo.csv"
    write_table(cols, path)
    return path


def test_run_job_skips_b_without_vo_only_where_b_is_optional(tmp_path, no_vo_log):
    skipped = batch_run.run_job(_job(tmp_path, no_vo_log, optional=True))
    assert (skipped["status"], skipped["method"], skipped["run"]) == ("skipped", "B", "novo.csv")
    assert "method B needs VO poses and the log has 0" in skipped["message"]
    assert skipped["rmse_m"] is None and skipped["robot_file"] == "<built-in>"
    error = batch_run.run_job(_job(tmp_path, no_vo_log))
    assert error["status"] == "error" and error["message"] == skipped["message"]


def test_run_job_reports_a_bad_log_and_a_bug_as_error_rows(tmp_path, monkeypatch):
    bad = tmp_path / "broken.csv"
    bad.write_text("t,torque_l\n0,1\n")
    row = batch_run.run_job(_job(tmp_path, bad, method="A"))
    assert row["status"] == "error" and "missing required column" in row["message"]

    def bug(*args, **kwargs):
        raise ZeroDivisionError("float division by zero")

    monkeypatch.setattr(batch_run, "run_estimate", bug)
    row = batch_run.run_job(_job(tmp_path, bad, method="A"))
    assert row["status"] == "error"
    assert row["message"] == "internal error: ZeroDivisionError: float division by zero"
