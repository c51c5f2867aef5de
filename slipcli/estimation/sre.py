"""Slip ratio estimator (paper Sec. III) with the instantaneous speed observer (Sec. IV).

Symbols: `lam` is lambda (slip ratio), `v_w` is V_omega = (r/G) omega, `fdr` is F_dr_hat,
`force_sum` is sum_i F_x_hat^i, M the mass, h = T_2 / 2 the trapezoid half step.

Two implementations of one discrete model, which tests check against each other:

- `integrate_reference`: a literal per-sample loop. Per wheel it integrates lambda_hat by
  the implicit trapezoid (16) of eq. (7) (acceleration mode) or eq. (12) (deceleration mode,
  linear in u = 1/(1 + lambda)), chosen by eq. (4); V_hat from eq. (10) or (15), averaged
  over the wheels; x_hat by eq. (17). Where eq. (4)'s denominator is epsilon or a wheel turns
  against the motion, the lambda form is singular and it steps the equivalent velocity form.
- `integrate_fast`: the production path. As NOTES.md shows, eqs. (6)/(7) and (11)/(12) are
  eq. (2) rewritten through (4), so it integrates M dV/dt = force_sum - s F_dr by the same
  trapezoid, in closed form from prefix sums, looping only over events (VO updates, stops,
  starts). It agrees with the reference to O(T_2^2).

Both share the motion model for real runs: resistance opposes motion (s = sign of motion);
at rest the robot stays put while the trapezoid of the driving force does not exceed F_dr;
a step that would reverse the velocity stops the robot instead. VO updates (Sec. IV): the
first pose anchors VO's frame to x_hat; each later pose resets x_hat (eq. 24), and corrects
V_hat and F_dr_hat (eqs. 20-23) only after an interval spent moving throughout.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import signal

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
    omega_l_rad_s: np.ndarray
    omega_r_rad_s: np.ndarray
    omega_dot_l_rad_s2: np.ndarray
    omega_dot_r_rad_s2: np.ndarray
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
    """VO bookkeeping shared by both implementations (one call per pose, in order)."""

    def __init__(self, p: MotionProblem):
        self.p = p
        self.offset = 0.0
        self.last_time = None
        self.rested = False
        self.rows: list[tuple[float, float, float, bool]] = []

    def apply(self, j: int, x_prev: float, x_now: float, v: float, fdr: float, s: int):
        """Pose j arrives; returns the corrected (x, v, fdr, s)."""
        p = self.p
        w = p.vo_weight[j]
        x_at = x_now if w >= 1.0 else x_prev + w * (x_now - x_prev)
        t_vo = float(p.vo_time_s[j])
        if self.last_time is None:
            self.offset = x_at - p.vo_x_m[j]
            self.last_time, self.rested = t_vo, s == 0
            return x_now, v, fdr, s
        dx = x_at - (p.vo_x_m[j] + self.offset)
        interval = t_vo - self.last_time
        full = not self.rested and s != 0 and interval >= MIN_UPDATE_STEPS * p.dt_s
        if full:
            out = iso_update(dx, v, fdr, interval, p.mass_kg, p.gamma_1, p.gamma_2, s)
            v, fdr = out.v_mps, out.fdr_n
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


def slip_ratio(v_w: np.ndarray, v: np.ndarray, epsilon: float) -> np.ndarray:
    """Eq. (4), sign-symmetric for reversing: positive when the wheel outruns the body."""
    direction = np.where(v != 0, np.sign(v), np.where(v_w != 0, np.sign(v_w), 1.0))
    return direction * (v_w - v) / np.maximum(np.maximum(np.abs(v_w), np.abs(v)), epsilon)


def integrate_reference(p: MotionProblem) -> MotionResult:
    """Literal per-sample loop over the paper's discrete equations (slow; for tests).

    With a speed-dependent resistance (b != 0, not in the paper) it steps the velocity form.
    """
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
                lam_prev = float(slip_ratio(np.array(v_w_prev), np.array(v_prev), eps))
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


class _Dynamics:
    """M dV/dt = force_sum - s (F_dr + b |V|) by the trapezoid, vectorised over a stretch.

    While moving (s = sign V, so s |V| = V) the implicit trapezoid is linear in V:
        V[i] (1 + h b / M) = V[i-1] (1 - h b / M) + (drive[i] - s F_dr dt) / M,
    drive[i] = h (force_sum[i] + force_sum[i-1]). With b = 0 that is a running sum (prefix
    sums P of drive); otherwise a first-order recurrence (one lfilter call per stretch).
    """

    def __init__(self, p: MotionProblem):
        self.dt, self.h, self.m = p.dt_s, p.dt_s / 2, p.mass_kg
        force = p.force_sum_n
        self.drive = np.zeros(p.n)
        self.drive[1:] = self.h * (force[1:] + force[:-1])
        self.b = p.fdr_speed_ns_per_m
        gain = 1.0 + self.h * self.b / self.m
        self.alpha, self.gain = (1.0 - self.h * self.b / self.m) / gain, 1.0 / gain
        self.prefix = np.cumsum(self.drive) if self.b == 0 else None

    def start_speed(self, i: int, s: int, fdr: float) -> float:
        """V[i] of the step that leaves rest in direction s."""
        return self.gain * (self.drive[i] - s * fdr * self.dt) / self.m

    def speeds(self, k: int, hi: int, v: float, s: int, fdr: float) -> np.ndarray:
        """V[k+1 .. hi] moving from V[k] = v in direction s."""
        steps = np.arange(1, hi - k + 1)
        if self.prefix is not None:
            out = self.prefix[k + 1 : hi + 1] - self.prefix[k]
            out -= (s * fdr * self.dt) * steps
            out *= 1.0 / self.m
            out += v
            return out
        u = (self.drive[k + 1 : hi + 1] - s * fdr * self.dt) * (self.gain / self.m)
        out, _ = signal.lfilter([1.0], [1.0, -self.alpha], u, zi=[self.alpha * v])
        return out


def integrate_fast(p: MotionProblem) -> MotionResult:
    """Production path: the trapezoid of the velocity form, vectorised between events.

    The loop visits only events (VO updates, stops, starts) and growing stretches of
    samples in between; each stretch is one vectorised evaluation of `_Dynamics.speeds`
    and a cumulative trapezoid (17) for x. Equivalent, sample for sample, to the velocity
    form of `integrate_reference`.
    """
    n, dt, h = p.n, p.dt_s, p.dt_s / 2
    dyn = _Dynamics(p)
    v_out, x_out, f_out = np.zeros(n), np.zeros(n), np.zeros(n)
    moving = np.zeros(n, dtype=bool)
    k0 = p.start_index
    k, v, x, fdr = k0, p.v0_mps, p.x0_m, p.fdr0_n
    s = _sign(v)
    updates = _Updates(p)
    j = int(np.searchsorted(p.vo_index, k0, side="left"))
    while j < p.vo_index.size and p.vo_index[j] == k0:
        x, v, fdr, s = updates.apply(j, x, x, v, fdr, s)
        j += 1
    v_out[k0], x_out[k0], f_out[k0], moving[k0] = v, x, fdr, s != 0
    n_vo, width = p.vo_index.size, 1024
    while k < n - 1:
        end = int(p.vo_index[j]) if j < n_vo else n - 1
        hi = min(end, k + width)
        if s == 0:
            starts = np.flatnonzero(np.abs(dyn.drive[k + 1 : hi + 1]) > fdr * dt)
            stop = int(starts[0]) if starts.size else hi - k  # samples at rest before hi
            v_out[k + 1 : k + 1 + stop] = 0.0
            x_out[k + 1 : k + 1 + stop] = x
            f_out[k + 1 : k + 1 + stop] = fdr
            x_prev = x
            if starts.size:
                k += stop + 1
                s = _sign(dyn.drive[k])
                v = dyn.start_speed(k, s, fdr)
                x = x + h * v
                updates.rested = True
            else:
                k = hi
        else:
            speeds = dyn.speeds(k, hi, v, s, fdr)
            crossed = np.flatnonzero(s * speeds <= 0.0)
            last = int(crossed[0]) if crossed.size else speeds.size  # samples still moving
            run = speeds[:last]
            xs = x + np.cumsum(h * (run + np.concatenate(([v], run[:-1])))) if last else run
            v_out[k + 1 : k + 1 + last] = run
            x_out[k + 1 : k + 1 + last] = xs
            f_out[k + 1 : k + 1 + last] = fdr
            moving[k + 1 : k + 1 + last] = True
            v_prev = run[-1] if last else v
            x_prev = xs[-1] if last else x
            if crossed.size:  # a step that would reverse the velocity stops the robot
                k += last + 1
                v, s, x = 0.0, 0, x_prev + h * v_prev
                updates.rested = True
            else:
                k, v, x = hi, v_prev, x_prev
                if last:
                    x_prev = xs[-2] if last > 1 else x_out[k - 1]
        if k == hi and hi < end:
            width *= 2
            v_out[k], x_out[k], f_out[k], moving[k] = v, x, fdr, s != 0
            continue
        width = 1024
        while j < n_vo and p.vo_index[j] == k:
            x, v, fdr, s = updates.apply(j, x_prev if k > k0 else x, x, v, fdr, s)
            j += 1
        v_out[k], x_out[k], f_out[k], moving[k] = v, x, fdr, s != 0
    f_out[:k0] = p.fdr0_n
    return MotionResult(v_out, x_out, f_out, moving, *updates.arrays())
