"""The start of motion (issue 13): the observer's friction term in the phase of LPF[T].

A torque step from rest (the `long` scenario's step starts, seeds 870/871: the speed
reference jumps at 1 s, the torque saturates at 0.3 N m) with a constant F_dr, Estimation A
at the true F_dr. With the friction term unfiltered (Fig. 4 as drawn) sum F_x_hat's integral
lagged the true impulse by tau (T G/r - friction share) per wheel, 0.30 N s on seed 805: A
left rest 6-8 ms after the body and V_hat stayed 6.8-7.5 mm/s low for the whole drive.
Filtered like every other term, F_x_hat = LPF[F_x] and the integral lags by tau sum F_x
only, which is tau F_dr at cruise (dfo.py)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from conftest import aligned_from, simulated

from slipcli.estimation.run import Method, build_problem
from slipcli.estimation.sre import integrate_fast
from slipcli.robot import Robot, with_overrides

V0_MPS = 2e-4  # the simulator's body sign smoothing, tanh(V / V0)


def _step_start(seed: int):
    fdr = float(np.random.default_rng(seed).uniform(8, 24))
    cols = simulated(scenario="long", seed=seed, duration_s=40.0, fdr_n=fdr, fdr_amplitude_n=0.0)
    aligned = aligned_from(cols)
    robot = with_overrides(Robot(), driving_resistance_n=fdr)
    problem = dataclasses.replace(build_problem(aligned, robot, Method.A), traction_bound=False)
    return cols, aligned, fdr, problem


@pytest.mark.parametrize("seed", [870, 871])
def test_estimation_a_leaves_rest_with_the_body_and_keeps_its_speed(seed):
    cols, aligned, fdr, problem = _step_start(seed)
    out = integrate_fast(problem)
    t, dt = aligned.time_s, aligned.dt_s
    gt_v = cols["gt_v"]
    body = int(np.flatnonzero(np.abs(gt_v) > 1e-3)[0])
    assert 0.99 < t[body] < 1.01  # the step start at 1 s
    left = int(np.flatnonzero(out.moving)[0])
    assert abs(left - body) * dt <= 2e-3  # unfiltered friction: 6-7 ms late
    later = body + int(1.5 / dt)  # cruising, 1.5 s after the start
    assert np.all(np.abs(gt_v[body:later]) > 1e-3)
    # the lag left is that of the resistance's own switch-on, at most tau F_dr / M (3 mm/s)
    bound = aligned.filter_tau_s * fdr / problem.mass_kg
    assert abs(out.v_mps[later] - gt_v[later]) < bound  # unfiltered: 6.8-7.5 mm/s


def test_observer_impulse_lags_by_tau_times_the_traction_force_only():
    """sum F_x_hat's integral from rest to cruise against the simulator's impulse
    M V + integral of F_dr tanh(V / V0): LPF[F_x] lags it by tau F_x = tau F_dr at cruise
    (0.09 N s); with the friction term unfiltered 0.33 N s (tau (sum T G/r - ...))."""
    cols, aligned, fdr, problem = _step_start(870)
    dt, tau, mass = aligned.dt_s, aligned.filter_tau_s, problem.mass_kg
    gt_v = cols["gt_v"]
    k0, k1 = int(0.9 / dt), int(3.0 / dt)  # from rest to 2 s into the drive
    resistance = cols["gt_fdr"] * np.tanh(gt_v / V0_MPS)
    true_impulse = mass * gt_v[k1] + np.sum(resistance[k0:k1]) * dt
    estimated = np.sum(problem.force_sum_n[k0:k1]) * dt
    assert np.all(np.abs(gt_v[int(2.5 / dt) : k1]) > 0.05)
    assert 0.0 <= true_impulse - estimated <= tau * fdr * 1.1


def _cruise_errors_mps(cols, problem) -> np.ndarray:
    """V_hat - V 1.5 s after each start of the simulated body that is still moving then."""
    out = integrate_fast(problem)
    t = cols["t"]
    moving = np.abs(cols["gt_v"]) > 1e-3
    starts = np.flatnonzero(moving[1:] & ~moving[:-1]) + 1
    later = starts + int(1.5 / (t[1] - t[0]))
    ok = [k for k, j in zip(starts, later, strict=True) if j < t.size and moving[k:j].all()]
    j = np.array(ok) + int(1.5 / (t[1] - t[0]))
    return out.v_mps[j] - cols["gt_v"][j]


def test_resistance_in_the_observers_phase_keeps_v_hat_at_cruise():
    """Five stop_and_go ramps from rest on alumina, constant 14 N, A at the true F_dr (bound
    off): with the resistance through the observer's low-pass (MotionProblem.lag_s, sre.py)
    V_hat is within 0.75 mm/s of V 1.5 s into each drive (measured 0.23-0.64); with s F_dr_hat
    unfiltered (lag_s = 0) it is 0.82-1.01 mm/s off on every one."""
    cols = simulated(scenario="stop_and_go", seed=3, fdr_n=14.0, fdr_amplitude_n=0.0)
    robot = with_overrides(Robot(), driving_resistance_n=14.0)
    problem = dataclasses.replace(
        build_problem(aligned_from(cols), robot, Method.A), traction_bound=False
    )
    assert problem.lag_s == pytest.approx(0.01)
    phased = _cruise_errors_mps(cols, problem)
    unfiltered = _cruise_errors_mps(cols, dataclasses.replace(problem, lag_s=0.0))
    assert phased.size == unfiltered.size == 5
    assert np.max(np.abs(phased)) < 0.75e-3
    assert np.min(np.abs(unfiltered)) > 0.8e-3
