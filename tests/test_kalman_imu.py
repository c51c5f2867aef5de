"""The IMU's forward acceleration as a kalman / smoothed input (estimation.kalman_imu, #14):
simulated runs with a 100 Hz accelerometer (0.05 m/s^2 noise, 0.2 m/s^2 bias) and known truth."""

from __future__ import annotations

import dataclasses

import numpy as np
import pandas as pd
import pytest
from conftest import aligned_from, simulated

from slipcli.data import Imu
from slipcli.estimation.kalman import Levels, Model, Segments, forward
from slipcli.estimation.kalman_imu import imu_on_grid
from slipcli.estimation.methods import Method
from slipcli.estimation.rts import smooth
from slipcli.estimation.run import estimate
from slipcli.pipeline import run_estimate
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


@pytest.mark.parametrize(("method", "bound"), [(Method.KALMAN, 0.95), (Method.SMOOTHED, 0.75)])
def test_the_imu_helps_on_firm_ground_with_vo_every_5_s(method, bound):
    """VO every 5 s on concrete: measured kalman 2.7 -> 2.4 mm, smoothed 2.6 -> 1.4 mm;
    since kalman's shrunk slip prior and frame prior (branch kalman) kalman 2.0 -> 1.6 mm,
    smoothed 1.3 -> 0.86 mm (0.66x: the gain without the IMU took part of the IMU's)."""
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


@pytest.mark.parametrize("method", [Method.KALMAN, Method.SMOOTHED])
def test_an_auto_imu_level_needs_poses_to_be_fitted(method):
    """The 14 s paper run with VO every 5 s has two poses besides the anchor, too few to fit
    any level (fusion.MIN_FIT_POSES): an auto IMU level is then left out, bit for bit the
    estimate without the IMU, and reported as off (at its guessed level the IMU raised
    smoothed's median error on six such alumina runs from 2.3 to 5.8 mm); a level from the
    robot file is used."""
    aligned = aligned_from(simulated(scenario="paper", seed=0, vo_rate_hz=0.2, **IMU))
    auto = estimate(aligned, Robot(), method)
    plain = estimate(dataclasses.replace(aligned, imu=None), Robot(), method)
    assert np.array_equal(auto.x_m, plain.x_m)
    assert auto.noise["imu_accel_mps2_per_rthz"] == np.inf
    noise = dataclasses.replace(Robot().noise, imu_accel_mps2_per_rthz=0.005)
    fixed = estimate(aligned, dataclasses.replace(Robot(), noise=noise), method)
    assert fixed.noise["imu_accel_mps2_per_rthz"] == 0.005
    assert np.max(np.abs(fixed.x_m - plain.x_m)) > 1e-3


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


def _imu_model_runs(n_runs: int, n_seg: int, qa: float, qi: float, seed: int):
    """Runs of exactly the filter's model (eq. (2) with white acceleration of density qa, an
    IMU of density qi, noisy wheel speeds, no slip, no VO): per run the true final V, the
    filter's estimate and variance of it, the same for F_dr, and the true V at the middle
    boundary with the smoother's estimate and variance there."""
    rng = np.random.default_rng(seed)
    mass, t, f_true_mean, var_w = 30.0, 0.02, 10.0, 0.02**2
    levels = Levels(0.01, np.sqrt(qa), 1e-6, np.sqrt(var_w), 0.0, 0.001, 1e-9, np.sqrt(qi))
    model = Model(mass, 0.0, 1.0, f_true_mean, 0.01, 1.0, 1e-9, 0.01)
    out = []
    for _ in range(n_runs):
        f_true = f_true_mean + rng.standard_normal()
        u = f_true + 3.0 * np.sin(np.arange(n_seg) / 7.0)
        a = (u - f_true) / mass + rng.standard_normal(n_seg) * np.sqrt(qa / t)
        v = 1.0 + 0.01 * rng.standard_normal() + t * np.cumsum(a)
        seg = Segments(
            bounds=np.arange(n_seg + 1, dtype=np.int64) * 20,
            length_s=np.full(n_seg, t),
            sum_u=u * t,
            sum_wu=u * t**2 / 2,
            mean_u=u,
            still=np.zeros(n_seg, dtype=bool),
            wheel_end=v + np.sqrt(var_w) * rng.standard_normal(n_seg),
            vo_kind=np.zeros(n_seg + 1, dtype=np.int64),
            vo_z=np.zeros(n_seg + 1),
            vo_back_s=np.zeros(n_seg + 1),
            vo_var=np.full(n_seg + 1, np.nan),
            imu_mean=a + rng.standard_normal(n_seg) * np.sqrt(qi / t),
            imu_sum=np.zeros(n_seg),
            imu_sum_w=np.zeros(n_seg),
        )
        if np.isfinite(qi):
            seg = seg._replace(imu_sum=seg.imu_mean * t, imu_sum_w=seg.imu_mean * t**2 / 2)
        else:  # no IMU: as kalman.make_segments leaves it
            seg = seg._replace(imu_mean=np.full(n_seg, np.nan))
        fp = forward(seg, model, levels)
        m_s, p_s = smooth(fp, model)
        mid = n_seg // 2  # boundary mid: V after segment mid - 1
        out.append((v[-1], fp.m_f[-1, 1], fp.p_f[-1, 1, 1], f_true, fp.m_f[-1, 2],
                    fp.p_f[-1, 2, 2], v[mid - 1], m_s[mid, 1], p_s[mid, 1, 1]))  # fmt: skip
    return np.array(out)


