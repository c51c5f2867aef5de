"""Log readers: `open_log(path, robot)` picks the reader by file name and returns a `Log`."""

from __future__ import annotations

import os
from pathlib import Path

from slipcli.data import Log
from slipcli.errors import LogFormatError
from slipcli.logs.table import TABLE_SUFFIXES, read_table
from slipcli.robot import Robot

SUPPORTED = TABLE_SUFFIXES


def is_log_file(path: Path) -> bool:
    return path.is_file() and path.name.lower().endswith(SUPPORTED)


def open_log(path: str | Path, robot: Robot) -> Log:
    """Read any supported log; every failure is a LogFormatError naming the file."""
    path = Path(path)
    if not path.exists():
        raise LogFormatError(f"{path}: no such file")
    if path.is_dir():
        raise LogFormatError(
            f"{path}: is a directory, expected a log file ({', '.join(SUPPORTED)})"
        )
    if not os.access(path, os.R_OK):
        raise LogFormatError(f"{path}: permission denied")
    if path.stat().st_size == 0:
        raise LogFormatError(f"{path}: file is empty")
    if not path.name.lower().endswith(SUPPORTED):
        raise LogFormatError(
            f"{path}: unknown log type '{''.join(path.suffixes) or path.name}';"
            f" supported: {', '.join(SUPPORTED)}"
        )
    return read_table(path, robot)
