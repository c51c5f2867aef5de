"""fusion.py's priors from the log: VO's frame offset (frame_prior) and the slip ratio
(slip_prior)."""

from __future__ import annotations

import numpy as np
import pytest

from slipcli.estimation.fusion import (
    FRAME_POSES,
    SLIP_PRIOR_FLOOR,
    SLIP_SIGNIFICANCE,
    SLIP_START_SHARE,
    frame_prior,
    slip_prior,
)
from slipcli.estimation.kalman import Segments


def _segments(wheel_mps: float, vo_z: np.ndarray) -> Segments:
    """1 s segments at a constant wheel speed, a VO pose at every boundary (z = vo_z)."""
    n = vo_z.size - 1
    kind = np.full(n + 1, 2, dtype=np.int64)
    kind[0] = 1
    return Segments(
        bounds=np.arange(n + 1, dtype=np.int64) * 1000,
        length_s=np.ones(n),
        sum_u=np.zeros(n),
        sum_wu=np.zeros(n),
        mean_u=np.zeros(n),
        still=np.zeros(n, dtype=bool),
        wheel_end=np.full(n, wheel_mps),
        vo_kind=kind,
        vo_z=vo_z,
        vo_back_s=np.zeros(n + 1),
        vo_var=np.full(n + 1, np.nan),
    )


def test_frame_prior_is_not_set_by_one_bad_first_pose():
    """Standing, 2 mm VO noise n, poses relative to the first, which reads 5 cm too far:
    z = x - o + n with o = 0.05 + n_0. o = x - z, their median, finds it within the noise
    (the first pose alone says 0)."""
    noise = 0.002 * np.random.default_rng(1).standard_normal(8)
    vo_x = noise.copy()
    vo_x[0] += 0.05
    z = vo_x - vo_x[0]
    offset, std = frame_prior(_segments(0.0, z), 0.0, 0.01, 0.002)
    d = -z[:FRAME_POSES]
    spread = max(1.4826 * np.median(np.abs(d - np.median(d))), 0.002)
    assert offset == pytest.approx(np.median(d), abs=1e-15)
    assert offset == pytest.approx(0.05 + noise[0], abs=0.004)
    assert abs(offset - 0.05 - noise[0]) < 2 * std
    assert std == pytest.approx(1.25 * spread / np.sqrt(FRAME_POSES), rel=1e-12)


def test_frame_prior_scales_the_wheels_by_the_slip_prior():
    """Moving at 0.1 m/s with slip 0.1, VO true: o = (1 - slip0) x_wheels - z = 0."""
    z = 0.9 * 0.1 * np.arange(6.0)
    offset, _ = frame_prior(_segments(0.1, z), 0.1, 0.001, 0.002)
    assert offset == pytest.approx(0.0, abs=1e-12)
    offset, _ = frame_prior(_segments(0.1, z), 0.0, 0.001, 0.002)  # slip ignored: biased
    assert offset == pytest.approx(np.median(0.01 * np.arange(FRAME_POSES)), abs=1e-12)


def test_frame_prior_falls_back_to_the_first_pose_when_the_wheels_cannot_tell():
    """Only poses whose wheel distance times slip0_std is within VO noise count: at 0.1
    m/s, slip0_std 0.01 and 2 mm noise that is the poses within 0.2 m (t <= 2 s): 3 of
    them pass, at slip0_std 0.02 only 2 (t <= 1 s): (0, 0), o then from the first pose."""
    z = 0.1 * np.arange(6.0)
    assert frame_prior(_segments(0.1, z), 0.0, 0.01, 0.002)[1] > 0.0
    assert frame_prior(_segments(0.1, z), 0.0, 0.02, 0.002) == (0.0, 0.0)


def _driving(slip: float, vo_noise_m: float, seed: int) -> Segments:
    """0.3 m/s for 10 s, VO at 2 Hz seeing (1 - slip) of the wheels' distance plus noise."""
    t = np.arange(21) * 0.5
    z = (1.0 - slip) * 0.3 * t + vo_noise_m * np.random.default_rng(seed).standard_normal(21)
    seg = _segments(0.3, z - z[0])
    return seg._replace(length_s=np.full(20, 0.5), bounds=np.arange(21, dtype=np.int64) * 500)


def test_slip_prior_trusts_the_wheels_where_vo_cannot_show_slip():
    """Slip 0.0015 under 20 mm VO noise over 3 m: the line fit's slope has a standard
    error of 0.006 (seed 3 fits -0.0007); shrunk, the prior is no slip, std the floor (the
    unshrunk prior was -0.0007 +- 0.007: 2 cm of freedom over 3 m)."""
    lam, std = slip_prior(_driving(0.0015, 0.02, 3), 0.02)
    assert abs(lam) < 1e-4
    assert std == pytest.approx(SLIP_PRIOR_FLOOR, abs=1e-4)


def test_slip_prior_keeps_a_slip_vo_shows():
    """Slip 0.1 under 2 mm VO noise: the prior is the fit (w = 1 - 3e-5), std the start's
    share of it plus the floor and the fit's standard error (measured 5.6e-4)."""
    lam, std = slip_prior(_driving(0.1, 0.002, 4), 0.002)
    assert lam == pytest.approx(0.1, abs=0.001)
    assert std == pytest.approx(SLIP_START_SHARE * lam + SLIP_PRIOR_FLOOR + 5.6e-4, abs=2e-5)


def _noiseless(slip_in_se: float, vo_std_m: float) -> tuple[Segments, float]:
    """_driving without noise draws, slip set to slip_in_se standard errors of the fit's slope
    (residual scatter 0, so se = vo_std_m / spread, spread = 0.15 m sqrt(770)); (seg, se)."""
    se = vo_std_m / (0.15 * np.sqrt(770.0))
    return _driving(slip_in_se * se, 0.0, 0), se


def test_slip_prior_counts_a_slip_only_beyond_its_significance():
    """A fitted slip of 2 se (what a VO noise draw gives: 0.0041 +- 0.004 for a true 0.0016 on
    a held-out concrete run) is no slip (with 1 se counted it kept 3/4 of it); one of 4 se
    keeps w = (16 - 9) / (16 - 9 + 1) of it, std share + sqrt(w) se + floor."""
    assert SLIP_SIGNIFICANCE == 3.0
    seg, se = _noiseless(2.0, 0.01)
    lam, std = slip_prior(seg, 0.01)
    assert lam == pytest.approx(0.0, abs=1e-12)
    assert std == pytest.approx(SLIP_PRIOR_FLOOR, abs=1e-12)
    seg, se = _noiseless(4.0, 0.01)
    lam, std = slip_prior(seg, 0.01)
    w = 7.0 / 8.0
    assert lam == pytest.approx(w * 4.0 * se, rel=1e-9)
    assert std == pytest.approx(SLIP_START_SHARE * lam + np.sqrt(w) * se + SLIP_PRIOR_FLOOR,
                                rel=1e-9)  # fmt: skip
