"""Tabular logs: CSV, CSV.gz and Parquet, one row per sample, columns named by the robot file."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa

from slipcli.data import Log
from slipcli.errors import LogFormatError
from slipcli.logs.convert import log_from_columns, optional_columns, required_columns
from slipcli.robot import Robot

TABLE_SUFFIXES = (".csv", ".csv.gz", ".parquet", ".pq")


def _read_frame(path: Path) -> pd.DataFrame:
    name = path.name.lower()
    try:
        if name.endswith((".parquet", ".pq")):
            return pd.read_parquet(path)
        return pd.read_csv(path, engine="pyarrow")
    except pd.errors.EmptyDataError:
        raise LogFormatError(f"{path}: file is empty") from None
    except (UnicodeDecodeError, pa.ArrowInvalid, pa.ArrowException, ValueError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        if "Empty CSV file" in first:
            raise LogFormatError(f"{path}: file is empty") from None
        kind = "Parquet" if name.endswith((".parquet", ".pq")) else "CSV"
        raise LogFormatError(f"{path}: not a readable {kind} file ({first})") from None
    except OSError as exc:
        raise LogFormatError(f"{path}: cannot read: {exc.strerror or exc}") from None


def _numeric(frame: pd.DataFrame, column: str, path: Path, required: bool) -> np.ndarray:
    series = frame[column]
    if pd.api.types.is_bool_dtype(series) or not pd.api.types.is_numeric_dtype(series):
        as_number = pd.to_numeric(series, errors="coerce")
        bad = as_number.isna() & series.notna() & (series.astype(str).str.strip() != "")
        if bad.any():
            row = int(np.flatnonzero(bad.to_numpy())[0])
            raise LogFormatError(
                f"{path}: line {row + 2}, column '{column}': not a number: {series.iloc[row]!r}"
            )
        series = as_number
    values = series.to_numpy(dtype=np.float64, na_value=np.nan)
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
    """Read a CSV/CSV.gz/Parquet log, mapping columns by `robot.log`."""
    path = Path(path)
    frame = _read_frame(path)
    if frame.shape[0] == 0:
        raise LogFormatError(
            f"{path}: no data rows (columns: {', '.join(map(str, frame.columns))})"
        )
    frame.columns = [str(c).strip() for c in frame.columns]
    required = required_columns(robot)
    missing = [c for c in required if c not in frame.columns]
    if missing:
        raise LogFormatError(
            f"{path}: missing required column(s) {', '.join(missing)}; columns are:"
            f" {', '.join(frame.columns)} (map names in the robot file's 'log' section)"
        )
    cols = {c: _numeric(frame, c, path, required=True) for c in required}
    for c in optional_columns(robot):
        if c in frame.columns:
            cols[c] = _numeric(frame, c, path, required=False)
    return log_from_columns(str(path), robot, cols)
