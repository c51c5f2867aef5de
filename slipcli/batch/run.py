"""Running a batch: each job in a worker process (or Dask task), errors as rows, the
summary and gates written into an output folder built aside.
"""

from __future__ import annotations

import math
import os
import shutil
from collections.abc import Callable, Iterable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from slipcli import workers
from slipcli.batch.discovery import Job, discover, make_jobs
from slipcli.batch.gates import apply_checks, load_baseline, parse_gate
from slipcli.batch.summary import (
    COLUMNS,
    _row,
    aggregates,
    csv_rows,
    junit_xml,
    summary_markdown,
)
from slipcli.errors import ConfigError, NoVoError, SlipError
from slipcli.estimation.methods import BATCH_METHODS
from slipcli.estimation.run import load_kernels
from slipcli.logs import SUPPORTED
from slipcli.logs.options import DEFAULT_OPTIONS, ReadOptions
from slipcli.pipeline import run_estimate
from slipcli.report.files import MARKER, atomic_dir, atomic_file, check_target, to_json


def run_job(job: Job) -> dict[str, Any]:
    """One run (`job`: log, robot file, method, output folder) through the estimate pipeline;
    never raises (errors become rows).
    """
    try:
        run = run_estimate(
            job.log,
            job.robot,
            method=job.method,
            out_dir=job.out_dir,
            read_options=job.read_options,
        )
    except NoVoError as exc:
        return _row(job, None, "skipped" if job.optional else "error", str(exc))
    except SlipError as exc:
        return _row(job, None, "error", str(exc))
    except Exception as exc:  # a bug, but one run must not stop the batch
        return _row(job, None, "error", f"internal error: {type(exc).__name__}: {exc}")
    return _row(job, run.report, "ok")


def _failed(job: Job, message: str) -> dict[str, Any]:
    return _row(job, None, "error", message)


def execute(
    jobs: list[Job],
    jobs_n: int,
    scheduler: Any = None,
    progress: Callable[[int], None] = lambda _: None,
    timeout_s: float | None = None,
) -> list[dict]:
    """Run every job, each in its own worker process (or Dask task); rows in the jobs' order.

    `scheduler` is a connected Dask client (`workers.connect`), or None for at most
    `jobs_n` local processes; `progress(done)` is called as runs finish; `timeout_s` stops a
    run that takes longer (None: no limit).
    """
    if scheduler is not None:
        return workers.run_dask(scheduler, run_job, jobs, timeout_s, _failed, progress)
    load_kernels()  # compiled once here; the forked workers inherit them
    return workers.run_local(run_job, jobs, jobs_n, timeout_s, _failed, progress)


def _tidy(out: Path) -> None:
    """Remove what stopped runs left in the batch's folder (their hidden temporary folders)."""
    for root, dirs, files in os.walk(out, topdown=True):
        here = Path(root)
        for name in [d for d in dirs if d.startswith(".")]:
            shutil.rmtree(here / name, ignore_errors=True)
        dirs[:] = [d for d in dirs if not d.startswith(".")]
        for name in files:
            if name.startswith(".") and name != MARKER:
                (here / name).unlink(missing_ok=True)


@dataclass(frozen=True)
class BatchResult:
    rows: list[dict]
    aggregates: list[dict]
    out_dir: Path

    @property
    def passed(self) -> bool:
        return all(r["status"] in ("ok", "skipped") for r in self.rows)


