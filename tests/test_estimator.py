"""The paper's claims, shown on simulated logs with known truth, and fast == reference."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import SAMPLE_LOGS, aligned_from, robot_with_fdr, simulated
from iso_map import error_map

from slipcli.estimation import reference, sre
from slipcli.estimation.dfo import driving_force, driving_force_reference
from slipcli.estimation.run import Method, estimate
from slipcli.evaluation.metrics import truth_on_grid
from slipcli.logs import open_log
from slipcli.logs.align import align
from slipcli.robot import Robot


def _errors(est, aligned):
    truth = truth_on_grid(est, aligned)
    return est.x_m - truth["x_m"], est.x_wo_m - truth["x_m"]


# --- fast path against the literal reference --------------------------------------------


# Largest gaps measured between the fast path (velocity form) and the literal reference
# (lambda_hat carried per wheel by (16)): x in m, v in m/s, F_dr after updates in N.
# Tolerances are 3x these; a wrong sign or factor in either path is far outside them.
# B's F_dr gap on stop_and_go grew from 1.84e-5 with the VO noise weights (iso.vo_shares):
# a weighted reset no longer wipes the paths' O(T_2^2) x gap at each pose, and the shares
# depend on it.
MEASURED_GAP = {
    ("paper.csv", "A"): (2.23e-5, 1.17e-4, 0.0),
    ("paper.csv", "B"): (2.21e-5, 1.29e-4, 4.31e-5),
    ("stop_and_go.csv.gz", "A"): (2.08e-5, 6.38e-5, 0.0),
    ("stop_and_go.csv.gz", "B"): (1.09e-5, 9.36e-5, 1.08e-4),
    ("long.parquet", "A"): (1.24e-6, 5.02e-7, 0.0),
    ("long.parquet", "B"): (1.66e-7, 4.44e-7, 3.68e-6),
}


@pytest.mark.parametrize("name", ["paper.csv", "stop_and_go.csv.gz", "long.parquet"])
@pytest.mark.parametrize("method", [Method.A, Method.B])
def test_fast_path_matches_reference_on_sample_logs(name, method):
    robot = Robot()
    aligned = align(open_log(SAMPLE_LOGS / name, robot), robot)
    fast = estimate(aligned, robot, method)
    ref = estimate(aligned, robot, method, reference=True)
    gap_x, gap_v, gap_f = MEASURED_GAP[(name, method.value)]
    assert np.max(np.abs(fast.x_m - ref.x_m)) <= 3 * gap_x
    assert np.max(np.abs(fast.v_mps - ref.v_mps)) <= 3 * gap_v
    # the O(T_2^2) gap may move a stop by one sample (paper.csv A: 1 sample at 11.22 s)
    assert np.count_nonzero(fast.moving != ref.moving) <= 2
    np.testing.assert_array_equal(fast.update_full, ref.update_full)
    np.testing.assert_allclose(fast.update_fdr_n, ref.update_fdr_n, rtol=0, atol=3 * gap_f)
    assert np.max(np.abs(fast.x_m - ref.x_m)) > 0  # the reference steps the lambda form


def test_compiled_observer_matches_literal_loop():
    """The compiled observer equals the per-sample loop of Fig. 4 (the start of the filters
    and standstill friction included)."""
    robot = Robot()
    aligned = align(open_log(SAMPLE_LOGS / "stop_and_go.csv.gz", robot), robot)
    still_mps = 6.2e-5
    args = (aligned.torque_l_nm, aligned.angle_l_rad, aligned.dt_s, 0.01, robot.plant, still_mps)
    fast, ref = driving_force(*args), driving_force_reference(*args)
    np.testing.assert_allclose(fast.wheel_speed_mps, ref.wheel_speed_mps, rtol=0, atol=1e-12)
    np.testing.assert_allclose(fast.force_n, ref.force_n, rtol=0, atol=1e-9)
    still = np.abs(ref.wheel_speed_mps) <= still_mps
    assert 0 < np.count_nonzero(still) < still.size


def test_slip_ratio_arrays_match_eq_4_per_sample():
    rng = np.random.default_rng(3)
    n = 40_000
    v_w = rng.normal(0, 0.2, n)
    v = np.where(rng.random(n) < 0.2, 0.0, rng.normal(0, 0.2, n))
    v_w[:50] = 0.0
    v_w[50:60], v[50:60] = 1e-4, 0.0  # below epsilon
    fast = sre.slip_ratio(v_w, v, 0.01)
    ref = [reference.slip_at(float(a), float(b), 0.01) for a, b in zip(v_w, v, strict=True)]
    np.testing.assert_allclose(fast, ref, rtol=1e-15, atol=0)


def test_reference_lambda_form_and_velocity_form_converge_with_step():
    """The two discretisations differ at O(T_2^2): halving the step quarters the gap."""
    cols = simulated(scenario="paper", fdr_amplitude_n=0.0, vo_noise_m=0.0)
    gaps = []
    for dt in (2e-3, 1e-3):
        robot = Robot()
        robot = robot.__class__(
            plant=robot.plant,
            estimator=robot.estimator.__class__(sample_time_s=dt),
            log=robot.log,
        )
        aligned = aligned_from(cols, robot)
        fast = estimate(aligned, robot, Method.A)
        ref = estimate(aligned, robot, Method.A, reference=True)
        gaps.append(np.max(np.abs(fast.v_mps - ref.v_mps)))
    assert gaps[1] < gaps[0] / 3


# --- Estimation A --------------------------------------------------------------------------


def test_estimation_a_true_fdr_beats_wheel_odometry():
    """Fig. 7: with the true mean F_dr, far smaller error than wheel odometry in heavy slip."""
    cols = simulated(scenario="paper", fdr_amplitude_n=0.0)
    aligned = aligned_from(cols)
    est = estimate(aligned, robot_with_fdr(16.0), Method.A)
    err, err_wo = _errors(est, aligned)
    assert abs(err_wo[-1]) > 0.2  # heavy slip: wheel odometry is 15 % long
    assert abs(err[-1]) < 0.1 * abs(err_wo[-1])
    assert np.sqrt(np.mean(err**2)) < 0.1 * np.sqrt(np.mean(err_wo**2))


def test_estimation_a_low_fdr_error_grows_with_time():
    """Fig. 8: F_dr_hat 2 N low, the error accumulates while the robot moves."""
    cols = simulated(scenario="paper", fdr_amplitude_n=0.0)
    aligned = aligned_from(cols)
    est = estimate(aligned, robot_with_fdr(14.0), Method.A)
    err, _ = _errors(est, aligned)
    t = est.time_s
    samples = [err[np.searchsorted(t, s)] for s in (3.0, 5.0, 7.0, 9.0, 11.0)]
    assert all(b > a > 0 for a, b in zip(samples, samples[1:], strict=False))
    # dF t^2 / (2M) would be 2 m by the end; the traction sign (eq. 5: V <= V_w while the
    # wheels push) keeps A behind wheel odometry instead (measured 0.236 m against 0.253 m)
    _, err_wo = _errors(est, aligned)
    assert 0.2 < err[-1] < err_wo[-1]


# --- Estimation B --------------------------------------------------------------------------


def test_estimation_b_dead_beat_with_noiseless_vo():
    """Fig. 9 without noise, gamma = 0.5 -> two updates. F_dr_hat0 = 18 N, truth 16 N: above
    the truth, so the traction bound (V_hat <= V_w while pushing) never holds the model
    back; from below (the paper's 14 N) it does, and F_dr_hat converges over more updates
    (test_sre_rest)."""
    cols = simulated(scenario="paper", fdr_amplitude_n=0.0, vo_noise_m=0.0)
    aligned = aligned_from(cols)
    est = estimate(aligned, robot_with_fdr(18.0), Method.B)
    fdr = est.update_fdr_n[est.update_full]
    # fdr[0]: after the interval that began at rest (test_sre_rest); then the paper's pair
    assert abs(fdr[1] - 16.0) > 0.1  # one update is not enough ...
    assert abs(fdr[2] - 16.0) < 0.01  # ... two are
    # Later intervals hold the sudden step, where the observer's F_x_hat lags the spin-up.
    assert np.all(np.abs(fdr[2:] - 16.0) < 0.1)
    err, err_wo = _errors(est, aligned)
    after = est.time_s >= est.update_time_s[est.update_full][2]
    assert np.max(np.abs(err[after])) < 0.009  # measured 7.7 mm, after the braking at 11 s


def test_estimation_b_with_vo_noise_converges_within_2_percent():
    cols = simulated(scenario="stop_and_go", seed=2)  # the sample logs' VO noise and F_dr
    aligned = aligned_from(cols)
    est = estimate(aligned, robot_with_fdr(14.0), Method.B)
    full = est.update_full
    settled = est.update_fdr_n[full][2:]
    true_mean = float(np.mean(cols["gt_fdr"]))
    assert abs(np.mean(settled) - true_mean) < 0.02 * true_mean
    err, err_wo = _errors(est, aligned)
    after = est.time_s >= est.update_time_s[full][1]
    rmse = np.sqrt(np.mean(err[after] ** 2))
    assert rmse < 4 * 0.003  # a few times the VO noise
    assert rmse < 0.1 * np.sqrt(np.mean(err_wo[after] ** 2))


def test_printed_sign_of_eq_23_diverges(monkeypatch):
    """NOTES.md: with the sign of eq. (23) as printed, the observer does not converge.
    The update is swapped in the reference path (the compiled one cannot be patched)."""
    cols = simulated(scenario="paper", fdr_amplitude_n=0.0, vo_noise_m=0.0)
    aligned = aligned_from(cols)
    robot = robot_with_fdr(18.0)  # above the truth: the traction bound stays out of it

    def printed(dx, v, fdr, interval, mass, g1, g2, s):
        dv = g1 * dx / interval
        dfdr = -s * 2 * mass * g2 * dx / max(interval, 1.0) ** 2
        return v - dv - s * interval / mass * dfdr, max(0.0, fdr - dfdr)

    monkeypatch.setattr(reference, "_observer_update", printed)
    bad = estimate(aligned, robot, Method.B, reference=True)
    monkeypatch.undo()
    good = estimate(aligned, robot, Method.B, reference=True)
    bad_err = np.abs(bad.update_fdr_n[bad.update_full] - 16.0)
    good_err = np.abs(good.update_fdr_n[good.update_full] - 16.0)
    assert bad_err[-1] > 10 * good_err[-1] and bad_err[-1] > 1.0


def _matrix_25_left(t1, m, g1, g2):
    """The left side of (25), as printed: [[1, T1/M], [0, 1]] (I - D^-1 g h)."""
    d = np.diag([t1, t1**2 / (2 * m)])
    g = np.array([[g1], [g2]])
    h = np.array([[t1, t1**2 / (2 * m)]])
    return np.array([[1, t1 / m], [0, 1]]) @ (np.eye(2) - np.linalg.inv(d) @ g @ h)


@pytest.mark.parametrize(("g1", "g2"), [(0.5, 0.5), (0.3, 0.7), (0.8, 0.2)])
@pytest.mark.parametrize("t1", [1.0, 2.5])
@pytest.mark.parametrize("direction", [1, -1])
def test_update_map_is_matrix_25_entry_by_entry(g1, g2, t1, direction):
    """In the paper's convention (e_V = V_hat - V, e_F = s (F_dr - F_dr_hat)) one update of
    the code is matrix (25), both sides as printed, entry by entry."""
    m = 30.6
    matrix = np.array(error_map(t1, m, g1, g2, direction))
    printed_right = [[-g2, t1 / (2 * m) * (2 - g1 - 2 * g2)], [-2 * m / t1 * g2, g1]]
    np.testing.assert_allclose(matrix, _matrix_25_left(t1, m, g1, g2), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(matrix, printed_right, rtol=1e-9, atol=1e-12)
    eig = np.sort(np.linalg.eigvals(matrix).real)
    np.testing.assert_allclose(eig, np.sort([0.0, g1 - g2]), atol=1e-6)  # defective at 0.5
    if g1 == g2:
        np.testing.assert_allclose(matrix @ matrix, 0.0, atol=1e-9)  # dead-beat: two updates


@pytest.mark.parametrize("t1", [0.1, 0.5, 0.9])
def test_bounded_fdr_gain_is_matrix_25_with_a_smaller_gamma_2(t1):
    """Below 1 s the F_dr gain is that of a 1 s interval: (25) with gamma_2 (T1 / 1 s)^2;
    still convergent (spectral radius < 1), no longer dead-beat."""
    m, g1, g2 = 30.6, 0.5, 0.5
    matrix = np.array(error_map(t1, m, g1, g2))
    np.testing.assert_allclose(matrix, _matrix_25_left(t1, m, g1, g2 * t1**2), rtol=1e-9)
    radius = np.max(np.abs(np.linalg.eigvals(matrix)))
    assert 0.1 < radius < 1.0


# --- real-run behaviour: rest, restart, reverse -------------------------------------------


def test_parked_robot_stays_put_and_no_fdr_update_at_rest():
    cols = simulated(scenario="stop_and_go", seed=2)
    aligned = aligned_from(cols)
    est = estimate(aligned, Robot(), Method.B)
    parked = np.abs(cols["gt_v"]) < 1e-3
    parked &= np.convolve(parked, np.ones(501), "same") == 501  # well inside a stop
    assert parked.sum() > 5000
    assert np.all(est.v_mps[parked] == 0.0) and not est.moving[parked].any()
    # an update after an interval in which the robot stopped, or that ends at rest, corrects
    # only x; one that began at rest and has moved since corrects F_dr too (V = 0 known)
    for t_prev, t_upd, full in zip(
        est.update_time_s[:-1], est.update_time_s[1:], est.update_full[1:], strict=True
    ):
        inside = est.moving[(est.time_s > t_prev) & (est.time_s <= t_upd)]
        stops = np.any(inside[:-1] & ~inside[1:])
        if stops or not inside[-1]:
            assert not full
    assert est.update_full.any()


def test_reversing_run_tracks_sign():
    cols = simulated(scenario="stop_and_go", seed=2)
    aligned = aligned_from(cols)
    est = estimate(aligned, Robot(), Method.A)
    reverse = cols["gt_v"] < -0.1
    assert np.all(est.v_mps[reverse] < 0)
    err, err_wo = _errors(est, aligned)
    assert abs(err[-1]) < abs(err_wo[-1])


def test_start_at_paper_wheel_speed():
    cols = simulated(scenario="paper", fdr_amplitude_n=0.0)
    robot = Robot()
    robot = robot.__class__(
        plant=robot.plant, estimator=robot.estimator.__class__(start="wheel_speed"), log=robot.log
    )
    aligned = aligned_from(cols, robot)
    est = estimate(aligned, robot, Method.A)
    k0 = est.start_index
    assert est.v_wo_mps[k0] >= 0.15 > est.v_wo_mps[k0 - 1]
    np.testing.assert_array_equal(est.x_m[:k0], est.x_wo_m[:k0])


def test_inputs_not_modified():
    cols = simulated(scenario="paper")
    aligned = aligned_from(cols)
    before = aligned.angle_l_rad.copy(), aligned.torque_l_nm.copy()
    estimate(aligned, Robot(), Method.B)
    np.testing.assert_array_equal(aligned.angle_l_rad, before[0])
    np.testing.assert_array_equal(aligned.torque_l_nm, before[1])


@pytest.mark.parametrize("b_ns_per_m", [20.0, 1e-6])  # 1e-6: as L-BFGS-B probes near b = 0
def test_speed_dependent_resistance_fast_matches_reference(b_ns_per_m):
    cols = simulated(scenario="stop_and_go", seed=2, fdr_speed_coeff_ns_per_m=20.0, fdr_n=12.0)
    robot = Robot()
    robot = robot.__class__(
        plant=robot.plant.__class__(
            driving_resistance_n=12.0, driving_resistance_speed_ns_per_m=b_ns_per_m
        ),
        estimator=robot.estimator,
        log=robot.log,
    )
    aligned = aligned_from(cols, robot)
    for method in (Method.A, Method.B):
        fast = estimate(aligned, robot, method)
        ref = estimate(aligned, robot, method, reference=True)
        assert np.max(np.abs(fast.x_m - ref.x_m)) < 1e-6
        np.testing.assert_array_equal(fast.moving, ref.moving)
    if b_ns_per_m == 20.0:  # the simulated truth: the model then beats wheel odometry
        err, err_wo = _errors(estimate(aligned, robot, Method.A), aligned)
        assert abs(err[-1]) < 0.5 * abs(err_wo[-1])


def test_loops_compile_without_a_writable_cache_directory(monkeypatch):
    """A read-only install whose user has no writable home: numba finds no cache locator and
    refuses cache=True; `compiled` then compiles without the disk cache instead of failing."""
    from numba import njit
    from numba.core import caching

    from slipcli.estimation.compiled import compiled

    monkeypatch.setattr(caching.CacheImpl, "_locator_classes", [])

    def twice(x):
        return 2 * x

    with pytest.raises(RuntimeError, match="no locator available"):
        njit(cache=True)(twice)
    assert compiled(twice)(21) == 42
