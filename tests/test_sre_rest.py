"""B fixed (issue 12): rest rules, the update after rest, the bounded F_dr gain, the still
threshold, the estimator's constants, and slip / force against the simulator's truth."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from conftest import aligned_from, robot_with_fdr, simulated

from slipcli.data import Aligned, VoTrack
from slipcli.estimation import reference
from slipcli.estimation.dfo import (
    QUANTUM_FLOOR_RAD,
    driving_force,
    encoder_quantum_rad,
    still_speed_mps,
)
from slipcli.estimation.reference import integrate_reference
from slipcli.estimation.run import Method, build_problem, estimate, observe
from slipcli.estimation.sre import MotionProblem, integrate_fast
from slipcli.evaluation.metrics import truth_on_grid
from slipcli.robot import Robot

Q14 = 2 * np.pi / 2**14  # the paper's 14-bit encoder
C = 0.05 / 31  # r/G


def _creeping_log(speed_mps: float, seconds: float = 3.0) -> Aligned:
    """Wheels creeping at `speed_mps` with zero torque, 14-bit encoders, no VO."""
    t = np.arange(int(seconds * 1000) + 1) * 1e-3
    angle = np.floor(speed_mps * t / C / Q14) * Q14
    zero = np.zeros_like(t)
    return Aligned("creep", t, 1e-3, zero, zero, angle, angle.copy())


# --- cause 5: phantom force at standstill --------------------------------------------------


@pytest.mark.parametrize("reference_path", [False, True])
def test_creeping_wheels_with_phantom_friction_do_not_drive_backwards(reference_path):
    """Wheels creeping forward at 1.5 mm/s with no torque: the observer subtracts full
    Coulomb friction (sum F_x_hat = -28.5 N, beyond F_dr_hat = 16 N); the body must stay
    at rest, never start against the wheels' direction. (The default creep band removes
    this phantom force, test_creep.py; without the band, plant.coulomb_creep_rad_s = 0,
    the rest rules alone must hold the body.)"""
    aligned = _creeping_log(1.5e-3)
    robot = Robot()
    robot = dataclasses.replace(
        robot, plant=dataclasses.replace(robot.plant, coulomb_creep_rad_s=0)
    )
    est = estimate(aligned, robot, Method.A, reference=reference_path)
    late = est.time_s > 0.5
    assert np.all(est.force_sum_n[late] < -20.0)  # the phantom force is there
    assert np.all(est.v_mps == 0.0) and not est.moving.any()
    assert np.all(est.x_m == 0.0)


# --- cause 1: parking while driving ---------------------------------------------------------


def test_fdr_hat_above_truth_does_not_park_a_driving_robot():
    """F_dr_hat 20 % above the truth: cruise force (= true F_dr) never exceeds it; V_hat
    is held, not parked, so B stays moving and VO brings F_dr_hat to the truth."""
    cols = simulated(scenario="paper", fdr_amplitude_n=0.0)
    aligned = aligned_from(cols)
    est = estimate(aligned, robot_with_fdr(19.2), Method.B)
    cruise = np.interp(est.time_s, cols["t"], cols["gt_v"]) > 0.05
    assert est.moving[cruise].all()
    assert np.all(np.abs(est.update_fdr_n[est.update_full][-3:] - 16.0) < 0.2)
    truth = truth_on_grid(est, aligned)["x_m"]
    assert np.sqrt(np.mean((est.x_m - truth) ** 2)) < 0.015  # measured 11 mm


def test_fdr_hat_above_truth_keeps_a_moving_without_vo():
    cols = simulated(scenario="paper", fdr_amplitude_n=0.0)
    est = estimate(aligned_from(cols), robot_with_fdr(19.2), Method.A)
    cruise = np.interp(est.time_s, cols["t"], cols["gt_v"]) > 0.05
    assert est.moving[cruise].mean() > 0.98  # measured 0.985 (the start of the first cruise)


@pytest.mark.parametrize("reference_path", [False, True])
@pytest.mark.parametrize("terrain", ["concrete", "alumina"])
def test_fdr_hat_above_truth_is_corrected_by_the_held_steps(terrain, reference_path):
    """F_dr_hat 1.2x the truth (16 N), VO every 2 s: V_hat falls to 0 and is held while the
    wheels drive, where (21) undershoots (19.2 -> 18.0 -> 16.6 N before the held-step
    bound). The held steps' eq. (2) at V = V_w brings the second update to the truth
    (measured 16.001 N on concrete, 15.999 N on alumina; the truth is constant)."""
    cols = simulated(
        scenario="paper", terrain=terrain, fdr_amplitude_n=0.0, vo_rate_hz=0.5, vo_noise_m=0.002
    )
    est = estimate(aligned_from(cols), robot_with_fdr(19.2), Method.B, reference=reference_path)
    fdr = est.update_fdr_n[est.update_full]
    assert abs(fdr[0] - 16.0) > 1.5  # the update after rest: nothing held yet
    assert abs(fdr[1] - 16.0) < 0.02
    assert np.all(np.abs(fdr[1:] - 16.0) < 0.25)  # measured 0.17 N at most (alumina)


@pytest.mark.parametrize("integrate", [integrate_fast, integrate_reference])
def test_held_steps_bound_fdr_hat_by_their_force(integrate):
    """Moving at 0.1 m/s with the wheels, 15 N of force against F_dr_hat = 19.2 N: V_hat
    decays to 0 in 0.73 s and is held; the pose at 1 s sets F_dr_hat to the held steps'
    force, 15 N (eq. (2) at V = V_w, dV_w = 0), where (21) alone gives 17.3 N."""
    result = integrate(_hand_problem(15.0, 0.1, [0, 999], fdr=19.2))
    np.testing.assert_array_equal(result.update_full, [True])
    assert result.update_fdr_n[0] == pytest.approx(15.0, abs=1e-9)


@pytest.mark.parametrize("integrate", [integrate_fast, integrate_reference])
def test_only_runs_of_held_steps_bound_fdr_hat(integrate):
    """As above, then from 0.8 s the force alternates 10 / 28.3 N every 6 steps (mean just
    below F_dr_hat): V_hat pops up and is held for a step or two at the 10 N ends. Such
    short runs select the low force; only the run of 71 held steps at 15 N counts (33 more
    held steps after 0.8 s; counting every one gives 14.82 N)."""
    p = _hand_problem(15.0, 0.1, [0, 999], fdr=19.2)
    k = np.arange(p.n)
    force = np.where(k < 800, 15.0, np.where((k // 6) % 2 == 0, 10.0, 28.3))
    result = integrate(dataclasses.replace(p, force_sum_n=force))
    np.testing.assert_array_equal(result.update_full, [True])
    assert np.count_nonzero(result.v_mps[800:] == 0.0) == 33
    assert result.update_fdr_n[0] == pytest.approx(15.0, abs=1e-9)


@pytest.mark.parametrize("integrate", [integrate_fast, integrate_reference])
def test_held_steps_right_after_a_start_do_not_bound_fdr_hat(integrate):
    """From rest, 15 N (above half of F_dr_hat = 19.2 N) for 0.5 s holds V_hat at 0 before
    it ever moved (at a start the observer's F_x_hat lags the torque: no evidence), then
    25 N drives it; VO agrees with x_hat. Only the update after rest acts (measured
    19.19 N); counting the start's held steps would give 15 N."""
    p = _hand_problem(15.0, 0.0, [0, 999], fdr=19.2)
    force = np.where(np.arange(p.n) < 500, 15.0, 25.0)
    x_hat = integrate(dataclasses.replace(p, force_sum_n=force, vo_index=p.vo_index[:1])).x_m
    vo_x = np.array([0.0, x_hat[999] + 1e-4])  # 0.1 mm behind: a small correction
    result = integrate(dataclasses.replace(p, force_sum_n=force, vo_x_m=vo_x))
    np.testing.assert_array_equal(result.update_full, [True])
    assert 19.0 < result.update_fdr_n[0] < 19.2


# --- cause 2: the interval that began at rest -----------------------------------------------


@pytest.mark.parametrize(
    ("fdr0", "after_rest", "after_three"),
    # measured: 18 -> 17.138 (0.6 s moving, bounded gain) -> 16.0019 after the paper's pair;
    # 14 -> 14.275 -> 14.892: from below, the traction bound holds V_hat at V_w, so dx
    # shows less of the F_dr error and the corrections are smaller.
    [(18.0, (17.05, 17.25), (15.99, 16.01)), (14.0, (14.2, 14.35), (14.8, 15.0))],
)
def test_interval_that_began_at_rest_corrects_fdr(fdr0, after_rest, after_three):
    """Noiseless VO every 1 s, start at rest at t = 1 s: the pose at 2 s corrects F_dr
    (V = 0 at the start of the motion is known), towards the truth (16 N)."""
    cols = simulated(scenario="paper", fdr_amplitude_n=0.0, vo_noise_m=0.0)
    est = estimate(aligned_from(cols), robot_with_fdr(fdr0), Method.B)
    np.testing.assert_allclose(est.update_time_s[:4], [1.0, 2.0, 3.0, 4.0])
    np.testing.assert_array_equal(est.update_full[:4], [False, True, True, True])
    assert after_rest[0] < est.update_fdr_n[1] < after_rest[1]
    assert after_three[0] < est.update_fdr_n[3] < after_three[1]


# --- cause 3: short, noisy VO intervals -----------------------------------------------------


def test_fdr_gain_bounded_for_short_noisy_intervals(monkeypatch):
    """VO every 0.5 s with 20 mm noise, F_dr_hat right, VO taken as exact (noise.vo_std_m
    1 um: the paper's full corrections): the bounded gain keeps F_dr_hat within 2.5 N (std
    0.91 N, 2.34 N at most, measured); eq. (21)'s full 1/T1^2 gain scatters it by 5.2 N.
    With the log's own VO noise (auto, iso.vo_shares) the noise moves F_dr_hat less still."""
    cols = simulated(scenario="paper", fdr_amplitude_n=0.0, vo_noise_m=0.02, vo_rate_hz=2.0, seed=5)
    aligned = aligned_from(cols)
    weighted = robot_with_fdr(16.0)
    robot = dataclasses.replace(weighted, noise=dataclasses.replace(weighted.noise, vo_std_m=1e-6))
    fast = estimate(aligned, robot, Method.B)
    fdr = fast.update_fdr_n[fast.update_full][2:]
    assert np.std(fdr) < 1.0 and np.max(np.abs(fdr - 16.0)) < 2.5
    auto = estimate(aligned, weighted, Method.B)
    assert np.max(np.abs(auto.update_fdr_n[auto.update_full][2:] - 16.0)) < 0.5 * np.std(fdr)
    monkeypatch.setattr(reference, "FDR_GAIN_INTERVAL_S", 0.0)
    loose = estimate(aligned, robot, Method.B, reference=True)
    assert np.std(loose.update_fdr_n[loose.update_full][2:]) > 5 * np.std(fdr)


# --- the traction sign, eq. (5) -------------------------------------------------------------


@pytest.mark.parametrize("reference_path", [False, True])
def test_traction_sign_bounds_v_hat_by_the_wheels(reference_path):
    """F_dr_hat 4 N low: without the bound V_hat outruns the wheels under a pushing force
    (A's position 4 m off by the end); with it V_hat <= V_w + still while the wheels drive
    (|V_w| > epsilon), and A ends within wheel odometry's error."""
    cols = simulated(scenario="paper", fdr_amplitude_n=0.0)
    aligned = aligned_from(cols)
    est = estimate(aligned, robot_with_fdr(12.0), Method.A, reference=reference_path)
    wheel, force, v = est.v_wo_mps, est.force_sum_n, est.v_mps
    still = observe(aligned, Robot())[0].still_mps
    drives = est.moving & (wheel > 0.01) & (force >= 0.5 * 12.0)
    assert np.all(v[drives] <= wheel[drives] + still * (1 + 1e-9))
    assert np.count_nonzero(np.isclose(v[drives], wheel[drives] + still, rtol=0, atol=1e-12)) > 1000
    truth = truth_on_grid(est, aligned)["x_m"]
    assert 0 < est.x_m[-1] - truth[-1] <= est.x_wo_m[-1] - truth[-1]


@pytest.mark.parametrize("integrate", [integrate_fast, integrate_reference])
def test_a_forward_force_cannot_drive_the_body_against_turning_wheels(integrate):
    """Eq. (5): a force in the direction of motion needs V_w > V. Body at +0.5 m/s, wheels
    turning backwards at 0.3 m/s, +20 N (a torque sign that disagrees with the wheels, as a
    real log's current did while reversing): the bound stops V_hat at once and it stays at
    rest (the force does not push in the wheels' direction). Without the bound (the paper's
    model, tune-fdr) V_hat grows to about 0.63 m/s; before the bound covered wheels turning
    against s, B on that real log reached +3.2 m/s while the wheels turned at -1 m/s."""
    hand = _hand_problem(20.0, 0.5, [0])
    back = dataclasses.replace(
        hand,
        omega_l_rad_s=-hand.omega_l_rad_s * 3,
        omega_r_rad_s=-hand.omega_r_rad_s * 3,
        wheel_speed_mps=-hand.wheel_speed_mps * 3,
    )
    bounded = integrate(back)
    assert np.all(bounded.v_mps[1:] == 0.0) and not bounded.moving[1:].any()
    free = integrate(dataclasses.replace(back, traction_bound=False))
    assert free.v_mps[-1] == pytest.approx(0.5 + (20.0 - 16.0) * 0.999 / 30.6, rel=1e-3)


@pytest.mark.parametrize("integrate", [integrate_fast, integrate_reference])
def test_traction_sign_bounds_v_hat_by_wheels_creeping_below_epsilon(integrate):
    """Wheels creeping at 2 mm/s (below eq. (4)'s epsilon = 10 mm/s, above the still
    threshold), 17 N against F_dr_hat = 16 N, V_hat at 0.04 m/s: the bound holds V_hat at
    V_w + still from the first step (the robot of bench run own-long-con-5s-3mm coasted at
    0.04 m/s past wheels creeping to a stop, 40 mm in a second, while the bound began at
    epsilon)."""
    hand = _hand_problem(17.0, 0.04, [0])
    creep = dataclasses.replace(
        hand,
        omega_l_rad_s=hand.omega_l_rad_s * 0.02,
        omega_r_rad_s=hand.omega_r_rad_s * 0.02,
        wheel_speed_mps=hand.wheel_speed_mps * 0.02,
    )
    result = integrate(creep)
    np.testing.assert_allclose(result.v_mps[1:], 0.002 + creep.still_mps, rtol=1e-12)
    assert result.moving.all()


# --- the still threshold ---------------------------------------------------------------------


def test_still_threshold_is_one_quantum_per_filter_tau():
    assert still_speed_mps(Q14, 0.01, C) == pytest.approx(6.1854e-5, rel=1e-4)  # by hand
    ramp = np.floor(np.linspace(0, 0.5, 4000) / Q14) * Q14  # slow: steps of 0 or 1 count
    assert encoder_quantum_rad((ramp, ramp), 0.0) == pytest.approx(Q14, rel=1e-12)
    assert encoder_quantum_rad((ramp,), 2 * np.pi / 4096) == 2 * np.pi / 4096
    assert encoder_quantum_rad((np.zeros(100),), 0.0) == QUANTUM_FLOOR_RAD
    noisy = ramp + 1e-9 * np.sin(np.arange(ramp.size))  # logged float rounding is no count
    assert encoder_quantum_rad((noisy,), 0.0) == pytest.approx(Q14, rel=1e-4)


def test_still_threshold_separates_count_jitter_from_turning():
    """One count back and forth never counts as turning; two counts per tau do."""
    still = still_speed_mps(Q14, 0.01, C)
    t = np.arange(3000) * 1e-3
    jitter = np.where((np.arange(t.size) // 37) % 2 == 1, Q14, 0.0)
    slow = np.floor(2 * Q14 / 0.01 * t / Q14) * Q14
    zero = np.zeros_like(t)
    robot = Robot()
    jit = driving_force(zero, jitter, 1e-3, 0.01, robot.plant, still)
    turn = driving_force(zero, slow, 1e-3, 0.01, robot.plant, still)
    assert np.max(np.abs(jit.wheel_speed_mps)) > 0.8 * still  # close, but below
    assert np.all(np.abs(jit.wheel_speed_mps) <= still)
    assert np.mean(np.abs(turn.wheel_speed_mps[1000:]) > still) > 0.9


def test_observer_takes_the_quantum_from_counts_per_rev():
    robot = Robot()
    robot = robot.__class__(
        plant=robot.plant,
        estimator=robot.estimator,
        log=robot.log.__class__(encoder_input="counts", counts_per_rev=1024.0),
    )
    aligned = _creeping_log(1e-3, 0.2)
    left, right = observe(aligned, robot)
    assert left.still_mps == pytest.approx(C * 2 * np.pi / 1024 / 0.01, rel=1e-12)
    left, _ = observe(aligned, Robot())
    assert left.still_mps == pytest.approx(C * Q14 / 0.01, rel=1e-9)


# --- the estimator's constants, each pinned by a behaviour ---------------------------------


def _hand_problem(force_n: float, v0: float, vo_steps: list[int], fdr: float = 16.0):
    """1000 steps of constant force, wheels at 0.1 m/s, VO poses after the given steps."""
    n, dt = 1000, 1e-3
    omega = np.full(n, 0.1 / C)
    k = np.array(vo_steps, dtype=np.int64)
    return MotionProblem(
        dt_s=dt,
        mass_kg=30.6,
        epsilon_mps=0.01,
        r_over_g_m=C,
        gamma_1=0.5,
        gamma_2=0.5,
        force_sum_n=np.full(n, force_n),
        omega_l_rad_s=omega,
        omega_r_rad_s=omega,
        omega_dot_l_rad_s2=np.zeros(n),
        omega_dot_r_rad_s2=np.zeros(n),
        start_index=0,
        v0_mps=v0,
        x0_m=0.0,
        fdr0_n=fdr,
        vo_index=k,
        vo_weight=np.ones(k.size),
        vo_time_s=k * dt,
        vo_x_m=k * dt * 0.1,
        wheel_speed_mps=np.full(n, 0.1),
        still_mps=6.2e-5,
    )


@pytest.mark.parametrize("integrate", [integrate_fast, integrate_reference])
def test_min_update_steps_gates_the_update(integrate):
    """Intervals of 9 and 10 steps: MIN_UPDATE_STEPS = 10 corrects V, F_dr after the second."""
    result = integrate(_hand_problem(17.0, 0.1, [100, 109, 119, 200]))
    np.testing.assert_array_equal(result.update_full, [False, True, True])


@pytest.mark.parametrize("integrate", [integrate_fast, integrate_reference])
@pytest.mark.parametrize(("force_n", "starts"), [(7.9, False), (8.1, True)])
def test_start_force_share_gates_leaving_rest(integrate, force_n, starts):
    """At rest with the wheels turning: leaves rest at >= half of F_dr_hat (16 N), in the
    wheels' direction; below, stays at rest."""
    result = integrate(_hand_problem(force_n, 0.0, [0, 500]))
    assert result.moving[1:].all() == starts and result.moving.any() == starts
    assert np.all(result.v_mps == 0.0)  # below F_dr_hat: held at 0, never negative


def test_vo_weight_interpolates_at_the_pose_time():
    t = np.arange(100) * 1e-3
    ramp = np.linspace(0.0, 1.0, t.size)
    vo = VoTrack(np.array([0.0103, 0.0507, 0.0900]), np.zeros(3), np.zeros(3), np.zeros(3))
    aligned = Aligned("w", t, 1e-3, ramp, ramp, ramp, ramp, vo)
    p = build_problem(aligned, Robot(), Method.B)
    np.testing.assert_array_equal(p.vo_index, [11, 51, 90])
    np.testing.assert_allclose(p.vo_weight, [0.3, 0.7, 1.0], atol=1e-9)


# --- slip ratios and F_x_hat against the simulator's truth ---------------------------------

# (window s, slip max error, force-sum RMS error N): 1.5x the measured 0.0086/0.107,
# 0.0150/0.214, 0.0019/0.025, 0.0935/0.831 (true mean F_dr, no VO).
PHASES = {
    "cruise at 0.1 m/s": ((3.0, 5.9), 0.013, 0.16),
    "acceleration after the step": ((6.05, 7.0), 0.023, 0.32),
    "cruise at 0.3 m/s": ((9.0, 10.9), 0.003, 0.04),
    "deceleration (braking slip)": ((11.03, 11.12), 0.14, 1.25),
}


@pytest.mark.parametrize("reference_path", [False, True])
@pytest.mark.parametrize("phase", list(PHASES))
def test_slip_ratio_and_force_match_simulator_truth(phase, reference_path):
    """Truth: gt_slip_l/r, and sum F_x = gt_fdr + M dV/dt while the body moves (eq. 2)."""
    (a, b), slip_tol, force_tol = PHASES[phase]
    cols = simulated(scenario="paper", fdr_amplitude_n=0.0)
    est = estimate(aligned_from(cols), robot_with_fdr(16.0), Method.A, reference=reference_path)
    t = est.time_s
    window = (t >= a) & (t < b)
    v_true = np.interp(t, cols["t"], cols["gt_v"])
    force_true = np.interp(t, cols["t"], cols["gt_fdr"]) + 30.6 * np.gradient(v_true, t)
    for side in ("l", "r"):
        slip_true = np.interp(t, cols["t"], cols[f"gt_slip_{side}"])[window]
        assert np.max(np.abs(getattr(est, f"slip_{side}")[window] - slip_true)) < slip_tol
    error = (est.force_sum_n - force_true)[window]
    assert np.sqrt(np.mean(error**2)) < force_tol
