"""report.md and the terminal summary, from the report dictionary of `evaluation.metrics`.

Every table names its reference and the tracks it compares, so a VO-fused estimate is never
set only against wheel odometry without VO.
"""

from __future__ import annotations

import math
from typing import Any

TRACK_INFO = {
    "estimate": "this run's estimate",
    "wheel_odometry": "wheel odometry (wheels only, no VO)",
    "vo_reset": "wheel odometry reset to each VO pose (causal)",
    "wheel_kf": "Kalman filter of wheel speed + VO (causal)",
    "wheel_rts": "RTS smoother of wheel speed + VO (offline)",
}
METHOD_INFO = {
    "A": "Estimation A (force model, constant F_dr, no VO)",
    "B": "Estimation B (A + the paper's instantaneous speed observer on VO)",
    "kalman": "Kalman filter of the force model with wheel speed and VO (causal)",
    "smoothed": "RTS smoother of the kalman filter (offline: uses the future)",
}
# evo's statistics of |error|, shown for every error in report.md (report.json holds them too)
EVO_STATS = ("rmse", "mean", "median", "std", "min", "max")
# (report key, title, unit, statistics shown)
BLOCKS = (
    ("position", "Position error vs truth", "m", EVO_STATS),
    ("holdout", "Position error at withheld VO poses", "m", EVO_STATS),
    ("velocity", "Velocity error vs truth", "mps", EVO_STATS),
    ("vo_intervals", "Drift between consecutive VO poses", "m", EVO_STATS),
)


def fmt(value: Any, digits: int = 4) -> str:
    """`value` for a report line: a float to `digits` significant digits, None and
    non-finite numbers as n/a.
    """
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "n/a"
    if isinstance(value, float):
        return f"{value:.{digits}g}"
    return str(value)


def _label(name: str, method: str) -> str:
    return f"estimate ({method})" if name == "estimate" else name


def comparison_line(block: dict[str, Any], method: str) -> str:
    """'improvement 1.8x over wheel_kf, the best fair baseline (...)' or why there is none,
    for `method` from the report's comparison `block`.
    """
    best = block.get("best_baseline")
    if best is None:
        return "no fair baseline to compare with"
    fair = ", ".join(block["fair_baselines"])
    return (
        f"improvement {fmt(block['improvement'], 3)}x: rmse of {best}, the best baseline that"
        f" uses no more information than {method} ({fair}), over the estimate's"
    )


def report_markdown(report: dict[str, Any]) -> str:
    """A human-readable report.md."""
    method = report["method"]
    lines = [
        f"# slipcli report: {report['log']}",
        "",
        f"- method: {METHOD_INFO.get(method, method)}",
        f"- duration: {fmt(report['duration_s'])} s, {report['samples']} samples",
        f"- distance travelled: {fmt(report['distance_m'])} m",
        f"- reference: {report['reference'] or 'none (use --holdout-vo K to score VO methods)'}",
        f"- F_dr_hat: {fdr_line(report['fdr'])}",
        *provenance_lines(report),
        "",
    ]
    for key, title, unit, stats in BLOCKS:
        block = report.get(key)
        if not block:
            continue
        lines += [f"## {title} [{unit.replace('mps', 'm/s')}]", ""]
        lines += [f"Reference: {block['reference']}.", ""]
        if key == "holdout":
            lines += [
                f"Every {block.get('every', '?')}th VO pose was withheld from fusion:"
                f" {block['poses_fused']} poses fused, {block['poses_withheld']} withheld and"
                " used only here; VO's frame is anchored to each track at the first fused pose.",
                "",
            ]
        extra = ("final_error", "drift_pct") if key in ("position", "holdout") else ()
        head = [f"{s}" for s in stats] + list(extra)
        lines += ["| track | " + " | ".join(head) + " | what it is |"]
        lines += ["|---" * (len(head) + 2) + "|"]
        for name, values in block["tracks"].items():
            cells = [fmt(values.get(f"{s}_{unit}")) for s in stats]
            if extra:
                cells += [fmt(values.get("final_error_m")), fmt(values.get("drift_pct"))]
            info = TRACK_INFO.get(name, "")
            if name == "estimate":
                info = METHOD_INFO.get(method, method)
            lines.append(f"| {_label(name, method)} | " + " | ".join(cells) + f" | {info} |")
        lines.append("")
        if "best_baseline" in block:
            lines += [comparison_line(block, method) + ".", ""]
    lines += planar_lines(report)
    if report.get("slip"):
        lines += ["## Slip ratio error vs truth (while moving) [-]", ""]
        lines += [f"Reference: {report['slip'].get('reference', 'truth')}.", ""]
        lines += ["| wheel | " + " | ".join(EVO_STATS) + " |", "|---" * (len(EVO_STATS) + 1) + "|"]
        for side, stats in report["slip"].items():
            if side != "reference":
                cells = [fmt(stats.get(f"{k}_ratio")) for k in EVO_STATS]
                lines.append(f"| {side} | " + " | ".join(cells) + " |")
        lines.append("")
    tum = report.get("tum")
    if tum:  # what --tum / --tum-all hold, and how it scores
        lines += ["## TUM export (--tum, --tum-all)", ""]
        lines += [f"- estimate track: {tum.get('estimate_track', 'the estimate as reported')}"]
        lines += [f"- space: {tum.get('tum_all_space', 'n/a')}"]
        lines += [f"- its position rmse vs truth: {fmt(tum.get('position_rmse_m'))} m", ""]
    lines += health_lines(report) + rates_lines(report) + noise_lines(report)
    if report.get("warnings"):
        lines += ["## Warnings", ""] + [f"- {w}" for w in report["warnings"]] + [""]
    lines += ["## Parameters", "", "```yaml", report["robot_yaml"].rstrip(), "```", ""]
    return "\n".join(lines)


