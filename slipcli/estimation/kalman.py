"""`kalman` / `smoothed`: the paper's motion model (eq. (2)) as a Kalman filter, and its
Rauch-Tung-Striebel smoother. Numpy + numba only; no files.

State z = [x, V, F_dr, b, o]; input u = sum F_x_hat, the driving force observer's output
(eq. (1)); s = direction of motion. Per fine step dt (the paper's eqs. (2), (17)):

    a = (u - s F_dr) / M,   x+ = x + dt V + dt^2/2 a,   V+ = V + dt a,   F_dr+ = F_dr (+ walk)

and b = V_w - V, the wheels' slip velocity, a random walk (added to the paper: slip is not
white noise; modelled as white, 100 wheel speeds a second would pin V to the slipping wheels),
and o, VO's frame offset, a constant (added: VO measures x - o).

Macro steps. The filter runs on a coarse grid of "segments" (about 10 ms, cut also at every
VO pose), whose prediction integrates the fine input exactly, because the model is linear in
u: over L fine steps of a segment of length T = L dt,

    x+ = x + T V - s T^2/(2M) F_dr + (dt^2/M) sum_k (L - 1 - k + 1/2) u_k
    V+ = V - s T/M F_dr + (dt/M) sum_k u_k

Process noise (continuous white noise, discretised exactly): white acceleration of density
q_a (the force model's error), random walks of F_dr (density q_f) and of b (density q_b).
Only the segment means and covariances are stored (5 + 25 floats each, filtered and
predicted: 173 MB for an hour at 10 ms, plus 86 MB smoothed), then the fine trajectory is
rebuilt from the segment states plus the integrated input between them; for the smoother
the small mismatch at a segment's end (process noise) is spread linearly over the segment.

Measurements (sequential scalar updates, in this order at a segment's end):
- wheel speed V_w (mean of both wheels, eq. (3)): z = V + b, variance
  sigma_w^2 + (k_slip (V_w - V_pred - b_pred))^2, so where the wheels disagree with the force
  model (slip changing) they count less, and where they agree they count fully; where the
  force model is poor (large q_a) V follows the wheels' changes, and b, the slow part of
  the slip, is held by VO;
- at rest, instead, a zero-velocity update V = 0 (rest: both wheels still for the whole
  segment, |u| <= F_dr_hat, and |V_hat| <= epsilon; a locked wheel sliding keeps |V_hat| up,
  so it is not taken for rest). At rest the body does not move: no input, no resistance;
- a VO pose at time t_vo <= t (the segment's end): z = x(t_vo) - o = x - (t - t_vo) V - o.
  The first pose sets o's prior mean (VO's frame anchored to the estimate, as B does) with
  a prior std of VO_FRAME_STD_M, then is a measurement like the others; only poses after
  the first enter the likelihood.
F_dr_hat is kept >= 0 (projected after each step).

Baselines reuse the same loop with no force model (`force_model=False`): s = 0, no input, no
ZUPT, no slip state (z = V), constant wheel variance: the constant-velocity filter of wheel
speed + VO (F_dr and b then decoupled, never measured).
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from slipcli.estimation.compiled import compiled

SEGMENT_S = 0.01  # macro step of the filter
TUNE_POSES = 300  # noise levels are fitted on the log's start up to this many VO poses,
TUNE_MIN_S = 120.0  # but on at least this long a stretch (or the whole log)
N = 5  # state size: x, V, F_dr, b (the slip velocity V_w - V), o (VO frame offset)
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
    slip_walk_mps_per_rts: float


@dataclass(frozen=True)
class Segments:
    """The macro grid: boundaries (fine sample indices) and per-segment input sums."""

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
) -> Segments:
    """Cut time_s (step dt_s) from `start` into segments of about `segment_s`, also at each VO
    pose (its first sample at or after it; of poses on one sample the first); force_n: sum
    F_x_hat; wheel_mps: mean V_w; still: both wheels still [bool]; vo_time_s, vo_x_m, vo_std_m."""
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
    return Segments(bounds, seg_len, sum_u, sum_wu, mean_u, still_seg,
                    np.ascontiguousarray(wheel_mps[bounds[1:]], dtype=float),
                    vo_kind, vo_z, vo_back, vo_var)  # fmt: skip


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
def _transition(phi, q, t, sgn, mass, qa, qf, qb):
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
def _filter(
    length, sum_u, sum_wu, mean_u, still, wheel_end, vo_kind, vo_z, vo_back, vo_var,
    mass, qa, qf, qb, var_w, slip2, var_zupt, var_vo, v_rest, force_model, m0, p0,
    store, m_f, p_f, m_p, p_p, sgn_out, rest_out, nu_out, s_out,
):  # fmt: skip
    """The forward pass over the segments; returns -2 log-likelihood of the VO innovations.
    With `store`, filtered (m_f, p_f: boundary j) and predicted (m_p, p_p: boundary j + 1
    before its updates) means and covariances, the direction s and rest flag per segment,
    and each boundary's VO innovation and its variance are written.
    """
    m = m0.copy()
    P = p0.copy()
    phi, q = np.zeros((N, N)), np.zeros((N, N))
    h, ph = np.zeros(N), np.zeros(N)
    nll = 0.0
    if vo_kind[0] == 1:  # a pose at the start: o from it (its prior), then measured
        m[4] = m[0] - vo_back[0] * m[1] - vo_z[0]
        h[:] = 0.0
        h[0], h[1], h[4] = 1.0, -vo_back[0], -1.0
        r = vo_var[0] if vo_var[0] == vo_var[0] else var_vo
        nu, s = _scalar_update(m, P, h, vo_z[0], r, ph)
        if store:
            nu_out[0] = nu
            s_out[0] = s
    if store:
        m_f[0] = m
        p_f[0] = P
    for j in range(length.size):
        v, f = m[1], m[2]
        rest = False
        sgn = 0.0
        if force_model:
            rest = still[j] and abs(mean_u[j]) <= max(f, 0.0) and abs(v) <= v_rest
            if not rest:
                if abs(v) > v_rest:
                    sgn = 1.0 if v > 0 else -1.0
                elif wheel_end[j] != 0.0:
                    sgn = 1.0 if wheel_end[j] > 0 else -1.0
                elif mean_u[j] != 0.0:
                    sgn = 1.0 if mean_u[j] > 0 else -1.0
        _transition(phi, q, length[j], sgn, mass, qa, qf, qb)
        t01, t02, t12 = phi[0, 1], phi[0, 2], phi[1, 2]  # F: identity but for these three
        m[0] += t01 * m[1] + t02 * m[2]  # x = F x + B u
        m[1] += t12 * m[2]
        if force_model and not rest:
            m[0] += sum_wu[j] / mass
            m[1] += sum_u[j] / mass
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
            sgn_out[j] = sgn
            rest_out[j] = rest
        h[:] = 0.0
        if rest:
            h[1] = 1.0
            _scalar_update(m, P, h, 0.0, var_zupt, ph)  # ZUPT: z = V = 0
        else:
            h[1] = 1.0
            if force_model:
                h[3] = 1.0  # V_w = V + b
            d = wheel_end[j] - m[1] - h[3] * m[3]
            _scalar_update(m, P, h, wheel_end[j], var_w + slip2 * d * d, ph)  # wheel speed
        kind = vo_kind[j + 1]
        if kind > 0:
            if kind == 1:  # the first pose: o's prior mean from it (VO's frame anchored)
                m[4] = m[0] - vo_back[j + 1] * m[1] - vo_z[j + 1]
            r = vo_var[j + 1] if vo_var[j + 1] == vo_var[j + 1] else var_vo  # NaN: not given
            h[:] = 0.0
            h[0], h[1], h[4] = 1.0, -vo_back[j + 1], -1.0  # z = x(t_vo) - o = x - (t - t_vo) V - o
            nu, s = _scalar_update(m, P, h, vo_z[j + 1], r, ph)
            if kind == 2:
                nll += np.log(s) + nu * nu / s
            if store:
                nu_out[j + 1] = nu
                s_out[j + 1] = s
        if force_model and m[2] < 0.0:
            m[2] = 0.0  # F_dr >= 0
        if store:
            m_f[j + 1] = m
            p_f[j + 1] = P
    return nll


@compiled
def _cholesky_solve(a, b, low, out):
    """out = a^-1 b for a symmetric positive definite a (Cholesky, in place of low)."""
    for i in range(N):
        for k in range(i + 1):
            acc = a[i, k]
            for c in range(k):
                acc -= low[i, c] * low[k, c]
            low[i, k] = np.sqrt(max(acc, 1e-300)) if i == k else acc / low[k, k]
    for col in range(b.shape[1]):
        for i in range(N):  # L y = b
            acc = b[i, col]
            for c in range(i):
                acc -= low[i, c] * out[c, col]
            out[i, col] = acc / low[i, i]
        for i in range(N - 1, -1, -1):  # L' x = y
            acc = out[i, col]
            for c in range(i + 1, N):
                acc -= low[c, i] * out[c, col]
            out[i, col] = acc / low[i, i]


@compiled
def _smooth(length, sgn, mass, force_model, m_f, p_f, m_p, p_p, m_s, p_s):
    """Rauch-Tung-Striebel backward pass over the stored segment states."""
    nb = m_f.shape[0]
    m_s[nb - 1] = m_f[nb - 1]
    p_s[nb - 1] = p_f[nb - 1]
    phi, q = np.zeros((N, N)), np.zeros((N, N))
    fp, gain_t, low, tmp = np.zeros((N, N)), np.zeros((N, N)), np.zeros((N, N)), np.zeros((N, N))
    dm = np.zeros(N)
    for j in range(nb - 2, -1, -1):
        _transition(phi, q, length[j], sgn[j], mass, 0.0, 0.0, 0.0)
        for a in range(N):  # F P
            for b in range(N):
                acc = 0.0
                for c in range(N):
                    acc += phi[a, c] * p_f[j, c, b]
                fp[a, b] = acc
        _cholesky_solve(p_p[j + 1], fp, low, gain_t)  # C' = Pp^-1 F P, C = P F' Pp^-1
        for a in range(N):
            dm[a] = m_s[j + 1, a] - m_p[j + 1, a]
        for a in range(N):  # xs = x + C (xs+ - xp+)
            acc = m_f[j, a]
            for c in range(N):
                acc += gain_t[c, a] * dm[c]
            m_s[j, a] = acc
        for a in range(N):  # Ps = P + C (Ps+ - Pp+) C'
            for b in range(N):
                acc = 0.0
                for c in range(N):
                    acc += gain_t[c, a] * (p_s[j + 1, c, b] - p_p[j + 1, c, b])
                tmp[a, b] = acc
        for a in range(N):
            for b in range(N):
                acc = p_f[j, a, b]
                for c in range(N):
                    acc += tmp[a, c] * gain_t[c, b]
                p_s[j, a, b] = acc
        if force_model and m_s[j, 2] < 0.0:
            m_s[j, 2] = 0.0  # F_dr >= 0


@compiled
def _rebuild(u, bounds, dt, mass, force_model, sgn, rest, m_b, m_end, p_a, p_b, blend,
             x_out, v_out, f_out, xs_out, vs_out, j0, j1):  # fmt: skip
    """The fine trajectory: each segment propagated from its start state m_b[j] with the
    fine input (eqs. (2), (17)); with `blend`, the mismatch with m_end[j + 1] at the
    segment's end is spread linearly over it. Standard deviations are interpolated
    linearly from p_a[j] (start) to p_b[j + 1] (end). Segments j0..j1 - 1 (two threads)."""
    for j in range(j0, j1):
        b, e = bounds[j], bounds[j + 1]
        x, v, f = m_b[j, 0], m_b[j, 1], m_b[j, 2]
        for k in range(b, e):
            x_out[k], v_out[k], f_out[k] = x, v, f
            a = 0.0
            if force_model and not rest[j]:
                a = (u[k] - sgn[j] * f) / mass
            x += dt * v + 0.5 * dt * dt * a  # eq. (17)
            v += dt * a  # eq. (2)
        dx, dv = m_end[j + 1, 0] - x, m_end[j + 1, 1] - v
        sx0, sx1 = np.sqrt(p_a[j, 0, 0]), np.sqrt(p_b[j + 1, 0, 0])
        sv0, sv1 = np.sqrt(p_a[j, 1, 1]), np.sqrt(p_b[j + 1, 1, 1])
        for k in range(b, e):
            w = (k - b) / (e - b)
            if blend:
                x_out[k] += w * dx
                v_out[k] += w * dv
            xs_out[k] = sx0 + w * (sx1 - sx0)
            vs_out[k] = sv0 + w * (sv1 - sv0)
    if j1 == bounds.size - 1:
        n = bounds[-1]
        x_out[n], v_out[n], f_out[n] = m_end[-1, 0], m_end[-1, 1], m_end[-1, 2]
        xs_out[n], vs_out[n] = np.sqrt(p_b[-1, 0, 0]), np.sqrt(p_b[-1, 1, 1])


@dataclass(frozen=True)
class Model:
    """The filter's fixed inputs besides the segments: mass, the start state, the mode."""

    mass_kg: float
    x0_m: float
    v0_mps: float
    fdr0_n: float
    v0_std_mps: float
    fdr0_std_n: float
    slip0_std_mps: float
    rest_speed_mps: float  # |V_hat| at or below this can be rest (ZUPT)
    force_model: bool = True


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


