"""Start-up and writing paths of issue 17's speed work: what a run imports, and that the fast
paths write what the plain library calls would."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pyarrow as pa
import pytest

from slipcli.report.files import _arrow_column


@pytest.mark.parametrize(
    "values",
    [
        np.linspace(-1.0, 1.0, 1001),
        np.where(np.arange(1003) % 7 == 0, np.nan, 0.25),  # nulls at bits across bytes
        np.full(9, np.nan),
        np.array([], dtype=float),
        np.arange(10.0)[::3],  # not contiguous
        np.array([1.0, np.nan], dtype=np.float32),
        np.arange(17, dtype=np.int8),
        np.arange(5, dtype=np.int64),
        np.array([True, False, True]),  # bools: Arrow packs bits, so pa.array
    ],
)
def test_arrow_column_equals_pa_array_from_pandas(values: np.ndarray) -> None:
    mine, plain = _arrow_column(values), pa.array(values, from_pandas=True)
    assert mine.type == plain.type
    assert mine.null_count == plain.null_count
    assert mine.equals(plain)


def test_estimate_imports_neither_pandas_nor_pyplot(tmp_path) -> None:
    code = (
        "import sys\n"
        "from slipcli.pipeline import run_estimate\n"
        f"run_estimate('sample_logs/paper.csv', out_dir={str(tmp_path / 'out')!r})\n"
        "print(sorted(m for m in ('pandas', 'matplotlib.pyplot') if m in sys.modules))\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    ).stdout
    assert out.strip() == "[]"


# What `slipcli info` on a table must not load: the MCAP and rosbags readers (10-20 ms), the
# Parquet module for a CSV (20-30 ms), nor numba, pandas or matplotlib.
_NOT_FOR_A_CSV = (
    "slipcli.logs.mcap_info",
    "slipcli.logs.mcap_records",
    "slipcli.logs.mcap_decode",
    "slipcli.logs.mcap_log",
    "slipcli.logs.rosbags_reader",
    "pyarrow.parquet",
    "numba",
    "pandas",
    "matplotlib",
)


def _info_modules(log: str) -> list[str]:
    code = (
        "import atexit, sys\n"
        "from slipcli.cli import main\n"
        f"sys.argv = ['slipcli', 'info', {log!r}]\n"
        # main() leaves through os._exit after the exit handlers: print from one
        f"names = {_NOT_FOR_A_CSV!r}\n"
        "atexit.register(lambda: print(sorted(m for m in names if m in sys.modules)))\n"
        "main()\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert "duration" in done.stdout  # it did describe the log
    return eval(done.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("log", ["sample_logs/paper.csv", "sample_logs/stop_and_go.csv.gz"])
def test_info_on_a_csv_imports_no_bag_reader_nor_parquet(log: str) -> None:
    assert _info_modules(log) == []


def test_info_on_a_plain_csv_takes_no_checksum_nor_gzip() -> None:
    """hashlib (OpenSSL's set-up, 10 ms) and gzip (5 ms) are imported where used: the
    estimate's input checksum and a .csv.gz reader."""
    code = (
        "import atexit, sys\n"
        "from slipcli.cli import main\n"
        "sys.argv = ['slipcli', 'info', sys.argv[1]]\n"
        "names = ('hashlib', 'gzip')\n"
        "atexit.register(lambda: print(sorted(m for m in names if m in sys.modules)))\n"
        "main()\n"
    )
    for log, loaded in [
        ("sample_logs/paper.csv", []),
        ("sample_logs/stop_and_go.csv.gz", ["gzip"]),
    ]:
        done = subprocess.run([sys.executable, "-c", code, log], capture_output=True, text=True)
        assert done.returncode == 0, done.stderr
        assert eval(done.stdout.strip().splitlines()[-1]) == loaded


def test_info_on_parquet_imports_no_bag_reader() -> None:
    assert _info_modules("sample_logs/long.parquet") == ["pyarrow.parquet"]


def test_info_on_an_mcap_still_loads_its_readers(tmp_path) -> None:
    """The check can fail: an MCAP's `info` does import the modules the list names."""
    from slipcli.pipeline import SimulateOptions, run_simulate

    log = tmp_path / "run.mcap"
    run_simulate(log, SimulateOptions(scenario="paper"))
    assert "slipcli.logs.mcap_info" in _info_modules(str(log))


def test_round_micro_is_numpy_round() -> None:
    from slipcli.pipeline.estimate import _round_micro

    values = np.array([-0.0, -4e-7, 5e-7, -5e-7, 1.5e-6, 2.5e-6, 1234.5678915, np.nan, np.inf])
    values = np.concatenate([values, np.random.default_rng(3).normal(0, 1e3, 10_000)])
    mine, plain = _round_micro(values), np.round(values, 6) + 0.0
    np.testing.assert_array_equal(mine, plain)
    assert not np.signbit(mine[np.isfinite(mine) & (mine == 0)]).any()  # no "-0.0" cells


def test_vo_along_m_cached_per_track_and_not_shared_by_replace() -> None:
    import dataclasses

    from slipcli.estimation.run import estimate
    from slipcli.logs import open_log
    from slipcli.logs.align import align
    from slipcli.robot import load_robot

    robot = load_robot(None)
    aligned = align(open_log("sample_logs/long.parquet", robot), robot)
    est = estimate(aligned, robot, None)
    assert est.planar is not None
    first = est.vo_along_m(aligned.vo)
    first[:] = -1.0  # a caller's change does not reach the cache
    again = est.vo_along_m(aligned.vo)
    assert np.all(again != -1.0)
    shifted = dataclasses.replace(
        est, planar=dataclasses.replace(est.planar, yaw_rad=est.planar.yaw_rad + 0.5)
    )
    assert not np.allclose(shifted.vo_along_m(aligned.vo), again)


@pytest.mark.parametrize("method", ["B", "smoothed"])
def test_trajectory_csv_written_in_parts_is_the_table_written_whole(tmp_path, monkeypatch, method):
    """trajectory.csv made and written CSV_PART_ROWS rows at a time is byte for byte the
    table made whole (14001 rows in parts of 1000: the last one short)."""
    from slipcli.estimation.run import Method, estimate
    from slipcli.evaluation.metrics import truth_on_grid
    from slipcli.logs import open_log
    from slipcli.logs.align import align
    from slipcli.pipeline import estimate as pipeline
    from slipcli.report.files import write_table
    from slipcli.robot import load_robot

    robot = load_robot(None)
    aligned = align(open_log("sample_logs/paper.csv", robot), robot)
    est = estimate(aligned, robot, Method(method))
    truth = truth_on_grid(est, aligned)
    start_ns = 1_700_000_000_123_456_789  # epoch stamps: t needs all its digits
    whole = tmp_path / "whole.csv"
    write_table(pipeline.trajectory_columns(est, truth, start_ns), whole)
    monkeypatch.setattr(pipeline, "CSV_PART_ROWS", 1000)
    parts = tmp_path / "parts.csv"
    pipeline._write_trajectory(est, truth, start_ns, parts)
    assert est.time_s.size % 1000 != 0
    assert parts.read_bytes() == whole.read_bytes()
    text = whole.read_text().splitlines()
    assert len(text) == est.time_s.size + 1 and text[0].startswith('"t","x","v"')


@pytest.mark.parametrize(
    ("args", "code", "said"),
    [(["info", "sample_logs/paper.csv"], 0, "duration"), (["info", "no/such.csv"], 2, "")],
)
def test_the_console_script_ends_with_its_output_code_and_exit_handlers(tmp_path, args, code,
                                                                         said):  # fmt: skip
    """`python -m slipcli` leaves through os._exit (cli.main): its printed output arrives
    whole through a pipe, the exit code is the command's, and atexit handlers (coverage's
    data, temporary files) still run."""
    marker = tmp_path / "handler-ran"
    prelude = (
        "import atexit, pathlib, runpy, sys\n"
        f"atexit.register(pathlib.Path({str(marker)!r}).write_text, 'yes')\n"
        f"sys.argv = ['slipcli', *{args!r}]\n"
        "runpy.run_module('slipcli', run_name='__main__')\n"
    )
    done = subprocess.run([sys.executable, "-c", prelude], capture_output=True, text=True)
    assert done.returncode == code, done.stderr
    assert said in done.stdout
    if code == 0:
        assert done.stdout.endswith("\n") and len(done.stdout.splitlines()) > 10
    else:
        assert done.stderr.startswith("Error: ")
    assert marker.read_text() == "yes"


def test_a_saved_figure_lets_go_of_its_data() -> None:
    """plots._release (in place of fig.clear(), 40 ms of overview.png): once a figure is
    saved, its lines and collections (each holding a copy of the data drawn) are freed at
    once, though the figure is still referenced."""
    import io
    import weakref

    from slipcli.report.plots import _release, _subplots

    fig, (top, bottom) = _subplots(2, 1, figsize=(4, 4))
    y = np.arange(100_000, dtype=float)
    drawn = [weakref.ref(top.plot(y, y, label="line")[0]), weakref.ref(bottom.scatter(y, y))]
    top.legend()
    fig.savefig(io.BytesIO(), dpi=30)
    assert all(ref() is not None for ref in drawn)  # the axes hold them
    _release(fig)
    assert all(ref() is None for ref in drawn)
    assert not any(ax.lines or ax.collections for ax in fig.axes)
