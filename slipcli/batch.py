"""`slipcli batch`: every run in a folder through the `estimate` pipeline, one summary, CI gates.

Runs go to worker processes (or a Dask cluster) one each; a broken, hung or killed run
becomes an error row and never stops the batch. Rows come back in the order of discovery.
"""

from __future__ import annotations

import math
import operator
import os
import re
import shutil
import statistics
from collections import Counter
from collections.abc import Callable, Iterable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any
from xml.etree import ElementTree

from slipcli import workers
from slipcli.errors import ConfigError, NoVoError, SlipError
from slipcli.estimation.methods import BATCH_METHODS, METHOD_SETS, Method
from slipcli.estimation.run import load_kernels
from slipcli.logs import SUPPORTED, is_bag_dir
from slipcli.logs.mcap_records import DEFAULT_OPTIONS, ReadOptions
from slipcli.report.files import (
    MARKER,
    atomic_dir,
    atomic_file,
    check_target,
    is_slipcli_output,
    to_json,
)

# Summary columns: identification, then metrics (the names gates use), then status.
METRICS = (
    "duration_s",
    "distance_m",
    "rmse_m",
    "final_error_m",
    "max_m",
    "drift_pct",
    "wo_rmse_m",
    "wo_final_error_m",
    "wo_max_m",
    "wo_drift_pct",
    "baseline_rmse_m",
    "improvement",
    "fdr_final_n",
    "fdr_mean_n",
    "vo_drift_rmse_m",
    "wo_vo_drift_rmse_m",
    "health_findings",
    # planar logs (report block `planar`, evaluation.planar): 2-D position, heading, along
    # the path; improvements over the best fair 2-D baseline
    "planar_rmse_m",
    "heading_rmse_deg",
    "along_track_rmse_m",
    "planar_improvement",
    "heading_improvement",
)
LOWER_IS_BETTER = {m for m in METRICS if m.endswith(("_m", "_pct", "_deg"))} - {"distance_m"}
LOWER_IS_BETTER.add("health_findings")
COLUMNS = ("run", "method", "best_baseline", *METRICS, "health", "status", "message", "robot_file")
_OPS = {
    ">": operator.gt,
    ">=": operator.ge,
    "<": operator.lt,
    "<=": operator.le,
    "==": operator.eq,
    "!=": operator.ne,
}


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
    """`run.yaml` beside `run.mcap`, else `robot.yaml` in its folder, else the global one."""
    from slipcli.pipeline import log_stem

    beside = log.parent / f"{log_stem(log)}.yaml"
    if beside.is_file():
        return beside
    folder = log.parent / "robot.yaml"
    return folder if folder.is_file() else default


def _row(job: Job, report: dict[str, Any] | None, status: str, message: str = "") -> dict:
    row: dict[str, Any] = {"run": job.name, "method": job.method, "best_baseline": None}
    row["health"] = None
    row.update({m: None for m in METRICS})
    if report is not None:
        row.update(
            duration_s=report["duration_s"],
            distance_m=report["distance_m"],
            fdr_final_n=report["fdr"]["final_n"],
            fdr_mean_n=report["fdr"].get("mean_after_updates_n"),
        )
        pos = report.get("position") or report.get("holdout")
        if pos:
            est, wo = pos["tracks"]["estimate"], pos["tracks"]["wheel_odometry"]
            for key in ("rmse_m", "final_error_m", "max_m", "drift_pct"):
                row[key], row[f"wo_{key}"] = est[key], wo[key]
            row["improvement"] = pos["improvement"]
            row["best_baseline"] = pos["best_baseline"]
            if pos["best_baseline"] is not None:
                row["baseline_rmse_m"] = pos["tracks"][pos["best_baseline"]]["rmse_m"]
        health = report.get("health")
        if health:  # findings of evaluation.health: a count to gate on, and their names
            found = [name for name, on in health["flags"].items() if on]
            row["health_findings"], row["health"] = len(found), " ".join(found)
        vo = report.get("vo_intervals")
        if vo:
            row["vo_drift_rmse_m"] = vo["tracks"]["estimate"]["rmse_m"]
            row["wo_vo_drift_rmse_m"] = vo["tracks"]["wheel_odometry"]["rmse_m"]
        planar = report.get("planar")
        if planar:
            est = planar["tracks"]["estimate"]
            row["planar_rmse_m"] = est["position"]["rmse_m"]
            row["heading_rmse_deg"] = math.degrees(est["heading"]["rmse_rad"])
            row["along_track_rmse_m"] = est["along_track"]["rmse_m"]
            row["planar_improvement"] = planar["improvement"]
            row["heading_improvement"] = planar["heading_improvement"]
    row.update(status=status, message=message)
    row["robot_file"] = job.robot or "<built-in>"  # a folder's robot.yaml overrides --robot
    return row