def provenance_lines(report: dict[str, Any]) -> list[str]:
    """Which slipcli, when, on which input (SHA-256) and with which robot file, from `report`
    (report.json's content).
    """
    lines = []
    if report.get("slipcli_version"):
        lines.append(f"- slipcli {report['slipcli_version']}, {report.get('created_utc', '')}")
    if report.get("input_sha256"):
        lines.append(f"- input SHA-256: {report['input_sha256']}")
    if report.get("robot_file"):
        lines.append(f"- robot file: {report['robot_file']}")
    return lines


FRAMES = {
    "vo": "the VO poses' frame (truth moved rigidly onto the first VO pose)",
    "start": "the start pose's frame (truth moved to start at 0, 0, 0)",
}


def _deg(value: Any) -> Any:
    return math.degrees(value) if isinstance(value, float) and math.isfinite(value) else value


def planar_comparison(block: dict[str, Any], method: str) -> str:
    """The 2-D position comparison line, and the heading one, for `method` from the report's
    planar `block`.
    """
    line = comparison_line(block, method)
    best = block.get("heading_best_baseline")
    if best is not None:
        line += (
            f"; heading: {fmt(block['heading_improvement'], 3)}x, the rmse of {best}"
            " (the best fair baseline in heading) over the estimate's"
        )
    return line


def planar_lines(report: dict[str, Any]) -> list[str]:
    """## Planar error vs truth: 2-D position (evo's APE, translation part), heading,
    along- and cross-track rmse per track (evaluation.planar), from `report` (report.json's
    content).
    """
    block = report.get("planar")
    if not block:
        return []
    method = report["method"]
    lines = ["## Planar error vs truth (2-D)", ""]
    lines += [f"Reference: truth, in {FRAMES.get(block['frame'], block['frame'])}; no alignment"
              " fitted (evo_ape without --align).", ""]  # fmt: skip
    head = ("position rmse [m]", "position max [m]", "heading rmse [deg]", "heading max [deg]")
    head += ("along-track rmse [m]", "cross-track rmse [m]")
    lines += ["| track | " + " | ".join(head) + " | what it is |"]
    lines += ["|---" * (len(head) + 2) + "|"]
    for name, e in block["tracks"].items():
        cells = [e["position"]["rmse_m"], e["position"]["max_m"]]
        cells += [_deg(e["heading"]["rmse_rad"]), _deg(e["heading"]["max_rad"])]
        cells += [e["along_track"]["rmse_m"], e["cross_track"]["rmse_m"]]
        info = METHOD_INFO.get(method, method) if name == "estimate" else TRACK_INFO.get(name, "")
        row = " | ".join(fmt(c) for c in cells)
        lines.append(f"| {_label(name, method)} | {row} | {info} |")
    return [*lines, "", planar_comparison(block, method) + ".", ""]


def health_lines(report: dict[str, Any]) -> list[str]:
    """## Health: which plausibility checks (evaluation.health) found something, with figures,
    from `report` (report.json's content).
    """
    health = report.get("health")
    if not health:
        return []
    found = [name for name, on in health["flags"].items() if on]
    head = "no finding" if not found else "**findings: " + ", ".join(found) + "**"
    lines = ["## Health", "", f"Checks of the estimate against what the log shows: {head}.", ""]
    lines += ["| figure | value |", "|---|---|"]
    lines += [f"| {k} | {fmt(v)} |" for k, v in health["figures"].items()]
    return [*lines, ""]


