"""Outputs never touch inputs or foreign files; races, full disk and signals (issue 16)."""

from __future__ import annotations

import errno
import hashlib
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from click.testing import CliRunner
from conftest import ROOT, SAMPLE_LOGS

import slipcli.pipeline.estimate as pipeline
from slipcli.cli import cli
from slipcli.errors import OutputError
from slipcli.report.files import MARKER, atomic_dir, atomic_file


def run(*args):
    return CliRunner().invoke(cli, [str(a) for a in args])


def _one_line_error(result, code, pattern):
    assert result.exit_code == code, result.output
    lines = [line for line in result.output.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("Error: "), result.output
    import re

    assert re.search(pattern, lines[0]), lines[0]


def _digest(folder: Path) -> dict[str, str]:
    """Every file under `folder` and its content hash: proof that nothing was touched."""
    return {
        p.relative_to(folder).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


@pytest.fixture
def data(tmp_path):
    """A user's data folder: a log, a robot file and an unrelated file."""
    folder = tmp_path / "data"
    folder.mkdir()
    shutil.copy(SAMPLE_LOGS / "paper.csv", folder / "run.csv")
    (folder / "robot.yaml").write_text("robot:\n  driving_resistance_n: 16\n")
    (folder / "notes.txt").write_text("mine")
    return folder


@pytest.fixture
def quick_plots(monkeypatch):
    """The overview plot is the slowest part of a run and irrelevant here."""
    monkeypatch.setattr(pipeline, "overview_figure", lambda *a, **k: Path(a[4]).write_bytes(b"png"))


@pytest.mark.parametrize(
    ("args", "pattern"),
    [
        (["--out", "{d}", "--force"], r"data: holds the input .*run.csv"),
        (["--out", "{d}/..", "--force"], r"is the current or a parent folder"),
        (["--mcap-out", "{d}/run.csv", "--force"], r"run.csv: is the input"),
        (["--tum", "{d}/robot.yaml", "--robot", "{d}/robot.yaml", "--force"], r"is the input"),
        (["--tum", "{d}/run.csv", "--force"], r"run.csv: is the input"),
        (["--out", "{d}/o", "--tum", "{d}/o/t.tum"], r"lies inside the output folder"),
        (["--tum", "{d}/t", "--mcap-out", "{d}/t"], r"named for two outputs"),
    ],
)
def test_estimate_never_writes_over_inputs(data, args, pattern):
    before = _digest(data)
    argv = [a.format(d=data) for a in args]
    _one_line_error(run("estimate", data / "run.csv", *argv), 2, pattern)
    assert _digest(data) == before
    assert sorted(p.name for p in data.iterdir()) == ["notes.txt", "robot.yaml", "run.csv"]


def test_output_that_is_the_log_is_refused(data):
    with pytest.raises(OutputError, match="run.csv: is the input"):
        pipeline.run_estimate(data / "run.csv", out_dir=data / "run.csv", force=True)
    assert (data / "run.csv").read_bytes() == (SAMPLE_LOGS / "paper.csv").read_bytes()


def test_estimate_input_under_a_hard_link_is_refused(data):
    os.link(data / "run.csv", data / "alias.tum")
    _one_line_error(
        run("estimate", data / "run.csv", "--tum", data / "alias.tum", "--force"), 2, "is the input"
    )
    assert (data / "run.csv").read_bytes() == (SAMPLE_LOGS / "paper.csv").read_bytes()


def test_out_dot_is_a_clear_error(data, monkeypatch):
    monkeypatch.chdir(data)
    before = _digest(data)
    for out in (".", ".."):
        _one_line_error(
            run("estimate", "run.csv", "--out", out, "--force"), 2, "current or a parent folder"
        )
    assert _digest(data) == before and not list(data.parent.glob(".*"))


def test_dangling_link_as_output_is_a_clear_error(data):
    (data / "gone").symlink_to(data / "nowhere")
    _one_line_error(
        run("estimate", data / "run.csv", "--out", data / "gone", "--force"),
        2,
        "gone: is a dangling symbolic link",
    )
    _one_line_error(
        run("estimate", data / "run.csv", "--out", data / "gone" / "x"), 2, "gone is not a folder"
    )


def test_force_replaces_only_a_folder_slipcli_wrote(data, quick_plots):
    foreign = data.parent / "foreign"
    foreign.mkdir()
    (foreign / "thesis.tex").write_text("years of work")
    _one_line_error(
        run("estimate", data / "run.csv", "--out", foreign, "--force"),
        2,
        rf"foreign: exists and was not written by slipcli \(no {MARKER} in it\)",
    )
    assert (foreign / "thesis.tex").read_text() == "years of work"
    out = data.parent / "out"
    assert run("estimate", data / "run.csv", "--out", out).exit_code == 0
    assert (out / MARKER).is_file()
    (out / "my_notes.md").write_text("added by the user")
    _one_line_error(
        run("estimate", data / "run.csv", "--out", out, "--force"),
        2,
        r"holds files slipcli did not write \(my_notes.md\)",
    )
    (out / "my_notes.md").unlink()
    assert run("estimate", data / "run.csv", "--out", out, "--force").exit_code == 0


def test_missing_parents_are_created_and_removed_again_on_failure(data, quick_plots, monkeypatch):
    out = data.parent / "a" / "b" / "c"
    assert run("estimate", data / "run.csv", "--out", out).exit_code == 0
    assert (out / "report.json").is_file()

    def broken(*args, **kwargs):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(pipeline, "write_table", broken)
    monkeypatch.setattr(pipeline, "write_csv_parts", broken)  # trajectory.csv's writer
    result = run("estimate", data / "run.csv", "--out", data.parent / "x" / "y")
    _one_line_error(result, 2, r"y: cannot write: No space left on device")
    assert not (data.parent / "x").exists()


def test_full_disk_is_a_named_error_and_leaves_nothing(data, monkeypatch):
    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    import slipcli.pipeline.simulate as simulate_runner

    monkeypatch.setattr(pipeline, "write_table", full)
    monkeypatch.setattr(pipeline, "write_csv_parts", full)  # trajectory.csv's writer
    monkeypatch.setattr(simulate_runner, "write_table", full)
    before = sorted(p.name for p in data.iterdir())
    _one_line_error(
        run("estimate", data / "run.csv"),
        2,
        r"run.slipcli: cannot write: No space left on device; the unfinished output was removed",
    )
    _one_line_error(
        run("simulate", data / "sim.csv"), 2, r"sim.csv: cannot write: No space left on device"
    )
    assert sorted(p.name for p in data.iterdir()) == before  # no target, no temporary


def test_tune_write_and_simulate_never_write_over_inputs(data):
    before = _digest(data)
    _one_line_error(
        run("tune-fdr", data / "run.csv", "--write", data / "run.csv", "--force"), 2, "is the input"
    )
    robot = ["--robot", data / "robot.yaml", "--force"]
    _one_line_error(
        run("tune-fdr", data / "run.csv", "--write", data / "robot.yaml", *robot), 2, "is the input"
    )
    _one_line_error(
        run("tune-fdr", data / "run.csv", "--out", data, "--force"), 2, "holds the input"
    )
    shutil.copy(data / "robot.yaml", data / "robot.csv")
    _one_line_error(
        run("simulate", data / "robot.csv", "--robot", data / "robot.csv", "--force"),
        2,
        "is the input",
    )
    (data / "robot.csv").unlink()
    assert _digest(data) == before


def test_two_runs_on_one_out_cannot_both_succeed(data, monkeypatch):
    """The other run finishes while this one is still plotting: this one must fail."""
    out = data.parent / "out"
    calls = []

    def racing(*args, **kwargs):
        Path(args[4]).write_bytes(b"png")
        if not calls:
            calls.append(1)
            pipeline.run_estimate(data / "run.csv", out_dir=out)

    monkeypatch.setattr(pipeline, "overview_figure", racing)
    result = run("estimate", data / "run.csv", "--out", out)
    _one_line_error(result, 2, r"out: was created by another run meanwhile; not replacing it")
    assert (out / "report.json").is_file() and not list(data.parent.glob(".out.*"))


def test_atomic_dir_and_file_race(tmp_path):
    target = tmp_path / "t"
    with pytest.raises(OutputError, match="created by another run meanwhile"):  # noqa: PT012, SIM117
        with atomic_dir(target) as first:
            (first / "a").write_text("first")
            with atomic_dir(target) as second:
                (second / "a").write_text("second")
    assert (target / "a").read_text() == "second"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["t"]
    single = tmp_path / "f.txt"
    with pytest.raises(OutputError, match="created by another run meanwhile"):  # noqa: PT012, SIM117
        with atomic_file(single) as first:
            first.write_text("first")
            with atomic_file(single) as second:
                second.write_text("second")
    assert single.read_text() == "second"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f.txt", "t"]


# Signals: a subprocess whose slow step is replaced by a sleep that first says "ready".
_PRELUDE = """
import importlib, os, sys, time

def slow(*args, **kwargs):
    open(os.path.join(os.environ["SLIPCLI_TEST_READY"], str(os.getpid())), "w").close()
    time.sleep(60)

module, name = "{name}".rsplit(".", 1)
setattr(importlib.import_module(f"slipcli.{{module}}"), name, slow)
from slipcli.cli import main
sys.argv = ["slipcli", *sys.argv[1:]]
main()
"""


def _interrupt(tmp_path: Path, name: str, args: list, signum: int, ready_count: int = 1):
    """Run slipcli with `slipcli.<name>` (module.function) hanging, signal it once ready;
    (rc, stderr, s, pids)."""
    ready = tmp_path / "ready"
    ready.mkdir()
    env = {
        **os.environ,
        "SLIPCLI_TEST_READY": str(ready),
        "PYTHONPATH": str(ROOT),
        "MPLBACKEND": "Agg",
    }
    code = _PRELUDE.format(name=name)
    proc = subprocess.Popen(
        [sys.executable, "-c", code, *map(str, args)],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.monotonic() + 60
        while len(list(ready.iterdir())) < ready_count:
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "never got ready"
            time.sleep(0.05)
        sent = time.monotonic()
        proc.send_signal(signum)
        _, err = proc.communicate(timeout=10)
        took = time.monotonic() - sent
    finally:
        proc.kill()
        proc.wait()
    return proc.returncode, err, took, [int(p.name) for p in ready.iterdir()]


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


@pytest.mark.parametrize(
    ("command", "hang", "signum", "code", "word"),
    [
        ("estimate", "pipeline.estimate.open_log", signal.SIGTERM, 143, "terminated (SIGTERM)"),
        ("estimate", "pipeline.estimate.open_log", signal.SIGINT, 130, "interrupted (SIGINT)"),
        # the plots hang while trajectory.csv is written on its thread
        ("estimate", "pipeline.estimate._plots", signal.SIGINT, 130, "interrupted (SIGINT)"),
        ("tune-fdr", "pipeline.tune.open_log", signal.SIGTERM, 143, "terminated (SIGTERM)"),
        (
            "simulate",
            "pipeline.simulate.simulate_columns",
            signal.SIGINT,
            130,
            "interrupted (SIGINT)",
        ),
    ],
)
def test_signal_ends_a_command_and_keeps_earlier_outputs(
    data, tmp_path, command, hang, signum, code, word
):
    out = data.parent / "out"
    out.mkdir()
    (out / "report.json").write_text("earlier")
    (out / MARKER).write_text('{"files": ["report.json"]}')
    target = data.parent / "sim.csv"
    target.write_text("earlier")
    args = {
        "estimate": ["estimate", data / "run.csv", "--out", out, "--force"],
        "tune-fdr": ["tune-fdr", data / "run.csv", "--out", out, "--force"],
        "simulate": ["simulate", target, "--force"],
    }[command]
    rc, err, took, _ = _interrupt(tmp_path, hang, args, signum)
    assert rc == code, err
    assert took < 1.0  # measured 0.05-0.12 s on a busy machine
    assert err.strip().splitlines() == [
        f"Error: {word}; unfinished outputs were removed, earlier outputs kept;"
        " nothing new was written"
    ]
    assert (out / "report.json").read_text() == "earlier" and target.read_text() == "earlier"
    assert sorted(p.name for p in data.parent.iterdir()) == ["data", "out", "ready", "sim.csv"]


@pytest.mark.parametrize(("signum", "code"), [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_signal_ends_a_batch_and_its_workers(data, tmp_path, signum, code):
    for i in range(3):
        shutil.copy(data / "run.csv", data / f"run{i}.csv")
    out = tmp_path / "results"
    rc, err, took, pids = _interrupt(
        tmp_path, "batch.run.run_estimate", ["batch", data, "--out", out, "--jobs", "2"], signum, 2
    )
    assert rc == code, err
    assert took < 1.0  # measured 0.05-0.12 s on a busy machine
    assert "nothing new was written" in err and not out.exists()
    assert len(pids) == 2
    time.sleep(0.2)
    assert not [pid for pid in pids if _alive(pid)]  # no orphans
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]
