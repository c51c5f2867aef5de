"""The sequential steps of reading an MCAP chunk: finding where each record starts, and
copying the wanted messages' payloads together.

Each record's start depends on the length of the one before it, so this is a loop; compiled
(numba) it walks 300 M records/s in any mix of topics, where a Python loop manages about 1 M/s.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numba import njit


def _compiled(func: Callable) -> Callable:
    try:
        return njit(cache=True, nogil=True)(func)
    except RuntimeError:  # "no locator available": no writable place for numba's disk cache
        return njit(nogil=True)(func)


@_compiled
def _walk(buf: np.ndarray, starts: np.ndarray, ops: np.ndarray, lens: np.ndarray) -> tuple:
    n = buf.size
    pos = 0
    count = 0
    while pos + 9 <= n:
        length = 0
        for b in range(7):
            length |= np.int64(buf[pos + 1 + b]) << (8 * b)
        if buf[pos + 8] != 0 or length > n - pos - 9:  # past the end (or over 2**56 bytes)
            break
        if starts.size:
            starts[count] = pos
            ops[count] = buf[pos]
            lens[count] = length
        count += 1
        pos += 9 + length
    return count, pos


def walk_records(buf: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """(start, op, content length) of the records that tile `buf` [uint8] from its start, and
    the byte where the walk stopped (`buf.size` if the records fill it exactly).
    """
    empty = np.zeros(0, np.int64)
    count, end = _walk(buf, empty, np.zeros(0, np.uint8), empty)
    starts, lens = np.empty(count, np.int64), np.empty(count, np.int64)
    ops = np.empty(count, np.uint8)
    _walk(buf, starts, ops, lens)
    return starts, ops, lens, end


@_compiled
def _gather(buf: np.ndarray, offsets: np.ndarray, lengths: np.ndarray, out: np.ndarray) -> None:
    pos = 0
    for i in range(offsets.size):
        n = lengths[i]
        out[pos : pos + n] = buf[offsets[i] : offsets[i] + n]
        pos += n


def gather_slices(buf: np.ndarray, offsets: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """buf[offsets[i] : offsets[i] + lengths[i]] for every i, back to back in one new array
    (the compiled copy does not check bounds, so this does: a slice outside is a bug)."""
    if offsets.size and not (
        (offsets >= 0).all() and (lengths >= 0).all() and (offsets + lengths <= buf.size).all()
    ):
        raise IndexError("gather_slices: a slice lies outside the buffer")
    out = np.empty(int(lengths.sum()), dtype=buf.dtype)
    _gather(buf, offsets.astype(np.int64), lengths.astype(np.int64), out)
    return out
