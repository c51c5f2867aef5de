"""The heading level fit's segment filter (estimation.heading_fit): with the gyro bias b and
the wheels' scale error c constant (no random walks) it is the time base's causal heading
filter exactly, on rates that vary (and jump) within the 20 ms segments; with the walks on,
it is the time base's filter up to their once-per-segment steps."""

from __future__ import annotations

import numpy as np
import pytest

from slipcli.estimation import heading
from slipcli.estimation.heading import BIAS_PRIOR_STD, SCALE_PRIOR_STD, wrap
from slipcli.estimation.heading_fit import segment_nll, segments

LEVELS = {
    "wheel_yaw_rate_noise_rad_per_sqrt_s": 2e-3,
    "wheel_yaw_rate_error_ratio": 0.05,
    "gyro_noise_rad_per_sqrt_s": 1e-3,
    "vo_yaw_noise_rad": 3e-3,
    "wheel_yaw_scale_walk_per_sqrt_s": 0.0,
}


def _inputs(with_gyro: bool, n: int = 3000, dt: float = 1e-3):
    """Rates on the time base with per-sample quantization-like jumps, poses off the 20 ms
    grid (two on one sample)."""
    rng = np.random.default_rng(3)
    t = np.arange(n) * dt
    rate = 0.4 * np.sin(3 * t) + 0.05 * rng.choice([-1.0, 0.0, 1.0], n)
    turn = 0.4 * np.sin(3 * t)
    index = np.array([0, 7, 20, 333, 334, 334, 1210, 2047, 2999], dtype=np.int64)
    vo_yaw = wrap(np.cumsum(1.3 * rate)[index] * dt + 3.0 + 0.003 * rng.standard_normal(9))
    gyro = 1.3 * rate + 0.01 + 0.002 * rng.standard_normal(n) if with_gyro else np.zeros(1)
    return dt, rate, turn, gyro, index, vo_yaw


def _nll(dt, rate, turn, gyro, with_gyro, index, vo_yaw, levels, walk):
    start, pose_segment = segments(dt, rate.size, index)
    return segment_nll(
        dt,
        start,
        rate,
        turn,
        gyro,
        with_gyro,
        levels["wheel_yaw_rate_noise_rad_per_sqrt_s"],
        levels["wheel_yaw_rate_error_ratio"],
        levels["gyro_noise_rad_per_sqrt_s"] ** 2,
        walk**2,
        levels["wheel_yaw_scale_walk_per_sqrt_s"] ** 2,
        10.0,
        BIAS_PRIOR_STD**2,
        SCALE_PRIOR_STD**2,
        pose_segment,
        vo_yaw,
        levels["vo_yaw_noise_rad"] ** 2,
    )


@pytest.mark.parametrize("with_gyro", [True, False])
def test_segment_likelihood_is_the_time_base_filters_with_constant_bias_and_scale(with_gyro):
    dt, rate, turn, gyro, index, vo_yaw = _inputs(with_gyro)
    full = heading._run(dt, rate, turn, gyro, with_gyro, index, vo_yaw, LEVELS, 0.0, 10.0, False)
    got = _nll(dt, rate, turn, gyro, with_gyro, index, vo_yaw, LEVELS, 0.0)
    assert abs(full[4]) > 10.0
    assert got == pytest.approx(full[4], rel=1e-9, abs=1e-9)
    # a gyro density off by 2x: 0.24 (measured), far beyond the tolerance
    off = dict(LEVELS, gyro_noise_rad_per_sqrt_s=2e-3)
    if with_gyro:
        assert abs(_nll(dt, rate, turn, gyro, with_gyro, index, vo_yaw, off, 0.0) - got) > 0.1


@pytest.mark.parametrize(("with_gyro", "tol"), [(True, 2e-3), (False, 1e-5)])
def test_segment_likelihood_with_random_walks_is_close_to_the_time_base_filters(with_gyro, tol):
    """Measured: 5.1e-4 with the gyro, 1.9e-6 without, in -2 log L of about 80."""
    dt, rate, turn, gyro, index, vo_yaw = _inputs(with_gyro)
    levels = dict(LEVELS, wheel_yaw_scale_walk_per_sqrt_s=1e-2)
    full = heading._run(dt, rate, turn, gyro, with_gyro, index, vo_yaw, levels, 1e-3, 10.0, False)
    got = _nll(dt, rate, turn, gyro, with_gyro, index, vo_yaw, levels, 1e-3)
    assert got == pytest.approx(full[4], rel=0, abs=tol)


def test_segments_are_cut_every_20_ms_and_at_every_pose():
    start, at = segments(1e-3, 50, np.array([0, 5, 31, 31], dtype=np.int64))
    np.testing.assert_array_equal(start, [0, 5, 20, 31, 40])
    np.testing.assert_array_equal(at, [0, 1, 3, 3])
