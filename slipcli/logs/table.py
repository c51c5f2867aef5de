"""Tabular logs: CSV, CSV.gz and Parquet, one row per sample, columns named by the robot file.

Read with pyarrow, only the columns slipcli uses (a one-hour 1 kHz CSV is ~450 MB).
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import zlib
from pathlib import Path
from typing import BinaryIO

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv

from slipcli.choices import is_parquet
from slipcli.data import Log
from slipcli.errors import LogFormatError
from slipcli.logs.convert import log_from_columns, optional_columns, required_columns
from slipcli.robot import Robot

# A .csv.gz may expand to this many times its size (logs compress about 4x), and to at least
# GZIP_MIN_LIMIT_BYTES; beyond that it is refused, so a small file cannot take gigabytes.
GZIP_MAX_RATIO = 64
GZIP_MIN_LIMIT_BYTES = 64_000_000
# The CSV parser allocates and frees about twice the file in blocks; pyarrow's default pool
# (mimalloc) hands each block's pages back to the OS and faults them in again: 2-3 s of
# kernel time on the one-hour 1 kHz log, against 0.7 s with the system allocator.
CSV_POOL = pa.system_memory_pool()


class _Hashing(io.RawIOBase):
    """A file read through once, its SHA-256 taken on the way (the report's input checksum
    without reading the log a second time)."""

    def __init__(self, path: Path):
        import hashlib  # here: `info` hashes nothing (10 ms of OpenSSL set-up)

        self._file = open(path, "rb")  # noqa: SIM115 (closed by close())
        self._sha256 = hashlib.sha256()

    def readable(self) -> bool:
        return True

    def readinto(self, buffer) -> int:
        n = self._file.readinto(buffer)
        self._sha256.update(memoryview(buffer)[:n])
        return n

    def hexdigest(self) -> str:
        """The whole file's SHA-256, including what the reader left unread."""
        while block := self._file.read(1 << 20):
            self._sha256.update(block)
        return self._sha256.hexdigest()

    def close(self) -> None:
        self._file.close()
        super().close()


class _BoundedGzip(io.RawIOBase):
    """A .csv.gz's text, refused (LogFormatError, through pyarrow) past `limit` bytes."""

    def __init__(self, path: Path, limit: int, raw: BinaryIO | None = None):
        # `raw`: the compressed file, opened (and closed) by the caller; else opened here
        import gzip  # here: a plain CSV does without it (5 ms)

        self._own = raw is None
        self._raw = open(path, "rb") if raw is None else raw  # noqa: SIM115 (closed by close())
        self._file = gzip.GzipFile(fileobj=self._raw, mode="rb")
        self._damaged = (zlib.error, EOFError, gzip.BadGzipFile)  # what a damaged file raises
        self.path = path
        self.limit = limit
        self._total = 0

    def readable(self) -> bool:
        return True

    def readinto(self, buffer) -> int:
        try:
            n = self._file.readinto(buffer)
        except self._damaged as exc:
            raise LogFormatError(f"{self.path}: not a readable gzip file ({exc})") from None
        self._total += n
        if self._total > self.limit:
            raise LogFormatError(
                f"{self.path}: expands to more than {self.limit / 1e6:.0f} MB, slipcli's limit"
                f" for a .csv.gz ({GZIP_MAX_RATIO}x its size, at least"
                f" {GZIP_MIN_LIMIT_BYTES / 1e6:.0f} MB); decompress it and read the .csv"
            )
        return n

    def close(self) -> None:
        self._file.close()
        if self._own:
            self._raw.close()
        super().close()


def csv_source(
    path: Path, raw: BinaryIO | None = None
) -> contextlib.AbstractContextManager[Path | BinaryIO]:
    """What pyarrow should read: the path (or `raw`, the file opened elsewhere), or for
    .csv.gz its text with the expansion bound (reading past it raises a LogFormatError
    saying so)."""
    if not path.name.lower().endswith(".gz"):
        return contextlib.nullcontext(path if raw is None else raw)
    limit = max(GZIP_MAX_RATIO * path.stat().st_size, GZIP_MIN_LIMIT_BYTES)
    return _BoundedGzip(path, limit, raw)


def _first_line(exc: Exception) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


def _read_arrow(path: Path, wanted: list[str]) -> tuple[pa.Table, list[str], str | None]:
    """The columns of `wanted` that the file has (all of its columns are listed on error),
    and for CSV the file's SHA-256, taken while reading it."""
    kind = "Parquet" if is_parquet(path.name) else "CSV"
    try:
        if is_parquet(path.name):  # ParquetFile, not read_table: that imports pandas (0.4 s)
            import pyarrow.parquet as pq  # here: a CSV's run does without it (20-30 ms)

            with pq.ParquetFile(path) as file:
                names = file.schema_arrow.names
                return file.read(columns=[c for c in wanted if c in names]), names, None
        with csv_source(path) as source, pacsv.open_csv(source) as reader:
            names = reader.schema.names
        include = [c for c in wanted if c in names]
        options = pacsv.ConvertOptions(include_columns=include)
        with _Hashing(path) as raw, csv_source(path, raw) as source:
            table = pacsv.read_csv(source, convert_options=options, memory_pool=CSV_POOL)
            return table, names, raw.hexdigest()
    except (pa.ArrowInvalid, pa.ArrowException, UnicodeDecodeError, EOFError, zlib.error) as exc:
        message = _first_line(exc)
        if "Empty CSV file" in message:
            raise LogFormatError(f"{path}: file is empty") from None
        raise LogFormatError(f"{path}: not a readable {kind} file ({message})") from None
    except OSError as exc:
        raise LogFormatError(f"{path}: cannot read: {exc.strerror or exc}") from None


