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
  trapezoid, in closed form from prefix sums: an event loop over chunks ending at VO poses,
  scanning samples only where the robot stops or starts. It agrees with the reference to
  O(T_2^2), and with the reference's velocity form to rounding.

Both share the motion model for real runs: resistance opposes motion (s = sign of motion);
at rest the robot stays put while the trapezoid of the driving force does not exceed F_dr;
a step that would reverse the velocity stops the robot instead. VO updates (Sec. IV): the
first pose anchors VO's frame to x_hat; each later pose resets x_hat (eq. 24), and corrects
V_hat and F_dr_hat (eqs. 20-23) only after an interval spent moving throughout.
"""

from __future__ import annotations

from concurrent.futures import Executor, ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
from scipy import signal

from slipcli.estimation.filters import blocks, prefix_sum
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
    """VO bookkeeping shared by both implementations (one call per pose, in order)."""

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


def slip_at(v_w: float, v: float, epsilon: float) -> float:
    """Eq. (4) for one sample, sign-symmetric for reversing: positive when the wheel outruns
    the body. The direction is that of V, else of V_w when the body is still."""
    direction = _sign(v) or _sign(v_w) or 1
    return direction * (v_w - v) / max(abs(v_w), abs(v), epsilon)


def slip_ratio(v_w: np.ndarray, v: np.ndarray, epsilon: float) -> np.ndarray:
    """`slip_at` over arrays, block by block (where V = 0 it is |V_w| / max(|V_w|, epsilon))."""
    out = np.empty(v.size)
    for lo, hi in blocks(v.size):
        wheel, body = v_w[lo:hi], v[lo:hi]
        wheel_speed = np.abs(wheel)
        scale = np.maximum(wheel_speed, np.abs(body))
        np.maximum(scale, epsilon, out=scale)
        ratio = wheel - body
        ratio *= np.copysign(1.0, body)
        np.copyto(ratio, wheel_speed, where=body == 0.0)
        np.divide(ratio, scale, out=out[lo:hi])
    return out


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


# Longest chunk of the event loop (samples). Each chunk costs one O(1) bound check unless the
# robot stops or starts in it; 4096 measured fastest on the bench's hour (1024: 8 % slower).
CHUNK_STEPS = 4096


@dataclass(frozen=True)
class _Segment:
    """Samples from `start` on follow one motion: at rest (s = 0), or moving in direction s
    from speed `v_mps` at sample `anchor` (start or start - 1) against resistance `fdr_n`."""

    start: int
    anchor: int
    v_mps: float
    s: int
    fdr_n: float


class _ConstantResistance:
    """M dV/dt = force_sum - s F_dr (the paper): closed form from one prefix sum.

    With a[i] = drive[i] / M, drive[i] = h (force_sum[i] + force_sum[i-1]) and g = F_dr dt / M,
    the trapezoid moving from V[k] in direction s is V[i] = V[k] + sum_{l=k+1..i} (a[l] - s g).
    D = cumsum(a - g_ref) is detrended by the starting resistance, so that while F_dr_hat stays
    near it, V[i] = V[k] + (D[i] - D[k]) - dg (i - k) with a small dg = s g - g_ref, and the
    extremes of D over a chunk bound V there: a chunk without a stop costs O(1).
    """

    def __init__(self, p: MotionProblem, a: np.ndarray, ends: np.ndarray, pool: Executor):
        self.dt_per_m = p.dt_s / p.mass_kg
        self.g_ref = p.fdr0_n * self.dt_per_m
        self.d = np.subtract(a, self.g_ref)
        ramp = pool.submit(np.arange, p.n + 1, dtype=float)
        prefix_sum(self.d, self.d, pool)
        starts = np.concatenate(([p.start_index + 1], ends[:-1] + 1))
        self.d_end = self.d[ends].tolist()
        low = pool.submit(np.minimum.reduceat, self.d, starts)
        self.d_hi = np.maximum.reduceat(self.d, starts).tolist()
        self.d_sum = np.add.reduceat(self.d, starts).tolist()
        self.d_lo = low.result().tolist()
        self.ramp = ramp.result()
        self.d_k0 = float(self.d[p.start_index])
        self.a_end = a[ends].tolist()

    def speeds(
        self, k: int, v_k: float, s: int, fdr: float, lo: int, hi: int, out=None
    ) -> np.ndarray:
        """V[lo:hi] moving from V[k] = v_k (into `out` if given)."""
        dg = s * fdr * self.dt_per_m - self.g_ref
        out = np.multiply(self.ramp[lo - k : hi - k], -dg, out=out)
        out += self.d[lo:hi]
        out += v_k - self.d[k]
        return out

    def start_speed(self, a_q: float, s: int, fdr: float) -> float:
        """V of the step that leaves rest in direction s."""
        return a_q - s * fdr * self.dt_per_m

    def coast(self, c: int, k: int, e: int, v: float, s: int, fdr: float, x: float, h: float):
        """(V[e], x[e], x[e-1]) if chunk c = (k, e] surely has no stop, else None."""
        dg = s * fdr * self.dt_per_m - self.g_ref
        d_k = self.d_end[c - 1] if c else self.d_k0
        steps = e - k
        extreme = self.d_lo[c] if s > 0 else self.d_hi[c]
        if s * v + s * (extreme - d_k) - max(s * dg, 0.0) * steps <= 0.0:
            # The bound is loose (reversing, or F_dr_hat far from g_ref): take the extreme.
            drift = self.ramp[1 : steps + 1] * -dg
            drift += self.d[k + 1 : e + 1]
            extreme = drift.min() if s > 0 else drift.max()
            if s * (v - d_k + extreme) <= 0.0:
                return None
        v_e = v + (self.d_end[c] - d_k) - dg * steps
        sum_v = steps * (v - d_k) + self.d_sum[c] - dg * steps * (steps + 1) / 2
        x_e = x + h * (2.0 * sum_v - v_e + v)
        v_before = v_e - (self.a_end[c] - self.g_ref) + dg
        return v_e, x_e, x_e - h * (v_e + v_before)


class _SpeedResistance:
    """M dV/dt = force_sum - s (F_dr + b |V|) (`fdr_speed_ns_per_m` = b, not in the paper).

    While moving (s |V| = V) the implicit trapezoid is V[i] = alpha V[i-1] + gain (a[i] - s g),
    alpha = (1 - hb/M) / (1 + hb/M), gain = 1 / (1 + hb/M): one lfilter call per stretch
    (a closed form through 1 / (1 - alpha) would lose all precision for small b). There is
    no cheap bound, so every chunk is scanned.
    """

    def __init__(self, p: MotionProblem, a: np.ndarray):
        hb_m = p.dt_s / 2 * p.fdr_speed_ns_per_m / p.mass_kg
        self.alpha, self.gain = (1.0 - hb_m) / (1.0 + hb_m), 1.0 / (1.0 + hb_m)
        self.a, self.dt_per_m = a, p.dt_s / p.mass_kg

    def start_speed(self, a_q: float, s: int, fdr: float) -> float:
        return self.gain * (a_q - s * fdr * self.dt_per_m)

    def speeds(
        self, k: int, v_k: float, s: int, fdr: float, lo: int, hi: int, out=None
    ) -> np.ndarray:
        """V[lo:hi] moving from V[k] = v_k (lo is k or k + 1; into `out` if given)."""
        u = self.a[k + 1 : hi] - s * fdr * self.dt_per_m
        u *= self.gain
        speeds, _ = signal.lfilter([1.0], [1.0, -self.alpha], u, zi=[self.alpha * v_k])
        speeds = np.concatenate(([v_k], speeds)) if lo == k else speeds
        if out is None:
            return speeds
        out[:] = speeds
        return out

    def coast(self, *_):
        return None


class _Motion:
    """The motion as the event loop finds it: its segments, and exact scans of chunks."""

    def __init__(self, p: MotionProblem, a: np.ndarray, dyn):
        self.p, self.a, self.dyn = p, a, dyn
        self.h = p.dt_s / 2
        self.segments: list[_Segment] = []
        self.stopped = False  # the robot was at rest somewhere in the current chunk

    def begin(self, k: int, v: float, s: int, fdr: float) -> None:
        """A new segment from sample k, whose (post-update) state is v, s, fdr."""
        self.segments.append(_Segment(k, k, v if s else 0.0, s, fdr))

    def scan(self, k: int, e: int, v: float, s: int, fdr: float, x: float):
        """Step (k, e] exactly: stops and starts found by vectorised scans of the chunk.

        Returns (V[e], s, x[e], x[e-1]).
        """
        h, a, dyn = self.h, self.a, self.dyn
        x_before = x
        while k < e:
            if s == 0:
                g = fdr * self.p.dt_s / self.p.mass_kg
                leave = np.abs(a[k + 1 : e + 1]) > g
                first = int(leave.argmax())
                self.stopped = True
                if not leave[first]:
                    return 0.0, 0, x, x
                q = k + 1 + first
                a_q = float(a[q])
                s = 1 if a_q > 0 else -1
                self.segments.append(_Segment(q, q - 1, 0.0, s, fdr))
                v = dyn.start_speed(a_q, s, fdr)
                x_before, x, k = x, x + h * v, q
                continue
            speeds = dyn.speeds(k, v, s, fdr, k + 1, e + 1)
            stop = speeds <= 0.0 if s > 0 else speeds >= 0.0
            crossed = int(stop.argmax())
            if not stop[crossed]:
                last = float(speeds[-1])
                v_before = float(speeds[-2]) if speeds.size > 1 else v
                x_e = x + h * (2.0 * float(speeds.sum()) - last + v)
                return last, s, x_e, x_e - h * (last + v_before)
            run = speeds[:crossed]  # still moving up to the stop sample q
            q = k + 1 + crossed
            total = float(run.sum())
            x_before = x + h * (2.0 * total - float(run[-1]) + v) if run.size else x
            x = x + h * (2.0 * total + v)  # the stop step: V[q] = 0
            self.segments.append(_Segment(q, q, 0.0, 0, fdr))
            v, s, k = 0.0, 0, q
            self.stopped = True
        return v, s, x, x_before


def _chunk_ends(k0: int, n: int, events: np.ndarray) -> np.ndarray:
    """Last samples of the chunks after k0: each event (VO pose) ends one, as does n - 1,
    and gaps longer than CHUNK_STEPS between them are split evenly."""
    if n - 1 <= k0:
        return np.zeros(0, dtype=np.int64)
    bounds = np.unique(np.concatenate(([k0], events, [n - 1])))
    pieces = -(-np.diff(bounds) // CHUNK_STEPS)  # ceil: chunks per gap
    first = np.repeat(bounds[:-1], pieces)
    step = np.repeat(np.diff(bounds) / pieces, pieces)
    within = np.arange(first.size) - np.repeat(np.cumsum(pieces) - pieces, pieces) + 1
    return first + np.round(within * step).astype(np.int64)


def integrate_fast(p: MotionProblem) -> MotionResult:
    """Production path: the velocity form of `integrate_reference`, sample for sample.

    An event loop walks chunks of at most CHUNK_STEPS samples ending at each VO pose. A chunk
    the closed form shows free of stops and starts costs O(1) (`coast`); others are scanned
    vectorised (`_Motion.scan`). The loop records where the motion changes (segments) and the
    x corrections of VO updates; V, x, F_dr and `moving` are then built in a few array passes.
    """
    n, h, k0 = p.n, p.dt_s / 2, p.start_index
    force = p.force_sum_n
    a = np.empty(n)
    a[0] = 0.0
    np.add(force[1:], force[:-1], out=a[1:])
    a *= h / p.mass_kg  # drive / M
    vo = p.vo_index
    j = int(np.searchsorted(vo, k0, side="left"))
    updates = _Updates(p)
    v, x, fdr = p.v0_mps, p.x0_m, p.fdr0_n
    s = _sign(v)
    while j < vo.size and vo[j] == k0:
        x, v, fdr, s = updates.apply(j, x, x, v, fdr, s)
        j += 1
    ends = _chunk_ends(k0, n, vo[j:])
    with ThreadPoolExecutor(max_workers=2) as pool:
        return _sweep(p, a, ends, pool, updates, j, x, v, fdr, s)


def _sweep(p, a, ends, pool, updates, j, x, v, fdr, s) -> MotionResult:
    """The event loop over the chunks `ends`, from the state after the start's VO poses;
    records the segments and the x jumps of VO updates, then assembles the arrays."""
    h, k0, vo = p.dt_s / 2, p.start_index, p.vo_index
    x_start = x
    if p.fdr_speed_ns_per_m == 0.0:
        dyn = _ConstantResistance(p, a, ends, pool) if ends.size else None
    else:
        dyn = _SpeedResistance(p, a)
    motion = _Motion(p, a, dyn)
    motion.begin(k0, v, s, fdr)
    starts_at_rest = None
    if ends.size:
        # Largest |a| per chunk: a chunk at rest whose drive never exceeds F_dr dt stays at rest.
        first = np.concatenate(([k0 + 1], ends[:-1] + 1))
        starts_at_rest = np.maximum.reduceat(np.abs(a), first).tolist()
    jump_at, jump_x = [], []
    vo_list, n_vo, k = vo.tolist(), vo.size, k0
    for c, e in enumerate(ends.tolist()):
        coasted = dyn.coast(c, k, e, v, s, fdr, x, h) if s != 0 else None
        if coasted is not None:
            v, x, x_before = coasted
        elif s == 0 and starts_at_rest[c] <= fdr * p.dt_s / p.mass_kg:
            x_before = x
            motion.stopped = True
        else:
            v, s, x, x_before = motion.scan(k, e, v, s, fdr, x)
        k = e
        if motion.stopped:
            updates.rested = True
            motion.stopped = False
        if j < n_vo and vo_list[j] == e:
            v_pre, x_pre, s_pre, fdr_pre = v, x, s, fdr
            while j < n_vo and vo_list[j] == e:
                x, v, fdr, s = updates.apply(j, x_before, x, v, fdr, s)
                j += 1
            jump_at.append(e)
            jump_x.append(x - x_pre + h * (v_pre - v))
            if (v, s, fdr) != (v_pre, s_pre, fdr_pre):
                motion.begin(e, v, s, fdr)
    return _assemble(p, motion.segments, dyn, x_start, jump_at, jump_x, updates, pool)


def _piecewise(p: MotionProblem, segments: list[_Segment]) -> tuple[np.ndarray, np.ndarray]:
    """F_dr_hat and `moving`, constant over each segment."""
    n, k0 = p.n, p.start_index
    lengths = np.diff([seg.start for seg in segments] + [n])
    f_out, moving = np.empty(n), np.zeros(n, dtype=bool)
    f_out[:k0] = p.fdr0_n
    f_out[k0:] = np.repeat([seg.fdr_n for seg in segments], lengths)
    moving[k0:] = np.repeat([seg.s != 0 for seg in segments], lengths)
    return f_out, moving


def _assemble(p, segments, dyn, x_start, jump_at, jump_x, updates, pool) -> MotionResult:
    """V, x, F_dr and `moving` on the whole time base from the event loop's segments."""
    n, h, k0 = p.n, p.dt_s / 2, p.start_index
    piecewise = pool.submit(_piecewise, p, segments)
    v_out, x_out = np.zeros(n), np.zeros(n)
    starts = [seg.start for seg in segments]
    for seg, hi in zip(segments, starts[1:] + [n], strict=True):
        if seg.s != 0:
            dyn.speeds(
                seg.anchor, seg.v_mps, seg.s, seg.fdr_n, seg.start, hi, out=v_out[seg.start : hi]
            )
    step = v_out[k0 + 1 :] + v_out[k0:-1]  # x increments by eq. (17)
    step *= h
    np.add.at(step, np.asarray(jump_at, dtype=np.int64) - (k0 + 1), jump_x)
    x_out[k0] = x_start
    prefix_sum(step, x_out[k0 + 1 :], pool)
    x_out[k0 + 1 :] += x_start
    return MotionResult(v_out, x_out, *piecewise.result(), *updates.arrays())
