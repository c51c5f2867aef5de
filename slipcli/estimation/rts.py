"""The Rauch-Tung-Striebel smoother of `kalman`'s filter and the rebuild of the fine (1 kHz)
trajectory from the stored segment states (see kalman.py for the model). Numpy + numba only;
no files.

Smoother, per segment j backwards (the filter's stored means m and covariances P, filtered
f at boundary j and predicted p at j + 1):

    C = P_f[j] F' P_p[j+1]^-1,  m_s[j] = m_f[j] + C (m_s[j+1] - m_p[j+1]),
    P_s[j] = P_f[j] + C (P_s[j+1] - P_p[j+1]) C'

Rebuild: each segment propagated from its start state with the fine input (eqs. (2), (17));
for the smoother the small mismatch with the next boundary's state (process noise) is spread
linearly over the segment.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from slipcli.estimation.compiled import compiled
from slipcli.estimation.kalman import Model, N, Pass


@compiled
def _cholesky_solve(a, b, low, out):
    """out = a^-1 b for a symmetric positive definite a (Cholesky, in place of low)."""
    for k in range(N):  # column by column: below the diagonal, independent divisions
        acc = a[k, k]
        for c in range(k):
            acc -= low[k, c] * low[k, c]
        low[k, k] = np.sqrt(max(acc, 1e-300))
        for i in range(k + 1, N):
            acc = a[i, k]
            for c in range(k):
                acc -= low[i, c] * low[k, c]
            low[i, k] = acc / low[k, k]
    # Row by row, all columns at once: each entry's operations and their order are a
    # column-by-column solve's, but the columns' divisions are independent of each other
    # and overlap (the column-by-column order chained them).
    cols = b.shape[1]
    for i in range(N):  # L y = b
        for col in range(cols):
            acc = b[i, col]
            for c in range(i):
                acc -= low[i, c] * out[c, col]
            out[i, col] = acc / low[i, i]
    for i in range(N - 1, -1, -1):  # L' x = y
        for col in range(cols):
            acc = out[i, col]
            for c in range(i + 1, N):
                acc -= low[c, i] * out[c, col]
            out[i, col] = acc / low[i, i]


@compiled
def _smooth(length, sgn, imu_w, mass, force_model, m_f, p_f, m_p, p_p, m_s, p_s):
    """Rauch-Tung-Striebel backward pass over the stored segment states (F_dr's part of the
    transition scaled by the force model's share 1 - imu_w, as in the filter: kalman_imu).

    F is the identity but for F01, F02, F12 (kalman.transition; the process noise is not
    needed here), so F P_f is taken on those terms only: row 0 is P_f's rows 0 + F01 row 1 +
    F02 row 2, row 1 is row 1 + F12 row 2, rows 2-4 are P_f's. The general product added
    terms with a factor 0.0 (a zero, finite P_f) and multiplied by 1.0; leaving them out
    changes at most the sign of a zero sum (v + (+-0) = v for v != 0), which the Cholesky
    solve (it divides by P_p's factor only), the sums and products after it carry as a
    zero: every value is equal (==; tests/test_speed_kernels_kalman.py holds the former form,
    with kalman.transition: a change to F there fails it).
    P_s,k+1 - P_p,k+1 is taken once per entry (it was taken once per row of C)."""
    nb = m_f.shape[0]
    m_s[nb - 1] = m_f[nb - 1]
    p_s[nb - 1] = p_f[nb - 1]
    fp, gain_t, low, tmp = np.zeros((N, N)), np.zeros((N, N)), np.zeros((N, N)), np.zeros((N, N))
    dp = np.zeros((N, N))
    dm = np.zeros(N)
    for j in range(nb - 2, -1, -1):
        t = length[j]
        c = -(sgn[j] * (1.0 - imu_w[j])) / mass  # transition's F01, F02, F12 (its sgn, t)
        t01, t02, t12 = t, c * t * t / 2.0, c * t
        pf = p_f[j]
        for b in range(N):  # F P on F's non-zero terms, in the general product's order
            fp[0, b] = ((0.0 + pf[0, b]) + t01 * pf[1, b]) + t02 * pf[2, b]
            fp[1, b] = (0.0 + pf[1, b]) + t12 * pf[2, b]
            for a in range(2, N):
                fp[a, b] = 0.0 + pf[a, b]
        _cholesky_solve(p_p[j + 1], fp, low, gain_t)  # C' = Pp^-1 F P, C = P F' Pp^-1
        for a in range(N):
            dm[a] = m_s[j + 1, a] - m_p[j + 1, a]
        for a in range(N):  # xs = x + C (xs+ - xp+)
            acc = m_f[j, a]
            for c_ in range(N):
                acc += gain_t[c_, a] * dm[c_]
            m_s[j, a] = acc
        for a in range(N):  # D = Ps+ - Pp+
            for b in range(N):
                dp[a, b] = p_s[j + 1, a, b] - p_p[j + 1, a, b]
        for a in range(N):  # Ps = P + C D C'
            for b in range(N):
                acc = 0.0
                for c_ in range(N):
                    acc += gain_t[c_, a] * dp[c_, b]
                tmp[a, b] = acc
        for a in range(N):
            for b in range(N):
                acc = pf[a, b]
                for c_ in range(N):
                    acc += tmp[a, c_] * gain_t[c_, b]
                p_s[j, a, b] = acc
        if force_model and m_s[j, 2] < 0.0:
            m_s[j, 2] = 0.0  # F_dr >= 0


@compiled
def _rebuild(u, imu, imu_w, bounds, dt, mass, force_model, sgn, rest, m_b, m_end, p_a, p_b,
             p_last, blend, x_out, v_out, f_out, xs_out, vs_out, rest_out, j0, j1):  # fmt: skip
    """The fine trajectory: each segment propagated from its start state m_b[j] with the
    fine input (eqs. (2), (17); shared with the IMU's acceleration `imu` in the ratio imu_w[j],
    kalman_imu); with `blend`, the mismatch with m_end[j + 1] at the
    segment's end is spread linearly over it. Standard deviations are interpolated
    linearly from p_a[j] (start) to p_b[j + 1] (end; at the last boundary `p_last` instead).
    rest_out[k] = rest[j] over segment j. Segments j0..j1 - 1."""
    last = bounds.size - 1
    for j in range(j0, j1):
        b, e = bounds[j], bounds[j + 1]
        pb = p_last if j + 1 == last else p_b[j + 1]
        x, v, f = m_b[j, 0], m_b[j, 1], m_b[j, 2]
        w_imu = imu_w[j]
        for k in range(b, e):
            x_out[k], v_out[k], f_out[k] = x, v, f
            a = 0.0
            if force_model and not rest[j]:
                a = (1.0 - w_imu) * (u[k] - sgn[j] * f) / mass
                if w_imu > 0.0:
                    a += w_imu * imu[k]
            x += dt * v + 0.5 * dt * dt * a  # eq. (17)
            v += dt * a  # eq. (2)
        dx, dv = m_end[j + 1, 0] - x, m_end[j + 1, 1] - v
        sx0, sx1 = np.sqrt(p_a[j, 0, 0]), np.sqrt(pb[0, 0])
        sv0, sv1 = np.sqrt(p_a[j, 1, 1]), np.sqrt(pb[1, 1])
        resting = rest[j]
        for k in range(b, e):
            rest_out[k] = resting
            w = (k - b) / (e - b)
            if blend:
                x_out[k] += w * dx
                v_out[k] += w * dv
            xs_out[k] = sx0 + w * (sx1 - sx0)
            vs_out[k] = sv0 + w * (sv1 - sv0)
    if j1 == last:
        n = bounds[-1]
        x_out[n], v_out[n], f_out[n] = m_end[-1, 0], m_end[-1, 1], m_end[-1, 2]
        xs_out[n], vs_out[n] = np.sqrt(p_last[0, 0]), np.sqrt(p_last[1, 1])
        rest_out[n] = rest[last - 1] if last > 0 else False


def smooth(fp: Pass, model: Model) -> tuple[np.ndarray, np.ndarray]:
    """(means, covariances) of the RTS smoother at the segment boundaries, from the forward
    pass `fp` of `model`.
    """
    m_s, p_s = np.empty_like(fp.m_f), np.empty_like(fp.p_f)
    _smooth(fp.seg.length_s, fp.sgn, fp.imu_w, float(model.mass_kg), bool(model.force_model),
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
            n: int, imu_mps2: np.ndarray | None = None) -> Trajectory:  # fmt: skip
    """The fine trajectory (n samples of step dt_s, input force_n) of the filter fp (causal:
    each segment predicted from its start) or, `smoothed`, of the smoother (blended to the
    smoothed states at both ends); model: the filter's fixed part; imu_mps2: the IMU's
    dV/dt on the grid [m/s^2] the filter was given (kalman.make_segments), or None.
    """
    if smoothed:
        m_s, p_s = smooth(fp, model)
        m_b, m_end, p_a, p_b, p_last = m_s, m_s, p_s, p_s, p_s[-1]
    else:  # the prediction's covariance at each segment's end, the filter's at the last
        m_b, m_end, p_a, p_b, p_last = fp.m_f, fp.m_f, fp.p_f, fp.p_p, fp.p_f[-1]
    bounds = fp.seg.bounds
    # _rebuild fills every sample from bounds[0] on; before it (the estimator's start) zeros.
    # np.empty, not np.zeros: from memory glibc kept, calloc would clear 5 x 29 MB an hour.
    x, v, f, xs, vs = (np.empty(n) for _ in range(5))
    rest = np.empty(n, dtype=np.bool_)
    for a in (x, v, f, xs, vs, rest):
        a[: bounds[0]] = 0
    imu = np.zeros(n) if imu_mps2 is None else np.nan_to_num(imu_mps2, nan=0.0)
    args = (np.ascontiguousarray(force_n, dtype=float), imu, fp.imu_w, bounds, float(dt_s),
            float(model.mass_kg), bool(model.force_model), fp.sgn, fp.rest, m_b, m_end,
            p_a, p_b, p_last, bool(smoothed), x, v, f, xs, vs, rest)  # fmt: skip
    _rebuild(*args, 0, bounds.size - 1)
    return Trajectory(x, v, f, xs, vs, rest)
