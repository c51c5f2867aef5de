"""trajectory.csv written on a thread beside the scoring, reports and plots (issue 17): the
same bytes as the table written whole, and a failure or Ctrl-C meanwhile stops the writer
before the unfinished output folder is removed."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
from conftest import SAMPLE_LOGS

import slipcli.pipeline.estimate as pipeline
from slipcli.report.background import Stopped, in_background
from slipcli.report.files import write_csv_parts, write_table


def _columns(rows: int) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(5)
    x = np.round(rng.normal(size=rows), 6) + 0.0
    x[::7] = np.nan  # empty cells
    return {
        "t": np.arange(rows) * 1e-3 + 1_700_000_000.123456,
        "x": x,
        "tiny": rng.normal(size=rows) * 1e-12,
        "moving": (np.arange(rows) % 3 == 0).astype(np.int8),
    }


def _parts(columns: dict[str, np.ndarray], size: int):
    rows = next(iter(columns.values())).size
    for start in range(0, max(rows, 1), size):
        yield {k: v[start : start + size] for k, v in columns.items()}


@pytest.mark.parametrize("rows", [0, 1, 999, 1000, 5001])
def test_parts_are_the_table_written_whole(tmp_path, rows):
    columns = _columns(rows)
    whole, parts = tmp_path / "whole.csv", tmp_path / "parts.csv"
    write_table(columns, whole)
    write_csv_parts(_parts(columns, 1000), parts)
    assert parts.read_bytes() == whole.read_bytes()
    assert whole.read_text().splitlines()[0] == '"t","x","tiny","moving"'


def test_a_set_stop_ends_the_writing(tmp_path):
    stop = threading.Event()
    made = []

    def parts():
        for i, part in enumerate(_parts(_columns(20_000), 1000)):
            made.append(i)
            if i == 3:
                stop.set()
            yield part

    with pytest.raises(Stopped):
        write_csv_parts(parts(), tmp_path / "parts.csv", stop)
    assert len(made) == 4  # the part made as it was set is not written, nor any after


def test_the_block_waits_for_the_work_and_raises_its_error():
    done = []

    def work(stop):
        time.sleep(0.2)
        done.append(stop.is_set())
        raise OSError(28, "No space left on device")

    with pytest.raises(OSError, match="No space"), in_background(work):
        pass  # the block ends at once: the wait is in_background's
    assert done == [False]


@pytest.mark.parametrize("failure", [KeyboardInterrupt, ValueError])
def test_a_failing_block_stops_the_work_and_waits_for_it(failure):
    seen = []
    started = threading.Event()

    def work(stop):
        started.set()
        for _ in range(300):  # 3 s at most, should nobody stop it
            if stop.wait(0.01):
                break
            seen.append("part")
        time.sleep(0.1)  # the part in hand
        seen.append("stopped" if stop.is_set() else "ran out")
        raise Stopped

    with pytest.raises(failure), in_background(work):
        started.wait()
        raise failure
    assert seen[-1] == "stopped"  # finished before the failure went on
    assert not [t for t in threading.enumerate() if t.name == "slipcli-writer"]


def test_an_interrupt_while_trajectory_csv_is_written_leaves_no_output(tmp_path, monkeypatch):
    """Ctrl-C in the plots while the writer thread is mid-file: the writer stops after the
    part in hand, and only then is the unfinished folder removed."""
    made = []
    original = pipeline.trajectory_columns
    plots_began = threading.Event()

    def slow_part(*args, **kwargs):
        made.append(1)
        if len(made) == 3:
            # Hold the writer mid-file until the plots run, however long the scoring before
            # them takes on a loaded machine (unheld, 141 parts could finish first).
            plots_began.wait(60)
        time.sleep(0.02)
        return original(*args, **kwargs)

    def interrupted_plots(*args):
        while len(made) < 3:  # the writer is under way
            time.sleep(0.01)
        plots_began.set()
        raise KeyboardInterrupt

    monkeypatch.setattr(pipeline, "CSV_PART_ROWS", 100)  # 141 parts of paper.csv
    monkeypatch.setattr(pipeline, "trajectory_columns", slow_part)
    monkeypatch.setattr(pipeline, "_plots", interrupted_plots)
    out = tmp_path / "run.slipcli"
    with pytest.raises(KeyboardInterrupt):
        pipeline.run_estimate(SAMPLE_LOGS / "paper.csv", out_dir=out)
    assert 3 <= len(made) < 100  # stopped early, not run to the end
    assert not [t for t in threading.enumerate() if t.name.startswith("slipcli-")]
    assert list(tmp_path.iterdir()) == []  # neither the folder nor its temporary
    count = len(made)
    time.sleep(0.1)
    assert len(made) == count  # nothing still writing
