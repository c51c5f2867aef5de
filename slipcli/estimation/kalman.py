"""`kalman` / `smoothed`: the paper's motion model (eq. (2)) as a Kalman filter (its
Rauch-Tung-Striebel smoother and the fine-grid rebuild are in rts.py). Numpy + numba only;
no files.

State z = [x, V, F_dr, lambda, o]; input u = sum F_x_hat, the driving force observer's output
(eq. (1)); s = direction of motion. Per fine step dt (the paper's eqs. (2), (17)):

    a = (u - s F_dr) / M,   x+ = x + dt V + dt^2/2 a,   V+ = V + dt a,   F_dr+ = F_dr (+ walk)

and lambda, the wheels' slip ratio in the paper's driving form (eq. (4): lambda =
(V_w - V) / V_w, so V_w = V + lambda V_w), a random walk (added to the paper: slip is not
white noise; modelled as white, 100 wheel speeds a second would pin V to the slipping
wheels). A slip *ratio* rather than a slip velocity V_w - V, because at a steady force the
ratio stays put while the speed changes: a velocity state had to re-learn the slip from
VO after every speed change (sparse VO: 1.7x the wheel-speed smoother's error, now 0.4x).
Its prior (mean and std) comes from the log: VO against wheel odometry (fusion.slip_prior).
o is VO's frame offset, a constant (added: VO measures x - o).

Macro steps. The filter runs on a coarse grid of "segments" (about 20 ms, cut also at every
VO pose), whose prediction integrates the fine input exactly, because the model is linear in
u: over L fine steps of a segment of length T = L dt,

    x+ = x + T V - s T^2/(2M) F_dr + (dt^2/M) sum_k (L - 1 - k + 1/2) u_k
    V+ = V - s T/M F_dr + (dt/M) sum_k u_k

Process noise (continuous white noise, discretised exactly): white acceleration of density
q_a (the force model's error), random walks of F_dr (density q_f) and of lambda (density q_b).
Only the segment means and covariances are stored (5 + 25 floats each, filtered and
predicted: 86 MB for an hour at 20 ms, plus 43 MB smoothed), then the fine trajectory is
rebuilt from the segment states plus the integrated input between them; for the smoother
the small mismatch at a segment's end (process noise) is spread linearly over the segment.

Measurements (sequential scalar updates, in this order at a segment's end):
- wheel speed V_w (mean of both wheels, eq. (3)): z = V_w = V + lambda V_w (H = [0, 1, 0,
  V_w, 0], linear given the measured V_w), variance
  sigma_w^2 + (k_slip (V_w - V_pred - lambda_pred V_w))^2, so where the wheels disagree with
  the force model (slip changing) they count less, and where they agree they count fully;
  where the force model is poor (large q_a) V follows the wheels' changes, and lambda, the
  slow part of the slip, is held by VO;
- at rest, instead, a zero-velocity update V = 0 at the segment's start and again at its end
  (rest: both wheels still for the whole segment, |u| <= F_dr_hat, and |V_hat| <= epsilon; a
  locked wheel sliding keeps |V_hat| up, so it is not taken for rest). At rest the body does
  not move: no input, no resistance, no white acceleration (else x's variance grew while
  standing and x, not o, took a VO pose's disagreement with the others). (At the start too,
  because the wheels are known to be still all through the segment: with only the end's
  update, a V_hat of a few mm/s left by the braking force model crept on through the first
  rest segment);
- a VO pose at time t_vo <= t (the segment's end): z = x(t_vo - d) - o = x - (d + t -
  t_vo) V - o, d how late VO's stamps are (below, "The clocks").
  o's prior (Model.frame0_m, frame0_std_m) is the median over the first poses taken near
  the start (fusion.frame_prior), so that no single pose sets VO's frame; every pose is
  then a measurement and enters the likelihood. Where fewer than 3 poses are near the
  start, the first pose sets o's prior mean (VO's frame anchored to the estimate, as B
  does) with a prior std of VO_FRAME_STD_M, and only the poses after it enter the
  likelihood.
F_dr_hat is kept >= 0 (projected after each step).

The clocks. A VO pose stamped t_vo shows the body at the wheels' time t_vo - d (d: VO's
stamps behind the wheels' clock, its latency; Model.vo_offset_s, from the robot file or the
log: vo_clock.py), so it is compared with x - (d + back) V. (Not compensated: every input
passes the observer's low-pass 1/(tau s + 1), so x and V are the body's LPF[x], LPF[V],
tau + dt/2 behind it, 10.5 ms for the paper's robot; experiments/clock.patch measures that.)

Baselines reuse the same loop with no force model (`force_model=False`): s = 0, no input, no
ZUPT, no slip state (z = V), constant wheel variance: the constant-velocity filter of wheel
speed + VO (F_dr and lambda then decoupled, never measured).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from slipcli.estimation.compiled import compiled
from slipcli.estimation.kalman_imu import imu_update

SEGMENT_S = 0.02  # macro step of the filter (10 ms: same accuracy on `--set own`, 2x time)
TUNE_POSES = 120  # noise levels are fitted on the log's start up to this many VO poses,
TUNE_MIN_S = 120.0  # but on at least this long a stretch (or the whole log)
N = 5  # state size: x, V, F_dr, lambda (slip ratio (V_w - V) / V_w), o (VO frame offset)
VO_FRAME_STD_M = 10.0  # prior of o around the first pose's value: effectively unknown


@dataclass(frozen=True)
class Levels:
    """Resolved noise levels (all numbers)."""

    vo_std_m: float
    accel_mps2_per_rthz: float
    fdr_walk_n_per_rts: float
    wheel_speed_std_mps: float
    slip_gain: float
    zupt_std_mps: float
    slip_walk_per_rts: float
    imu_accel_mps2_per_rthz: float = np.inf  # the IMU's noise density; inf: no IMU


class Segments(NamedTuple):
    """The macro grid: boundaries (fine sample indices) and per-segment input sums (a named
    tuple, so the compiled loops take it whole)."""

    bounds: np.ndarray  # int64, boundary j is fine sample bounds[j]
    length_s: np.ndarray  # T_j
    sum_u: np.ndarray  # dt/M-free: dt * sum u_k
    sum_wu: np.ndarray  # dt^2 * sum (L - 1 - k + 1/2) u_k
    mean_u: np.ndarray
    still: np.ndarray  # both wheels still over the whole segment
    wheel_end: np.ndarray  # V_w at the segment's end
    vo_kind: np.ndarray  # per boundary: 0 none, 1 anchor, 2 measurement
    vo_z: np.ndarray  # per boundary: VO x relative to the anchor pose
    vo_back_s: np.ndarray  # per boundary: t_boundary - t_vo
    vo_var: np.ndarray  # per boundary: VO variance if known (message), else NaN
    # The IMU (kalman_imu), per segment; None: no IMU (filled in by _with_imu)
    imu_mean: np.ndarray | None = None  # mean IMU dV/dt [m/s^2], NaN where not all covered
    imu_sum: np.ndarray | None = None  # dt * sum a_k (as sum_u, of the IMU's acceleration)
    imu_sum_w: np.ndarray | None = None  # dt^2 * sum (L - 1 - k + 1/2) a_k


def _with_imu(seg: Segments) -> Segments:
    """seg with its IMU fields filled (NaN means, zero sums: no IMU) where they are None."""
    if seg.imu_mean is not None:
        return seg
    k = seg.length_s.size
    return seg._replace(imu_mean=np.full(k, np.nan), imu_sum=np.zeros(k), imu_sum_w=np.zeros(k))


def make_segments(
    time_s: np.ndarray,
    dt_s: float,
    start: int,
    force_n: np.ndarray,
    wheel_mps: np.ndarray,
    still: np.ndarray,
    vo_time_s: np.ndarray,
    vo_x_m: np.ndarray,
    vo_std_m: np.ndarray | None,
    segment_s: float,
    imu_mps2: np.ndarray | None = None,
) -> Segments:
    """Cut time_s (step dt_s) from `start` into segments of about `segment_s`, also at each VO
    pose (its first sample at or after it; of poses on one sample the first); force_n: sum
    F_x_hat; wheel_mps: mean V_w; still: both wheels still [bool]; vo_time_s, vo_x_m, vo_std_m;
    imu_mps2: the IMU's dV/dt on the same grid [m/s^2] (NaN where none), or None."""
    n = time_s.size
    step = max(1, int(round(segment_s / dt_s)))
    regular = np.arange(start, n, step, dtype=np.int64)
    vo_time_s = np.asarray(vo_time_s, dtype=float)
    keep = (vo_time_s >= time_s[start]) & (vo_time_s <= time_s[-1])
    vo_t, vo_x = vo_time_s[keep], vo_x_m[keep]
    vo_s = None if vo_std_m is None else vo_std_m[keep]
    vo_idx = np.searchsorted(time_s, vo_t, side="left").astype(np.int64)
    vo_idx, first = np.unique(vo_idx, return_index=True)
    vo_t, vo_x = vo_t[first], vo_x[first]
    mask = np.zeros(n, dtype=np.bool_)
    mask[regular], mask[vo_idx], mask[n - 1] = True, True, True
    bounds = np.flatnonzero(mask).astype(np.int64)
    nb = bounds.size
    seg_len = np.diff(bounds).astype(float) * dt_s
    sum_u, sum_wu, mean_u = np.empty(nb - 1), np.empty(nb - 1), np.empty(nb - 1)
    still_seg = np.empty(nb - 1, dtype=np.bool_)
    _segment_sums(np.ascontiguousarray(force_n, dtype=float), still, bounds, float(dt_s),
                  sum_u, sum_wu, mean_u, still_seg)  # fmt: skip
    vo_kind = np.zeros(nb, dtype=np.int64)
    vo_z, vo_back, vo_var = np.zeros(nb), np.zeros(nb), np.full(nb, np.nan)
    if vo_idx.size:
        at = np.searchsorted(bounds, vo_idx)
        vo_kind[at] = 2
        vo_kind[at[0]] = 1
        vo_z[at] = vo_x - vo_x[0]
        vo_back[at] = time_s[vo_idx] - vo_t
        if vo_s is not None:
            vo_var[at] = vo_s[first] ** 2
    imu_mean, imu_sum, imu_sum_w = np.full(nb - 1, np.nan), np.zeros(nb - 1), np.zeros(nb - 1)
    if imu_mps2 is not None:  # a NaN sample leaves its segment's mean NaN: no IMU there
        covered = np.empty(nb - 1, dtype=np.bool_)
        _segment_sums(np.ascontiguousarray(imu_mps2, dtype=float), np.ones(n, dtype=np.bool_),
                      bounds, float(dt_s), imu_sum, imu_sum_w, imu_mean, covered)  # fmt: skip
        imu_sum[~np.isfinite(imu_mean)], imu_sum_w[~np.isfinite(imu_mean)] = 0.0, 0.0
    return Segments(bounds, seg_len, sum_u, sum_wu, mean_u, still_seg,
                    np.ascontiguousarray(wheel_mps[bounds[1:]], dtype=float),
                    vo_kind, vo_z, vo_back, vo_var, imu_mean, imu_sum, imu_sum_w)  # fmt: skip


