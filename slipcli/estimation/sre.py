"""Slip ratio estimator (paper Sec. III) with the instantaneous speed observer (Sec. IV).

Symbols: `lam` is lambda (slip ratio), `v_w` is V_omega = (r/G) omega, `fdr` is F_dr_hat,
`force_sum` is sum_i F_x_hat^i, M the mass, h = T_2 / 2 the trapezoid half step.

Two implementations of one discrete model, which tests check against each other:

- `integrate_fast` (here): the production path, a compiled loop (numba). As NOTES.md
  shows, eqs. (6)/(7) and (11)/(12) are eq. (2) rewritten through (4), so it integrates
  M dV/dt = force_sum - s F_dr by the implicit trapezoid (16), x_hat by (17).
- `slipcli.estimation.reference.integrate_reference`: a literal per-sample loop that
  carries lambda_hat per wheel through (7)/(12) and (16), V_hat by (10)/(15). It shares no
  code with this module; it agrees with it to O(T_2^2), and to rounding where it steps the
  velocity form.

The motion model for real runs (not in the paper, the same in both): resistance opposes
motion (s = direction of motion). The wheels "drive in d" when the mean wheel speed
|V_w| > still_mps (`dfo.still_speed_mps`: one encoder quantum per filter time constant)
with d = sgn V_w, and the step's mean driving force is at least START_FORCE_SHARE F_dr_hat
in direction d. At rest the body leaves rest only when the wheels drive in d, in direction
d, never against the wheels (creeping wheels with a phantom friction force cannot start
it). While moving, a step that would reverse V_hat holds V_hat = 0 while the wheels still
drive in s (an F_dr_hat above the truth cannot park a driving robot, and VO then corrects
it), and otherwise stops the robot.

The traction sign (eq. (5), F_x = mu(lambda) N with mu odd and increasing through 0): the
driving force has the sign of V_w - V, so while the step's force drives the body in s (at
least START_FORCE_SHARE F_dr_hat) and the wheels turn, it cannot outrun them: each such
step bounds s V_hat by s V_w + still_mps (the wheel speed's resolution), at any wheel speed
above still_mps (an earlier floor at eq. (4)'s epsilon let V_hat coast at 0.04 m/s past
wheels creeping to a stop at 1 mm/s: 40 mm in a second on concrete). Wheels turning against
s then stop the body (a torque sign that disagrees with the wheels, as a real log's current
did while reversing, cannot drive it on). The slip ratio estimator alone has no such bound;
with F_dr_hat too low, V_hat overtook the wheels (negative slip under a pushing force) and
the position ran away by dF t^2 / (2M). Only this side: the braking side (V >= V_w while
the force brakes) lifted V_hat at the force's sign noise (coarse encoders make F_x_hat
noisy by +-10 N) and a few ms early at the onset of braking. The price: while the bound
holds V_hat at V_w, dx no longer grows as dF T1^2 / (2M), so the observer's F_dr
corrections are smaller than the paper's dead-beat ones (F_dr_hat converges over more
updates, while the position is closer to the truth; see the README).
`MotionProblem.traction_bound = False` drops the bound (the paper's unconstrained model):
tune-fdr fits F_dr on that physical model, the estimate the user runs keeps the bound.

VO updates (Sec. IV): the first pose anchors VO's frame to x_hat; each later pose resets
x_hat (eq. 24) by the share K_x of dx that VO's noise allows, and the observer takes the
share K_d of the interval's own mismatch (`iso.vo_shares`; both 1 with exact VO); V_hat
and F_dr_hat are corrected (iso.py) after an interval spent moving throughout (eqs.
20-23), or after one that began at rest and has been moving since it left rest (V = 0
known: `iso_update_from_rest`, over the time since V_hat was last 0);
otherwise only x. After such a correction, F_dr_hat[m+1] is at most the resistance that the
interval's held steps show (`iso.held_force`): steps that held V_hat = 0 while the wheels
drove faster than eq. (4)'s epsilon, after V_hat had been above 0 since the body left
rest, in runs of at least MIN_UPDATE_STEPS. There eq. (19)'s
dx = -s dF T1^2 / (2M) fails (x_hat stands still whatever F_dr_hat is), so (21) corrects
F_dr_hat by a fraction of its error (measured: 19.2 -> 17.1 N against a true 16 N).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from slipcli.estimation.compiled import compiled
from slipcli.estimation.iso import (
    FDR_GAIN_INTERVAL_S,
    NOISE_WINDOW,
    held_force,
    iso_update,
    iso_update_from_rest,
    model_prior,
    vo_shares,
    with_prior,
)

# Shortest VO interval (or time moving since rest), in estimator steps, that corrects V, F_dr.
MIN_UPDATE_STEPS = 10
# Share of F_dr_hat the wheels' driving force must reach to start the body or keep it moving.
START_FORCE_SHARE = 0.5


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
    wheel_speed_mps: np.ndarray | None = None  # mean V_w of both wheels (None: zeros)
    still_mps: float = 0.0  # |V_w| at or below this: the wheels are not turning
    # False: no traction sign bound, the paper's unconstrained eqs. (2), (16), (17) (tune-fdr)
    traction_bound: bool = True
    # VO position noise per pose, 1-sigma [m] (iso.vo_shares); None: exact poses, the paper's
    # hard reset (24) and full corrections (20)-(23)
    vo_std_m: np.ndarray | None = None

    @property
    def n(self) -> int:
        return int(self.force_sum_n.size)

    def wheel_speed(self) -> np.ndarray:
        """The mean wheel speed, zeros when the problem has none."""
        if self.wheel_speed_mps is None:
            return np.zeros(self.n)
        return np.ascontiguousarray(self.wheel_speed_mps, dtype=float)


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


def slip_ratio(v_w: np.ndarray, v: np.ndarray, epsilon: float) -> np.ndarray:
    """Eq. (4) per sample (compiled), sign-symmetric for reversing: positive when the wheel
    outruns the body. The direction is that of V, else of V_w when the body is still.

    v_w: the wheel's surface speed V_w [m/s]; v: the body speed V [m/s]; epsilon: the
    smallest denominator [m/s]. Returns lambda [-].
    """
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


class KernelParams(NamedTuple):
    """The integrator kernel's scalars, by name (a numba-typed record)."""

    dt_s: float  # T_2
    mass_kg: float  # M
    epsilon_mps: float  # eq. (4)'s epsilon: held steps count as evidence above it
    still_mps: float  # |V_w| at or below it: the wheels do not turn
    fdr_speed_ns_per_m: float  # b of F_dr_hat + b |V|
    start_index: int  # k0
    v0_mps: float  # V_hat at k0
    x0_m: float  # x_hat at k0
    fdr0_n: float  # F_dr_hat before the first update
    gamma_1: float  # eq. (20)
    gamma_2: float  # eq. (21)
    min_update_steps: int  # MIN_UPDATE_STEPS
    start_force_share: float  # START_FORCE_SHARE
    fdr_gain_interval_s: float  # iso.FDR_GAIN_INTERVAL_S
    traction_bound: bool  # MotionProblem.traction_bound
    noise_window: int  # iso.NOISE_WINDOW


