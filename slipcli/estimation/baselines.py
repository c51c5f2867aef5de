"""Baselines: what a user without slipcli would do with the same wheel speeds and VO poses.

All from the same arrays the estimate uses, numpy only, no files:

- `wheel_odometry`: x_wo = (r/G) mean wheel angle, eq. (3) (causal).
- `vo_reset`: wheel odometry reset to each VO pose, x = x_vo[j] + x_wo(t) - x_wo(t_j) for
  t_j <= t < t_(j+1) (causal; what a user writes in ten minutes).
- `wheel_kf`: a linear Kalman filter, state (x, v), constant-velocity model (white
  acceleration), wheel speed and VO x as measurements: robot_localization's approach
  (causal). It is `kalman`'s loop without the force model, on the same 20 ms segments.
- `wheel_rts`: the Rauch-Tung-Striebel smoother of wheel_kf: no force model, uses the
  future; the fair baseline of an offline method.

The first VO pose anchors VO's frame to each baseline's own estimate at that time. Noise
levels of wheel_kf / wheel_rts are robot-file keys (`noise.baseline_*`, `noise.vo_std_m`),
"auto" fitted per log by the same VO-innovation likelihood as `kalman`'s (fusion.py), so
the comparison is fair.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from slipcli.estimation.fusion import fuse
from slipcli.estimation.kalman import Model
from slipcli.robot import NoiseSettings

CAUSAL = ("wheel_odometry", "vo_reset", "wheel_kf")
ALL = (*CAUSAL, "wheel_rts")


@dataclass(frozen=True)
class Track:
    """One baseline's trajectory on the estimator's time base."""

    name: str
    x_m: np.ndarray
    v_mps: np.ndarray | None
    x_std_m: np.ndarray | None
    causal: bool
    noise: dict[str, float] = field(default_factory=dict)


def vo_reset(
    time_s: np.ndarray, x_wo_m: np.ndarray, vo_time_s: np.ndarray, vo_x_m: np.ndarray
) -> np.ndarray:
    """Wheel odometry reset to each VO pose (poses in any frame: the first anchors it).

    time_s, x_wo_m: the estimator's time base and wheel odometry on it; vo_time_s, vo_x_m:
    the poses' times and along-track positions. Returns x on time_s [m].
    """
    keep = (vo_time_s >= time_s[0]) & (vo_time_s <= time_s[-1])
    vo_t, vo_x = vo_time_s[keep], vo_x_m[keep]
    if vo_t.size == 0:
        return x_wo_m.copy()
    wo_at = np.interp(vo_t, time_s, x_wo_m)
    anchored = vo_x - vo_x[0] + wo_at[0]
    last = np.searchsorted(vo_t, time_s, side="right") - 1  # last pose at or before t
    out = x_wo_m.copy()
    after = last >= 0
    j = last[after]
    out[after] = anchored[j] + x_wo_m[after] - wo_at[j]
    return out


def vo_baselines(
    time_s: np.ndarray,
    v_wo_mps: np.ndarray,
    x_wo_m: np.ndarray,
    vo_time_s: np.ndarray | None,
    vo_x_m: np.ndarray | None,
    vo_std_m: np.ndarray | None,
    settings: NoiseSettings,
) -> list[Track]:
    """The baselines in the order of `ALL` (only wheel_odometry when there are fewer than
    two VO poses). Arrays on the uniform estimator grid (time_s, mean wheel speed v_wo_mps,
    wheel odometry x_wo_m); VO at its own times `vo_time_s` (None: no VO), `vo_x_m`
    along-track, `vo_std_m` per pose 1-sigma from the message covariance or None;
    `settings` the robot's `noise` section.
    """
    tracks = [Track("wheel_odometry", x_wo_m, v_wo_mps, None, True)]
    if vo_time_s is None or vo_x_m is None or vo_time_s.size < 2:
        return tracks
    tracks.append(Track("vo_reset", vo_reset(time_s, x_wo_m, vo_time_s, vo_x_m), None, None, True))
    dt = float(time_s[1] - time_s[0]) if time_s.size > 1 else 1.0
    model = Model(
        mass_kg=1.0,
        x0_m=float(x_wo_m[0]),
        v0_mps=float(v_wo_mps[0]),
        fdr0_n=0.0,
        v0_std_mps=0.1,
        fdr0_std_n=1.0,
        slip0_std=1.0,
        rest_speed_mps=0.0,
        force_model=False,
    )
    zeros, still = np.zeros(time_s.size), np.zeros(time_s.size, dtype=np.bool_)
    fused = fuse(time_s, dt, 0, zeros, v_wo_mps, still, model, vo_time_s, vo_x_m, vo_std_m,
                 settings, smoothed=True, filtered_too=True)  # fmt: skip
    for name, traj in (("wheel_kf", fused.filtered), ("wheel_rts", fused.traj)):
        assert traj is not None
        causal = name == "wheel_kf"
        tracks.append(Track(name, traj.x_m, traj.v_mps, traj.x_std_m, causal, dict(fused.noise)))
    return tracks