@compiled
def _segment_sums(u, still, bounds, dt, sum_u, sum_wu, mean_u, still_seg):
    """Per segment: dt sum u_k, dt^2 sum (L-1-k+1/2) u_k, the mean of u, wheels still."""
    for j in range(bounds.size - 1):
        b, e = bounds[j], bounds[j + 1]
        a0, a1, st = 0.0, 0.0, True
        for k in range(b, e):
            a0 += u[k]
            a1 += (e - 1 - k + 0.5) * u[k]
            st = st and still[k + 1]
        sum_u[j], sum_wu[j] = dt * a0, dt * dt * a1
        mean_u[j] = a0 / (e - b)
        still_seg[j] = st


@compiled
def _scalar_update(m, P, h, z, r, ph):
    """One scalar measurement z = h m + noise(r); returns (innovation, its variance)."""
    for a in range(N):  # P H'
        acc = 0.0
        for b in range(N):
            acc += P[a, b] * h[b]
        ph[a] = acc
    s = r  # S = H P H' + R
    nu = z  # y = z - H x
    for a in range(N):
        s += h[a] * ph[a]
        nu -= h[a] * m[a]
    for a in range(N):  # x = x + K y, K = P H' / S
        m[a] += ph[a] / s * nu
    for a in range(N):  # P = P - K S K' (= (I - K H) P)
        for b in range(N):
            P[a, b] -= ph[a] * ph[b] / s
    return nu, s