def _args(seg: Segments, model: Model, lv: Levels) -> tuple:
    m0 = np.array([model.x0_m, model.v0_mps, model.fdr0_n, 0.0, 0.0])
    p0 = np.diag(
        [1e-12, model.v0_std_mps**2, model.fdr0_std_n**2, model.slip0_std_mps**2,
         VO_FRAME_STD_M**2]
    )  # fmt: skip
    return (
        seg.length_s, seg.sum_u, seg.sum_wu, seg.mean_u, seg.still, seg.wheel_end,
        seg.vo_kind, seg.vo_z, seg.vo_back_s, seg.vo_var, float(model.mass_kg),
        float(lv.accel_mps2_per_rthz) ** 2, float(lv.fdr_walk_n_per_rts) ** 2,
        float(lv.slip_walk_mps_per_rts) ** 2,
        float(lv.wheel_speed_std_mps) ** 2, float(lv.slip_gain) ** 2,
        float(lv.zupt_std_mps) ** 2, float(lv.vo_std_m) ** 2,
        float(model.rest_speed_mps), bool(model.force_model), m0, p0,
    )  # fmt: skip


def neg_log_likelihood(seg: Segments, model: Model, lv: Levels) -> float:
    """-2 log-likelihood (constant aside) of the VO innovations for seg, model, lv; no storage."""
    e1, e3 = np.zeros((1, N)), np.zeros((1, N, N))
    z1, zb = np.zeros(1), np.zeros(1, dtype=np.bool_)
    return float(_filter(*_args(seg, model, lv), False, e1, e3, e1, e3, z1, zb, z1, z1))


