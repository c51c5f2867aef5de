"""The compiled CSV formatter prints exactly what pyarrow's CSV writer prints, or refuses."""

from __future__ import annotations

import io

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv
import pytest

from slipcli.evaluation.metrics import truth_on_grid
from slipcli.pipeline import run_estimate, trajectory_columns
from slipcli.report import csv_text
from slipcli.report.csv_text import LIMIT, round_micro, write_csv_text
from slipcli.report.files import write_table


def _arrow_text(columns: dict[str, np.ndarray]) -> bytes:
    table = pa.table({k: pa.array(v, from_pandas=True) for k, v in columns.items()})
    sink = pa.BufferOutputStream()
    pacsv.write_csv(table, sink)
    return sink.getvalue().to_pybytes()


def _fast_text(columns: dict[str, np.ndarray]) -> bytes | None:
    out = io.BytesIO()
    return out.getvalue() if write_csv_text(columns, out) else None


def _rounded(values: np.ndarray) -> np.ndarray:
    return np.round(values, 6) + 0.0  # as trajectory_columns rounds


def test_equals_pyarrow_on_every_magnitude_sign_and_gap(monkeypatch):
    rng = np.random.default_rng(7)
    n = 20_000
    monkeypatch.setattr(csv_text, "CHUNK_ROWS", 3_001)  # several blocks, a short last one
    columns = {
        "t": _rounded(1.7e9 + np.arange(n) * 1e-3 + rng.uniform(0, 1e-3, n)),  # epoch seconds
        "x": _rounded(rng.normal(size=n) * 10.0 ** rng.integers(-7, 10, n)),
        "near_limit": _rounded(rng.uniform(-LIMIT, LIMIT, n) * (1 - 1e-12)),
        "gaps": np.where(rng.uniform(size=n) < 0.3, np.nan, _rounded(rng.normal(size=n))),
        "whole": _rounded(rng.integers(-1000, 1000, n).astype(float)),
        "moving": rng.integers(0, 2, n).astype(np.int8),
        "count": rng.integers(-(10**9), 10**9, n),
        'quoted "name"': np.full(n, 1e-6),
    }
    fast = _fast_text(columns)
    assert fast is not None
    assert fast == _arrow_text(columns)


@pytest.mark.parametrize(
    "value",
    [0.1234567, 1 / 3, -0.0, np.inf, -np.inf, LIMIT, -1.5 * LIMIT],
    ids=["off-grid", "third", "negative-zero", "inf", "-inf", "limit", "beyond-limit"],
)
def test_refuses_what_it_would_not_print_as_pyarrow(value):
    assert _fast_text({"a": np.array([0.5, value, 1.0])}) is None


def test_refuses_integers_beyond_the_limit_and_text():
    assert _fast_text({"a": np.array([2**40])}) is None
    assert _fast_text({"a": np.array(["x"])}) is None


def test_write_table_falls_back_to_pyarrow_for_unrounded_columns(tmp_path):
    columns = {"a": np.array([0.1, 1 / 3, np.nan]), "b": np.array([1, 2, 3], dtype=np.int8)}
    path = tmp_path / "t.csv"
    write_table(columns, path)
    assert path.read_bytes() == _arrow_text(columns)
    assert path.read_bytes().startswith(b'"a","b"\n0.1,1\n0.3333333333333333,2\n,3\n')


def test_trajectory_of_a_sample_log_is_what_pyarrow_writes(tmp_path):
    run = run_estimate("sample_logs/paper.csv", out_dir=tmp_path / "out")
    text = (run.out_dir / "trajectory.csv").read_bytes()
    truth = truth_on_grid(run.estimate, run.aligned)
    columns = trajectory_columns(run.estimate, truth, run.aligned.start_ns)
    assert text == _arrow_text(columns)


def test_round_micro_is_numpys_round_bit_for_bit():
    rng = np.random.default_rng(3)
    values = np.concatenate([
        rng.normal(size=50_000) * 10.0 ** rng.integers(-9, 12, 50_000),
        (np.arange(-2000, 2000) + 0.5) * 1e-6,  # halves: rint rounds them to even
        [0.0, -0.0, -4e-7, np.nan, np.inf, -np.inf, 1.7e9 + 0.1234565, 2.0**60],
    ])  # fmt: skip
    expected = np.round(values, 6) + 0.0
    got = round_micro(values)
    assert got.tobytes() == expected.tobytes()  # also the NaN and the sign of zero
    assert not np.signbit(round_micro(np.array([-4e-7, -0.0]))).any()