@compiled
def _vo_update(m, P, h, ph, kind, z, back, r, par):
    """A VO pose z = x(t_vo - d) - o = x + (ahead - back) V - o (back = t - t_vo, ahead =
    par.vo_ahead_s = -d: the clocks, module docstring); kind 1: the first pose, 2: others.
    Returns (innovation, its variance, its -2 log-likelihood term)."""
    anchored = par.frame_std_m > 0.0
    shift = par.vo_ahead_s - back
    if kind == 1 and not anchored:  # o's prior mean from the first pose (VO's frame anchored)
        m[4] = m[0] + shift * m[1] - z
    h[:] = 0.0
    h[0], h[1], h[4] = 1.0, shift, -1.0
    nu, s = _scalar_update(m, P, h, z, r, ph)
    if kind == 1 and not anchored:  # its innovation is 0 by construction
        return nu, s, 0.0
    return nu, s, np.log(s) + nu * nu / s  # -2 log L term: log S + y^2 / S


@compiled
def transition(phi, q, t, sgn, mass, qa, qf, qb):
    """Phi and Q of one segment of length t (continuous white noise, discretised exactly)."""
    c = -sgn / mass
    phi[:, :] = 0.0
    for a in range(N):
        phi[a, a] = 1.0
    phi[0, 1], phi[0, 2], phi[1, 2] = t, c * t * t / 2.0, c * t
    t2, t3 = t * t, t * t * t
    q[:, :] = 0.0
    q[0, 0] = qa * t3 / 3.0 + qf * c * c * t2 * t3 / 20.0
    q[0, 1] = qa * t2 / 2.0 + qf * c * c * t2 * t2 / 8.0
    q[0, 2] = qf * c * t3 / 6.0
    q[1, 1] = qa * t + qf * c * c * t3 / 3.0
    q[1, 2] = qf * c * t2 / 2.0
    q[2, 2] = qf * t
    q[3, 3] = qb * t
    q[1, 0], q[2, 0], q[2, 1] = q[0, 1], q[0, 2], q[1, 2]