def column_values(data: pa.ChunkedArray, dtype: type = np.float64) -> np.ndarray:
    """A numeric (integer or floating) arrow column `data` as a new numpy array of `dtype`,
    nulls NaN. Read from the column's buffers: pyarrow's own to_numpy imports pandas (0.4 s,
    most of `slipcli info`'s time); a copy, so the arrow buffers can be released.
    """
    out = np.empty(len(data), dtype=dtype)
    pos = 0
    for chunk in data.chunks:
        n = len(chunk)
        kind = "f" if pa.types.is_floating(chunk.type) else "i"
        if pa.types.is_unsigned_integer(chunk.type):
            kind = "u"
        source = np.dtype(f"{kind}{chunk.type.bit_width // 8}")
        validity, values = chunk.buffers()[:2]
        part = out[pos : pos + n]
        if n:
            part[:] = np.frombuffer(values, source, count=n, offset=chunk.offset * source.itemsize)
        if chunk.null_count:
            bits = np.frombuffer(validity, np.uint8)
            valid = np.unpackbits(bits, count=chunk.offset + n, bitorder="little")[chunk.offset :]
            part[valid == 0] = np.nan
        pos += n
    return out


def _numeric(table: pa.Table, column: str, path: Path, required: bool) -> np.ndarray:
    data = table.column(column)
    if pa.types.is_floating(data.type) or pa.types.is_integer(data.type):
        values = column_values(data)
    elif pa.types.is_null(data.type):
        values = np.full(len(data), np.nan)
    elif pa.types.is_binary(data.type) or pa.types.is_large_binary(data.type):
        for row, cell in enumerate(data.to_pylist()):
            try:
                if cell is not None:
                    cell.decode("utf-8")
            except UnicodeDecodeError:
                raise LogFormatError(
                    f"{path}: line {row + 2}, column '{column}': not text (invalid UTF-8 bytes)"
                ) from None
        raise LogFormatError(f"{path}: column '{column}': not numbers")
    else:
        import pandas as pd  # only for a text column (0.4 s to import): the error names the cell

        series = data.to_pandas()
        as_number = pd.to_numeric(series, errors="coerce")
        bad = as_number.isna() & series.notna() & (series.astype(str).str.strip() != "")
        if bad.any():
            row = int(np.flatnonzero(bad.to_numpy())[0])
            raise LogFormatError(
                f"{path}: line {row + 2}, column '{column}': not a number: {series.iloc[row]!r}"
            )
        values = as_number.to_numpy(dtype=np.float64, na_value=np.nan)
    if required:
        bad_rows = np.flatnonzero(~np.isfinite(values))
        if bad_rows.size:
            row = int(bad_rows[0])
            raise LogFormatError(
                f"{path}: line {row + 2}, column '{column}': {values[row]} in a required column"
                f" ({bad_rows.size} such rows)"
            )
    return values


def read_table(path: str | Path, robot: Robot) -> Log:
    """Read the CSV/CSV.gz/Parquet log at `path`, mapping columns by `robot.log`."""
    path = Path(path)
    required = required_columns(robot)
    optional = optional_columns(robot)
    table, names, digest = _read_arrow(path, required + [c for c in optional if c not in required])
    missing = [c for c in required if c not in names]
    if missing:
        raise LogFormatError(
            f"{path}: missing required column(s) {', '.join(missing)}; columns are:"
            f" {', '.join(names)} (map names in the robot file's 'log' section)"
        )
    if table.num_rows == 0:
        raise LogFormatError(f"{path}: no data rows (columns: {', '.join(names)})")
    time_data = table.column(robot.log.time)
    cols = {c: _numeric(table, c, path, required=True) for c in required}
    if pa.types.is_integer(time_data.type) and time_data.null_count == 0:
        cols[robot.log.time] = column_values(time_data, np.int64)  # exact, e.g. epoch ns
    for c in optional:
        if c in table.column_names and c not in cols:
            cols[c] = _numeric(table, c, path, required=False)
    del table
    # The CSV parser's buffers are about twice the file; hand them back to the OS now.
    pa.default_memory_pool().release_unused()
    CSV_POOL.release_unused()
    return dataclasses.replace(log_from_columns(str(path), robot, cols), sha256=digest)