def rates_lines(report: dict[str, Any]) -> list[str]:
    """## Time base: the rates chosen for this log, and each signal's real update rate, from
    `report` (report.json's content).
    """
    rates = report.get("rates")
    if not rates:
        return []
    auto = set(rates.get("auto", ()))
    lines = ["## Time base", "", f"Log rate {fmt(rates.get('log_rate_hz'))} Hz (median)."]
    for key in ("sample_time_s", "filter_tau_s", "max_gap_s"):
        if key in rates:
            how = "auto" if key in auto else "robot file"
            lines.append(f"- estimator.{key}: {fmt(rates[key])} s ({how})")
    signals = rates.get("signals") or {}
    if signals:
        lines += ["", "| signal | rows [Hz] | updates [Hz] | held |", "|---|---|---|---|"]
        for name, sig in signals.items():
            held = "yes" if sig.get("held") else "no"
            lines.append(
                f"| {name} | {fmt(sig.get('rows_hz'))} | {fmt(sig.get('update_hz'))} | {held} |"
            )
    return [*lines, ""]


def noise_lines(report: dict[str, Any]) -> list[str]:
    """## Noise levels: the kalman / smoothed levels used on this log (robot-file numbers or
    fitted, estimation.fusion), each under its robot-file key, from `report`'s noise_levels."""
    levels = report.get("noise_levels")
    if not levels:
        return []
    lines = [
        "## Noise levels",
        "",
        "Used by the filter (noise.* in the robot file; auto: fitted).",
        "",
    ]
    lines += ["| noise key | value |", "|---|---|"]
    lines += [f"| {k} | {fmt(v)} |" for k, v in levels.items()]
    return [*lines, ""]


def fdr_line(fdr: dict[str, Any]) -> str:
    """F_dr's initial and final values (and the mean after VO updates) from the report's
    `fdr` block.
    """
    text = f"initial {fmt(fdr['initial_n'])} N, final {fmt(fdr['final_n'])} N"
    if "vo_updates" in fdr:
        text += (
            f", mean after updates {fmt(fdr['mean_after_updates_n'])} N"
            f" ({fdr['full_updates']} of {fdr['vo_updates']} VO updates corrected F_dr)"
        )
    return text


def summary_text(report: dict[str, Any]) -> str:
    """The one-screen summary `slipcli estimate` prints for `report` (report.json's content):
    rmse per track, per reference.
    """
    method = report["method"]
    lines = [
        f"{report['log']}: {METHOD_INFO.get(method, method)}, {report['duration_s']:.1f} s,"
        f" {report['samples']} samples, {report['distance_m']:.3f} m travelled",
    ]
    for key, title, unit, _ in BLOCKS:
        block = report.get(key)
        if not block:
            continue
        shown = unit.replace("mps", "m/s")
        lines.append(f"  {title} [{shown}]  ({block['reference']})")
        lines.append(f"    {'track':<22} {'rmse':>10} {'max':>10}")
        for name, values in block["tracks"].items():
            lines.append(
                f"    {_label(name, method):<22} {fmt(values.get(f'rmse_{unit}')):>10}"
                f" {fmt(values.get(f'max_{unit}')):>10}"
            )
        if "best_baseline" in block:
            lines.append(f"    {comparison_line(block, method)}")
    if not any(report.get(k) for k in ("position", "holdout", "planar")):
        lines.append(
            "  position not scored: no truth in the log (--holdout-vo K scores every track at"
            " withheld VO poses)"
        )
    planar = report.get("planar")
    if planar:
        lines.append(f"  Planar error vs truth (2-D, {planar['frame']} frame)")
        lines.append(f"    {'track':<22} {'rmse [m]':>10} {'heading [deg]':>14} {'along [m]':>10}")
        for name, e in planar["tracks"].items():
            lines.append(
                f"    {_label(name, method):<22} {fmt(e['position']['rmse_m']):>10}"
                f" {fmt(_deg(e['heading']['rmse_rad'])):>14} {fmt(e['along_track']['rmse_m']):>10}"
            )
        lines.append(f"    {planar_comparison(planar, method)}")
    lines.append(f"  F_dr_hat: {fdr_line(report['fdr'])}")
    health = report.get("health")
    if health:
        found = [name for name, on in health["flags"].items() if on]
        lines.append(f"  health: {'FINDINGS: ' + ', '.join(found) if found else 'no finding'}")
    return "\n".join(lines)