def forward(seg: Segments, model: Model, lv: Levels) -> Pass:
    """The filter over seg with model and lv, storing what the smoother and the rebuild need."""
    nb = seg.bounds.size
    m_f, m_p = np.zeros((nb, N)), np.zeros((nb, N))
    p_f, p_p = np.zeros((nb, N, N)), np.zeros((nb, N, N))
    m_p[0], p_p[0] = np.nan, np.nan
    sgn, rest = np.zeros(nb - 1), np.zeros(nb - 1, dtype=np.bool_)
    nu, s = np.full(nb, np.nan), np.full(nb, np.nan)
    nll = _filter(*_args(seg, model, lv), True, m_f, p_f, m_p, p_p, sgn, rest, nu, s)
    return Pass(seg, m_f, p_f, m_p, p_p, sgn, rest, nu, s, float(nll))


def smooth(fp: Pass, model: Model) -> tuple[np.ndarray, np.ndarray]:
    """(means, covariances) of the RTS smoother at the boundaries, from fp (forward) and model."""
    m_s, p_s = np.empty_like(fp.m_f), np.empty_like(fp.p_f)
    _smooth(fp.seg.length_s, fp.sgn, float(model.mass_kg), bool(model.force_model),
            fp.m_f, fp.p_f, fp.m_p, fp.p_p, m_s, p_s)  # fmt: skip
    return m_s, p_s


