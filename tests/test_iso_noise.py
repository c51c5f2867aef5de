"""B's VO noise weights (iso.vo_shares): the weighted reset of eq. (24), the mismatch the
observer (20)-(23) takes, and where the VO noise comes from (robot file, message, log)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from conftest import aligned_from, robot_with_fdr, simulated
from iso_map import error_map

from slipcli.data import VoTrack
from slipcli.estimation import sre
from slipcli.estimation.iso import iso_update, model_prior, vo_shares, with_prior
from slipcli.estimation.run import Method, build_problem, estimate
from slipcli.evaluation.metrics import truth_on_grid
from slipcli.robot import Robot

M = 30.6


def test_vo_shares_are_covariance_matching():
    """K_x = 1 - R / C_dx (C_dx = P + R: the scalar gain P / (P + R)), K_d = 1 - (R_m +
    R_m+1) / C_d; exact VO gives the paper's (1, 1); noise alone gives (0, 0), not below."""
    assert vo_shares(4e-4, 5e-4, 1e-4, 3e-4) == pytest.approx((0.75, 0.2), rel=1e-12)
    assert vo_shares(4e-4, 5e-4, 0.0, 0.0) == (1.0, 1.0)
    assert vo_shares(1e-4, 1e-4, 4e-4, 4e-4) == (0.0, 0.0)


@pytest.mark.parametrize(("g1", "g2"), [(0.5, 0.5), (0.3, 0.7), (0.8, 0.2)])
@pytest.mark.parametrize("share", [0.05, 0.3, 0.7])
def test_one_share_of_both_gammas_keeps_matrix_25_stable(g1, g2, share):
    """(20)-(23) on K_d d are (25) with gamma_1, gamma_2 scaled by K_d: determinant 1 - K_d,
    both eigenvalues inside the unit circle (the paper's proof covers only K_d = 1)."""
    matrix = np.array(error_map(1.0, M, share * g1, share * g2))
    assert np.linalg.det(matrix) == pytest.approx(1.0 - share, abs=1e-9)
    assert np.max(np.abs(np.linalg.eigvals(matrix))) < 1.0


def _three_state_map(k_x: float, mismatch: bool, t1: float = 1.0) -> np.ndarray:
    """The noise-free error map of (x_hat - x, V_hat - V, F_dr_hat - F_dr) over one interval
    and update through `iso_update`, with x_hat reset by K_x dx; the observer takes the
    interval's mismatch (dx less the error at its start) or, wrongly, dx itself."""
    cols = []
    for e0 in np.eye(3):
        e_x, e_v, e_f = e0
        dx = e_x + e_v * t1 - e_f * t1**2 / (2 * M)  # eq. (19)'s signature plus x's own
        v_end, f_hat = e_v - e_f * t1 / M, 1000.0 + e_f  # truth: V = 0, F_dr = 1000 N
        fed = dx - e_x if mismatch else dx
        v_new, f_new = iso_update(fed, v_end, f_hat, t1, M, 0.5, 0.5, 1, 1.0)
        cols.append(((1.0 - k_x) * dx, v_new, f_new - 1000.0))  # eq. (24) weighted
    return np.array(cols).T


@pytest.mark.parametrize("k_x", [0.5, 0.3, 0.1])
def test_soft_reset_needs_the_mismatch(k_x):
    """Fed dx after a partial reset, the observer counts x_hat's left-over error as velocity
    and resistance error: unstable for K_x <= 0.5; fed the mismatch it stays stable."""
    assert np.max(np.abs(np.linalg.eigvals(_three_state_map(k_x, mismatch=False)))) >= 1 - 1e-9
    assert np.max(np.abs(np.linalg.eigvals(_three_state_map(k_x, mismatch=True)))) < 1.0


@pytest.mark.parametrize("seed", [3, 4])
def test_noisy_vo_on_concrete_beats_the_hard_reset(seed):
    """Concrete (wheels within 2.5 mm), VO 20 mm at 2 Hz, F_dr_hat 20 % low: the hard reset
    (24) puts each pose's noise into x_hat (measured 21.7 / 17.9 mm); the weighted reset
    leans on the model between poses (13.6 / 4.8 mm)."""
    cols = simulated(scenario="paper", seed=seed, terrain="concrete", vo_rate_hz=2, vo_noise_m=0.02)
    aligned = aligned_from(cols)
    robot = robot_with_fdr(0.8 * 16)
    est = estimate(aligned, robot, Method.B)
    truth = truth_on_grid(est, aligned)["x_m"]
    hard = sre.integrate_fast(dataclasses.replace(build_problem(aligned, robot, Method.B),
                                                  vo_std_m=None))  # fmt: skip
    rmse, rmse_hard = (float(np.sqrt(np.mean((x - truth) ** 2))) for x in (est.x_m, hard.x_m))
    assert rmse_hard > 0.015
    assert rmse < 0.7 * rmse_hard


