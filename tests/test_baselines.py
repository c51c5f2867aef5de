"""Baselines: wheel odometry reset to VO, and the wheel-speed + VO Kalman filter / RTS
smoother against a textbook implementation."""

from __future__ import annotations

import numpy as np
import pytest

from slipcli.estimation import kalman
from slipcli.estimation.baselines import ALL, vo_baselines, vo_reset
from slipcli.robot import NoiseSettings

LEVELS = NoiseSettings(
    vo_std_m=0.004, baseline_accel_mps2_per_rthz=0.2, baseline_wheel_speed_std_mps=0.01
)


def _run(n: int = 400, dt: float = kalman.SEGMENT_S, seed: int = 0):
    """A robot speeding up with slipping wheels, one sample per filter segment; VO on every
    50th sample from the 20th."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * dt
    v_true = 0.3 * (1 - np.exp(-t / 0.8))
    x_true = np.concatenate([[0.0], np.cumsum(v_true[:-1] * dt)])
    v_wo = 1.08 * v_true + 0.005 * rng.standard_normal(n)  # 8 % slip plus noise
    x_wo = np.concatenate([[0.0], np.cumsum(v_wo[:-1] * dt)])
    vo_idx = np.arange(20, n, 50)
    vo_x = x_true[vo_idx] + 0.004 * rng.standard_normal(vo_idx.size) + 3.0  # own frame
    return t, v_wo, x_wo, t[vo_idx], vo_x, x_true


def _textbook(t, v_wo, vo_t, vo_x, smoothed: bool):
    """Constant-velocity KF on (x, v, o) with numpy matrices, one step per sample."""
    dt, q = t[1] - t[0], LEVELS.baseline_accel_mps2_per_rthz**2
    phi = np.array([[1, dt, 0], [0, 1, 0], [0, 0, 1.0]])
    qm = q * np.array([[dt**3 / 3, dt**2 / 2, 0], [dt**2 / 2, dt, 0], [0, 0, 0]])
    x = np.array([0.0, v_wo[0], 0.0])
    p = np.diag([1e-12, 0.1**2, kalman.VO_FRAME_STD_M**2])
    vo_at = {int(round(tv / dt)): z - vo_x[0] for tv, z in zip(vo_t, vo_x, strict=True)}
    xs, ps, xp, pp = [x], [p], [None], [None]

    def update(x, p, h, z, r):
        h = np.array(h, dtype=float).reshape(1, 3)
        k = p @ h.T / (h @ p @ h.T + r)
        return x + k[:, 0] * (z - (h @ x)[0]), (np.eye(3) - k @ h) @ p

    first = True
    for k in range(1, t.size):
        x, p = phi @ x, phi @ p @ phi.T + qm
        xp.append(x), pp.append(p)
        x, p = update(x, p, [0, 1, 0], v_wo[k], LEVELS.baseline_wheel_speed_std_mps**2)
        if k in vo_at:
            if first:
                x[2], first = x[0] - vo_at[k], False
            x, p = update(x, p, [1, 0, -1], vo_at[k], LEVELS.vo_std_m**2)
        xs.append(x), ps.append(p)
    if not smoothed:
        return np.array(xs)[:, 0], np.sqrt(np.array(ps)[:, 0, 0])
    sx, sp = [xs[-1]], [ps[-1]]
    for k in range(t.size - 2, -1, -1):
        c = ps[k] @ phi.T @ np.linalg.inv(pp[k + 1])
        sx.insert(0, xs[k] + c @ (sx[0] - xp[k + 1]))
        sp.insert(0, ps[k] + c @ (sp[0] - pp[k + 1]) @ c.T)
    return np.array(sx)[:, 0], np.sqrt(np.array(sp)[:, 0, 0])


def test_vo_reset_is_wheel_odometry_restarted_at_each_pose():
    t = np.arange(10) * 0.1
    x_wo = 0.11 * np.arange(10)  # wheels 10 % long
    vo_t, vo_x = np.array([0.2, 0.55]), np.array([5.0, 5.3])
    out = vo_reset(t, x_wo, vo_t, vo_x)
    wo_055 = 0.11 * 5.5
    expected = x_wo.copy()  # before the first pose: wheel odometry
    expected[2:6] = 0.22 + x_wo[2:6] - 0.22  # anchored: the first pose is x_wo(0.2)
    expected[6:] = 0.22 + 0.3 + x_wo[6:] - wo_055
    np.testing.assert_allclose(out, expected, rtol=0, atol=1e-12)


@pytest.mark.parametrize("name, smoothed", [("wheel_kf", False), ("wheel_rts", True)])
def test_wheel_filters_match_textbook(name, smoothed):
    t, v_wo, x_wo, vo_t, vo_x, _ = _run()
    tracks = {tr.name: tr for tr in vo_baselines(t, v_wo, x_wo, vo_t, vo_x, None, LEVELS)}
    x_ref, std_ref = _textbook(t, v_wo, vo_t, vo_x, smoothed)
    np.testing.assert_allclose(tracks[name].x_m, x_ref, rtol=0, atol=1e-9)
    np.testing.assert_allclose(tracks[name].x_std_m, std_ref, rtol=1e-6)
    assert tracks[name].causal is not smoothed
    assert tracks[name].noise == {
        "vo_std_m": 0.004,
        "baseline_accel_mps2_per_rthz": 0.2,
        "baseline_wheel_speed_std_mps": 0.01,
    }


def test_baselines_with_vo_beat_wheel_odometry_and_auto_levels_are_fitted():
    t, v_wo, x_wo, vo_t, vo_x, x_true = _run(n=3000, seed=1)
    tracks = vo_baselines(t, v_wo, x_wo, vo_t, vo_x, None, NoiseSettings())
    assert tuple(tr.name for tr in tracks) == ALL
    err = {tr.name: np.sqrt(np.mean((tr.x_m - x_true) ** 2)) for tr in tracks}
    assert err["vo_reset"] < 0.2 * err["wheel_odometry"]
    assert err["wheel_rts"] < err["wheel_kf"] < err["wheel_odometry"]
    noise = tracks[2].noise
    assert set(noise) == {"vo_std_m", "baseline_accel_mps2_per_rthz",
                          "baseline_wheel_speed_std_mps"}  # fmt: skip
    assert all(np.isfinite(v) and v > 0 for v in noise.values())


def test_without_vo_only_wheel_odometry():
    t, v_wo, x_wo, *_ = _run()
    for vo_t, vo_x in ((None, None), (np.array([0.5]), np.array([1.0]))):
        tracks = vo_baselines(t, v_wo, x_wo, vo_t, vo_x, None, NoiseSettings())
        assert [tr.name for tr in tracks] == ["wheel_odometry"]
        assert tracks[0].x_m is x_wo and tracks[0].causal