@compiled
def _filter(seg, par, store, out):
    """The forward pass over the segments `seg` (Segments) with `par` (FilterParams); returns
    -2 log-likelihood of the VO innovations. With `store`, `out` (Store) receives filtered
    (m_f, p_f: boundary j) and predicted (m_p, p_p: boundary j + 1 before its updates) means
    and covariances, the direction s and rest flag per segment, and each boundary's VO
    innovation and its variance.
    """
    length, mean_u, still, wheel_end = seg.length_s, seg.mean_u, seg.still, seg.wheel_end
    vo_kind, vo_z, vo_back, vo_var = seg.vo_kind, seg.vo_z, seg.vo_back_s, seg.vo_var
    mass, force_model, var_vo, var_zupt = par.mass_kg, par.force_model, par.var_vo, par.var_zupt
    m_f, p_f, m_p, p_p = out.m_f, out.p_f, out.m_p, out.p_p
    m = par.m0.copy()
    P = par.p0.copy()
    phi, q = np.zeros((N, N)), np.zeros((N, N))
    h, ph = np.zeros(N), np.zeros(N)
    nll = 0.0
    if vo_kind[0] == 1:  # a pose at the start
        r = vo_var[0] if vo_var[0] == vo_var[0] else var_vo
        nu, s, term = _vo_update(m, P, h, ph, 1, vo_z[0], vo_back[0], r, par)
        nll += term
        if store:
            out.nu[0] = nu
            out.s[0] = s
    if store:
        m_f[0] = m
        p_f[0] = P
    for j in range(length.size):
        v, f = m[1], m[2]
        rest = False
        sgn = 0.0
        if force_model:
            rest = still[j] and abs(mean_u[j]) <= max(f, 0.0) and abs(v) <= par.v_rest_mps
            if not rest:  # s = sgn(V), else the wheels' direction, else the force's
                if abs(v) > par.v_rest_mps:
                    sgn = 1.0 if v > 0 else -1.0
                elif wheel_end[j] != 0.0:
                    sgn = 1.0 if wheel_end[j] > 0 else -1.0
                elif mean_u[j] != 0.0:
                    sgn = 1.0 if mean_u[j] > 0 else -1.0
        if rest:  # the wheels are still over the whole segment: V = 0 from its start on
            h[:] = 0.0
            h[1] = 1.0
            _scalar_update(m, P, h, 0.0, var_zupt, ph)  # ZUPT at the segment's start
            if store:
                m_f[j] = m
                p_f[j] = P
        # --- IMU (kalman_imu.py): dV/dt measured observes F_dr, then shares the input ---
        w_imu = 0.0
        if force_model and not rest and sgn != 0.0:
            w_imu = imu_update(m, P, h, ph, length[j], sgn, mass, mean_u[j],
                               seg.imu_mean[j], par.qa, par.qi)  # fmt: skip
            if store and w_imu > 0.0:
                m_f[j] = m
                p_f[j] = P
        qa = 0.0 if rest else par.qa  # at rest the body does not move: no white acceleration
        transition(phi, q, length[j], sgn * (1.0 - w_imu), mass, qa * (1.0 - w_imu),
                   par.qf, par.qb)  # Phi, Q  # fmt: skip
        t01, t02, t12 = phi[0, 1], phi[0, 2], phi[1, 2]  # F: identity but for these three
        m[0] += t01 * m[1] + t02 * m[2]  # x = F x + B u
        m[1] += t12 * m[2]
        if force_model and not rest:  # B u: eq. (2) integrated over the segment's input
            m[0] += (1.0 - w_imu) * seg.sum_wu[j] / mass + w_imu * seg.imu_sum_w[j]
            m[1] += (1.0 - w_imu) * seg.sum_u[j] / mass + w_imu * seg.imu_sum[j]
        for b in range(N):  # P = F P F' + Q: rows (F P), then columns ((F P) F'), then Q
            P[0, b] += t01 * P[1, b] + t02 * P[2, b]
            P[1, b] += t12 * P[2, b]
        for a in range(N):
            P[a, 0] += t01 * P[a, 1] + t02 * P[a, 2]
            P[a, 1] += t12 * P[a, 2]
        for a in range(N):
            for b in range(N):
                P[a, b] += q[a, b]
        if store:
            m_p[j + 1] = m
            p_p[j + 1] = P
            out.sgn[j] = sgn
            out.rest[j] = rest
            out.imu_w[j] = w_imu
        h[:] = 0.0
        if rest:
            h[1] = 1.0
            _scalar_update(m, P, h, 0.0, var_zupt, ph)  # ZUPT: z = V = 0
        else:
            h[1] = 1.0
            if force_model:
                h[3] = wheel_end[j]  # V_w = V + lambda V_w
            d = wheel_end[j] - m[1] - h[3] * m[3]  # R = sigma_w^2 + (k d)^2, d the innovation
            _scalar_update(m, P, h, wheel_end[j], par.var_w + par.slip2 * d * d, ph)
        kind = vo_kind[j + 1]
        if kind > 0:
            r = vo_var[j + 1] if vo_var[j + 1] == vo_var[j + 1] else var_vo  # NaN: not given
            nu, s, term = _vo_update(m, P, h, ph, kind, vo_z[j + 1], vo_back[j + 1], r, par)
            nll += term
            if store:
                out.nu[j + 1] = nu
                out.s[j + 1] = s
        if force_model and m[2] < 0.0:
            m[2] = 0.0  # F_dr >= 0
        if store:
            m_f[j + 1] = m
            p_f[j + 1] = P
    return nll


