"""The fixed choices of the robot file and the commands, each named once.

Each choice is a `Literal` type; its tuple of values (`typing.get_args`) is what the robot
file's schema accepts, what click offers and what the code compares against, so that a
value added here is known everywhere and a value compared anywhere else is caught by
tests/test_choices.py. (The estimation methods are an enum of their own:
estimation/methods.py.)
"""

from __future__ import annotations

from typing import Literal, get_args

StartMode = Literal["auto", "rest", "moving", "wheel_speed"]
Side = Literal["motor", "wheel"]
TorqueInput = Literal["torque", "current", "current_unsigned", "power"]
EncoderInput = Literal["angle_rad", "counts", "velocity_rad_s", "velocity_mps"]
Drive = Literal["sides", "single"]
TimeUnit = Literal["s", "ms", "us", "ns"]
TimeSource = Literal["header", "log"]
TuneModel = Literal["constant", "linear"]
TuneReference = Literal["truth", "vo"]  # tune-fdr --reference: truth columns or VO poses
# Tables slipcli reads and writes, by file name; .pq is Parquet too.
TableSuffix = Literal[".csv", ".csv.gz", ".parquet", ".pq"]

START_MODES: tuple[str, ...] = get_args(StartMode)
SIDES: tuple[str, ...] = get_args(Side)
TORQUE_INPUTS: tuple[str, ...] = get_args(TorqueInput)
ENCODER_INPUTS: tuple[str, ...] = get_args(EncoderInput)
DRIVES: tuple[str, ...] = get_args(Drive)
TIME_UNITS: tuple[str, ...] = get_args(TimeUnit)
TIME_SOURCES: tuple[str, ...] = get_args(TimeSource)
TUNE_MODELS: tuple[str, ...] = get_args(TuneModel)
TUNE_REFERENCES: tuple[str, ...] = get_args(TuneReference)
TABLE_SUFFIXES: tuple[str, ...] = get_args(TableSuffix)
PARQUET_SUFFIXES: tuple[str, ...] = (".parquet", ".pq")


def table_suffix(name: str) -> str | None:
    """The table suffix `name` (a file name) ends in, case-insensitively, the longest one
    (".csv.gz", not ".gz"); None when it is not a table."""
    lower = name.lower()
    found = [s for s in TABLE_SUFFIXES if lower.endswith(s)]
    return max(found, key=len) if found else None


def is_parquet(name: str) -> bool:
    """Whether the file name `name` is a Parquet table (.parquet or .pq)."""
    return table_suffix(name) in PARQUET_SUFFIXES
