"""Log readers: `open_log(path, robot)` picks the reader by file name and returns a `Log`."""

from __future__ import annotations

import os
from pathlib import Path

from slipcli.choices import TABLE_SUFFIXES
from slipcli.data import Log
from slipcli.errors import LogFormatError, MissingInputError
from slipcli.logs.options import DEFAULT_OPTIONS, ReadOptions
from slipcli.logs.table import read_table
from slipcli.robot import Robot

SUPPORTED = (*TABLE_SUFFIXES, ".mcap", ".db3", ".bag")


def is_bag_dir(path: Path) -> bool:
    """Whether `path` is a ROS 2 bag: a folder with metadata.yaml."""
    return path.is_dir() and (path / "metadata.yaml").is_file()


def log_stem(path: Path) -> str:
    """The name of the log at `path` without its log suffix: `run.csv.gz` -> `run` (outputs
    are named after it)."""
    name = path.name
    for suffix in sorted(SUPPORTED, key=len, reverse=True):
        if name.lower().endswith(suffix):
            return name[: -len(suffix)]
    return path.stem


def open_log(path: str | Path, robot: Robot, options: ReadOptions = DEFAULT_OPTIONS) -> Log:
    """Read any supported log at `path`, mapped onto slipcli's inputs by `robot`; every
    failure is a LogFormatError naming the file.

    `options.skip_damaged`: read past damaged MCAP chunks (with a warning) instead of failing.
    ROS 1 `.bag` files and ROS 2 sqlite3 bags (`.db3`, or a folder) are read with rosbags.
    """
    path = Path(path)
    if not path.exists():
        raise MissingInputError(f"{path}: no such file")
    if is_bag_dir(path):
        return _read_bag(path, robot, options)
    if path.is_dir():
        raise LogFormatError(
            f"{path}: is a directory without metadata.yaml, expected a log file"
            f" ({', '.join(SUPPORTED)}) or a ROS 2 bag folder"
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
    if path.name.lower().endswith(TABLE_SUFFIXES):
        return read_table(path, robot)
    return _read_bag(path, robot, options)


def _read_bag(path: Path, robot: Robot, options: ReadOptions) -> Log:
    """An MCAP file or a ROS 2 bag (mcap_log), or what rosbags reads. The bag readers are
    imported here: a table log's run does not load them (30-50 ms of its start-up)."""
    from slipcli.logs.rosbags_reader import is_rosbags_input, read_rosbag

    if is_rosbags_input(path):
        return read_rosbag(path, robot)
    from slipcli.logs.mcap_log import read_bag

    return read_bag(path, robot, options)
