"""kalman's loops rewritten for speed (issue 12: estimation.rts) against the forms they
replaced, kept here as the reference: equal values (np.array_equal) on a filter pass with
rest, braking and IMU shares. A reordered sum fails it (checked: F P's row 0 summed as
p0 + (t01 p1 + t02 p2))."""

from __future__ import annotations

import numpy as np
import pytest
from numba import njit

from slipcli.estimation.kalman import (
    Levels,
    Model,
    Segments,
    Store,
    _filter,
    _params,
    _with_imu,
    forward,
    transition,
)
from slipcli.estimation.kalman import N as KN
from slipcli.estimation.rts import _smooth as _kalman_smooth
from slipcli.estimation.rts import rebuild


# --- the 5x5 RTS smoother of kalman (estimation.rts._smooth) before F P on F's non-zeros ---
@njit(cache=False)
def _cholesky_solve_ref(a, b, low, out):
    """The former rts._cholesky_solve: L row by row, then each column solved in turn."""
    for i in range(KN):
        for k in range(i + 1):
            acc = a[i, k]
            for c in range(k):
                acc -= low[i, c] * low[k, c]
            low[i, k] = np.sqrt(max(acc, 1e-300)) if i == k else acc / low[k, k]
    for col in range(b.shape[1]):
        for i in range(KN):
            acc = b[i, col]
            for c in range(i):
                acc -= low[i, c] * out[c, col]
            out[i, col] = acc / low[i, i]
        for i in range(KN - 1, -1, -1):
            acc = out[i, col]
            for c in range(i + 1, KN):
                acc -= low[c, i] * out[c, col]
            out[i, col] = acc / low[i, i]


@njit(cache=False)
def _kalman_smooth_ref(length, sgn, imu_w, mass, force_model, m_f, p_f, m_p, p_p, m_s, p_s):
    nb = m_f.shape[0]
    m_s[nb - 1] = m_f[nb - 1]
    p_s[nb - 1] = p_f[nb - 1]
    phi, q = np.zeros((KN, KN)), np.zeros((KN, KN))
    fp, gain_t, low, tmp = (np.zeros((KN, KN)), np.zeros((KN, KN)), np.zeros((KN, KN)),
                            np.zeros((KN, KN)))  # fmt: skip
    dm = np.zeros(KN)
    for j in range(nb - 2, -1, -1):
        transition(phi, q, length[j], sgn[j] * (1.0 - imu_w[j]), mass, 0.0, 0.0, 0.0)
        for a in range(KN):  # F P
            for b in range(KN):
                acc = 0.0
                for c in range(KN):
                    acc += phi[a, c] * p_f[j, c, b]
                fp[a, b] = acc
        _cholesky_solve_ref(p_p[j + 1], fp, low, gain_t)
        for a in range(KN):
            dm[a] = m_s[j + 1, a] - m_p[j + 1, a]
        for a in range(KN):
            acc = m_f[j, a]
            for c in range(KN):
                acc += gain_t[c, a] * dm[c]
            m_s[j, a] = acc
        for a in range(KN):
            for b in range(KN):
                acc = 0.0
                for c in range(KN):
                    acc += gain_t[c, a] * (p_s[j + 1, c, b] - p_p[j + 1, c, b])
                tmp[a, b] = acc
        for a in range(KN):
            for b in range(KN):
                acc = p_f[j, a, b]
                for c in range(KN):
                    acc += tmp[a, c] * gain_t[c, b]
                p_s[j, a, b] = acc
        if force_model and m_s[j, 2] < 0.0:
            m_s[j, 2] = 0.0


