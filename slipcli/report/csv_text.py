"""CSV text of tables whose numbers are rounded to 1e-6 (trajectory.csv), formatted by a
compiled loop, byte for byte what pyarrow's CSV writer prints for the same table.

Formatting floats is the cost of a big CSV: pyarrow's writer takes about 2 us a row of 13
columns (8 s for a one-hour 1 kHz trajectory). A number rounded to 1e-6 is an integer
count m of micro-units, and for |v| < 2**33 its shortest round-trip decimal (what pyarrow
prints: arrow's shortest form, fixed-point below 1e10) is exactly m / 10**6 with the
trailing zeros of its fraction dropped: there the spacing of doubles is below 1e-6, so no
other decimal of at most as many digits rounds to the same double. Writing m's digits is
integer work, about ten times faster.

`write_csv_text` refuses (returns False) a table it cannot print exactly (a value not on
the 1e-6 grid, |v| >= 2**33, infinity, -0.0): the caller then writes it with pyarrow.
NaN is an empty cell, as in pyarrow.
"""

from __future__ import annotations

from typing import BinaryIO

import numpy as np

from slipcli.estimation.compiled import compiled

LIMIT = 2.0**33  # below it the micro-unit digits are the shortest decimal (module docstring)
CHUNK_ROWS = 65_536
CELL_BYTES = 20  # sign, 10 integer digits, point, 6 fraction digits, comma (and room)


def round_micro(values: np.ndarray) -> np.ndarray:
    """`np.round(values, 6) + 0.0` (no -0.0) in one compiled pass, bit for bit: numpy rounds
    to decimals as rint(v * 10**6) / 10**6, and so does this (tests compare them)."""
    out = np.empty(np.shape(values))
    _round_micro(np.ascontiguousarray(values, dtype=float).ravel(), out.reshape(-1))
    return out


@compiled
def _round_micro(values, out):
    for k in range(values.size):
        out[k] = np.rint(values[k] * 1e6) / 1e6 + 0.0


def _header(names: list[str]) -> bytes:
    """pyarrow's header line: every name quoted, quotes inside doubled."""
    return (",".join('"' + name.replace('"', '""') + '"' for name in names) + "\n").encode()


def write_csv_text(columns: dict[str, np.ndarray], out: BinaryIO) -> bool:
    """Write the CSV of float columns on the 1e-6 grid and integer columns to `out`, block by
    block; False (after writing part of it) at the first value the fast path does not print
    as pyarrow does: the caller then starts the file again with pyarrow."""
    names = list(columns)
    arrays = [np.asarray(v) for v in columns.values()]
    if not arrays or any(a.ndim != 1 or a.size != arrays[0].size for a in arrays):
        return False
    if any(a.dtype.kind not in "fiub" or a.dtype.itemsize > 8 for a in arrays):
        return False
    if any(a.dtype.kind in "iu" and a.size and np.max(np.abs(a)) >= LIMIT for a in arrays):
        return False
    integer = np.array([a.dtype.kind in "iub" for a in arrays], dtype=np.bool_)
    n = arrays[0].size
    out.write(_header(names))
    block = np.empty(min(CHUNK_ROWS, max(n, 1)) * (len(names) * CELL_BYTES + 1), dtype=np.uint8)
    for start in range(0, n, CHUNK_ROWS):
        rows = np.column_stack([a[start : start + CHUNK_ROWS] for a in arrays])
        used = _format_rows(rows.astype(float, copy=False), integer, LIMIT, block)
        if used < 0:
            return False
        out.write(memoryview(block)[:used])
    return True


@compiled
def _format_rows(values, integer, limit, out):
    """Rows of `values` as CSV text into `out`; the bytes used, or -1 at the first value the
    fast path cannot print exactly (see the module docstring)."""
    pos = 0
    digits = np.empty(24, dtype=np.uint8)
    rows, cols = values.shape
    for i in range(rows):
        for j in range(cols):
            if j:
                out[pos] = 44  # ","
                pos += 1
            v = values[i, j]
            if v != v:  # NaN: an empty cell
                continue
            if integer[j]:
                m, scale = np.int64(v), False
            else:
                if not abs(v) < limit:
                    return -1
                m = np.int64(np.rint(v * 1e6))
                if m / 1e6 != v or (v == 0.0 and np.signbit(v)):
                    return -1  # not on the 1e-6 grid, or -0.0 (pyarrow prints "-0")
                scale = True
            if m < 0:
                out[pos] = 45  # "-"
                pos += 1
                m = -m
            whole, frac = (m // 1_000_000, m % 1_000_000) if scale else (m, 0)
            count = 0
            while True:  # the integer part's digits, last first
                digits[count] = 48 + whole % 10
                whole //= 10
                count += 1
                if whole == 0:
                    break
            for k in range(count - 1, -1, -1):
                out[pos] = digits[k]
                pos += 1
            if frac:
                width = 6
                while frac % 10 == 0:  # trailing zeros of the fraction are not printed
                    frac //= 10
                    width -= 1
                out[pos] = 46  # "."
                pos += 1
                for k in range(width - 1, -1, -1):
                    out[pos + k] = 48 + frac % 10
                    frac //= 10
                pos += width
        out[pos] = 10  # "\n"
        pos += 1
    return pos
