"""Which runs a batch has: logs under a folder, each run's robot file, result folder and
jobs (one per method).
"""

from __future__ import annotations

import os
from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

from slipcli.estimation.methods import METHOD_SETS
from slipcli.logs import SUPPORTED, is_bag_dir, log_stem
from slipcli.logs.options import DEFAULT_OPTIONS, ReadOptions
from slipcli.report.files import is_slipcli_output


@dataclass(frozen=True)
class Job:
    log: str
    name: str  # path relative to the batch folder: the run's id in every summary
    robot: str | None
    method: str
    out_dir: str
    optional: bool = False  # B within --method both/all: skipped, not an error, without VO
    read_options: ReadOptions = DEFAULT_OPTIONS


def discover(folder: Path, exclude: Path | None = None) -> list[Path]:
    """Logs under `folder` in a stable order: files by suffix and ROS 2 bag folders.

    Never inside `exclude`, a hidden folder or a folder slipcli wrote (marker or .slipcli)."""
    found: list[Path] = []
    for root, dirs, files in os.walk(folder):
        here = Path(root)
        keep = []
        for d in sorted(dirs):
            sub = here / d
            if (
                d.startswith(".")
                or d.endswith(".slipcli")
                or (exclude and sub == exclude)
                or is_slipcli_output(sub)
            ):
                continue
            if is_bag_dir(sub):
                found.append(sub)
            else:
                keep.append(d)
        dirs[:] = keep
        found += [here / f for f in files if f.lower().endswith(SUPPORTED)]
    return sorted(found, key=lambda p: p.relative_to(folder).as_posix())


def robot_for(log: Path, default: Path | None) -> Path | None:
    """The robot file for `log`: `run.yaml` beside `run.mcap`, else `robot.yaml` in its
    folder, else `default` (the global one, or None for the built-in robot).
    """
    beside = log.parent / f"{log_stem(log)}.yaml"
    if beside.is_file():
        return beside
    folder = log.parent / "robot.yaml"
    return folder if folder.is_file() else default


def _run_folders(folder: Path, logs: list[Path]) -> list[Path]:
    """Each log's result folder, relative: `run.csv` -> `run/`; logs whose stems collide
    (`dup.csv`, `dup.parquet`) or match a folder of runs keep their whole name."""
    rels = [log.relative_to(folder) for log in logs]
    keys = [rel.parent / log_stem(log) for rel, log in zip(rels, logs, strict=True)]
    taken = {parent for rel in rels for parent in rel.parents}
    counts = Counter(keys)
    return [
        rel if counts[key] > 1 or key in taken else key for rel, key in zip(rels, keys, strict=True)
    ]


def make_jobs(
    folder: Path, logs: Iterable[Path], robot: Path | None, method: str, out: Path
) -> list[Job]:
    """One job per log of `logs` (found under `folder`) and method of `method` (a method, or
    a set: both, all), each with its robot file (`robot_for`, `robot` the global one) and its
    own output folder under `out`.
    """
    logs = list(logs)
    jobs = []
    for log, run_folder in zip(logs, _run_folders(folder, logs), strict=True):
        name = log.relative_to(folder).as_posix()
        robot_file = robot_for(log, robot)
        methods = METHOD_SETS.get(method, (method,))
        for m in methods:
            target = out / run_folder
            if len(methods) > 1:
                target = target / m
            jobs.append(
                Job(
                    str(log),
                    name,
                    str(robot_file) if robot_file else None,
                    m,
                    str(target),
                    optional=len(methods) > 1 and m == "B",
                )
            )
    return jobs