def test_robot_file_vo_noise_is_used_and_exact_vo_is_the_papers_reset():
    """noise.vo_std_m = 1 um: the paper's observer (hard reset, full corrections) to 1 nm;
    "auto" on the same noisy log weighs the poses and differs by millimetres."""
    cols = simulated(scenario="paper", seed=4, terrain="concrete", vo_rate_hz=2, vo_noise_m=0.02)
    aligned = aligned_from(cols)
    robot = robot_with_fdr(0.8 * 16)
    exact = dataclasses.replace(robot, noise=dataclasses.replace(robot.noise, vo_std_m=1e-6))
    hard = sre.integrate_fast(dataclasses.replace(build_problem(aligned, robot, Method.B),
                                                  vo_std_m=None))  # fmt: skip
    keyed = estimate(aligned, exact, Method.B)
    auto = estimate(aligned, robot, Method.B)
    assert np.max(np.abs(keyed.x_m - hard.x_m)) < 1e-9
    assert np.max(np.abs(auto.x_m - hard.x_m)) > 0.005


def test_message_covariance_is_each_poses_noise():
    """A pose's covariance (VoTrack.std_m) is its R; a pose without one (NaN) takes the log's
    guess."""
    cols = simulated(scenario="paper", seed=4, vo_rate_hz=1, vo_noise_m=0.003)
    aligned = aligned_from(cols)
    vo = aligned.vo
    std = np.linspace(0.001, 0.004, vo.time_s.size)
    std[3] = np.nan
    with_cov = dataclasses.replace(aligned, vo=VoTrack(vo.time_s, vo.x_m, vo.y_m, vo.yaw_rad, std))
    p = build_problem(with_cov, Robot(), Method.B)
    guess = build_problem(aligned, Robot(), Method.B).vo_std_m
    keep = np.isfinite(std)
    np.testing.assert_array_equal(p.vo_std_m[keep], std[keep])
    assert p.vo_std_m[3] == guess[3]


def test_model_prior_is_the_position_error_of_a_whole_f_dr_error():
    """P_0 = (F_dr_hat T^2 / 2M)^2: eq. (16)-(17) stepped with a force error of F_dr_hat
    builds that position error over T (trapezoid, exact for a constant force)."""
    fdr, t_s, dt = 17.0, 0.8, 0.001
    v, x = 0.0, 0.0
    for _ in range(round(t_s / dt)):
        v_new = v + fdr / M * dt
        x, v = x + dt * (v + v_new) / 2, v_new
    assert np.sqrt(model_prior(fdr, t_s, M)) == pytest.approx(x, rel=1e-9)
    assert with_prior(2e-4, 3, 6e-4) == pytest.approx((6e-4 + 3 * 2e-4) / 4, rel=1e-12)


@pytest.mark.parametrize("seed", [3, 4, 6])
def test_paper_scenario_with_3mm_vo_is_no_worse_than_the_hard_reset(seed):
    """The paper's scenario on alumina, VO 3 mm at 1 Hz, true F_dr_hat (issue 12: B must not
    lose there): without the prior P_0 the poses at rest kept K_d near 0.6 after each start
    (measured 6.15 / 10.38 / 7.69 mm against the hard reset's 5.00 / 8.46 / 6.34); with it
    4.99 / 8.20 / 6.27."""
    cols = simulated(scenario="paper", seed=seed, terrain="alumina", vo_rate_hz=1, vo_noise_m=0.003)
    aligned = aligned_from(cols)
    robot = robot_with_fdr(16)
    est = estimate(aligned, robot, Method.B)
    truth = truth_on_grid(est, aligned)["x_m"]
    hard = sre.integrate_fast(dataclasses.replace(build_problem(aligned, robot, Method.B),
                                                  vo_std_m=None))  # fmt: skip
    rmse, rmse_hard = (float(np.sqrt(np.mean((x - truth) ** 2))) for x in (est.x_m, hard.x_m))
    assert rmse < 1.01 * rmse_hard
