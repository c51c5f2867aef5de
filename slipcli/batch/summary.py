"""The batch summary: one row per run (its metrics, the names gates use), aggregates over
the runs, and the Markdown and JUnit renderings.
"""

from __future__ import annotations

import math
import re
import statistics
from typing import Any
from xml.etree import ElementTree

from slipcli.batch.discovery import Job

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


CSV_DECIMALS = 6  # summary.csv: 1 um, 1 us, 1e-6 of a ratio, as trajectory.csv


def csv_rows(rows: list[dict]) -> list[dict]:
    """`rows` (summary rows and aggregates) as summary.csv holds them: every float rounded to
    CSV_DECIMALS decimals (no "-0.0"), the rest as they are. summary.json keeps the full
    values, which the gates and --baseline compare."""
    return [
        {k: round(v, CSV_DECIMALS) + 0.0 if isinstance(v, float) else v for k, v in row.items()}
        for row in rows
    ]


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
    """JUnit XML of the summary `rows`: one testcase per run, failed or in error as its status
    says.
    """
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
    """summary.md: the table of `rows` (one per run and method) and the aggregates `aggs` per
    method.
    """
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
        "health_findings",
        "health",
        "robot_file",  # which file each run used: a folder's robot.yaml overrides --robot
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
        cells = [row.get(c) if isinstance(row.get(c), str) else _num(row.get(c)) for c in cols]
        cells = [
            c if c != "n/a" or row.get(col) is not None else ""
            for c, col in zip(cells, cols, strict=True)
        ]
        lines.append("| " + " | ".join(cells) + " |")
    problems = [r for r in rows if r["message"]]
    if problems:
        lines += ["", "## Problems", ""] + [
            f"- {r['run']} [{r['method']}]: {r['message']}" for r in problems
        ]
    return "\n".join(lines) + "\n"
