"""The literal per-sample reference of the estimator (paper Secs. III-IV), for tests only.

It shares no code with the production path (sre.py, iso.py): every equation is written
out here again, so a wrong formula or constant in one shows up as a disagreement.

Per wheel i it carries lambda_hat^i and its mode, as eq. (16) does:

- mode by eq. (4): acceleration when |V_w^i| >= |V_hat^i| (the denominator is V_w), else
  deceleration (the denominator is V_hat); on a change of mode, or after V_hat was set
  from outside (start, rest, an update, a velocity-form step), lambda_hat^i is taken
  from V_hat^i by eq. (4) in the new mode (eq. (23) "using (4)");
- acceleration, eq. (7): lam' = (1 - lam) a - b, with a = omega_dot / omega and
  b = (sum F_x_hat - s F_dr_hat) / (M (r/G) omega); the trapezoid (16) is linear in lam;
  V_hat^i by eq. (10);
- deceleration, eq. (12): lam' = (1 + lam) a - (1 + lam)^2 b; the trapezoid (16) is a
  quadratic in y = 1 + lam[k], solved for the root that tends to the explicit value as
  b -> 0; V_hat^i by eq. (15);
- where eq. (4)'s denominator would be epsilon (any speed at or below epsilon), a wheel
  turns against the motion, or F_dr depends on speed (b != 0, not in the paper), lambda
  is singular or undefined: that wheel steps M dV/dt = sum F_x_hat - s F_dr by (16).

V_hat is the mean over the wheels, bounded by the traction sign (eq. (5)) unless the
problem's `traction_bound` is off, x_hat follows eq. (17). The rest rules and the VO
updates (eqs. 20-24, with the bounded F_dr gain, the update after rest, the bound of
F_dr_hat by the held steps' eq. (2) at V = V_w and the VO noise weights of x_hat's reset
and of the mismatch the observer takes) are those documented in sre.py and iso.py,
written out again below.
"""

from __future__ import annotations

import math

import numpy as np

from slipcli.estimation.sre import MotionProblem, MotionResult

# The production constants, restated: tests mutate the production ones and expect a failure.
MIN_UPDATE_STEPS = 10
START_FORCE_SHARE = 0.5
FDR_GAIN_INTERVAL_S = 1.0
NOISE_WINDOW = 10
ACCELERATION, DECELERATION, UNSET = 1, -1, 0


def slip_at(v_w: float, v: float, epsilon: float) -> float:
    """Eq. (4) for one sample, sign-symmetric: positive when the wheel outruns the body;
    the direction is that of V, else of V_w when the body is still.

    v_w: the wheel's surface speed V_w [m/s]; v: the body speed V [m/s]; epsilon: the
    smallest denominator [m/s]. Returns lambda [-].
    """
    if v > 0:
        direction = 1.0
    elif v < 0:
        direction = -1.0
    else:
        direction = 1.0 if v_w >= 0 else -1.0
    return direction * (v_w - v) / max(abs(v_w), abs(v), epsilon)


def _lambda_from_v(mode: int, v_w: float, v: float) -> float:
    """Eq. (4) without the epsilon (both speeds are above it): lambda in the given mode."""
    return (v_w - v) / v_w if mode == ACCELERATION else (v_w - v) / v


def _wheel_step(
    lam: float, mode: int, k: int, v_i: float, p: MotionProblem, omega, omega_dot, s: int, fdr
) -> tuple[float, float, int] | None:
    """One wheel's (lambda_hat[k], V_hat^i[k], mode) by (16) of (7) or (12); None where
    the lambda form cannot be used this step (eq. (4) at epsilon, or a negative root)."""
    c, m, h, eps = p.r_over_g_m, p.mass_kg, p.dt_s / 2, p.epsilon_mps
    v_w_prev, v_w = c * omega[k - 1], c * omega[k]
    if not (s * v_w_prev > eps and s * v_w > eps and s * v_i > eps):
        return None
    new_mode = ACCELERATION if abs(v_w_prev) >= abs(v_i) else DECELERATION
    if new_mode != mode:
        lam = _lambda_from_v(new_mode, v_w_prev, v_i)
    a_prev = omega_dot[k - 1] / omega[k - 1]
    a = omega_dot[k] / omega[k]
    b_prev = (p.force_sum_n[k - 1] - s * fdr) / (m * c * omega[k - 1])
    b = (p.force_sum_n[k] - s * fdr) / (m * c * omega[k])
    if new_mode == ACCELERATION:
        # lam[k] = lam[k-1] + h ((1 - lam[k]) a[k] - b[k] + (1 - lam[k-1]) a[k-1] - b[k-1])
        lam_new = (lam + h * (a - b + (1 - lam) * a_prev - b_prev)) / (1 + h * a)
        return lam_new, (1 - lam_new) * v_w, new_mode  # eq. (10)
    # y = 1 + lam[k]:  h b y^2 + (1 - h a) y - (1 + lam + h ((1+lam) a' - (1+lam)^2 b')) = 0
    rhs = 1 + lam + h * ((1 + lam) * a_prev - (1 + lam) ** 2 * b_prev)
    lin = 1 - h * a
    disc = lin * lin + 4 * h * b * rhs
    if disc < 0 or lin + math.sqrt(disc) == 0:
        return None
    y = 2 * rhs / (lin + math.sqrt(disc))
    if y <= 0:
        return None
    lam_new = y - 1
    return lam_new, v_w / (1 + lam_new), new_mode  # eq. (15)


