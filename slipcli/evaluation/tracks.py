"""The tracks the report scores, as poses for TUM files (`--tum`, `--tum-all`), and B's
continuous track.

Each track is (time_s, x_m, y_m, yaw_rad). Along the path: the `position` block's tracks,
the distance on the x axis. 2-D: the `planar` block's tracks in its frame. evo's APE
(translation part, no alignment) of a track against `truth` is the report's position rmse.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from slipcli.data import Aligned
from slipcli.estimation.run import Estimate
from slipcli.evaluation.metrics import Scored, truth_on_grid
from slipcli.evaluation.planar import planar_tracks, planar_truth
from slipcli.robot import Robot


def continuous(values: np.ndarray, time_s: np.ndarray, est: Estimate) -> np.ndarray:
    """B's track without its jumps, causally: at each VO pose the track keeps the pre-update
    pose and takes the correction (the step at the update sample less the step before it)
    in linearly over the interval to the next pose (after the last: over one interval as
    long as the one before it), so it reaches B's corrected track just before the next
    reset. It uses no VO pose before its time (only when the next one comes), so it is never
    better informed than B; the reset is a correction event, not motion. Other methods:
    unchanged.

    values: the track [m] on the time base time_s; est: the estimate (its method and VO
    updates).
    """
    if est.method.value != "B" or est.update_time_s.size == 0:
        return values
    index = np.searchsorted(time_s, est.update_time_s)
    index = np.unique(index[(index >= 2) & (index > est.start_index) & (index < time_s.size)])
    if index.size == 0:
        return values
    taken = values[index] - 2 * values[index - 1] + values[index - 2]  # post - extrapolated
    ends = time_s[index[1:]]
    last = ends[-1] - time_s[index[-2]] if index.size > 1 else time_s[-1] - time_s[index[0]]
    ends = np.append(ends, time_s[index[-1]] + max(last, 1e-9))
    seg = np.searchsorted(index, np.arange(time_s.size), side="right") - 1
    inside = seg >= 0
    s = seg[inside]
    t0 = time_s[index[s]]
    frac = np.clip((time_s[inside] - t0) / (ends[s] - t0), 0.0, 1.0)
    out = values.astype(float, copy=True)
    out[inside] -= taken[s] * (1.0 - frac)
    return out


Track = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]  # time_s, x_m, y_m, yaw_rad


def along_tracks(
    est: Estimate,
    aligned: Aligned,
    baselines: list[Scored],
    truth: dict[str, np.ndarray] | None = None,
) -> dict[str, Track]:
    """Every track the report's `position` block scores, as distance along the path on the
    x axis: estimate (`continuous`), wheel odometry, `baselines` (metrics.baseline_tracks),
    the VO poses (along the path as the methods see them) and the truth.

    est: the estimate; aligned: its log (VO and truth); truth: `truth_on_grid(est, aligned)`
    if the caller has it (None: computed here).
    """
    t = est.time_s
    zeros = np.zeros(t.size)
    tracks: dict[str, Track] = {
        "estimate": (t, continuous(est.x_m, t, est), zeros, zeros),
        "wheel_odometry": (t, est.x_wo_m, zeros, zeros),
    }
    for baseline in baselines:
        tracks[baseline.name] = (t, baseline.x_m, zeros, zeros)
    vo = aligned.vo
    if vo is not None and vo.time_s.size:
        along = est.vo_along_m(vo)
        tracks["vo"] = (vo.time_s, along, np.zeros(along.size), np.zeros(along.size))
    truth = truth_on_grid(est, aligned) if truth is None else truth
    if "x_m" in truth:
        tracks["truth"] = (t, truth["x_m"], zeros, zeros)
    return tracks


def planar_tum_tracks(est: Estimate, aligned: Aligned, robot: Robot) -> dict[str, Track]:
    """The tracks the report's `planar` block scores, as 2-D poses in its frame: estimate
    (`continuous`), wheel odometry, vo_reset; the VO poses; the planar truth (if any).

    est: the estimate; aligned: its log; robot: the plant (track width, r/G).
    """
    t = est.time_s
    tracks: dict[str, Track] = {}
    for tr in planar_tracks(est, aligned, robot):
        x, y = tr.x_m, tr.y_m
        if tr.name == "estimate":
            x, y = continuous(x, t, est), continuous(y, t, est)
        tracks[tr.name] = (t, x, y, tr.yaw_rad)
    vo = aligned.vo
    if vo is not None and vo.time_s.size:
        tracks["vo"] = (vo.time_s, vo.x_m, vo.y_m, np.nan_to_num(vo.yaw_rad))
    truth = planar_truth(est, aligned)
    if truth is not None:
        tracks["truth"] = (t, truth["x_m"], truth["y_m"], truth["yaw_rad"])
    return tracks


def tum_position_rmse(tracks: dict[str, Track], name: str = "estimate") -> float | None:
    """The rmse of |p - p_truth| [m] of the track `name` of `tracks` (what
    `evo_ape tum truth.tum NAME.tum` gives); None without a truth track.
    """
    if "truth" not in tracks or name not in tracks:
        return None
    _, x, y, _ = tracks[name]
    _, tx, ty, _ = tracks["truth"]
    return float(np.sqrt(np.mean((x - tx) ** 2 + (y - ty) ** 2)))


CONTINUOUS_NOTE = (
    "B's estimate without its jumps: the pre-update pose at each VO reset, the correction"
    " taken in linearly until the next pose (causal; the reset is a correction, not motion)"
)


def tum_block(
    est: Estimate,
    along: dict[str, Track],
    planar: dict[str, Track] | None,
) -> dict[str, Any]:
    """report.json `tum`: which track --tum / --tum-all hold for the estimate, in which space,
    and that track's position rmse against truth (what evo_ape gives on the files).

    est: the estimate; along: `along_tracks`; planar: `planar_tum_tracks`, or None.
    """
    jumps = est.method.value == "B" and est.update_time_s.size > 0
    block: dict[str, Any] = {
        "estimate_track": CONTINUOUS_NOTE if jumps else "the estimate as reported",
        "tum_all_space": "planar pose (along-path tracks in along/)"
        if planar is not None
        else "distance along the path on the x axis",
        "position_rmse_m": tum_position_rmse(along),
    }
    if planar is not None:
        block["planar_position_rmse_m"] = tum_position_rmse(planar)
    return block
