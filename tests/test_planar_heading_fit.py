"""The heading level fit's coarse filter (estimation.heading.coarse_inputs): on inputs that
are constant over each segment, and with b and c constant (no random walks), the segment
filter is the full-rate filter: without a gyro the same yaw at the poses and the same
likelihood to rounding; with one, a segment's gyro-minus-wheels rows are all taken at its
start, so each pose also sees the gyro of up to 20 ms after it (the full-rate filter: of one
step): 7.8e-6 rad, 1.3 % of var(yaw) and 0.013 in -2 log L measured, against 7.7 in
-2 log L for a gyro density off by sqrt(20) (the segment's width left out of its R)."""

from __future__ import annotations

import numpy as np
import pytest

from slipcli.estimation import heading
from slipcli.estimation.heading import FIT_STEP_S, coarse_inputs, wrap

LEVELS = {
    "wheel_yaw_rate_noise_rad_per_sqrt_s": 2e-3,
    "wheel_yaw_rate_error_ratio": 0.05,
    "gyro_noise_rad_per_sqrt_s": 1e-3,
    "vo_yaw_noise_rad": 3e-3,
    "wheel_yaw_scale_walk_per_sqrt_s": 0.0,
}


def _piecewise(n: int, dt: float, index: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """A rate constant over every FIT_STEP_S block and every stretch between poses."""
    seg = round(FIT_STEP_S / dt)
    start = np.union1d(np.arange(0, n, seg), index)
    values = 0.4 * np.sin(0.05 * start) + 0.02 * rng.standard_normal(start.size)
    return np.repeat(values, np.diff(np.append(start, n)))


@pytest.mark.parametrize(
    ("with_gyro", "yaw_tol", "nll_tol"), [(True, 2e-5, 0.03), (False, 1e-12, 1e-9)]
)
def test_segment_filter_equals_full_rate_filter_on_piecewise_constant_inputs(
    with_gyro, yaw_tol, nll_tol
):
    rng = np.random.default_rng(3)
    n, dt = 3000, 1e-3
    index = np.array([0, 7, 20, 333, 334, 1210, 2047, 2999], dtype=np.int64)
    rate = _piecewise(n, dt, index, rng)
    turn = _piecewise(n, dt, index, rng)
    gyro = 1.3 * rate + 0.01 + 0.002 * _piecewise(n, dt, index, rng) if with_gyro else np.zeros(1)
    vo_yaw = wrap(np.cumsum(1.3 * rate)[index] * dt + 3.0 + 0.003 * rng.standard_normal(8))
    fit_dt, part, fit_index = coarse_inputs(dt, rate, turn, gyro, with_gyro, index)
    assert fit_dt.size < n / 15  # 20 ms segments plus the cuts at the poses
    assert fit_dt.sum() == pytest.approx(n * dt, rel=1e-12)
    full = heading._run(dt, rate, np.abs(turn), gyro, with_gyro, index, vo_yaw, LEVELS, 0.0,
                        10.0, False)  # fmt: skip
    coarse = heading._run(fit_dt, *part, with_gyro, fit_index, vo_yaw, LEVELS, 0.0, 10.0, False)
    np.testing.assert_allclose(coarse[0][fit_index], full[0][index], rtol=0, atol=yaw_tol)
    var_rtol = 0.03 if with_gyro else 1e-9  # measured 0.013 with the gyro (at 7 ms)
    np.testing.assert_allclose(coarse[3][fit_index], full[3][index], rtol=var_rtol, atol=1e-18)
    assert coarse[4] == pytest.approx(full[4], rel=0, abs=nll_tol)
    assert abs(full[4]) > 1.0  # the likelihood is not trivially zero


def test_segments_cut_at_every_pose_and_average_the_rates():
    dt = 1e-3
    rate = np.arange(50, dtype=float)
    index = np.array([0, 5, 31], dtype=np.int64)
    fit_dt, (r, t, _), at = coarse_inputs(dt, rate, -rate, np.zeros(1), False, index)
    # cuts at 0, 5, 20, 31, 40: widths 5, 15, 11, 9, 10 samples
    np.testing.assert_allclose(fit_dt, np.array([5, 15, 11, 9, 10]) * dt, rtol=1e-12)
    np.testing.assert_array_equal(at, [0, 1, 3])
    np.testing.assert_allclose(r, [2.0, 12.0, 25.0, 35.0, 44.5])
    np.testing.assert_allclose(t, r)  # |turn|
    np.testing.assert_allclose(np.sum(r * fit_dt), np.sum(rate) * dt)  # the yaw increments