def _observer_update(
    dx: float, v: float, fdr: float, t1: float, m: float, g1: float, g2: float, s: int
) -> tuple[float, float]:
    """Eqs. (20)-(23) after an interval of T1 = t1 spent moving: (V_hat[m+1,0], F_dr_hat[m+1])."""
    d_v = g1 * dx / t1  # eq. (20)
    d_f = -s * 2 * m * g2 * dx / max(t1, FDR_GAIN_INTERVAL_S) ** 2  # eq. (21), bounded gain
    return v - d_v + s * t1 / m * d_f, max(fdr - d_f, 0.0)  # eqs. (23) sign corrected, (22)


def integrate_reference(p: MotionProblem) -> MotionResult:
    """Literal per-sample loop over the paper's discrete equations (slow; for tests), on the
    problem `p` (sre.MotionProblem).
    """
    inputs = (p.omega_l_rad_s, p.omega_r_rad_s, p.omega_dot_l_rad_s2, p.omega_dot_r_rad_s2)
    if any(a is None for a in inputs):
        raise ValueError("integrate_reference needs the reference observer's omega, omega_dot")
    n, dt, h, m = p.n, p.dt_s, p.dt_s / 2, p.mass_kg
    force, b_v = p.force_sum_n, p.fdr_speed_ns_per_m
    wheel = p.wheel_speed()
    omegas = (p.omega_l_rad_s, p.omega_r_rad_s)
    omega_dots = (p.omega_dot_l_rad_s2, p.omega_dot_r_rad_s2)
    v_out, x_out, fdr_out = np.zeros(n), np.zeros(n), np.zeros(n)
    moving = np.zeros(n, dtype=bool)
    rows: list[tuple[float, float, float, bool]] = []
    k0 = p.start_index
    v, x, fdr = float(p.v0_mps), float(p.x0_m), float(p.fdr0_n)
    s = 1 if v > 0 else (-1 if v < 0 else 0)
    v_i, lam, mode = [v, v], [0.0, 0.0], [UNSET, UNSET]
    anchored, offset, last_time = False, 0.0, 0.0
    rest_at_pose, stopped, k_zero = s == 0, False, k0
    held_impulse, held_count = 0.0, 0  # steps held at V_hat = 0 after free motion (iso.py)
    run_impulse, run_count = 0.0, 0  # the current run of held steps (counts from 10 steps)
    was_free = s != 0  # V_hat > 0 in s at some step since the body left rest
    vo_var = np.zeros(p.vo_index.size) if p.vo_std_m is None else np.asarray(p.vo_std_m) ** 2
    left_in_x, var_before = 0.0, 0.0  # x_hat - x_VO after the last pose, its VO variance
    dx_squares: list[float] = []  # the last NOISE_WINDOW poses' dx^2 and mismatch^2
    mismatch_squares: list[float] = []
    moved_in = False  # V_hat off 0 at some step since the last pose
    j = 0
    while j < p.vo_index.size and p.vo_index[j] < k0:
        j += 1
    for k in range(k0, n):
        v_prev, x_prev = v, x
        held_now = False
        if k > k0:
            drive = h * (force[k] + force[k - 1])
            if wheel[k] > p.still_mps:
                d = 1
            elif wheel[k] < -p.still_mps:
                d = -1
            else:
                d = 0
            pushes = d != 0 and d * drive >= START_FORCE_SHARE * fdr * dt
            if s == 0:
                v = 0.0
                if pushes:
                    s = d
                    # M (V[k] - 0) = drive - s F_dr dt - h b V[k], not below 0
                    v = d * max(d * drive - fdr * dt, 0.0) / (m + h * b_v)
                v_i, mode = [v, v], [UNSET, UNSET]
            else:
                for i in (0, 1):
                    step = None
                    if b_v == 0.0:
                        step = _wheel_step(
                            lam[i], mode[i], k, v_i[i], p, omegas[i], omega_dots[i], s, fdr
                        )
                    if step is None:
                        # M (V[k] - V[k-1]) = drive - s dt F_dr - h b (V[k] + V[k-1])
                        v_i[i] = (m * v_i[i] - h * b_v * v_i[i] + drive - s * dt * fdr) / (
                            m + h * b_v
                        )
                        mode[i] = UNSET
                    else:
                        lam[i], v_i[i], mode[i] = step
                v = (v_i[0] + v_i[1]) / 2
                # eq. (5): while the force drives in s and the wheels turn, V_hat may not
                # outrun them (but by their resolution); wheels turning against s then stop it
                outruns = s * (v - wheel[k]) > p.still_mps
                forward = s * drive >= START_FORCE_SHARE * fdr * dt
                bounded = p.traction_bound and d != 0 and forward
                if bounded and outruns:
                    v = float(wheel[k] + s * p.still_mps)
                    v_i, mode = [v, v], [UNSET, UNSET]
                if s * v <= 0.0:
                    v = 0.0
                    if not (pushes and d == s):
                        s, stopped, was_free = 0, True, False
                    elif was_free and abs(float(wheel[k])) > p.epsilon_mps:
                        # eq. (2) with the body at the wheels' speed V_w while held:
                        # M (V_w[k] - V_w[k-1]) = drive - s dt (F_dr + b |V_w[k]|)
                        dvw = float(wheel[k] - wheel[k - 1])
                        run_impulse += s * (drive - m * dvw) - dt * b_v * abs(float(wheel[k]))
                        run_count += 1
                        held_now = True
                    v_i, mode = [0.0, 0.0], [UNSET, UNSET]
                else:
                    was_free = True
            x = x_prev + h * (v + v_prev)  # eq. (17)
            moved_in = moved_in or s != 0
            if v == 0.0:
                k_zero = k
        pose_now = j < p.vo_index.size and p.vo_index[j] == k
        if run_count > 0 and (pose_now or not held_now):  # a run of held steps ends here
            if run_count >= MIN_UPDATE_STEPS:
                held_impulse += run_impulse
                held_count += run_count
            run_impulse, run_count = 0.0, 0
        while j < p.vo_index.size and p.vo_index[j] == k:
            w = float(p.vo_weight[j])
            x_at = x if w >= 1.0 else x_prev + w * (x - x_prev)
            t_vo = float(p.vo_time_s[j])
            if not anchored:
                offset, anchored = x_at - float(p.vo_x_m[j]), True
                var_before = float(vo_var[j])
            else:
                dx = x_at - (float(p.vo_x_m[j]) + offset)  # x_hat[m,K] - x_VO[m+1]
                # the interval's own mismatch: x_hat's displacement since the last pose less VO's
                mismatch = dx - left_in_x
                var_now = float(vo_var[j])
                dx_squares = (dx_squares + [dx * dx])[-NOISE_WINDOW:]
                mismatch_squares = (mismatch_squares + [mismatch * mismatch])[-NOISE_WINDOW:]
                n_win = len(dx_squares)
                c_dx = sum(dx_squares) / n_win
                c_mis = sum(mismatch_squares) / n_win
                t1 = t_vo - last_time
                t_mov = (k - 1 - k_zero + w) * dt  # since V_hat was last 0, at t[k_zero]
                if moved_in:  # a prior worth one pose: R + the model's error P_0 (iso.py)
                    t_model = t_mov if rest_at_pose else t1
                    p_0 = (fdr * t_model**2 / (2 * m)) ** 2  # F_dr_hat off by all of itself
                    c_dx = (var_now + p_0 + n_win * c_dx) / (n_win + 1)
                    c_mis = (var_now + var_before + p_0 + n_win * c_mis) / (n_win + 1)
                # covariance matching: C_dx = P + R, so P / (P + R) = 1 - R / C_dx
                k_x = max(0.0, 1.0 - var_now / c_dx) if c_dx > 0 else 1.0
                k_d = max(0.0, 1.0 - (var_now + var_before) / c_mis) if c_mis > 0 else 1.0
                used = k_d * mismatch  # the model's share of the mismatch, for (20)-(23)
                full = False
                if s != 0 and not stopped and not rest_at_pose and t1 >= MIN_UPDATE_STEPS * dt:
                    v, fdr = _observer_update(used, v, fdr, t1, m, p.gamma_1, p.gamma_2, s)
                    full = True
                elif s != 0 and not stopped and rest_at_pose and t_mov >= MIN_UPDATE_STEPS * dt:
                    d_f = -s * 2 * m * used / max(t_mov, FDR_GAIN_INTERVAL_S) ** 2  # (21), dV = 0
                    fdr = max(fdr - d_f, 0.0)  # eq. (22)
                    v = v + s * t_mov / m * d_f  # eq. (23) with dV = 0
                    full = True
                if full:
                    if s * v <= 0.0:
                        v, s, was_free = 0.0, 0, False
                    v_i, mode = [v, v], [UNSET, UNSET]  # lambda_hat[m+1,0] from (23) by (4)
                    if held_count > 0:  # F_dr_hat[m+1] <= the held steps' resistance
                        fdr = min(fdr, held_impulse / (held_count * dt))
                rows.append((t_vo, dx, fdr, full))
                x = x - k_x * dx  # eq. (24), weighted by VO's noise
                left_in_x, var_before = (1.0 - k_x) * dx, var_now
            last_time, rest_at_pose, stopped = t_vo, s == 0, False
            held_impulse, held_count, moved_in = 0.0, 0, False
            j += 1
        v_out[k], x_out[k], fdr_out[k], moving[k] = v, x, fdr, s != 0
    return MotionResult(
        v_out,
        x_out,
        fdr_out,
        moving,
        np.array([r[0] for r in rows], dtype=float),
        np.array([r[1] for r in rows], dtype=float),
        np.array([r[2] for r in rows], dtype=float),
        np.array([r[3] for r in rows], dtype=bool),
    )
