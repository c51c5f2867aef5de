"""The simulator's physics and reproducibility."""

from __future__ import annotations

import numpy as np
from conftest import simulated

from slipcli.robot import Plant
from slipcli.sim.plant import GRAVITY_MPS2, TERRAINS


def _wheel_speed(cols, side):
    return np.gradient(cols[f"enc_{side}"], cols["t"]) * Plant().r_over_g_m


def test_no_slip_terrain_wheel_speed_equals_body_speed():
    cols = simulated(scenario="paper", terrain="concrete", fdr_amplitude_n=0.0)
    cruise = (cols["t"] > 3.0) & (cols["t"] < 5.5)  # steady 0.1 m/s
    v_w = _wheel_speed(cols, "l")[cruise]
    assert np.mean(cols["gt_v"][cruise]) > 0.09
    assert np.max(np.abs(v_w - cols["gt_v"][cruise])) < 0.005 * 0.1 + 0.004  # quantisation
    assert np.max(np.abs(cols["gt_slip_l"][cruise])) < 0.005


def test_heavy_slip_terrain_slips():
    cols = simulated(scenario="paper", seed=1)
    sudden = (cols["t"] > 6.0) & (cols["t"] < 6.3)
    braking = (cols["t"] > 11.0) & (cols["t"] < 11.2)
    assert np.max(cols["gt_slip_l"][sudden]) > 0.4  # big slip when accelerating
    assert np.min(cols["gt_slip_l"][braking]) < -0.3  # negative slip when braking
    cruise = (cols["t"] > 3.0) & (cols["t"] < 5.5)
    assert 0.05 < np.mean(cols["gt_slip_l"][cruise]) < 0.3


def test_momentum_balance():
    """M dV/dt = sum F_x - F_dr, with F_x = mu(lambda) N rebuilt from the truth columns."""
    cols = simulated(scenario="paper", fdr_amplitude_n=0.0)
    plant, terrain = Plant(), TERRAINS["alumina"]
    normal = plant.mass_kg * GRAVITY_MPS2 * (2 / 3) / 2
    moving = (cols["t"] > 2.5) & (cols["t"] < 10.5)
    force = sum(
        normal * terrain.mu_max * np.tanh(cols[f"gt_slip_{s}"] / terrain.lambda_c) for s in "lr"
    )
    net = force - cols["gt_fdr"]
    t = cols["t"]
    impulse = np.sum(0.5 * (net[1:] + net[:-1]) * np.diff(t) * moving[1:])
    dv = cols["gt_v"][moving][-1] - cols["gt_v"][moving][0]
    assert abs(plant.mass_kg * dv - impulse) < 0.02 * abs(impulse) + 0.05


def test_position_is_integral_of_velocity():
    cols = simulated(scenario="stop_and_go", seed=2)
    x = np.concatenate(([0.0], np.cumsum(0.5 * (cols["gt_v"][1:] + cols["gt_v"][:-1]) * 1e-3)))
    assert np.max(np.abs(x - cols["gt_x"])) < 1e-3
    assert cols["gt_v"].min() < -0.1  # the reverse leg


def test_encoder_is_quantised_to_14_bits():
    cols = simulated(scenario="paper")
    quantum = 2 * np.pi / 2**14
    steps = np.round(cols["enc_l"] / quantum)
    assert np.max(np.abs(steps * quantum - cols["enc_l"])) < 1e-8


def test_vo_rate_noise_and_dropouts():
    cols = simulated(scenario="stop_and_go", seed=2, vo_dropout=0.3, vo_noise_m=0.01)
    rows = np.isfinite(cols["vo_x"])
    assert rows[0] and cols["vo_x"][0] == 0.0  # VO's frame is its first pose
    expected = int(cols["t"][-1]) + 1
    assert 0.5 * expected < rows.sum() < 0.9 * expected
    noise = cols["vo_x"][rows][1:] - cols["gt_x"][rows][1:]
    assert 0.005 < np.std(noise) < 0.02


def test_same_seed_same_log_other_seed_other_noise():
    a = simulated(scenario="paper", seed=7)
    b = simulated(scenario="paper", seed=7)
    c = simulated(scenario="paper", seed=8)
    for key in a:
        np.testing.assert_array_equal(a[key], b[key])
    rows = np.isfinite(a["vo_x"])
    assert not np.array_equal(a["vo_x"][rows], c["vo_x"][rows])


def test_torque_limit_holds():
    cols = simulated(scenario="paper")
    assert np.max(np.abs(cols["torque_l"])) <= 0.3 + 1e-12