class KernelVo(NamedTuple):
    """VO poses as the kernel applies them (MotionProblem's vo_* arrays)."""

    index: np.ndarray  # int64: sample at which each pose is applied
    weight: np.ndarray  # (t_vo - t[k-1]) / T_2
    time_s: np.ndarray
    x_m: np.ndarray
    var_m2: np.ndarray  # VO noise variance per pose (zeros: exact poses)


class KernelOut(NamedTuple):
    """Arrays the kernel fills: per sample, then per VO update."""

    v_mps: np.ndarray
    x_m: np.ndarray
    fdr_n: np.ndarray
    moving: np.ndarray
    update_time_s: np.ndarray
    update_dx_m: np.ndarray
    update_fdr_n: np.ndarray
    update_full: np.ndarray


def integrate_fast(p: MotionProblem) -> MotionResult:
    """Production path: M dV/dt = force_sum - s (F_dr_hat + b |V|), compiled (numba).

    Eqs. (6)/(7) and (11)/(12) are eq. (2) rewritten through (4) (NOTES.md), so the kernel
    steps the velocity form by the implicit trapezoid (16) for V_hat, (17) for x_hat, with
    the rest rules and VO updates of the module docstring; `p` holds the problem.
    """
    n, n_vo = p.n, p.vo_index.size
    per_sample, per_update = (np.empty(n) for _ in range(3)), (np.empty(n_vo) for _ in range(3))
    out = KernelOut(*per_sample, np.empty(n, dtype=bool), *per_update, np.empty(n_vo, dtype=bool))
    params = KernelParams(
        dt_s=float(p.dt_s),
        mass_kg=float(p.mass_kg),
        epsilon_mps=float(p.epsilon_mps),
        still_mps=float(p.still_mps),
        fdr_speed_ns_per_m=float(p.fdr_speed_ns_per_m),
        start_index=int(p.start_index),
        v0_mps=float(p.v0_mps),
        x0_m=float(p.x0_m),
        fdr0_n=float(p.fdr0_n),
        gamma_1=float(p.gamma_1),
        gamma_2=float(p.gamma_2),
        min_update_steps=MIN_UPDATE_STEPS,
        start_force_share=float(START_FORCE_SHARE),
        fdr_gain_interval_s=float(FDR_GAIN_INTERVAL_S),
        traction_bound=bool(p.traction_bound),
        noise_window=NOISE_WINDOW,
    )
    vo_var = np.zeros(n_vo) if p.vo_std_m is None else np.square(p.vo_std_m, dtype=float)
    vo = KernelVo(
        np.ascontiguousarray(p.vo_index, dtype=np.int64),
        np.ascontiguousarray(p.vo_weight, dtype=float),
        np.ascontiguousarray(p.vo_time_s, dtype=float),
        np.ascontiguousarray(p.vo_x_m, dtype=float),
        np.ascontiguousarray(vo_var),
    )
    force = np.ascontiguousarray(p.force_sum_n, dtype=float)
    count = _integrate(force, p.wheel_speed(), params, vo, out)
    return MotionResult(out.v_mps, out.x_m, out.fdr_n, out.moving, out.update_time_s[:count],
                        out.update_dx_m[:count], out.update_fdr_n[:count],
                        out.update_full[:count])  # fmt: skip