@dataclass(frozen=True)
class Trajectory:
    """Fine-grid output from `start` on (samples before it are left for the caller)."""

    x_m: np.ndarray
    v_mps: np.ndarray
    fdr_n: np.ndarray
    x_std_m: np.ndarray
    v_std_mps: np.ndarray
    rest: np.ndarray


def rebuild(fp: Pass, force_n: np.ndarray, dt_s: float, model: Model, smoothed: bool,
            n: int) -> Trajectory:  # fmt: skip
    """The fine trajectory (n samples of step dt_s, input force_n) of the filter fp (causal:
    each segment predicted from its start) or, `smoothed`, of the smoother (blended to the
    smoothed states at both ends); model: the filter's fixed part."""
    if smoothed:
        m_s, p_s = smooth(fp, model)
        m_b, m_end, p_a, p_b = m_s, m_s, p_s, p_s
    else:
        p_b = fp.p_p.copy()
        p_b[-1] = fp.p_f[-1]
        m_b, m_end, p_a = fp.m_f, fp.m_f, fp.p_f
    x, v, f = np.zeros(n), np.zeros(n), np.zeros(n)
    xs, vs = np.zeros(n), np.zeros(n)
    bounds = fp.seg.bounds
    args = (np.ascontiguousarray(force_n, dtype=float), bounds, float(dt_s),
            float(model.mass_kg), bool(model.force_model), fp.sgn, fp.rest, m_b, m_end,
            p_a, p_b, bool(smoothed), x, v, f, xs, vs)  # fmt: skip
    nseg = bounds.size - 1
    with ThreadPoolExecutor(max_workers=2) as pool:  # the loop releases the GIL
        list(pool.map(lambda r: _rebuild(*args, *r), ((0, nseg // 2), (nseg // 2, nseg))))
    rest = np.zeros(n, dtype=np.bool_)
    lengths = np.diff(bounds)
    rest[bounds[0] : bounds[-1]] = np.repeat(fp.rest, lengths)
    rest[bounds[-1]] = fp.rest[-1] if fp.rest.size else False
    return Trajectory(x, v, f, xs, vs, rest)
