"""2-D errors of the planar track and its baselines against a planar truth (report block
`planar`): position (evo's APE, translation part), heading, and along/across the path.

Frames: a VO-fused estimate is in the VO poses' frame, so the truth is moved rigidly to
agree with the first VO pose there (VO's frame is its first keyframe); A's estimate is in
the start pose's frame, so the truth is moved to start at (0, 0, 0). No alignment is fitted
(evo's `evo_ape` without `--align`), so a wrong start shows as error.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from slipcli.data import Aligned
from slipcli.estimation.heading import wrap
from slipcli.estimation.planar import (
    anchor_to,
    vo_in_span,
    vo_reset_planar,
    wheel_odometry_planar,
    wheel_yaw,
)
from slipcli.estimation.run import Estimate
from slipcli.evaluation.metrics import _compare, error_stats
from slipcli.robot import Robot


@dataclass(frozen=True)
class PlanarScored:
    name: str
    x_m: np.ndarray
    y_m: np.ndarray
    yaw_rad: np.ndarray


def planar_truth(est: Estimate, aligned: Aligned) -> dict[str, np.ndarray] | None:
    """Truth x, y, yaw of the log `aligned` on the time base in the estimate `est`'s frame;
    None without planar truth.
    """
    truth = aligned.truth
    if truth is None or truth.x_m is None or truth.y_m is None or truth.yaw_rad is None:
        return None
    t = est.time_s
    ok = np.isfinite(truth.x_m) & np.isfinite(truth.y_m) & np.isfinite(truth.yaw_rad)
    tt = truth.time_s[ok]
    x, y = np.interp(t, tt, truth.x_m[ok]), np.interp(t, tt, truth.y_m[ok])
    yaw = np.interp(t, tt, np.unwrap(truth.yaw_rad[ok]))
    vo = aligned.vo
    if est.method.value != "A" and vo is not None and vo.time_s.size:
        k = float(np.interp(vo.time_s[0], t, np.arange(t.size)))
        pose = (float(vo.x_m[0]), float(vo.y_m[0]), float(np.nan_to_num(vo.yaw_rad[0])))
    else:
        k, pose = 0.0, (float(est.planar.x_m[0]), float(est.planar.y_m[0]), 0.0)
    x, y, yaw = anchor_to(x, y, yaw, k, pose)
    return {"x_m": x, "y_m": y, "yaw_rad": yaw}


def planar_tracks(est: Estimate, aligned: Aligned, robot: Robot) -> list[PlanarScored]:
    """The estimate `est`, plain wheel odometry and (with VO) wheel odometry reset at each
    pose, from the log `aligned` and `robot`'s plant (track width, r/G).
    """
    pl = est.planar
    vo = vo_in_span(aligned.vo, est.time_s, est.start_index)
    anchor = vo if est.method.value != "A" else None
    x_wo, y_wo, yaw_wo = wheel_odometry_planar(aligned, robot, est.x_wo_m, anchor)
    tracks = [
        PlanarScored("estimate", pl.x_m, pl.y_m, pl.yaw_rad),
        PlanarScored("wheel_odometry", x_wo, y_wo, yaw_wo),
    ]
    if vo is not None and vo.time_s.size >= 2:
        x, y, yaw = vo_reset_planar(vo, est.time_s, est.x_wo_m, wheel_yaw(aligned, robot))
        tracks.append(PlanarScored("vo_reset", x, y, yaw))
    return tracks


def planar_errors(track: PlanarScored, truth: dict[str, np.ndarray]) -> dict[str, Any]:
    """Position (|p - p_true|, evo APE translation), heading, along- and cross-track stats
    of `track` against `truth` (`planar_truth`: x, y [m], yaw [rad]).
    """
    ex, ey = track.x_m - truth["x_m"], track.y_m - truth["y_m"]
    c, s = np.cos(truth["yaw_rad"]), np.sin(truth["yaw_rad"])
    return {
        "position": error_stats(np.hypot(ex, ey), "m"),
        "heading": error_stats(wrap(track.yaw_rad - truth["yaw_rad"]), "rad"),
        "along_track": error_stats(ex * c + ey * s, "m"),
        "cross_track": error_stats(-ex * s + ey * c, "m"),
    }


def planar_metrics(est: Estimate, aligned: Aligned, robot: Robot) -> dict[str, Any] | None:
    """The report's `planar` block for the estimate `est` of the log `aligned` with `robot`,
    or None without a planar track or a planar truth: per track its position, heading,
    along- and cross-track errors; the best fair baseline (metrics.FAIR_BASELINES, of the
    2-D tracks) and improvement ratio (its rmse over the estimate's) for position and,
    separately, for heading."""
    if est.planar is None:
        return None
    truth = planar_truth(est, aligned)
    if truth is None:
        return None
    tracks = {tr.name: planar_errors(tr, truth) for tr in planar_tracks(est, aligned, robot)}
    method = est.method.value
    position = _compare({k: v["position"] for k, v in tracks.items()}, method)
    heading = _compare({k: v["heading"] for k, v in tracks.items()}, method, "rmse_rad")
    return {
        "reference": "truth",
        "frame": "vo" if method != "A" and aligned.vo is not None else "start",
        "tracks": tracks,
        **position,  # fair_baselines, best_baseline, improvement: 2-D position rmse
        "heading_best_baseline": heading["best_baseline"],
        "heading_improvement": heading["improvement"],
    }