@compiled
def _integrate(force, wheel, p, vo, out):
    """The loop of `integrate_fast` over sum F_x_hat (`force`) and V_w (`wheel`), with the
    scalars `p` (KernelParams) and poses `vo` (KernelVo), filling `out` (KernelOut); returns
    the number of VO updates recorded (after the anchoring first pose). Samples before k0
    are zero, as in the reference."""
    n, n_vo, dt, mass, still = force.size, vo.index.size, p.dt_s, p.mass_kg, p.still_mps
    h = dt / 2  # the trapezoid's half step
    b_v = p.fdr_speed_ns_per_m
    hb_m = h * b_v / mass
    keep, gain = 1.0 - hb_m, 1.0 / (1.0 + hb_m)  # (16) with b |V| taken implicitly
    k0, v, x, fdr = p.start_index, p.v0_mps, p.x0_m, p.fdr0_n
    for k in range(k0):
        out.v_mps[k], out.x_m[k], out.fdr_n[k], out.moving[k] = 0.0, 0.0, 0.0, False
    s = 1 if v > 0 else (-1 if v < 0 else 0)  # direction of motion, 0 at rest
    j = 0
    while j < n_vo and vo.index[j] < k0:
        j += 1
    anchored, offset, last_time, count = False, 0.0, 0.0, 0
    # the interval since the last pose: at rest at that pose, stopped since, left rest at
    rest_at_pose, stopped, k_zero = s == 0, False, k0
    # steps held at V_hat = 0 since the last pose (after free motion), the sum of their drive:
    # runs of at least min_update_steps (`run_*`: the current run)
    held_drive, held_steps, run_drive, run_steps = 0.0, 0, 0.0, 0
    free = s != 0  # V_hat has been above 0 since the body last left rest
    # VO noise weights (iso.vo_shares): x_hat - x_VO left at the last pose, that pose's VO
    # variance, the last noise_window squares of dx and of the interval's mismatch
    resid, var_last = 0.0, 0.0
    dx2, mis2, n_seen = np.zeros(p.noise_window), np.zeros(p.noise_window), 0
    went = False  # V_hat was off 0 at some step of the interval since the last pose
    for k in range(k0, n):
        v_prev, x_prev = v, x
        held = False
        if k > k0:
            drive = h * (force[k] + force[k - 1])  # integral of sum F_x_hat over the step
            d = 1 if wheel[k] > still else (-1 if wheel[k] < -still else 0)  # wheels drive in d
            pushes = d != 0 and d * drive >= p.start_force_share * fdr * dt
            if s == 0:  # at rest: leave only in the direction the wheels drive
                if pushes:
                    s = d
                    # (16) from V = 0: M V+ = d max(d drive - F_dr_hat T_2, 0)
                    v = d * max(d * drive - fdr * dt, 0.0) / mass * gain
                else:
                    v = 0.0
            else:
                # (16): M (V+ - V) = drive - s T_2 (F_dr_hat + b (|V+| + |V|) / 2)
                v = (v_prev * keep + (drive - dt * s * fdr) / mass) * gain
                # the force drives in s while the wheels turn (either way): V may not outrun V_w
                drives = p.traction_bound and d != 0 and s * drive >= p.start_force_share * fdr * dt
                if drives and s * (v - wheel[k]) > still:
                    v = wheel[k] + s * still  # the traction sign, eq. (5), to V_w's resolution
                if s * v <= 0.0:  # would reverse: held while the wheels drive, else stops
                    v = 0.0  # held steps after free motion measure F_dr (module docstring)
                    if not (pushes and d == s):
                        s, stopped, free = 0, True, False
                    elif free and abs(wheel[k]) > p.epsilon_mps:
                        # eq. (2) at V = V_w: F_dr_hat = sum F_x_hat - M dV_w/dt - b |V_w|
                        dvw = wheel[k] - wheel[k - 1]
                        run_drive += s * (drive - mass * dvw) - dt * b_v * abs(wheel[k])
                        run_steps, held = run_steps + 1, True
                elif not free:
                    free = True
            x = x_prev + h * (v + v_prev)  # eq. (17): x+ = x + T_2 (V+ + V) / 2
            went = went or s != 0
            if v == 0.0:
                k_zero = k
        if run_steps > 0 and (not held or (j < n_vo and vo.index[j] == k)):
            if run_steps >= p.min_update_steps:  # a run ends: short ones select low forces
                held_drive, held_steps = held_drive + run_drive, held_steps + run_steps
            run_drive, run_steps = 0.0, 0
        while j < n_vo and vo.index[j] == k:  # VO poses (Sec. IV)
            w = vo.weight[j]
            x_at = x if w >= 1.0 else x_prev + w * (x - x_prev)  # x_hat at t_vo
            if not anchored:
                offset, anchored = x_at - vo.x_m[j], True  # the first pose anchors VO's frame
                var_last = vo.var_m2[j]
            else:
                dx = x_at - (vo.x_m[j] + offset)  # dx = x_hat[m,K] - x_VO[m+1], Sec. IV
                mis = dx - resid  # the interval's own mismatch: x_hat's displacement less VO's
                var = vo.var_m2[j]
                interval = vo.time_s[j] - last_time  # T1
                moved_s = (k - 1 - k_zero + w) * dt  # since V_hat was last 0, at t[k_zero]
                slot, n_seen = n_seen % p.noise_window, n_seen + 1
                dx2[slot], mis2[slot] = dx * dx, mis * mis
                seen = min(n_seen, p.noise_window)
                c_dx, c_mis = np.mean(dx2[:seen]), np.mean(mis2[:seen])
                if went:  # the model's own error over the interval, one pose's prior weight
                    p0 = model_prior(fdr, moved_s if rest_at_pose else interval, mass)
                    c_dx = with_prior(c_dx, seen, var + p0)
                    c_mis = with_prior(c_mis, seen, var + var_last + p0)
                k_x, k_d = vo_shares(c_dx, c_mis, var, var_last)
                d_iso = k_d * mis  # the model's share of the mismatch, for (20)-(23)
                full = False
                if s != 0 and not stopped:
                    if not rest_at_pose and interval >= p.min_update_steps * dt:
                        v, fdr = iso_update(  # eqs. (20)-(23)
                            d_iso, v, fdr, interval, mass, p.gamma_1, p.gamma_2, s,
                            p.fdr_gain_interval_s,
                        )  # fmt: skip
                        full = True
                    elif rest_at_pose and moved_s >= p.min_update_steps * dt:
                        v, fdr = iso_update_from_rest(  # (19), (21)-(23) with dV = 0
                            d_iso, v, fdr, moved_s, mass, s, p.fdr_gain_interval_s
                        )
                        full = True
                    if full and s * v <= 0.0:
                        v, s, free = 0.0, 0, False
                if full and held_steps > 0:  # held at 0 while the wheels drove (iso.held_force)
                    fdr = min(fdr, held_force(held_drive, held_steps, dt))
                out.update_time_s[count], out.update_dx_m[count] = vo.time_s[j], dx
                out.update_fdr_n[count], out.update_full[count] = fdr, full
                count += 1
                x -= k_x * dx  # eq. (24) weighted: x_hat[m+1,0] = x_hat[m,K] - K_x dx
                resid, var_last = (1.0 - k_x) * dx, var
            last_time, rest_at_pose, stopped = vo.time_s[j], s == 0, False
            held_drive, held_steps = 0.0, 0
            went = False
            j += 1
        out.v_mps[k], out.x_m[k], out.fdr_n[k], out.moving[k] = v, x, fdr, s != 0
    return count
