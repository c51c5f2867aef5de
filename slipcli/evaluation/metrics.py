"""Errors of an Estimate against truth (or VO when there is no truth), beside wheel odometry."""

from __future__ import annotations

from typing import Any

import numpy as np

from slipcli.data import Aligned
from slipcli.estimation.run import Estimate, Method


def _position_stats(error_m: np.ndarray, distance_m: float) -> dict[str, float]:
    final = float(error_m[-1])
    return {
        "final_error_m": final,
        "rmse_m": float(np.sqrt(np.mean(error_m**2))),
        "max_error_m": float(np.max(np.abs(error_m))),
        "drift_pct": float(abs(final) / distance_m * 100.0) if distance_m > 0 else float("nan"),
    }


def _rms_max(error: np.ndarray, unit: str) -> dict[str, float]:
    if error.size == 0:
        return {f"rmse_{unit}": float("nan"), f"max_error_{unit}": float("nan")}
    return {
        f"rmse_{unit}": float(np.sqrt(np.mean(error**2))),
        f"max_error_{unit}": float(np.max(np.abs(error))),
    }


def truth_on_grid(est: Estimate, aligned: Aligned) -> dict[str, np.ndarray]:
    """Truth signals interpolated onto the estimate's time base (only those present)."""
    truth = aligned.truth
    out: dict[str, np.ndarray] = {}
    if truth is None:
        return out
    for name in ("x_m", "v_mps", "slip_l", "slip_r", "fdr_n"):
        values = getattr(truth, name)
        if values is not None:
            ok = np.isfinite(values)
            out[name] = np.interp(est.time_s, truth.time_s[ok], values[ok])
    if "x_m" in out:
        out["x_m"] = out["x_m"] - out["x_m"][0] + est.x_wo_m[0]
    return out


def vo_interval_errors(est: Estimate, aligned: Aligned) -> dict[str, np.ndarray]:
    """Position drift between consecutive VO poses, for the estimate and for wheel odometry.

    For Estimation B that is the observer's innovation (x_hat - x_VO before each reset);
    for A and wheel odometry, the change in position over each interval minus VO's.
    """
    vo = aligned.vo
    if vo is None or vo.time_s.size < 2:
        return {}
    t = est.time_s
    keep = (vo.time_s >= t[est.start_index]) & (vo.time_s <= t[-1])
    times, along = vo.time_s[keep], vo.along_track_m()[keep]
    if times.size < 2:
        return {}
    d_vo = np.diff(along)
    d_wo = np.diff(np.interp(times, t, est.x_wo_m))
    if est.method is Method.B:
        drift = est.update_dx_m
    else:
        drift = np.diff(np.interp(times, t, est.x_m)) - d_vo
    return {"time_s": times[1:], "estimate": drift, "wheel_odometry": d_wo - d_vo}


def compute_metrics(est: Estimate, aligned: Aligned) -> dict[str, Any]:
    """The report's numbers: position, velocity and slip errors; F_dr; VO-interval drift."""
    truth = truth_on_grid(est, aligned)
    t = est.time_s
    dt = aligned.dt_s
    if "v_mps" in truth:
        distance = float(np.sum(np.abs(truth["v_mps"])) * dt)
    elif "x_m" in truth:
        distance = float(np.sum(np.abs(np.diff(truth["x_m"]))))
    else:
        distance = float(np.sum(np.abs(est.v_mps)) * dt)
    full = est.update_full
    report: dict[str, Any] = {
        "method": est.method.value,
        "samples": int(t.size),
        "duration_s": float(t[-1] - t[0]),
        "distance_m": distance,
        "reference": "truth" if "x_m" in truth else ("vo" if aligned.vo is not None else None),
        "fdr": {
            "initial_n": est.fdr0_n,
            "final_n": float(est.fdr_n[-1]),
            "mean_after_updates_n": float(np.mean(est.update_fdr_n[full])) if full.any() else None,
            "vo_updates": int(est.update_time_s.size),
            "full_updates": int(np.count_nonzero(full)),
        },
    }
    if "x_m" in truth:
        report["position"] = {
            "estimate": _position_stats(est.x_m - truth["x_m"], distance),
            "wheel_odometry": _position_stats(est.x_wo_m - truth["x_m"], distance),
        }
    if "v_mps" in truth:
        report["velocity"] = {
            "estimate": _rms_max(est.v_mps - truth["v_mps"], "mps"),
            "wheel_odometry": _rms_max(est.v_wo_mps - truth["v_mps"], "mps"),
        }
    slip_truth = {k: truth[f"slip_{k[0]}"] for k in ("left", "right") if f"slip_{k[0]}" in truth}
    if slip_truth:
        # Slip is only defined while the robot moves.
        moving = np.abs(truth.get("v_mps", est.v_mps)) > 0.02
        report["slip"] = {
            side: _rms_max((getattr(est, f"slip_{side[0]}") - values)[moving], "ratio")
            for side, values in slip_truth.items()
        }
    intervals = vo_interval_errors(est, aligned)
    if intervals:
        report["vo_intervals"] = {
            "count": int(intervals["time_s"].size),
            "estimate": _rms_max(intervals["estimate"], "m"),
            "wheel_odometry": _rms_max(intervals["wheel_odometry"], "m"),
        }
    return report
