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
    """Literal per-sample loop over the paper's discrete equations (slow; for tests)."""
    n, dt, h, m, eps, c = p.n, p.dt_s, p.dt_s / 2, p.mass_kg, p.epsilon_mps, p.r_over_g_m
    force = p.force_sum_n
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
                v = (drive - s * fdr * dt) / m
            else:
                v = 0.0
        else:
            v_wheels = []
            for omega, omega_dot in zip(omegas, omega_dots, strict=True):
                v_w_prev, v_w = c * omega[k - 1], c * omega[k]
                usable = s * v_w_prev > eps and s * v_w > eps and s * v_prev > eps
                if not usable:
                    v_wheels.append(v_prev + h * (force[k] + force[k - 1] - 2 * s * fdr) / m)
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


def _first_true(test, lo: int, hi: int) -> int:
    """Smallest i in [lo, hi] with test(i0, i1)[i - i0] true, or -1; searches growing windows."""
    width = 1024
    while lo <= hi:
        top = min(hi, lo + width - 1)
        hits = test(lo, top + 1)
        if hits.any():
            return lo + int(np.argmax(hits))
        lo, width = top + 1, width * 2
    return -1


def integrate_fast(p: MotionProblem) -> MotionResult:
    """Production path: trapezoid of M dV/dt = force_sum - s F_dr in closed form per segment.

    Within a segment (constant s and F_dr, starting at sample k with V, x):
        V[i] = V + (P[i] - P[k] - s F_dr (i - k) dt) / M
        x[i] = x + V tau + (R[i] - R[k] - P[k] tau) / M - s F_dr tau^2 / (2M),  tau = (i - k) dt
    with P the running trapezoid of force_sum and R the running trapezoid of P: exactly the
    sums eq. (17) forms sample by sample.
    """
    n, dt, h, m = p.n, p.dt_s, p.dt_s / 2, p.mass_kg
    force = p.force_sum_n
    drive = np.zeros(n)
    drive[1:] = h * (force[1:] + force[:-1])
    big_p = np.cumsum(drive)
    step_r = np.zeros(n)
    step_r[1:] = h * (big_p[1:] + big_p[:-1])
    big_r = np.cumsum(step_r)
    index = np.arange(n, dtype=float)

    def v_at(i, k, v, s, fdr):
        return v + (big_p[i] - big_p[k] - s * fdr * (i - k) * dt) / m

    def v_slice(a, b, k, v, s, fdr):
        return v + (big_p[a:b] - big_p[k] - s * fdr * dt * (index[a:b] - k)) / m

    def x_at(i, k, v, x, s, fdr):
        tau = (i - k) * dt
        return (
            x + v * tau + (big_r[i] - big_r[k] - big_p[k] * tau) / m - s * fdr * tau * tau / (2 * m)
        )

    k0 = p.start_index
    k, v, x, fdr = k0, p.v0_mps, p.x0_m, p.fdr0_n
    s = _sign(v)
    updates = _Updates(p)
    j = int(np.searchsorted(p.vo_index, k0, side="left"))
    while j < p.vo_index.size and p.vo_index[j] == k0:
        x, v, fdr, s = updates.apply(j, x, x, v, fdr, s)
        j += 1
    starts = [k]
    seg = [(v, x, s, fdr)]
    n_vo = p.vo_index.size
    while k < n - 1:
        end = int(p.vo_index[j]) if j < n_vo else n - 1
        if s == 0:
            threshold = fdr * dt
            event = _first_true(lambda a, b, t=threshold: np.abs(drive[a:b]) > t, k + 1, end)
        else:
            event = _first_true(
                lambda a, b, k=k, v=v, s=s, f=fdr: s * v_slice(a, b, k, v, s, f) <= 0.0,
                k + 1,
                end,
            )
        stop_at = end if event < 0 else event
        x_prev = (x if stop_at - 1 == k else x_at(stop_at - 1, k, v, x, s, fdr)) if s else x
        if event < 0:
            if s:
                v_new, x_new = v_at(stop_at, k, v, s, fdr), x_at(stop_at, k, v, x, s, fdr)
            else:
                v_new, x_new = 0.0, x
            s_new = s
        elif s == 0:
            s_new = _sign(drive[event])
            v_new = (drive[event] - s_new * fdr * dt) / m
            x_new = x + h * v_new
            updates.rested = True
        else:
            v_prev = v if event - 1 == k else v_at(event - 1, k, v, s, fdr)
            v_new, s_new, x_new = 0.0, 0, x_prev + h * v_prev
            updates.rested = True
        k, v, x, s = stop_at, v_new, x_new, s_new
        while j < n_vo and p.vo_index[j] == k:
            x, v, fdr, s = updates.apply(j, x_prev, x, v, fdr, s)
            j += 1
        starts.append(k)
        seg.append((v, x, s, fdr))
    return _fill(p, starts, seg, big_p, big_r, updates)


def _fill(p: MotionProblem, starts, seg, big_p, big_r, updates) -> MotionResult:
    """Evaluate each segment's closed form on its own slice (no log-long temporaries)."""
    n, dt, m, k0 = p.n, p.dt_s, p.mass_kg, p.start_index
    out_v, out_x, out_f = np.zeros(n), np.zeros(n), np.zeros(n)
    moving = np.zeros(n, dtype=bool)
    ends = [*starts[1:], n]
    for k, end, (v0, x0, s, fdr) in zip(starts, ends, seg, strict=True):
        out_f[k:end] = fdr
        if s == 0:
            out_x[k:end] = x0
            continue
        moving[k:end] = True
        tau = np.arange(end - k) * dt
        v = out_v[k:end]
        np.subtract(big_p[k:end], big_p[k], out=v)
        v -= s * fdr * tau
        v *= 1.0 / m
        v += v0
        x = out_x[k:end]
        np.subtract(big_r[k:end], big_r[k], out=x)
        x -= big_p[k] * tau
        x -= (s * fdr / 2) * tau * tau
        x *= 1.0 / m
        x += v0 * tau
        x += x0
    out_f[:k0] = p.fdr0_n
    return MotionResult(out_v, out_x, out_f, moving, *updates.arrays())