def _kalman_pass(force_model: bool, seed: int):
    """A forward pass of kalman's filter over synthetic segments: driving, braking to rest
    (s = 0, F_dr's terms -0.0) and driving again, VO every 7th boundary."""
    rng = np.random.default_rng(seed)
    n_seg = 900
    length = np.full(n_seg, 0.02)
    length[::50] = 0.013  # cut at a VO pose
    mean_u = 15.0 + 5.0 * np.sin(np.arange(n_seg) / 9.0)
    still = np.zeros(n_seg, dtype=bool)
    wheel = 0.4 + 0.02 * rng.standard_normal(n_seg)
    mean_u[300:420], still[300:420], wheel[300:420] = -5.0, True, 0.0
    nb = n_seg + 1
    kind = np.zeros(nb, dtype=np.int64)
    kind[3::7] = 2
    kind[3] = 1
    z = np.where(kind > 0, 0.008 * np.arange(nb) + 0.005 * rng.standard_normal(nb), 0.0)
    back = np.where(kind > 0, rng.uniform(0, 0.001, nb), 0.0)
    seg = Segments(np.arange(nb, dtype=np.int64) * 20, length, mean_u * length,
                   mean_u * length**2 / 2, mean_u, still, wheel, kind, z, back,
                   np.full(nb, np.nan))  # fmt: skip
    model = Model(30.0, 0.0, 0.4, 15.0, 0.05, 3.0, 0.02, 0.01, force_model, slip0=0.03)
    levels = Levels(0.005, 0.05, 0.3, 0.004, 0.7 if force_model else 0.0, 0.001, 0.01)
    return forward(seg, model, levels), model


@pytest.mark.parametrize("force_model", [True, False])
def test_kalman_smoother_is_the_general_product_form(force_model):
    """rts._smooth (F P on F's non-zero terms, D once per entry, the Cholesky factor by columns
    and the solve by rows) against the former form (general 5x5 products, the factor by rows,
    the solve by columns): equal values (==), at rest too (s = 0), with IMU shares."""
    fp, model = _kalman_pass(force_model, 11 + force_model)
    assert (fp.sgn == 0).any()  # rest (or no force model): F_dr's terms are -0.0
    assert force_model == (fp.sgn != 0).any()
    imu_w = np.where(np.arange(fp.sgn.size) % 3 == 0, 0.3, 0.0)  # the IMU's share
    outs = []
    for kernel in (_kalman_smooth, _kalman_smooth_ref):
        m_s, p_s = np.empty_like(fp.m_f), np.empty_like(fp.p_f)
        kernel(fp.seg.length_s, fp.sgn, imu_w, 30.0, force_model, fp.m_f, fp.p_f, fp.m_p,
               fp.p_p, m_s, p_s)  # fmt: skip
        outs.append((m_s, p_s))
    (m_new, p_new), (m_old, p_old) = outs
    assert np.array_equal(m_new, m_old) and np.array_equal(p_new, p_old)
    assert not np.array_equal(m_new, fp.m_f)  # the smoother moved the states


@pytest.mark.parametrize("force_model", [True, False])
def test_filter_writes_every_stored_entry(force_model):
    """kalman.forward and rts.rebuild take np.empty for what the loops fill: every entry is
    written (the stores start as NaN here; only m_p[0], p_p[0] stay NaN), so uninitialised
    memory never reaches an output."""
    fp, model = _kalman_pass(force_model, 5)
    nb = fp.seg.bounds.size
    store = Store(np.full((nb, KN), np.nan), np.full((nb, KN, KN), np.nan),
                  np.full((nb, KN), np.nan), np.full((nb, KN, KN), np.nan),
                  np.full(nb - 1, np.nan), np.ones(nb - 1, dtype=np.bool_),
                  np.full(nb, np.nan), np.full(nb, np.nan), np.full(nb - 1, np.nan))  # fmt: skip
    levels = Levels(0.005, 0.05, 0.3, 0.004, 0.7 if force_model else 0.0, 0.001, 0.01)
    _filter(_with_imu(fp.seg), _params(model, levels), True, store)
    for got, want in zip(store[:5], (fp.m_f, fp.p_f, fp.m_p, fp.p_p, fp.sgn), strict=True):
        assert np.array_equal(got, want, equal_nan=True)
    assert np.isnan(store.m_p[0]).all() and not np.isnan(store.m_p[1:]).any()
    assert not np.isnan(store.m_f).any() and not np.isnan(store.p_f).any()
    assert np.array_equal(store.rest, fp.rest) and force_model == fp.rest.any()
    traj = rebuild(fp, np.linspace(10.0, 20.0, int(fp.seg.bounds[-1]) + 1), 1e-3, model,
                   False, int(fp.seg.bounds[-1]) + 1)  # fmt: skip
    for a in (traj.x_m, traj.v_mps, traj.fdr_n, traj.x_std_m, traj.v_std_mps):
        assert np.isfinite(a).all()
    lengths = np.diff(fp.seg.bounds)
    assert np.array_equal(traj.rest[:-1], np.repeat(fp.rest, lengths))  # the former form
    assert traj.rest[-1] == fp.rest[-1]