def run_batch(
    folder: str | Path,
    robot: str | Path | None = None,
    *,
    method: str = "B",
    out_dir: str | Path | None = None,
    jobs: int | None = None,
    gates: Iterable[str] = (),
    baseline: str | Path | None = None,
    tolerance: float = 0.1,
    junit: str | Path | None = None,
    scheduler: str | None = None,
    force: bool = False,
    timeout_s: float | None = None,
    progress: Callable[[int], Callable[[int], None]] | None = None,
    read_options: ReadOptions = DEFAULT_OPTIONS,
) -> BatchResult:
    """`slipcli batch`: estimate every run under `folder`, write the summary, apply gates.

    The whole output folder is built aside and replaces an earlier one (`force`) only once
    the new summary is written; `timeout_s` limits each run.
    robot: the global robot file (None: built-in); method: a method, both or all; out_dir:
    the output folder (None: FOLDER/slipcli-batch); jobs: parallel processes (None: all
    cores); gates: `--fail-if` texts; baseline: an earlier summary.json;
    tolerance: the regression allowed against it [-, relative]; junit: a JUnit XML file
    to write; scheduler: a Dask scheduler address; progress(total) returns the callback
    of finished runs; read_options: as for reading a log (`--skip-damaged`).
    """
    import pandas as pd

    from slipcli.report.plots import summary_figure

    folder = Path(folder)
    if not folder.is_dir():
        raise ConfigError(f"{folder}: not a folder")
    if method not in BATCH_METHODS:
        raise ConfigError(f"--method must be one of {', '.join(BATCH_METHODS)}, got '{method}'")
    if timeout_s is not None and not (math.isfinite(timeout_s) and timeout_s > 0):
        raise ConfigError(f"--timeout must be a number of seconds > 0, got {timeout_s:g}")
    if not (math.isfinite(tolerance) and tolerance >= 0):
        raise ConfigError(f"--tolerance must be a number >= 0, got {tolerance:g}")
    parsed = [parse_gate(g) for g in gates]
    base = load_baseline(Path(baseline)) if baseline else None
    out = Path(out_dir) if out_dir else folder / "slipcli-batch"
    inputs = [folder] + ([Path(robot)] if robot else [])
    check_target(out, force, inputs, folder=True)
    junit_path = Path(junit) if junit else None
    junit_inside = junit_path is not None and junit_path.resolve().is_relative_to(out.resolve())
    if junit_path is not None and not junit_inside:
        check_target(junit_path, force, inputs)
    logs = discover(folder, exclude=out)
    if not logs:
        raise ConfigError(f"{folder}: no logs found ({', '.join(SUPPORTED)} or ROS 2 bags)")
    client = workers.connect(scheduler) if scheduler else None  # before anything is written
    try:
        with atomic_dir(out, force, inputs) as tmp:
            job_list = make_jobs(folder, logs, Path(robot) if robot else None, method, tmp)
            job_list = [replace(j, read_options=read_options) for j in job_list]
            tick = progress(len(job_list)) if progress else (lambda _: None)
            rows = execute(job_list, jobs or os.cpu_count() or 1, client, tick, timeout_s)
            _tidy(tmp)
            for row in rows:  # a file name that is not UTF-8: its bytes as backslash escapes
                for key in ("run", "message"):
                    row[key] = row[key].encode("utf-8", "backslashreplace").decode("utf-8")
            apply_checks(rows, parsed, base, tolerance)
            aggs = aggregates(rows)
            frame = pd.DataFrame(csv_rows([*rows, *aggs]), columns=list(COLUMNS))
            frame.to_csv(tmp / "summary.csv", index=False)
            summary = {"runs": rows, "aggregates": aggs, "gates": [g.text for g in parsed]}
            (tmp / "summary.json").write_text(to_json(summary), encoding="utf-8")
            (tmp / "summary.md").write_text(summary_markdown(rows, aggs), encoding="utf-8")
            summary_figure(rows, tmp / "summary.png")
            if junit_path is not None and junit_inside:
                inside = tmp / junit_path.resolve().relative_to(out.resolve())
                inside.parent.mkdir(parents=True, exist_ok=True)
                inside.write_text(junit_xml(rows), encoding="utf-8")
            elif junit_path is not None:
                with atomic_file(junit_path, force, inputs) as part:
                    part.write_text(junit_xml(rows), encoding="utf-8")
    finally:
        if client is not None:
            client.close()
    return BatchResult(rows, aggs, out)