@dataclass(frozen=True)
class Model:
    """The filter's fixed inputs besides the segments: mass, the start state, the mode."""

    mass_kg: float
    x0_m: float
    v0_mps: float
    fdr0_n: float
    v0_std_mps: float
    fdr0_std_n: float
    slip0_std: float  # the slip ratio's prior std [-]
    rest_speed_mps: float  # |V_hat| at or below this can be rest (ZUPT)
    force_model: bool = True
    slip0: float = 0.0  # the slip ratio's prior mean
    frame0_m: float = 0.0  # o's prior mean (VO's frame offset), used where frame0_std_m > 0
    frame0_std_m: float = 0.0  # o's prior std; 0: o from the first pose (diffuse prior)
    vo_offset_s: float = 0.0  # d: VO's stamps behind the wheels' clock [s] (vo_clock.py)


@dataclass(frozen=True)
class Pass:
    """The stored forward pass (and, when smoothed, the backward pass) over the segments."""

    seg: Segments
    m_f: np.ndarray
    p_f: np.ndarray
    m_p: np.ndarray
    p_p: np.ndarray
    sgn: np.ndarray
    rest: np.ndarray
    nu: np.ndarray
    s: np.ndarray
    nll: float
    imu_w: np.ndarray  # per segment: the IMU's share of the input (kalman_imu.imu_update)


