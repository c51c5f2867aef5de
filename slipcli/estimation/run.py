"""`estimate(aligned, robot, method)`: Estimation A or B on aligned arrays (Fig. 5).

A: driving-force observer + slip ratio estimator with a constant F_dr_hat.
B: A plus the instantaneous speed observer fed by VO poses at their actual times.
Wheel odometry (x_wo = (r/G) mean angle) is computed alongside as the baseline.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np

from slipcli.data import Aligned
from slipcli.errors import LogFormatError, NoVoError
from slipcli.estimation.dfo import driving_force
from slipcli.estimation.sre import (
    MotionProblem,
    MotionResult,
    integrate_fast,
    integrate_reference,
    slip_ratio,
)
from slipcli.robot import Robot


class Method(str, enum.Enum):
    A = "A"
    B = "B"


@dataclass(frozen=True)
class Estimate:
    """Estimator outputs on the aligned time base, plus the wheel-odometry baseline."""

    method: Method
    time_s: np.ndarray
    x_m: np.ndarray
    v_mps: np.ndarray
    slip_l: np.ndarray
    slip_r: np.ndarray
    fdr_n: np.ndarray
    moving: np.ndarray
    x_wo_m: np.ndarray
    v_wo_mps: np.ndarray
    force_sum_n: np.ndarray
    start_index: int
    update_time_s: np.ndarray
    update_dx_m: np.ndarray
    update_fdr_n: np.ndarray
    update_full: np.ndarray
    fdr0_n: float


def default_method(aligned: Aligned) -> Method:
    """B when the log has VO poses, else A."""
    return Method.B if aligned.vo is not None and aligned.vo.time_s.size >= 2 else Method.A


def _start(v_wo: np.ndarray, robot: Robot, source: str) -> tuple[int, float]:
    est = robot.estimator
    mode = est.start
    if mode == "auto":
        mode = "rest" if abs(v_wo[0]) < est.epsilon_mps else "moving"
    if mode == "rest":
        return 0, 0.0
    if mode == "moving":
        return 0, float(v_wo[0])
    reached = np.flatnonzero(np.abs(v_wo) >= est.start_wheel_speed_mps)
    if reached.size == 0:
        raise LogFormatError(
            f"{source}: wheel speed never reaches estimator.start_wheel_speed_mps ="
            f" {est.start_wheel_speed_mps:g} m/s (max {np.max(np.abs(v_wo)):.3g} m/s)"
        )
    k0 = int(reached[0])
    return k0, float(v_wo[k0])


def build_problem(
    aligned: Aligned, robot: Robot, method: Method
) -> tuple[MotionProblem, dict[str, np.ndarray]]:
    """Run the observer (Fig. 4) and set up the integration; also returns WO and wheel speeds."""
    plant, est = robot.plant, robot.estimator
    dt, tau = aligned.dt_s, est.filter_tau_s
    left = driving_force(aligned.torque_l_nm, aligned.angle_l_rad, dt, tau, plant)
    right = driving_force(aligned.torque_r_nm, aligned.angle_r_rad, dt, tau, plant)
    c = plant.r_over_g_m
    v_w_l, v_w_r = left.wheel_speed_mps(plant), right.wheel_speed_mps(plant)
    v_wo = 0.5 * (v_w_l + v_w_r)
    mean_angle = 0.5 * (aligned.angle_l_rad + aligned.angle_r_rad)
    x_wo = c * (mean_angle - mean_angle[0])
    k0, v0 = _start(v_wo, robot, aligned.source)
    t = aligned.time_s
    empty_i, empty_f = np.zeros(0, dtype=np.int64), np.zeros(0)
    vo_index, vo_weight, vo_time, vo_x = empty_i, empty_f, empty_f, empty_f
    if method is Method.B:
        vo = aligned.vo
        if vo is None or vo.time_s.size < 2:
            raise NoVoError(
                f"{aligned.source}: method B needs VO poses and the log has"
                f" {0 if vo is None else vo.time_s.size}; use --method A"
            )
        along = vo.along_track_m()
        keep = (vo.time_s >= t[k0]) & (vo.time_s <= t[-1])
        vo_time, vo_x = vo.time_s[keep], along[keep]
        if vo_time.size < 2:
            raise LogFormatError(
                f"{aligned.source}: fewer than 2 VO poses inside the estimated span"
                f" {t[k0]:.6g}..{t[-1]:.6g} s; use --method A"
            )
        vo_x = vo_x - vo_x[0]
        vo_index = np.searchsorted(t, vo_time, side="left").astype(np.int64)
        vo_weight = np.where(vo_index > 0, (vo_time - t[np.maximum(vo_index - 1, 0)]) / dt, 1.0)
    problem = MotionProblem(
        dt_s=dt,
        mass_kg=plant.mass_kg,
        epsilon_mps=est.epsilon_mps,
        r_over_g_m=c,
        gamma_1=est.gamma_1,
        gamma_2=est.gamma_2,
        force_sum_n=left.force_n + right.force_n,
        omega_l_rad_s=left.omega_rad_s,
        omega_r_rad_s=right.omega_rad_s,
        omega_dot_l_rad_s2=left.omega_dot_rad_s2,
        omega_dot_r_rad_s2=right.omega_dot_rad_s2,
        start_index=k0,
        v0_mps=v0,
        x0_m=float(x_wo[k0]),
        fdr0_n=plant.driving_resistance_n,
        fdr_speed_ns_per_m=plant.driving_resistance_speed_ns_per_m,
        vo_index=vo_index,
        vo_weight=vo_weight,
        vo_time_s=vo_time,
        vo_x_m=vo_x,
    )
    return problem, {"v_w_l": v_w_l, "v_w_r": v_w_r, "v_wo": v_wo, "x_wo": x_wo}


def estimate(
    aligned: Aligned, robot: Robot, method: Method | None = None, *, reference: bool = False
) -> Estimate:
    """Run Estimation A or B (default: B when the log has VO). `reference` uses the slow loop."""
    method = default_method(aligned) if method is None else Method(method)
    problem, wo = build_problem(aligned, robot, method)
    result: MotionResult = (integrate_reference if reference else integrate_fast)(problem)
    k0 = problem.start_index
    v, x, fdr = result.v_mps.copy(), result.x_m.copy(), result.fdr_n.copy()
    # Before the estimator starts (start = wheel_speed), report wheel odometry.
    v[:k0], x[:k0], fdr[:k0] = wo["v_wo"][:k0], wo["x_wo"][:k0], problem.fdr0_n
    eps = robot.estimator.epsilon_mps
    return Estimate(
        method=method,
        time_s=aligned.time_s,
        x_m=x,
        v_mps=v,
        slip_l=slip_ratio(wo["v_w_l"], v, eps),
        slip_r=slip_ratio(wo["v_w_r"], v, eps),
        fdr_n=fdr,
        moving=result.moving,
        x_wo_m=wo["x_wo"],
        v_wo_mps=wo["v_wo"],
        force_sum_n=problem.force_sum_n,
        start_index=k0,
        update_time_s=result.update_time_s,
        update_dx_m=result.update_dx_m,
        update_fdr_n=result.update_fdr_n,
        update_full=result.update_full,
        fdr0_n=problem.fdr0_n,
    )
