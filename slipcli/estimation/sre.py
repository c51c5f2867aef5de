"""Slip ratio estimator (paper Sec. III) with the instantaneous speed observer (Sec. IV).

Symbols: `lam` is lambda (slip ratio), `v_w` is V_omega = (r/G) omega, `fdr` is F_dr_hat,
`force_sum` is sum_i F_x_hat^i, M the mass, h = T_2 / 2 the trapezoid half step.

Two implementations of one discrete model, which tests check against each other:

- `integrate_reference`: a literal per-sample loop. Per wheel it integrates lambda_hat by
  the implicit trapezoid (16) of eq. (7) (acceleration mode) or eq. (12) (deceleration mode,
  linear in u = 1/(1 + lambda)), chosen by eq. (4); V_hat from eq. (10) or (15), averaged
  over the wheels; x_hat by eq. (17). Where eq. (4)'s denominator is epsilon or a wheel turns
  against the motion, the lambda form is singular and it steps the equivalent velocity form.
- `integrate_fast`: the production path, a compiled loop (numba). As NOTES.md shows,
  eqs. (6)/(7) and (11)/(12) are eq. (2) rewritten through (4), so it integrates
  M dV/dt = force_sum - s F_dr by the same trapezoid. It agrees with the reference to
  O(T_2^2), and with the reference's velocity form to rounding.

Both share the motion model for real runs: resistance opposes motion (s = sign of motion);
at rest the robot stays put while the trapezoid of the driving force does not exceed F_dr;
a step that would reverse the velocity stops the robot instead. VO updates (Sec. IV): the
first pose anchors VO's frame to x_hat; each later pose resets x_hat (eq. 24), and corrects
V_hat and F_dr_hat (eqs. 20-23) only after an interval spent moving throughout.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from slipcli.estimation.compiled import compiled
from slipcli.estimation.iso import iso_update

# Shortest VO interval, in estimator steps, from which V and F_dr are corrected.
MIN_UPDATE_STEPS = 10


@dataclass(frozen=True)
class MotionProblem:
    """Everything the integrator needs, on a uniform time base of step `dt_s`."""

    dt_s: float
    mass_kg: float
    epsilon_mps: float
    r_over_g_m: float
    gamma_1: float
    gamma_2: float
    force_sum_n: np.ndarray
    omega_l_rad_s: np.ndarray | None  # the lambda form needs these: reference only
    omega_r_rad_s: np.ndarray | None
    omega_dot_l_rad_s2: np.ndarray | None
    omega_dot_r_rad_s2: np.ndarray | None
    start_index: int
    v0_mps: float
    x0_m: float
    fdr0_n: float
    vo_index: np.ndarray  # sample at which each pose is applied: first with t >= t_vo
    vo_weight: np.ndarray  # (t_vo - t[k-1]) / dt, to interpolate x_hat at t_vo
    vo_time_s: np.ndarray
    vo_x_m: np.ndarray  # along-track VO position relative to the first pose
    fdr_speed_ns_per_m: float = 0.0  # b of F_dr = F_dr_hat + b |V| (0: the paper's constant)

    @property
    def n(self) -> int:
        return int(self.force_sum_n.size)


@dataclass(frozen=True)
class MotionResult:
    v_mps: np.ndarray
    x_m: np.ndarray
    fdr_n: np.ndarray
    moving: np.ndarray
    update_time_s: np.ndarray
    update_dx_m: np.ndarray  # x_hat - x_VO just before each update
    update_fdr_n: np.ndarray  # F_dr_hat after each update
    update_full: np.ndarray  # True where V and F_dr were corrected, not only x


class _Updates:
    """VO bookkeeping of the reference loop (one call per pose, in order); the compiled loop
    of `integrate_fast` does the same inline, and tests compare the two."""

    def __init__(self, p: MotionProblem):
        self.p = p
        self.offset = 0.0
        self.last_time = None
        self.rested = False
        self.rows: list[tuple[float, float, float, bool]] = []
        # Python floats: numpy scalars would make every later sum in the loops a numpy call.
        self.weight, self.time_s = p.vo_weight.tolist(), p.vo_time_s.tolist()
        self.x_m = p.vo_x_m.tolist()

    def apply(self, j: int, x_prev: float, x_now: float, v: float, fdr: float, s: int):
        """Pose j arrives; returns the corrected (x, v, fdr, s)."""
        p = self.p
        w = self.weight[j]
        x_at = x_now if w >= 1.0 else x_prev + w * (x_now - x_prev)
        t_vo = self.time_s[j]
        if self.last_time is None:
            self.offset = x_at - self.x_m[j]
            self.last_time, self.rested = t_vo, s == 0
            return x_now, v, fdr, s
        dx = x_at - (self.x_m[j] + self.offset)
        interval = t_vo - self.last_time
        full = not self.rested and s != 0 and interval >= MIN_UPDATE_STEPS * p.dt_s
        if full:
            v, fdr = iso_update(dx, v, fdr, interval, p.mass_kg, p.gamma_1, p.gamma_2, s)
            if s * v <= 0.0:
                v, s = 0.0, 0
        self.rows.append((t_vo, dx, fdr, full))
        self.last_time, self.rested = t_vo, s == 0
        return x_now - dx, v, fdr, s

    def arrays(self):
        rows = self.rows
        return (
            np.array([r[0] for r in rows], dtype=float),
            np.array([r[1] for r in rows], dtype=float),
            np.array([r[2] for r in rows], dtype=float),
            np.array([r[3] for r in rows], dtype=bool),
        )


def _sign(value: float) -> int:
    return 1 if value > 0 else (-1 if value < 0 else 0)


def _lambda_step(
    lam_prev: float,
    v_w_prev: float,
    v_w: float,
    v_prev: float,
    a_prev: float,
    a: float,
    b_prev: float,
    b: float,
    h: float,
) -> float:
    """One wheel's V_hat[k] from eq. (7) or (12) by the trapezoid (16), then (10) or (15).

    a = omega_dot / omega and b = (sum F_x - s F_dr) / (M (r/G) omega) at k-1 and k.
    """
    if abs(v_w_prev) >= abs(v_prev):
        # Acceleration mode, eq. (7): lam' = (1 - lam) a - b, linear in lam.
        lam = (lam_prev + h * (a - b + (1.0 - lam_prev) * a_prev - b_prev)) / (1.0 + h * a)
        return (1.0 - lam) * v_w  # eq. (10)
    # Deceleration mode, eq. (12): with u = 1/(1 + lam), u' = b - a u, linear in u.
    u_prev = 1.0 / (1.0 + lam_prev)
    u = (u_prev * (1.0 - h * a_prev) + h * (b + b_prev)) / (1.0 + h * a)
    lam = 1.0 / u - 1.0
    return v_w / (1.0 + lam)  # eq. (15)


def slip_at(v_w: float, v: float, epsilon: float) -> float:
    """Eq. (4) for one sample, sign-symmetric for reversing: positive when the wheel outruns
    the body. The direction is that of V, else of V_w when the body is still."""
    direction = _sign(v) or _sign(v_w) or 1
    return direction * (v_w - v) / max(abs(v_w), abs(v), epsilon)


def slip_ratio(v_w: np.ndarray, v: np.ndarray, epsilon: float) -> np.ndarray:
    """`slip_at` over arrays (compiled)."""
    out = np.empty(v.size)
    _slip_ratio(
        np.ascontiguousarray(v_w, dtype=float),
        np.ascontiguousarray(v, dtype=float),
        float(epsilon),
        out,
    )
    return out


@compiled
def _slip_ratio(v_w, v, epsilon, out):
    for k in range(v.size):
        wheel, body = v_w[k], v[k]
        direction = 1.0 if body > 0 or (body == 0 and wheel >= 0) else -1.0
        out[k] = direction * (wheel - body) / max(abs(wheel), abs(body), epsilon)


def integrate_reference(p: MotionProblem) -> MotionResult:
    """Literal per-sample loop over the paper's discrete equations (slow; for tests).

    With a speed-dependent resistance (b != 0, not in the paper) it steps the velocity form.
    """
    lambda_inputs = (p.omega_l_rad_s, p.omega_r_rad_s, p.omega_dot_l_rad_s2, p.omega_dot_r_rad_s2)
    if any(a is None for a in lambda_inputs):
        raise ValueError("integrate_reference needs the reference observer's omega, omega_dot")
    n, dt, h, m, eps, c = p.n, p.dt_s, p.dt_s / 2, p.mass_kg, p.epsilon_mps, p.r_over_g_m
    force, b_v = p.force_sum_n, p.fdr_speed_ns_per_m
    omegas = (p.omega_l_rad_s, p.omega_r_rad_s)
    omega_dots = (p.omega_dot_l_rad_s2, p.omega_dot_r_rad_s2)
    v_out = np.zeros(n)
    x_out = np.zeros(n)
    fdr_out = np.zeros(n)
    moving = np.zeros(n, dtype=bool)
    k0 = p.start_index
    v, x, fdr = p.v0_mps, p.x0_m, p.fdr0_n
    s = _sign(v)
    v_out[k0], x_out[k0], fdr_out[k0], moving[k0] = v, x, fdr, s != 0
    updates = _Updates(p)
    j = int(np.searchsorted(p.vo_index, k0, side="left"))
    while j < p.vo_index.size and p.vo_index[j] == k0:
        x, v, fdr, s = updates.apply(j, x, x, v, fdr, s)
        j += 1
    x_out[k0], v_out[k0] = x, v
    for k in range(k0 + 1, n):
        v_prev, x_prev = v, x
        if s == 0:
            drive = h * (force[k] + force[k - 1])
            if abs(drive) > fdr * dt:
                s = _sign(drive)
                v = (drive - s * fdr * dt) / m / (1 + h * b_v / m)
            else:
                v = 0.0
        else:
            v_wheels = []
            for omega, omega_dot in zip(omegas, omega_dots, strict=True):
                v_w_prev, v_w = c * omega[k - 1], c * omega[k]
                usable = s * v_w_prev > eps and s * v_w > eps and s * v_prev > eps
                if not usable or b_v != 0.0:
                    # velocity form; with F_dr = F_dr_hat + b |V| the implicit trapezoid in V
                    drive = h * (force[k] + force[k - 1] - 2 * s * fdr)
                    v_wheels.append((v_prev * (1 - h * b_v / m) + drive / m) / (1 + h * b_v / m))
                    continue
                lam_prev = slip_at(v_w_prev, v_prev, eps)
                a_prev, a = omega_dot[k - 1] / omega[k - 1], omega_dot[k] / omega[k]
                b_prev = (force[k - 1] - s * fdr) / (m * c * omega[k - 1])
                b = (force[k] - s * fdr) / (m * c * omega[k])
                v_wheels.append(
                    _lambda_step(lam_prev, v_w_prev, v_w, v_prev, a_prev, a, b_prev, b, h)
                )
            v = 0.5 * (v_wheels[0] + v_wheels[1])
            if s * v <= 0.0:
                v, s = 0.0, 0
        x = x_prev + h * (v + v_prev)  # eq. (17)
        if s == 0:
            updates.rested = True
        while j < p.vo_index.size and p.vo_index[j] == k:
            x, v, fdr, s = updates.apply(j, x_prev, x, v, fdr, s)
            j += 1
        v_out[k], x_out[k], fdr_out[k], moving[k] = v, x, fdr, s != 0
    return MotionResult(v_out, x_out, fdr_out, moving, *updates.arrays())


def integrate_fast(p: MotionProblem) -> MotionResult:
    """Production path: the velocity form of `integrate_reference`, compiled (numba).

    Eqs. (6)/(7) and (11)/(12) are eq. (2) rewritten through (4) (NOTES.md), so the kernel
    steps M dV/dt = force_sum - s (F_dr_hat + b |V|) by the same implicit trapezoid (16) for
    V_hat, (17) for x_hat, with the same stops, starts and VO updates as the reference.
    """
    n, n_vo = p.n, p.vo_index.size
    v_out, x_out, fdr_out = np.empty(n), np.empty(n), np.empty(n)
    moving = np.empty(n, dtype=bool)
    up_time, up_dx, up_fdr = np.empty(n_vo), np.empty(n_vo), np.empty(n_vo)
    up_full = np.empty(n_vo, dtype=bool)
    count = _integrate(
        np.ascontiguousarray(p.force_sum_n, dtype=float),
        float(p.dt_s),
        float(p.mass_kg),
        float(p.fdr_speed_ns_per_m),
        int(p.start_index),
        float(p.v0_mps),
        float(p.x0_m),
        float(p.fdr0_n),
        np.ascontiguousarray(p.vo_index, dtype=np.int64),
        np.ascontiguousarray(p.vo_weight, dtype=float),
        np.ascontiguousarray(p.vo_time_s, dtype=float),
        np.ascontiguousarray(p.vo_x_m, dtype=float),
        float(p.gamma_1),
        float(p.gamma_2),
        MIN_UPDATE_STEPS,
        v_out,
        x_out,
        fdr_out,
        moving,
        up_time,
        up_dx,
        up_fdr,
        up_full,
    )
    return MotionResult(
        v_out,
        x_out,
        fdr_out,
        moving,
        up_time[:count],
        up_dx[:count],
        up_fdr[:count],
        up_full[:count],
    )


@compiled
def _integrate(
    force,
    dt,
    mass,
    b_v,
    k0,
    v,
    x,
    fdr,
    vo_index,
    vo_weight,
    vo_time,
    vo_x,
    gamma_1,
    gamma_2,
    min_steps,
    v_out,
    x_out,
    fdr_out,
    moving,
    up_time,
    up_dx,
    up_fdr,
    up_full,
):
    """The loop of `integrate_fast`; returns the number of VO updates recorded (after the
    anchoring first pose). Samples before k0 are zero, as in the reference."""
    n, n_vo, h = force.size, vo_index.size, dt / 2
    hb_m = h * b_v / mass
    keep, gain = 1.0 - hb_m, 1.0 / (1.0 + hb_m)
    for k in range(k0):
        v_out[k], x_out[k], fdr_out[k], moving[k] = 0.0, 0.0, 0.0, False
    s = 1 if v > 0 else (-1 if v < 0 else 0)
    j = 0
    while j < n_vo and vo_index[j] < k0:
        j += 1
    anchored, offset, last_time, rested, count = False, 0.0, 0.0, False, 0
    for k in range(k0, n):
        v_prev, x_prev = v, x
        if k > k0:
            if s == 0:  # at rest: leave only when the drive exceeds F_dr
                drive = h * (force[k] + force[k - 1])
                if abs(drive) > fdr * dt:
                    s = 1 if drive > 0 else -1
                    v = (drive - s * fdr * dt) / mass * gain
                else:
                    v = 0.0
            else:
                drive = h * (force[k] + force[k - 1] - 2 * s * fdr)
                v = (v_prev * keep + drive / mass) * gain
                if s * v <= 0.0:  # would reverse: stops instead
                    v, s = 0.0, 0
            x = x_prev + h * (v + v_prev)  # eq. (17)
            if s == 0:
                rested = True
        while j < n_vo and vo_index[j] == k:  # VO poses (Sec. IV), as _Updates.apply
            w = vo_weight[j]
            x_at = x if w >= 1.0 else x_prev + w * (x - x_prev)
            if not anchored:
                offset, anchored = x_at - vo_x[j], True
            else:
                dx = x_at - (vo_x[j] + offset)
                interval = vo_time[j] - last_time
                full = not rested and s != 0 and interval >= min_steps * dt
                if full:
                    v, fdr = iso_update(dx, v, fdr, interval, mass, gamma_1, gamma_2, s)
                    if s * v <= 0.0:
                        v, s = 0.0, 0
                up_time[count], up_dx[count], up_fdr[count] = vo_time[j], dx, fdr
                up_full[count] = full
                count += 1
                x -= dx  # eq. (24)
            last_time, rested = vo_time[j], s == 0
            j += 1
        v_out[k], x_out[k], fdr_out[k], moving[k] = v, x, fdr, s != 0
    return count