def run_job(job: Job) -> dict[str, Any]:
    """One run through the estimate pipeline; never raises (errors become rows)."""
    from slipcli.pipeline import run_estimate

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


@dataclass(frozen=True)
class Gate:
    text: str
    metric: str
    op: str
    value: float
    method: str | None = None  # 'kalman:rmse_m > 0.01' applies to kalman rows only

    def failed(self, row: dict) -> bool:
        """`--fail-if 'rmse_m > 0.05'` fails a run whose rmse_m is above 0.05, or missing."""
        if self.method is not None and row["method"] != self.method:
            return False
        got = row.get(self.metric)
        missing = got is None or (isinstance(got, float) and math.isnan(got))
        return missing or _OPS[self.op](got, self.value)


def parse_gate(text: str) -> Gate:
    match = re.fullmatch(
        r"\s*(?:([A-Za-z]+)\s*:)?\s*([a-z_]+)\s*(>=|<=|==|!=|>|<)\s*([-+0-9.eE]+)\s*", text
    )
    if not match:
        raise ConfigError(
            f"--fail-if '{text}': expected [METHOD:]METRIC OP NUMBER, e.g. 'rmse_m > 0.05'"
            " or 'kalman:improvement < 2'"
        )
    method, metric, op, value = match.groups()
    methods = [m.value for m in Method]
    if method is not None and method not in methods:
        raise ConfigError(
            f"--fail-if '{text}': unknown method '{method}'; methods are: {', '.join(methods)}"
        )
    if metric not in METRICS:
        raise ConfigError(
            f"--fail-if '{text}': unknown metric '{metric}'; metrics are: {', '.join(METRICS)}"
        )
    try:
        number = float(value)
    except ValueError:
        raise ConfigError(f"--fail-if '{text}': '{value}' is not a number") from None
    return Gate(text.strip(), metric, op, number, method)


def load_baseline(path: Path) -> dict[tuple[str, str], dict]:
    import json

    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
        rows = {(r["run"], r["method"]): r for r in data["runs"]}
    except FileNotFoundError:
        raise ConfigError(f"--baseline {path}: no such file") from None
    except OSError as exc:
        raise ConfigError(f"--baseline {path}: cannot read: {exc.strerror}") from None
    except (ValueError, KeyError, TypeError):
        raise ConfigError(f"--baseline {path}: not a slipcli summary.json") from None
    for (run, method), row in rows.items():
        for metric in ("rmse_m", "vo_drift_rmse_m"):
            value = row.get(metric)
            number = isinstance(value, (int, float)) and not isinstance(value, bool)
            if value is not None and not (number and math.isfinite(value) and value >= 0):
                raise ConfigError(
                    f"--baseline {path}: run {run!r} [{method}]: {metric} is {value!r},"
                    " expected a number >= 0 or null"
                )
    return rows


def apply_checks(
    rows: list[dict], gates: list[Gate], baseline: dict | None, tolerance: float
) -> None:
    """Mark rows that fail a gate or regress against the baseline (status 'fail')."""
    for row in rows:
        if row["status"] != "ok":
            continue
        problems = [f"{g.text} (got {_num(row.get(g.metric))})" for g in gates if g.failed(row)]
        old = (baseline or {}).get((row["run"], row["method"]))
        if old:
            for metric in ("rmse_m", "vo_drift_rmse_m"):
                before, now = old.get(metric), row.get(metric)
                if before is not None and now is not None and now > before * (1 + tolerance) + 1e-4:
                    problems.append(
                        f"{metric} regressed: {_num(before)} -> {_num(now)}"
                        f" (tolerance {tolerance:.0%})"
                    )
        if problems:
            row["status"], row["message"] = "fail", "; ".join(problems)


def _num(value: Any) -> str:
    return "n/a" if value is None else f"{value:.4g}"


SIGNED = {"final_error_m", "wo_final_error_m"}  # aggregated by magnitude: signs must not cancel