class FilterParams(NamedTuple):
    """The compiled filter's numbers: the model and the squared noise levels."""

    mass_kg: float
    qa: float  # white acceleration density^2 [m^2/s^3]
    qf: float  # F_dr walk density^2 [N^2/s]
    qb: float  # slip-ratio walk density^2 [1/s]
    var_w: float  # wheel-speed variance at no slip [m^2/s^2]
    slip2: float  # slip gain^2
    var_zupt: float  # zero-velocity update variance [m^2/s^2]
    var_vo: float  # VO variance where a pose has none [m^2]
    v_rest_mps: float  # |V_hat| at or below this can be rest
    force_model: bool
    frame_std_m: float  # o's prior std from the first poses (m0[4] its mean); 0: anchored
    m0: np.ndarray  # start mean
    p0: np.ndarray  # start covariance
    qi: float = np.inf  # IMU acceleration noise density^2 [m^2/s^3]; inf: no IMU
    vo_ahead_s: float = 0.0  # -d [s]: a pose is compared with x + (this - back) V


class Store(NamedTuple):
    """Where the compiled filter writes its pass (see _filter)."""

    m_f: np.ndarray
    p_f: np.ndarray
    m_p: np.ndarray
    p_p: np.ndarray
    sgn: np.ndarray
    rest: np.ndarray
    nu: np.ndarray
    s: np.ndarray
    imu_w: np.ndarray


def _params(model: Model, lv: Levels) -> FilterParams:
    framed = model.frame0_std_m > 0.0
    m0 = np.array([model.x0_m, model.v0_mps, model.fdr0_n, model.slip0,
                   model.frame0_m if framed else 0.0])  # fmt: skip
    p0 = np.diag(
        [1e-12, model.v0_std_mps**2, model.fdr0_std_n**2, model.slip0_std**2,
         model.frame0_std_m**2 if framed else VO_FRAME_STD_M**2]
    )  # fmt: skip
    return FilterParams(
        mass_kg=float(model.mass_kg),
        qa=float(lv.accel_mps2_per_rthz) ** 2,
        qf=float(lv.fdr_walk_n_per_rts) ** 2,
        qb=float(lv.slip_walk_per_rts) ** 2,
        var_w=float(lv.wheel_speed_std_mps) ** 2,
        slip2=float(lv.slip_gain) ** 2,
        var_zupt=float(lv.zupt_std_mps) ** 2,
        var_vo=float(lv.vo_std_m) ** 2,
        v_rest_mps=float(model.rest_speed_mps),
        force_model=bool(model.force_model),
        frame_std_m=float(model.frame0_std_m),
        m0=m0,
        p0=p0,
        qi=float(lv.imu_accel_mps2_per_rthz) ** 2,
        vo_ahead_s=-float(model.vo_offset_s),
    )


def neg_log_likelihood(seg: Segments, model: Model, lv: Levels) -> float:
    """-2 log-likelihood (constant aside) of the VO innovations for seg, model, lv; no storage."""
    e1, e3 = np.zeros((1, N)), np.zeros((1, N, N))
    z1, zb = np.zeros(1), np.zeros(1, dtype=np.bool_)
    store = Store(e1, e3, e1, e3, z1, zb, z1, z1, z1)
    return float(_filter(_with_imu(seg), _params(model, lv), False, store))


def forward(seg: Segments, model: Model, lv: Levels) -> Pass:
    """The filter over seg with model and lv, storing what the smoother and the rebuild need."""
    nb = seg.bounds.size
    # _filter writes every entry but these NaNs (np.empty: calloc would clear 88 MB an hour
    # where glibc reuses freed memory)
    m_f, m_p = np.empty((nb, N)), np.empty((nb, N))
    p_f, p_p = np.empty((nb, N, N)), np.empty((nb, N, N))
    m_p[0], p_p[0] = np.nan, np.nan
    sgn, rest = np.empty(nb - 1), np.empty(nb - 1, dtype=np.bool_)
    nu, s = np.full(nb, np.nan), np.full(nb, np.nan)
    imu_w = np.zeros(nb - 1)
    store = Store(m_f, p_f, m_p, p_p, sgn, rest, nu, s, imu_w)
    nll = _filter(_with_imu(seg), _params(model, lv), True, store)
    return Pass(seg, m_f, p_f, m_p, p_p, sgn, rest, nu, s, float(nll), imu_w)
