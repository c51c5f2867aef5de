"""What the command runners share: provenance of a report, default output folders, the
checks of single-file outputs beside a result folder.
"""

from __future__ import annotations

import datetime
import hashlib
from collections.abc import Callable
from pathlib import Path
from typing import Any

from slipcli import __version__
from slipcli.errors import OutputError
from slipcli.logs import log_stem
from slipcli.report.files import check_target
from slipcli.robot import Robot

Progress = Callable[[str], None]


def _quiet(_: str) -> None:
    pass


def input_sha256(path: Path) -> str:
    """SHA-256 of the log file at `path`, or of a bag folder's files (names and contents,
    sorted).
    """
    digest = hashlib.sha256()
    files = sorted(p for p in path.rglob("*") if p.is_file()) if path.is_dir() else [path]
    for file in files:
        if path.is_dir():
            digest.update(file.relative_to(path).as_posix().encode() + b"\0")
        with open(file, "rb") as f:
            while block := f.read(1 << 20):
                digest.update(block)
    return digest.hexdigest()


def provenance(log_path: Path, robot: Robot, sha256: str | None = None) -> dict[str, Any]:
    """What made a report: slipcli's version, when, from which input (`log_path`, its
    `sha256` if already taken while reading, else hashed here) and robot file
    (`robot.source`).
    """
    return {
        "slipcli_version": __version__,
        "created_utc": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "input_sha256": input_sha256(log_path) if sha256 is None else sha256,
        "robot_file": robot.source,
    }


def default_out_dir(log_path: Path) -> Path:
    """Results go next to the log at `log_path`, named after it: run.csv -> run.slipcli/."""
    return log_path.parent / f"{log_stem(log_path)}.slipcli"


def _check_extras(out: Path, extras: list[Path], force: bool, inputs: list[Path]) -> None:
    """Single-file outputs beside a result folder: never an input, never inside the folder
    (it is replaced as a whole), never two outputs on one file."""
    seen: list[Path] = []
    for extra in extras:
        check_target(extra, force, inputs)
        real = extra.resolve()
        if real.is_relative_to(out.resolve()):
            raise OutputError(f"{extra}: lies inside the output folder {out}; write it elsewhere")
        if real in seen:
            raise OutputError(f"{extra}: named for two outputs; give each its own file")
        seen.append(real)