def aggregates(rows: list[dict]) -> list[dict]:
    """Mean, median and worst of every metric, per method (A rows with A rows)."""
    ok = [r for r in rows if r["status"] in ("ok", "fail")]
    methods = list(dict.fromkeys(r["method"] for r in ok))
    out = []
    for method in methods:
        mine = [r for r in ok if r["method"] == method]
        for label in ("mean", "median", "worst"):
            agg: dict[str, Any] = {
                "run": label,
                "method": method,
                "best_baseline": None,
                "status": "",
                "message": "",
            }
            for m in METRICS:
                values = [r[m] for r in mine if r[m] is not None and not math.isnan(r[m])]
                if m in SIGNED:
                    values = [abs(v) for v in values]
                if not values:
                    agg[m] = None
                elif label == "mean":
                    agg[m] = statistics.fmean(values)
                elif label == "median":
                    agg[m] = statistics.median(values)
                elif m.endswith("improvement"):
                    agg[m] = min(values)
                else:
                    agg[m] = max(values) if m in LOWER_IS_BETTER else None
            out.append(agg)
    return out


_NOT_XML = re.compile("[\x00-\x08\x0b\x0c\x0e-\x1f\ud800-\udfff\ufffe\uffff]")


def xml_text(text: str) -> str:
    """`text` with what XML 1.0 cannot hold (control characters) written as \\xNN."""
    return _NOT_XML.sub(lambda m: f"\\x{ord(m.group()):02x}", text)


def junit_xml(rows: list[dict]) -> str:
    suite = ElementTree.Element(
        "testsuite",
        name="slipcli batch",
        tests=str(len(rows)),
        failures=str(sum(r["status"] == "fail" for r in rows)),
        errors=str(sum(r["status"] == "error" for r in rows)),
    )
    for row in rows:
        case = ElementTree.SubElement(
            suite,
            "testcase",
            classname="slipcli.batch",
            name=xml_text(f"{row['run']} [{row['method']}]"),
        )
        numbers = ", ".join(
            f"{m}={_num(row[m])}"
            for m in (
                "rmse_m",
                "final_error_m",
                "drift_pct",
                "wo_rmse_m",
                "improvement",
                "vo_drift_rmse_m",
            )
            if row[m] is not None
        )
        message = xml_text(row["message"])
        if row["status"] == "fail":
            ElementTree.SubElement(case, "failure", message=message).text = numbers
        elif row["status"] == "error":
            ElementTree.SubElement(case, "error", message=message).text = message
        else:
            ElementTree.SubElement(case, "system-out").text = numbers
    return ElementTree.tostring(suite, encoding="unicode", xml_declaration=True) + "\n"


def summary_markdown(rows: list[dict], aggs: list[dict]) -> str:
    cols = (
        "run",
        "method",
        "status",
        "duration_s",
        "distance_m",
        "rmse_m",
        "best_baseline",
        "baseline_rmse_m",
        "wo_rmse_m",
        "improvement",
        "final_error_m",
        "drift_pct",
        "wo_drift_pct",
        "fdr_final_n",
        "vo_drift_rmse_m",
    )
    if any(r.get("planar_rmse_m") is not None for r in rows):  # planar logs: the 2-D figures
        cols += ("planar_rmse_m", "heading_rmse_deg", "planar_improvement", "heading_improvement")
    lines = [
        "# slipcli batch summary",
        "",
        "| " + " | ".join(cols) + " |",
        "|" + "---|" * len(cols),
    ]
    for row in [*rows, *aggs]:
        cells = [row[c] if isinstance(row[c], str) else _num(row[c]) for c in cols]
        cells = [
            c if c != "n/a" or row[col] is not None else ""
            for c, col in zip(cells, cols, strict=True)
        ]
        lines.append("| " + " | ".join(cells) + " |")
    problems = [r for r in rows if r["message"]]
    if problems:
        lines += ["", "## Problems", ""] + [
            f"- {r['run']} [{r['method']}]: {r['message']}" for r in problems
        ]
    return "\n".join(lines) + "\n"


def _run_folders(folder: Path, logs: list[Path]) -> list[Path]:
    """Each log's result folder, relative: `run.csv` -> `run/`; logs whose stems collide
    (`dup.csv`, `dup.parquet`) or match a folder of runs keep their whole name."""
    from slipcli.pipeline import log_stem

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


def execute(
    jobs: list[Job],
    jobs_n: int,
    scheduler: Any = None,
    progress: Callable[[int], None] = lambda _: None,
    timeout_s: float | None = None,
) -> list[dict]:
    """Run every job, each in its own worker process (or Dask task); rows in the jobs' order.

    `scheduler` is a connected Dask client (`workers.connect`), or None for local processes."""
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
    the new summary is written; `timeout_s` limits each run."""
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
            frame = pd.DataFrame([*rows, *aggs], columns=list(COLUMNS))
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
