"""The command line's memory policy (slipcli.memory, issue 17): `slipcli estimate` sets it,
`import slipcli` and the library's run_estimate never do (it is process-wide)."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest
from click.testing import CliRunner
from conftest import ROOT, SAMPLE_LOGS

import slipcli.pipeline
from slipcli import memory
from slipcli.cli import cli

_HUGE = (
    "from numpy._core import multiarray as m\n"
    "print('huge pages', m._set_madvise_hugepage(True))\n"  # returns the setting before
)


def _python(code: str) -> str:
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MPLBACKEND": "Agg"}
    done = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True
    )
    return done.stdout


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt")
def test_the_policy_is_taken_and_turns_numpy_huge_pages_off():
    out = _python("from slipcli.memory import keep_freed_memory\n"
                  "print('taken', keep_freed_memory())\n" + _HUGE)  # fmt: skip
    assert "taken True" in out
    assert "huge pages False" in out


def test_the_library_leaves_the_process_policy_alone(tmp_path):
    before = _python(_HUGE)
    out = _python(
        "from slipcli.pipeline import run_estimate\n"
        f"run_estimate({str(SAMPLE_LOGS / 'paper.csv')!r}, out_dir={str(tmp_path / 'o')!r})\n"
        + _HUGE
    )
    assert out == before  # numpy's default, whatever this machine's is


def test_slipcli_estimate_sets_it_before_reading(tmp_path, monkeypatch):
    calls = []
    monkeypatch.setattr(memory, "keep_freed_memory", lambda: calls.append("policy"))

    def run_estimate(*args, **kwargs):
        calls.append("run")
        raise KeyboardInterrupt

    monkeypatch.setattr(slipcli.pipeline, "run_estimate", run_estimate)
    log = tmp_path / "run.csv"
    log.write_text("t\n0\n")
    CliRunner().invoke(cli, ["estimate", str(log)])
    assert calls == ["policy", "run"]
