"""TEMPORARY stub (lead): replaced by the kalman branch's baselines module on merge."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class Track:
    name: str
    x_m: np.ndarray
    v_mps: np.ndarray | None
    x_std_m: np.ndarray | None
    causal: bool
    noise: dict[str, float] = field(default_factory=dict)


def vo_baselines(time_s, v_wo_mps, x_wo_m, vo_time_s, vo_x_m, vo_std_m=None, settings=None):
    k = np.searchsorted(vo_time_s, time_s, side="right") - 1
    ok = k >= 0
    anchor = np.interp(vo_time_s, time_s, x_wo_m)
    vo_est = vo_x_m - vo_x_m[0] + anchor[0]
    x = x_wo_m.copy()
    x[ok] = vo_est[k[ok]] + x_wo_m[ok] - anchor[k[ok]]
    return [Track("vo_reset", x, v_wo_mps, None, True)]
