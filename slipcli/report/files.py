"""Output files, written atomically: tables (CSV, CSV.gz, Parquet), JSON and Markdown reports.

A result directory is built in a temporary sibling and renamed into place when complete, so
an interrupted or failed run leaves no partial report; a single file goes through a
temporary file and `os.replace`.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import shutil
import tempfile
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv
import pyarrow.parquet as pq

from slipcli.errors import OutputError

TABLE_FORMATS = (".csv", ".csv.gz", ".parquet")


def table_format(path: Path) -> str:
    name = path.name.lower()
    for suffix in (".csv.gz", ".csv", ".parquet"):
        if name.endswith(suffix):
            return suffix
    raise OutputError(f"{path}: unknown table type; use one of {', '.join(TABLE_FORMATS)}")


CSV_CHUNK_ROWS = 262_144


def _csv_chunk(table: pa.Table, start: int, header: bool) -> pa.Buffer:
    sink = pa.BufferOutputStream()
    options = pacsv.WriteOptions(include_header=header)
    pacsv.write_csv(table.slice(start, CSV_CHUNK_ROWS), sink, write_options=options)
    return sink.getvalue()


def _write_csv_parallel(table: pa.Table, path: Path) -> None:
    """Format row chunks on all cores (pyarrow releases the GIL), write them in order.

    Formatting floats is the cost of a big CSV; one thread does about 450 k rows/s of 13
    columns here, so a one-hour 1 kHz trajectory would take 8 s single-threaded.
    """
    starts = range(0, max(table.num_rows, 1), CSV_CHUNK_ROWS)
    with (
        ThreadPoolExecutor(max_workers=os.cpu_count() or 1) as pool,
        open(path, "wb") as out,
    ):
        for buffer in pool.map(lambda s: _csv_chunk(table, s, s == 0), starts):
            out.write(buffer)


def write_table(columns: dict[str, np.ndarray], path: Path) -> None:
    """Write named columns to `path` (type from its name); NaN becomes an empty CSV cell."""
    kind = table_format(path)
    table = pa.table({k: pa.array(v, from_pandas=True) for k, v in columns.items()})
    if kind == ".parquet":
        pq.write_table(table, path, compression="zstd")
    elif kind == ".csv.gz":
        with pa.CompressedOutputStream(str(path), "gzip") as stream:
            pacsv.write_csv(table, stream)
    else:
        _write_csv_parallel(table, path)


def _clean(value: Any) -> Any:
    """JSON has no NaN: write null."""
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, np.generic):
        return _clean(value.item())
    return value


def to_json(report: dict[str, Any]) -> str:
    return json.dumps(_clean(report), indent=2) + "\n"


def _umask_mode(mode: int) -> int:
    """`mode` less the process umask, as a plain open() or mkdir() would give."""
    mask = os.umask(0)
    os.umask(mask)
    return mode & ~mask


def check_target(target: Path, force: bool) -> None:
    """Refuse an existing target without `force`, or a place that cannot be written."""
    if target.exists() and not force:
        raise OutputError(f"{target}: already exists; use --force to replace it")
    parent = target.parent
    if not parent.exists():
        raise OutputError(f"{target}: folder {parent} does not exist")
    if not os.access(parent, os.W_OK):
        raise OutputError(f"{target}: cannot write in {parent} (permission denied)")


@contextlib.contextmanager
def atomic_dir(target: Path, force: bool = False) -> Iterator[Path]:
    """Yield a temporary folder that replaces `target` only if the block completes."""
    target = Path(target)
    check_target(target, force)
    try:
        tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.", dir=target.parent))
    except OSError as exc:
        raise OutputError(f"{target}: cannot create output folder: {exc.strerror}") from None
    try:
        yield tmp
        os.chmod(tmp, _umask_mode(0o777))
        old = None
        if target.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{target.name}.old.", dir=target.parent))
            os.replace(target, old / "previous")
        os.replace(tmp, target)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


@contextlib.contextmanager
def atomic_file(target: Path, force: bool = False) -> Iterator[Path]:
    """Yield a temporary path (same suffix) that replaces `target` if the block completes."""
    target = Path(target)
    check_target(target, force)
    suffix = "".join(target.suffixes[-2:]) if target.name.lower().endswith(".gz") else target.suffix
    fd, name = tempfile.mkstemp(prefix=f".{target.name}.", suffix=suffix, dir=target.parent)
    os.close(fd)
    tmp = Path(name)
    try:
        yield tmp
        os.chmod(tmp, _umask_mode(0o666))
        os.replace(tmp, target)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
