"""Errors of an estimate and of its baselines, on the same reference, scored the same way.

Tracks are position (and velocity) series on the estimator's time base: the estimate, plain
wheel odometry, and the VO baselines (wheel odometry reset at each VO pose, a wheel-speed +
VO Kalman filter and its smoother; `estimation.baselines`). The reference is the truth when
the log has it; with `--holdout-vo K` the withheld VO poses score every track too, so a
VO-fused method is judged on poses it never saw.

Statistics follow evo's APE: rmse, mean, median, std, min and max of the absolute error,
plus the signed final error and the drift (final |error| per distance travelled).

`improvement` is the best *fair* baseline's rmse over the estimate's: a baseline is fair
when it uses no more information than the method (FAIR_BASELINES).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from slipcli.data import Aligned, Truth, VoTrack
from slipcli.estimation.baselines import vo_baselines
from slipcli.estimation.run import Estimate
from slipcli.robot import Robot

CAUSAL_VO_BASELINES = ("wheel_odometry", "vo_reset", "wheel_kf")
# Method -> the baselines that use no more information than it does.
FAIR_BASELINES: dict[str, tuple[str, ...]] = {
    "A": ("wheel_odometry",),  # no VO, causal: only plain wheel odometry is comparable
    "B": CAUSAL_VO_BASELINES,
    "kalman": CAUSAL_VO_BASELINES,
    "smoothed": (*CAUSAL_VO_BASELINES, "wheel_rts"),  # offline: the smoother baseline too
}


@dataclass(frozen=True)
class Scored:
    """One track to score: positions (and velocities, if it has them) on the time base."""

    name: str
    x_m: np.ndarray
    v_mps: np.ndarray | None = None


def baseline_tracks(est: Estimate, aligned: Aligned, robot: Robot) -> list[Scored]:
    """The VO baselines (vo_reset, wheel_kf, wheel_rts) on the estimate's time base, from the
    same wheel speeds and the same fused VO poses (those inside the estimated span), with the
    robot's `noise` settings; none without VO. Plain wheel odometry comes with the estimate.

    est: the estimate; aligned: its log (the fused VO poses); robot: the `noise` section.
    """
    vo, t = aligned.vo, est.time_s
    if vo is None:
        return []
    inside = (vo.time_s >= t[est.start_index]) & (vo.time_s <= t[-1])
    if np.count_nonzero(inside) < 2:
        return []
    std = None if vo.std_m is None else vo.std_m[inside]
    tracks = vo_baselines(
        t, est.v_wo_mps, est.x_wo_m, vo.time_s[inside], est.vo_along_m(vo)[inside], std,
        robot.noise,
    )  # fmt: skip
    return [Scored(tr.name, tr.x_m, tr.v_mps) for tr in tracks if tr.name != "wheel_odometry"]


def error_stats(error: np.ndarray, unit: str = "m") -> dict[str, float]:
    """evo's statistics of |error| (rmse, mean, median, std, min, max), in `unit`.

    error: the signed errors [unit, m by default].
    """
    if error.size == 0:
        return {
            f"{k}_{unit}": float("nan") for k in ("rmse", "mean", "median", "std", "min", "max")
        }
    a = np.abs(error)
    return {
        f"rmse_{unit}": float(np.sqrt(np.mean(a**2))),
        f"mean_{unit}": float(np.mean(a)),
        f"median_{unit}": float(np.median(a)),
        f"std_{unit}": float(np.std(a)),
        f"min_{unit}": float(np.min(a)),
        f"max_{unit}": float(np.max(a)),
    }


def position_stats(error_m: np.ndarray, distance_m: float) -> dict[str, float]:
    """`error_stats` of the position errors error_m, plus the signed final error and the final
    drift in % of distance_m, the distance travelled.
    """
    out = error_stats(error_m, "m")
    final = float(error_m[-1]) if error_m.size else float("nan")
    out["final_error_m"] = final
    out["drift_pct"] = abs(final) / distance_m * 100.0 if distance_m > 0 else float("nan")
    return out


def split_vo(vo: VoTrack | None, every: int | None) -> tuple[VoTrack | None, VoTrack | None]:
    """(fused, withheld): every `every`-th pose (the 1st pose is never withheld) is withheld.

    With `every` None or the log without VO (`vo` None), all poses are fused and none withheld.
    """
    if vo is None or not every:
        return vo, None
    index = np.arange(vo.time_s.size)
    held = (index % every == every - 1) & (index > 0)

    def pick(mask: np.ndarray) -> VoTrack:
        std = None if vo.std_m is None else vo.std_m[mask]
        return VoTrack(vo.time_s[mask], vo.x_m[mask], vo.y_m[mask], vo.yaw_rad[mask], std)

    return pick(~held), pick(held)


def truth_on_grid(est: Estimate, aligned: Aligned) -> dict[str, np.ndarray]:
    """Truth signals of the log `aligned` interpolated onto the estimate `est`'s time base
    (only those present).

    Truth position is shifted to start where wheel odometry starts (the estimate's frame).
    """
    truth = aligned.truth
    out: dict[str, np.ndarray] = {}
    if truth is None:
        return out
    for name in ("x_m", "v_mps", "slip_l", "slip_r", "fdr_n"):
        values = getattr(truth, name)
        if values is not None:
            ok = np.isfinite(values)
            out[name] = np.interp(est.time_s, truth.time_s[ok], values[ok])
    if truth.y_m is not None and truth.yaw_rad is not None and truth.x_m is not None:
        out["x_m"] = _distance_along(est.time_s, truth)  # planar truth: the path's distance
    if "x_m" in out:
        out["x_m"] = out["x_m"] - out["x_m"][0] + est.x_wo_m[0]
    return out


def _distance_along(time_s: np.ndarray, truth: Truth) -> np.ndarray:
    """A planar truth's signed distance along its path: increments on its own heading."""
    ok = np.isfinite(truth.x_m) & np.isfinite(truth.y_m) & np.isfinite(truth.yaw_rad)
    x, y, yaw = truth.x_m[ok], truth.y_m[ok], np.unwrap(truth.yaw_rad[ok])
    mid = 0.5 * (yaw[1:] + yaw[:-1])
    steps = np.diff(x) * np.cos(mid) + np.diff(y) * np.sin(mid)
    return np.interp(time_s, truth.time_s[ok], np.concatenate(([0.0], np.cumsum(steps))))


def _distance_m(est: Estimate, truth: dict[str, np.ndarray], dt_s: float) -> float:
    if "v_mps" in truth:
        return float(np.sum(np.abs(truth["v_mps"])) * dt_s)
    if "x_m" in truth:
        return float(np.sum(np.abs(np.diff(truth["x_m"]))))
    return float(np.sum(np.abs(est.v_mps)) * dt_s)


def vo_interval_errors(est: Estimate, aligned: Aligned) -> dict[str, np.ndarray]:
    """Drift between consecutive (fused) VO poses of the log `aligned`, for the estimate `est`
    and for wheel odometry.

    For Estimation B that is the observer's innovation (x_hat - x_VO before each reset);
    for A and wheel odometry, the change in position over each interval minus VO's. Only
    A and B: a filter's or smoother's corrected track has no comparable drift.
    """
    vo = aligned.vo
    if vo is None or vo.time_s.size < 2 or est.method.value not in ("A", "B"):
        return {}
    t = est.time_s
    keep = (vo.time_s >= t[est.start_index]) & (vo.time_s <= t[-1])
    times, along = vo.time_s[keep], est.vo_along_m(vo)[keep]
    if times.size < 2:
        return {}
    d_vo = np.diff(along)
    d_wo = np.diff(np.interp(times, t, est.x_wo_m))
    if est.method.value == "B":
        drift = est.update_dx_m
    else:
        drift = np.diff(np.interp(times, t, est.x_m)) - d_vo
    return {"time_s": times[1:], "estimate": drift, "wheel_odometry": d_wo - d_vo}


def holdout_errors(
    track_x_m: np.ndarray,
    time_s: np.ndarray,
    fused: VoTrack,
    withheld: VoTrack,
    est: Estimate | None = None,
) -> np.ndarray:
    """A track's position error at the withheld VO poses (times after the first fused one).

    VO's frame is anchored to the track at the first fused pose (as B anchors it), so the
    error is the track's displacement since then minus VO's. VO's displacement is measured
    along the path the way the longitudinal methods see VO (`Estimate.vo_along_m`: projected
    on the first pose's direction for a straight log, along the estimated heading when the
    estimate is planar); without `est`, on the first pose's direction.

    track_x_m: the track on the time base time_s; fused, withheld: the VO poses (split_vo).
    Returns one error per withheld pose [m].
    """
    poses = VoTrack(
        *(np.concatenate([a[:1], b]) for a, b in (
            (fused.time_s, withheld.time_s), (fused.x_m, withheld.x_m),
            (fused.y_m, withheld.y_m), (fused.yaw_rad, withheld.yaw_rad),
        ))
    )  # fmt: skip
    along = poses.along_track_m() if est is None else est.vo_along_m(poses)
    x_first = np.interp(fused.time_s[0], time_s, track_x_m)
    return np.interp(withheld.time_s, time_s, track_x_m) - x_first - (along[1:] - along[0])


def _compare(
    stats: dict[str, dict[str, float]], method: str, key: str = "rmse_m"
) -> dict[str, Any]:
    """The best fair baseline and the improvement ratio for one block of track statistics."""
    fair = [b for b in FAIR_BASELINES.get(method, ("wheel_odometry",)) if b in stats]
    values = {b: stats[b][key] for b in fair if np.isfinite(stats[b][key])}
    est = stats["estimate"][key]
    if not values:
        return {"fair_baselines": fair, "best_baseline": None, "improvement": None}
    best = min(values, key=values.get)
    ratio = values[best] / est if est > 0 and np.isfinite(est) else None
    return {"fair_baselines": fair, "best_baseline": best, "improvement": ratio}


def compute_metrics(
    est: Estimate,
    aligned: Aligned,
    baselines: list[Scored] = (),
    withheld: VoTrack | None = None,
    truth: dict[str, np.ndarray] | None = None,
) -> dict[str, Any]:
    """The report's numbers for every track: position, velocity and slip errors; F_dr; VO.

    `aligned` carries the VO poses that were fused; `withheld` the ones kept for scoring;
    est: the estimate; baselines: the VO baselines to score beside it (`baseline_tracks`);
    truth: `truth_on_grid(est, aligned)` if the caller has it (None: computed here).
    """
    truth = truth_on_grid(est, aligned) if truth is None else truth
    t = est.time_s
    method = est.method.value
    distance = _distance_m(est, truth, aligned.dt_s)
    tracks = [
        Scored("estimate", est.x_m, est.v_mps),
        Scored("wheel_odometry", est.x_wo_m, est.v_wo_mps),
        *baselines,
    ]
    has_updates = est.update_time_s.size > 0
    full = est.update_full
    fdr: dict[str, Any] = {"initial_n": est.fdr0_n, "final_n": float(est.fdr_n[-1])}
    if has_updates:
        fdr.update(
            mean_after_updates_n=float(np.mean(est.update_fdr_n[full])) if full.any() else None,
            vo_updates=int(est.update_time_s.size),
            full_updates=int(np.count_nonzero(full)),
        )
    report: dict[str, Any] = {
        "method": method,
        "samples": int(t.size),
        "duration_s": float(t[-1] - t[0]),
        "distance_m": distance,
        "reference": "truth" if "x_m" in truth else ("vo_holdout" if withheld else None),
        # without either, the drift between VO poses is the only reference (set below)
        "tracks": [tr.name for tr in tracks],
        "fdr": fdr,
    }
    if "x_m" in truth:
        stats = {tr.name: position_stats(tr.x_m - truth["x_m"], distance) for tr in tracks}
        report["position"] = {"reference": "truth", "tracks": stats, **_compare(stats, method)}
    if withheld is not None and withheld.time_s.size and aligned.vo is not None:
        inside = (withheld.time_s >= t[est.start_index]) & (withheld.time_s <= t[-1])
        held = VoTrack(
            withheld.time_s[inside],
            withheld.x_m[inside],
            withheld.y_m[inside],
            withheld.yaw_rad[inside],
        )
        fused = aligned.vo
        first = np.searchsorted(fused.time_s, t[est.start_index])  # B's anchor: first in span
        fused = VoTrack(*(a[first:] for a in (fused.time_s, fused.x_m, fused.y_m, fused.yaw_rad)))
        stats = {
            tr.name: position_stats(holdout_errors(tr.x_m, t, fused, held, est), distance)
            for tr in tracks
        }
        report["holdout"] = {
            "reference": "withheld VO poses",
            "poses_fused": int(aligned.vo.time_s.size),
            "poses_withheld": int(held.time_s.size),
            "tracks": stats,
            **_compare(stats, method),
        }
    if "v_mps" in truth:
        report["velocity"] = {
            "reference": "truth",
            "tracks": {
                tr.name: error_stats(tr.v_mps - truth["v_mps"], "mps")
                for tr in tracks
                if tr.v_mps is not None
            },
        }
    slip_truth = {k: truth[f"slip_{k[0]}"] for k in ("left", "right") if f"slip_{k[0]}" in truth}
    if slip_truth:
        moving = np.abs(truth.get("v_mps", est.v_mps)) > 0.02  # slip is defined while moving
        report["slip"] = {
            "reference": "truth",
            **{
                side: error_stats((getattr(est, f"slip_{side[0]}") - values)[moving], "ratio")
                for side, values in slip_truth.items()
            },
        }
    intervals = vo_interval_errors(est, aligned)
    if intervals:
        if report["reference"] is None:
            report["reference"] = "vo_intervals"
        report["vo_intervals"] = {
            "reference": "change of VO position between consecutive fused poses",
            "count": int(intervals["time_s"].size),
            "tracks": {
                "estimate": error_stats(intervals["estimate"], "m"),
                "wheel_odometry": error_stats(intervals["wheel_odometry"], "m"),
            },
        }
    return report
