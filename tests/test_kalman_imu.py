"""The IMU's forward acceleration as a kalman / smoothed input (estimation.kalman_imu, #14):
simulated runs with a 100 Hz accelerometer (0.05 m/s^2 noise, 0.2 m/s^2 bias) and known truth."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from conftest import aligned_from, simulated

from slipcli.data import Imu
from slipcli.estimation.kalman_imu import imu_on_grid
from slipcli.estimation.methods import Method
from slipcli.estimation.run import estimate
from slipcli.robot import Robot

IMU = {"imu_rate_hz": 100.0, "imu_noise_mps2": 0.05, "imu_bias_mps2": 0.2}


def _rmse_mm(est, aligned) -> float:
    tr = aligned.truth
    return 1e3 * float(np.sqrt(np.mean((np.interp(tr.time_s, est.time_s, est.x_m) - tr.x_m) ** 2)))


def _with_and_without(method, robot=None, **run):
    aligned = aligned_from(simulated(**run, **IMU))
    robot = robot or Robot()
    no_imu = estimate(dataclasses.replace(aligned, imu=None), robot, method)
    with_imu = estimate(aligned, robot, method)
    return _rmse_mm(no_imu, aligned), _rmse_mm(with_imu, aligned), with_imu


@pytest.mark.parametrize(("method", "bound"), [(Method.KALMAN, 0.7), (Method.SMOOTHED, 0.8)])
def test_the_imu_helps_with_dense_vo(method, bound):
    """VO at 2 Hz on alumina (slip): measured kalman 2.4 -> 1.4 mm, smoothed 1.6 -> 1.1 mm."""
    without, with_imu, est = _with_and_without(
        method, scenario="stop_and_go", seed=508, vo_rate_hz=2.0
    )
    assert with_imu < bound * without, (without, with_imu)
    assert "imu_accel_mps2_per_rthz" in est.noise  # the level used is reported


@pytest.mark.parametrize(("method", "bound"), [(Method.KALMAN, 0.95), (Method.SMOOTHED, 0.65)])
def test_the_imu_helps_on_firm_ground_with_vo_every_5_s(method, bound):
    """VO every 5 s on concrete: measured kalman 2.7 -> 2.4 mm, smoothed 2.6 -> 1.4 mm."""
    without, with_imu, _ = _with_and_without(
        method, scenario="stop_and_go", seed=3, vo_rate_hz=0.2, terrain="concrete"
    )
    assert with_imu < bound * without, (without, with_imu)


@pytest.mark.parametrize(("method", "bound"), [(Method.KALMAN, 0.7), (Method.SMOOTHED, 0.5)])
def test_the_imu_carries_a_poor_force_model_between_sparse_vo(method, bound):
    """The robot file's torque 0.7x the truth, VO every 5 s, concrete: the force model is
    poor and the IMU carries V; measured kalman 3.7 -> 2.2 mm, smoothed 5.7 -> 2.4 mm."""
    plant = dataclasses.replace(Robot().plant, torque_scale=0.7)
    without, with_imu, _ = _with_and_without(
        method,
        dataclasses.replace(Robot(), plant=plant),
        scenario="stop_and_go",
        seed=3,
        vo_rate_hz=0.2,
        terrain="concrete",
    )
    assert with_imu < bound * without, (without, with_imu)


@pytest.mark.parametrize("factor", [-1.0, 2.0])
def test_a_wrong_sign_or_scale_of_the_imu_costs_accuracy(factor):
    """With the IMU's noise level fixed (no fit to hide it), an accelerometer read with the
    wrong sign or twice its scale makes the estimate worse than the right one: fails if the
    measurement's sign or scale in the filter is wrong."""
    aligned = aligned_from(simulated(scenario="stop_and_go", seed=508, vo_rate_hz=2.0, **IMU))
    noise = dataclasses.replace(Robot().noise, imu_accel_mps2_per_rthz=0.005)
    robot = dataclasses.replace(Robot(), noise=noise)
    right = _rmse_mm(estimate(aligned, robot, Method.KALMAN), aligned)
    imu = aligned.imu
    bad = Imu(imu.time_s, factor * imu.accel_x_mps2, imu.gyro_z_rad_s, factor * imu.accel_bias_mps2)
    wrong = _rmse_mm(estimate(dataclasses.replace(aligned, imu=bad), robot, Method.KALMAN), aligned)
    assert wrong > 2.0 * right, (right, wrong)


def test_imu_on_grid_holds_each_reading_over_the_interval_it_averages():
    t = np.arange(0.0, 0.1, 0.001)
    imu = Imu(np.array([0.02, 0.04, 0.06, 0.09]), np.array([1.0, 2.0, 3.0, np.nan]),
              np.full(4, np.nan), 0.5)  # fmt: skip
    got = imu_on_grid(t, imu)
    assert np.isnan(got[t < 0.02 - 1e-12]).all()  # before the first reading: no interval
    assert np.allclose(got[(t > 0.02 + 1e-9) & (t <= 0.04 - 1e-9)], 1.5)  # reading 2, less bias
    assert np.allclose(got[(t > 0.04 + 1e-9) & (t <= 0.06 - 1e-9)], 2.5)
    assert np.isnan(got[t > 0.06 + 1e-9]).all()  # the NaN reading is skipped; past the last


def test_imu_on_grid_leaves_gaps_empty():
    t = np.arange(0.0, 1.0, 0.001)
    stamps = np.concatenate([np.arange(0.0, 0.3, 0.01), np.arange(0.6, 1.0, 0.01)])
    imu = Imu(stamps, np.ones(stamps.size), np.full(stamps.size, np.nan))
    got = imu_on_grid(t, imu)
    assert np.isnan(got[(t > 0.3) & (t < 0.59)]).all()
    assert np.isfinite(got[(t > 0.61) & (t < 0.98)]).all()
    assert imu_on_grid(t, None) is None
    assert imu_on_grid(t, Imu(stamps, np.full(stamps.size, np.nan), np.ones(stamps.size))) is None
