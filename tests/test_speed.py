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