@pytest.mark.parametrize(("qa", "qi"), [(0.05**2, 0.01**2), (0.05**2, 0.05**2)])
def test_the_imu_filter_is_consistent_on_its_own_model(qa, qi):
    """On 1000 runs of exactly its model the filter with the IMU is unbiased and its variance
    is the error's: the mean normalised squared error of V and of F_dr is 1 within 0.12
    (measured 0.94-1.09 on three seeds; its 2-sigma sampling spread is 0.09); and the IMU
    lowers V's error below the filter's without it (measured 2.5e-5 and 8.4e-5 against
    1.3e-4 m^2/s^2); the smoother's V mid-run is as consistent (measured 0.95, 1.00). Fails
    if the split of the shared noise is wrong: keeping the full q_a gave a V ratio of 0.61
    and 0.77, dropping the IMU's share of the input 2.3-305."""
    runs = _imu_model_runs(1000, 150, qa, qi, seed=11)
    v_err, f_err = runs[:, 1] - runs[:, 0], runs[:, 4] - runs[:, 3]
    assert np.mean(v_err**2 / runs[:, 2]) == pytest.approx(1.0, abs=0.12)
    assert np.mean(f_err**2 / runs[:, 5]) == pytest.approx(1.0, abs=0.12)
    assert abs(np.mean(v_err)) < 3 * np.sqrt(np.mean(runs[:, 2]) / runs.shape[0])
    mid_err = runs[:, 7] - runs[:, 6]  # the smoother, mid-run: as consistent (rts.py)
    assert np.mean(mid_err**2 / runs[:, 8]) == pytest.approx(1.0, abs=0.12)
    without = _imu_model_runs(300, 150, qa, np.inf, seed=11)
    assert np.mean((without[:, 1] - without[:, 0]) ** 2) > 1.4 * np.mean(v_err**2)


def test_the_report_shows_the_noise_levels_used_with_the_imu(tmp_path):
    cols = simulated(scenario="paper", seed=1, vo_rate_hz=2.0, **IMU)
    path = tmp_path / "imu.csv"
    pd.DataFrame(cols).to_csv(path, index=False)
    report = run_estimate(path, method="smoothed", out_dir=tmp_path / "s").report
    levels = report["noise_levels"]
    assert levels["imu_accel_mps2_per_rthz"] > 0 and levels["vo_std_m"] > 0
    text = (tmp_path / "s" / "report.md").read_text()
    assert "## Noise levels" in text and "| imu_accel_mps2_per_rthz |" in text
    no_imu = tmp_path / "plain.csv"
    pd.DataFrame({k: v for k, v in cols.items() if k != "imu_ax"}).to_csv(no_imu, index=False)
    plain = run_estimate(no_imu, method="kalman", out_dir=tmp_path / "k").report
    assert "imu_accel_mps2_per_rthz" not in plain["noise_levels"]
    assert "noise_levels" not in run_estimate(no_imu, method="B", out_dir=tmp_path / "b").report
