"""The per-sample loops rewritten for speed (issue 12: estimation.heading_kernel,
estimation.planar_kernel) against the forms they replaced, bit for bit: the heading filter
and smoother in 3x3 arrays (the former kernel, kept here as the reference), the planar
layer's numpy expressions and np.interp. A changed product order, a dropped zero term or a
missed numpy rule (an exact knot, a NaN fallback) fails np.array_equal."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numba import njit

from slipcli.estimation.dfo import QUANTUM_FLOOR_RAD, encoder_quantum_rad
from slipcli.estimation.heading import STRAIGHT_RAD, step_rate, vo_yaw_noise_guess, wrap
from slipcli.estimation.heading_fit import (
    _segment_sums,
    _segment_sums_no_gyro,
    segment_sums,
    segments,
)
from slipcli.estimation.heading_kernel import (
    _filter,
    _filter_no_gyro,
    _smooth,
    _smooth_no_gyro,
    heading_filter,
)
from slipcli.estimation.planar import _reckoned_at, dead_reckon
from slipcli.estimation.planar_kernel import (
    interp_sorted,
    reckon,
    wheel_step_rate,
    y_std_causal,
)


# --- the former array-form heading kernel (estimation/heading.py before the scalar form) ---
@njit(cache=False)
def _wrap(a):
    return (a + math.pi) % (2 * math.pi) - math.pi


@njit(cache=False)
def _sym_inv(p, out):
    """The inverse of a symmetric 3x3 `p` into `out` (cofactors)."""
    c00 = p[1, 1] * p[2, 2] - p[1, 2] * p[1, 2]
    c01 = p[0, 2] * p[1, 2] - p[0, 1] * p[2, 2]
    c02 = p[0, 1] * p[1, 2] - p[0, 2] * p[1, 1]
    c11 = p[0, 0] * p[2, 2] - p[0, 2] * p[0, 2]
    c12 = p[0, 1] * p[0, 2] - p[0, 0] * p[1, 2]
    c22 = p[0, 0] * p[1, 1] - p[0, 1] * p[0, 1]
    det = p[0, 0] * c00 + p[0, 1] * c01 + p[0, 2] * c02
    out[0, 0], out[0, 1], out[0, 2] = c00 / det, c01 / det, c02 / det
    out[1, 0], out[1, 1], out[1, 2] = c01 / det, c11 / det, c12 / det
    out[2, 0], out[2, 1], out[2, 2] = c02 / det, c12 / det, c22 / det


@njit(cache=False)
def _predict(p, f, q):
    """p <- f p f' + diag(q) in place, for f = I except its first row (1, f01, f02)."""
    f01, f02 = f[0, 1], f[0, 2]
    p01 = p[0, 1] + f01 * p[1, 1] + f02 * p[1, 2]
    p02 = p[0, 2] + f01 * p[1, 2] + f02 * p[2, 2]
    p[0, 0] += f01 * (p[0, 1] + p01) + f02 * (p[0, 2] + p02) + q[0]
    p[0, 1] = p[1, 0] = p01
    p[0, 2] = p[2, 0] = p02
    p[1, 1] += q[1]
    p[2, 2] += q[2]


@njit(cache=False)
def _update(x, p, h, inn, r, ph):
    """Scalar measurement with row h, innovation inn, noise r: x, p in place; returns the
    innovation variance."""
    for i in range(3):
        ph[i] = p[i, 0] * h[0] + p[i, 1] * h[1] + p[i, 2] * h[2]
    s = h[0] * ph[0] + h[1] * ph[1] + h[2] * ph[2] + r
    for i in range(3):
        x[i] += ph[i] / s * inn
    for i in range(3):
        for j in range(3):
            p[i, j] -= ph[i] * ph[j] / s
    return s


@njit(cache=False)
def _transition(k, dt, rate, gyro, has_gyro, s_wheel, q_gyro, q_bias, q_scale, f, q):
    """F, diag(Q) and the input u of step k -> k+1 (module docstring): yaw' = w_g (g - b)
    + w_w (1 + c) Omega_w; without a gyro w_g = 0."""
    sw = s_wheel[k]
    wg = sw / (q_gyro + sw) if has_gyro else 0.0
    ww = 1.0 - wg
    f[0, 1], f[0, 2] = -wg * dt, ww * rate[k] * dt
    q[0] = (wg * q_gyro if has_gyro else sw) * dt
    q[1], q[2] = q_bias * dt, q_scale * dt
    return ((wg * gyro[k] if has_gyro else 0.0) + ww * rate[k]) * dt


@njit(cache=False)
def _heading_filter(  # noqa: PLR0913, PLR0915
    dt,
    rate,
    gyro,
    has_gyro,
    s_wheel,
    vo_index,
    vo_yaw,
    r_vo,
    p0_yaw,
    q_gyro,
    q_bias,
    p0_bias,
    q_scale,
    p0_scale,
    smooth,
):
    """Kalman filter (and RTS smoother) on [yaw, gyro bias b, wheel-rate scale error c].
    Without a gyro b is inert (variance 1, never measured). Returns yaw, b, c, var(yaw) and
    -2 log likelihood of the VO yaw innovations after the first pose."""
    n = rate.shape[0]
    out = np.empty((n, 3))
    var = np.empty(n)
    m = n if smooth else 1
    cov = np.empty((m, 6))  # filtered covariance: 00 01 02 11 12 22
    x = np.zeros(3)
    p = np.zeros((3, 3))
    p[0, 0], p[1, 1], p[2, 2] = p0_yaw, p0_bias if has_gyro else 1.0, p0_scale
    qb = q_bias if has_gyro else 0.0
    f = np.eye(3)
    q = np.zeros(3)
    h = np.zeros(3)
    tmp = np.empty((3, 3))
    ph = np.empty(3)
    nll = 0.0
    j = 0
    for k in range(n):
        if k > 0:
            u = _transition(k - 1, dt, rate, gyro, has_gyro, s_wheel, q_gyro, qb, q_scale, f, q)
            x[0] += u + f[0, 1] * x[1] + f[0, 2] * x[2]
            _predict(p, f, q)
        if has_gyro:  # g - Omega_w = b + c Omega_w + e_g - e_w
            h[0], h[1], h[2] = 0.0, 1.0, rate[k]
            inn = gyro[k] - rate[k] - x[1] - rate[k] * x[2]
            _update(x, p, h, inn, (q_gyro + s_wheel[k]) / dt, ph)
        h[0], h[1], h[2] = 1.0, 0.0, 0.0
        while j < vo_index.shape[0] and vo_index[j] == k:
            r = r_vo if j > 0 else 0.0  # the first pose is VO's frame: exact
            inn = _wrap(vo_yaw[j] - x[0])
            s = _update(x, p, h, inn, r, ph)
            if j > 0:
                nll += math.log(s) + inn * inn / s
            j += 1
        out[k, 0], out[k, 1], out[k, 2] = x[0], x[1], x[2]
        var[k] = p[0, 0]
        if smooth:
            cov[k, 0], cov[k, 1], cov[k, 2] = p[0, 0], p[0, 1], p[0, 2]
            cov[k, 3], cov[k, 4], cov[k, 5] = p[1, 1], p[1, 2], p[2, 2]
    if not smooth:
        return out[:, 0].copy(), out[:, 1].copy(), out[:, 2].copy(), var, nll
    # Rauch-Tung-Striebel, in place: x_s,k = x_f,k + C (x_s,k+1 - x_p,k+1),
    # P_s,k = P_f,k + C (P_s,k+1 - P_p,k+1) C', C = P_f,k F' P_p,k+1^-1.
    pf = np.empty((3, 3))
    pp = np.empty((3, 3))
    ipp = np.empty((3, 3))
    gain = np.empty((3, 3))
    d = np.empty((3, 3))
    dx = np.empty(3)
    for k in range(n - 2, -1, -1):
        u = _transition(k, dt, rate, gyro, has_gyro, s_wheel, q_gyro, qb, q_scale, f, q)
        c = cov[k]
        pf[0, 0], pf[0, 1], pf[0, 2] = c[0], c[1], c[2]
        pf[1, 0], pf[1, 1], pf[1, 2] = c[1], c[3], c[4]
        pf[2, 0], pf[2, 1], pf[2, 2] = c[2], c[4], c[5]
        for a in range(3):
            for b in range(3):
                pp[a, b] = pf[a, b]
        _predict(pp, f, q)
        _sym_inv(pp, ipp)
        for a in range(3):  # tmp = P_f F'
            for b in range(3):
                tmp[a, b] = pf[a, 0] * f[b, 0] + pf[a, 1] * f[b, 1] + pf[a, 2] * f[b, 2]
        for a in range(3):
            for b in range(3):
                gain[a, b] = tmp[a, 0] * ipp[0, b] + tmp[a, 1] * ipp[1, b] + tmp[a, 2] * ipp[2, b]
        xp0 = out[k, 0] + u + f[0, 1] * out[k, 1] + f[0, 2] * out[k, 2]
        dx[0], dx[1], dx[2] = (
            out[k + 1, 0] - xp0,
            out[k + 1, 1] - out[k, 1],
            out[k + 1, 2] - out[k, 2],
        )
        for a in range(3):
            out[k, a] += gain[a, 0] * dx[0] + gain[a, 1] * dx[1] + gain[a, 2] * dx[2]
        s = cov[k + 1]
        d[0, 0], d[0, 1], d[0, 2] = s[0] - pp[0, 0], s[1] - pp[0, 1], s[2] - pp[0, 2]
        d[1, 1], d[1, 2], d[2, 2] = s[3] - pp[1, 1], s[4] - pp[1, 2], s[5] - pp[2, 2]
        d[1, 0], d[2, 0], d[2, 1] = d[0, 1], d[0, 2], d[1, 2]
        for a in range(3):  # tmp = C D
            for b in range(3):
                tmp[a, b] = gain[a, 0] * d[0, b] + gain[a, 1] * d[1, b] + gain[a, 2] * d[2, b]
        for a in range(3):
            for b in range(a, 3):
                pf[a, b] += tmp[a, 0] * gain[b, 0] + tmp[a, 1] * gain[b, 1] + tmp[a, 2] * gain[b, 2]
        c[0], c[1], c[2], c[3], c[4], c[5] = (
            pf[0, 0],
            pf[0, 1],
            pf[0, 2],
            pf[1, 1],
            pf[1, 2],
            pf[2, 2],
        )
        var[k] = pf[0, 0]
    return out[:, 0].copy(), out[:, 1].copy(), out[:, 2].copy(), var, nll


def _inputs(n, with_gyro, seed):
    rng = np.random.default_rng(seed)
    rate = np.repeat(rng.normal(0.0, 0.3, n // 50 + 1), 50)[:n] + rng.normal(0, 1e-3, n)
    rate[: n // 4] = 0.0  # a straight start: zero rates exactly
    gyro = rate * 1.05 + 0.01 + rng.normal(0.0, 0.01, n) if with_gyro else np.zeros(1)
    s_wheel = (2e-3 + 0.05 * np.abs(rate)) ** 2
    index = np.sort(rng.choice(np.arange(n), size=n // 200, replace=False)).astype(np.int64)
    index[1] = index[0]  # two poses on one sample
    vo_yaw = np.cumsum(rate)[index] * 1e-3 + rng.normal(0.0, 3e-3, index.size) + 3.1
    return rate, gyro, s_wheel, index, vo_yaw


@pytest.mark.parametrize("with_gyro", [False, True])
@pytest.mark.parametrize("smooth", [False, True])
def test_heading_kernel_is_the_array_form_bit_for_bit(with_gyro, smooth):
    n = 20_000
    rate, gyro, s_wheel, index, vo_yaw = _inputs(n, with_gyro, 3 + with_gyro)
    args = (1e-3, rate, gyro, with_gyro, s_wheel, index, vo_yaw, 2e-5, 10.0, 1e-6,
            1e-8 if with_gyro else 0.0, 4e-4, 1e-6, 0.09, smooth)  # fmt: skip
    ref = _heading_filter(*args)
    # without a gyro: P_f's 02 and 22 only (n x 2), and b not written (inert, +0)
    layouts = [6] if with_gyro else [2, 6]
    for width in layouts:
        out = [np.empty(n) for _ in range(4)]
        out[1] = np.empty(n if with_gyro else 1)
        nll = heading_filter(*args, *out, np.empty((n if smooth else 1, width)))
        for i, (mine, theirs) in enumerate(zip(out, ref[:4], strict=True)):
            if i == 1 and not with_gyro:
                assert not np.any(theirs) and not np.any(np.signbit(theirs))  # b: +0
                continue
            assert np.array_equal(mine, theirs)
            assert np.array_equal(np.signbit(mine), np.signbit(theirs))
        assert nll == ref[4]
    assert out[0].min() < math.pi < out[0].max()  # the inputs turn past pi (VO yaw wraps)


@njit(cache=False)
def _reckon_ref(along, yaw, x0, y0):
    n = along.shape[0]
    x, y = np.empty(n), np.empty(n)
    x[0], y[0] = x0, y0
    for k in range(1, n):
        ds = along[k] - along[k - 1]
        if ds == 0.0:
            x[k], y[k] = x[k - 1], y[k - 1]
            continue
        mid = 0.5 * (yaw[k] + yaw[k - 1])
        x[k] = x[k - 1] + ds * math.cos(mid)
        y[k] = y[k - 1] + ds * math.sin(mid)
    return x, y


def test_reckon_and_its_path_are_the_former_loop_and_cumsum():
    rng = np.random.default_rng(5)
    n = 30_000
    along = np.cumsum(np.where(rng.random(n) < 0.3, 0.0, rng.normal(1e-3, 1e-3, n)))
    yaw = np.repeat(rng.normal(0.0, 2.0, n // 100), 100)  # held between "poses", as causal
    yaw[::7] += 1e-3  # and changing
    yaw[5] = -0.0
    x, y, path = np.empty(n), np.empty(n), np.empty(n)
    reckon(along, yaw, 0.5, -2.0, x, y, path)
    rx, ry = _reckon_ref(along, yaw, 0.5, -2.0)
    assert np.array_equal(x, rx) and np.array_equal(y, ry)
    assert np.array_equal(path, np.concatenate(([0.0], np.cumsum(np.abs(np.diff(along))))))


def test_y_std_causal_is_the_numpy_expression():
    rng = np.random.default_rng(6)
    n, m = 20_000, 40
    time_s = np.arange(n) * 1e-3
    t = np.sort(rng.uniform(0.5, 19.0, m))
    t[3] = t[2]  # two poses at one time
    t[10] = time_s[np.searchsorted(time_s, t[10])]  # a pose exactly on a sample
    assert np.all(np.diff(t) >= 0)
    pa, pb, pc = rng.uniform(1e-6, 1e-4, m), rng.uniform(-1e-6, 1e-6, m), rng.uniform(1e-6, 1e-4, m)
    yaw_i = rng.normal(0.0, 2.0, m)
    path = np.cumsum(np.abs(rng.normal(0, 1e-3, n)))
    s_i = np.interp(t, time_s, path)
    yaw = np.repeat(rng.normal(0.0, 2.0, n // 500), 500)
    along = rng.uniform(0.0, 0.01, n)
    drift = 0.02
    # estimation.planar.y_std's causal branch as it was, in numpy
    j = np.maximum(np.searchsorted(t, time_s, side="right") - 1, 0)
    grow = (drift * np.abs(path - s_i[j])) ** 2
    sn, cs = np.sin(yaw_i[j]), np.cos(yaw_i[j])
    across = sn * sn * pa[j] - 2.0 * sn * cs * pb[j] + cs * cs * pc[j] + grow
    sy, cy = np.sin(yaw), np.cos(yaw)
    ref = np.sqrt(sy * sy * along**2 + cy * cy * across)
    sn_i, cs_i = np.sin(yaw_i), np.cos(yaw_i)
    pose_across = sn_i * sn_i * pa - 2.0 * sn_i * cs_i * pb + cs_i * cs_i * pc
    out = np.empty(n)
    y_std_causal(time_s, t, s_i, pose_across, path, yaw, along, drift, out)
    assert np.array_equal(out, ref)


def test_interp_sorted_is_np_interp():
    rng = np.random.default_rng(7)
    xp = np.sort(rng.uniform(0.0, 10.0, 50))
    xp[20] = xp[19]  # a repeated knot
    fp = rng.normal(0.0, 1.0, (3, 50))
    fp[1, 30] = np.inf  # the NaN fallbacks: inf - inf next to it
    fp[2, 40] = fp[2, 41] = np.inf
    x = np.sort(np.concatenate([rng.uniform(-1.0, 11.0, 5000), xp, [xp[-1]] * 3]))
    out = np.empty((3, x.size))
    interp_sorted(x, xp, fp, out, 0)
    for row in range(3):
        assert np.array_equal(out[row], np.interp(x, xp, fp[row]), equal_nan=True)
    one = np.empty((1, x.size))  # a single knot
    interp_sorted(x, xp[:1], fp[:1, :1], one, 0)
    assert np.array_equal(one[0], np.interp(x, xp[:1], fp[0, :1]))
    # onto: the first rows added onto what out holds (the smoothed planar layer's x, y)
    base = rng.normal(0.0, 5.0, (3, x.size))
    base[0, :10] = -0.0
    onto = base.copy()
    interp_sorted(x, xp, fp, onto, 2)
    for row in range(2):
        want = np.interp(x, xp, fp[row])
        want += base[row]  # the former form: out[row] = interp, then out[row] += x
        assert np.array_equal(onto[row], want, equal_nan=True)
        assert np.array_equal(np.signbit(onto[row]), np.signbit(want))
    assert np.array_equal(onto[2], np.interp(x, xp, fp[2]), equal_nan=True)


def test_wheel_step_rate_is_step_rate_of_wheel_yaw():
    rng = np.random.default_rng(8)
    angle_l = np.cumsum(rng.normal(0.01, 0.01, 5000)) + 3.0
    angle_r = np.cumsum(rng.normal(0.012, 0.01, 5000)) - 1.0
    scale = 0.05 / (1.3 * 0.4)
    ref = step_rate(((angle_r - angle_r[0]) - (angle_l - angle_l[0])) * scale, 1e-3)
    out = np.empty(angle_l.size)
    wheel_step_rate(angle_l, angle_r, scale, 1e-3, out)
    assert np.array_equal(out, ref)


def test_encoder_quantum_is_the_smallest_step_numpy_finds():
    rng = np.random.default_rng(9)
    angles = (np.round(np.cumsum(rng.normal(0, 0.01, 4000)), 3), np.cumsum(rng.random(4000)))
    angles[0][100] = np.nan  # NaN steps are not steps
    ref = min(
        float(np.min(steps[steps > QUANTUM_FLOOR_RAD]))
        for steps in (np.abs(np.diff(a)) for a in angles)
    )
    assert encoder_quantum_rad(angles, 0.0) == ref
    assert encoder_quantum_rad((np.zeros(10),), 0.0) == QUANTUM_FLOOR_RAD


def test_reckoned_at_is_np_interp_of_the_whole_track():
    rng = np.random.default_rng(10)
    n = 20_000
    time_s = np.arange(n) * 1e-3
    along = np.cumsum(np.where(rng.random(n) < 0.2, 0.0, rng.uniform(0.0, 1e-3, n)))
    yaw = np.cumsum(rng.normal(0.0, 1e-3, n))
    times = np.sort(np.concatenate([rng.uniform(-1.0, 21.0, 300), time_s[[0, 5, 999, n - 1]]]))
    x, y = dead_reckon(along, yaw)
    px, py = _reckoned_at(times, time_s, along, yaw)
    assert np.array_equal(px, np.interp(times, time_s, x))
    assert np.array_equal(py, np.interp(times, time_s, y))


def test_heading_smoother_without_gyro_is_the_general_one():
    """_smooth_no_gyro (the terms that are not zeros) against _smooth, on the same filtered
    pass: equal values (==), b left +0, on inputs with exact zero rates."""
    n = 20_000
    rate, gyro, s_wheel, index, vo_yaw = _inputs(n, False, 5)
    args = (1e-3, rate, gyro, False, s_wheel, index, vo_yaw, 2e-5, 10.0, 1e-6, 0.0, 4e-4,
            1e-6, 0.09)  # fmt: skip
    cov = np.empty((n, 6))  # all six entries of P_f, as _smooth needs
    heading_filter(*args, True, *[np.empty(n) for _ in range(4)], cov)  # fills P_f
    filtered = [np.empty(n) for _ in range(4)]
    filtered[1][:] = 0.0  # b, not written without a gyro: +0, as the former kernel left it
    heading_filter(*args, False, *filtered, np.empty((1, 6)))
    assert not np.any(cov[:, [1, 4]]) and np.all(cov[:, 3] == 1.0)  # b inert in P_f
    assert np.array_equal(cov[:, 0], filtered[3])  # P_f's 00 is the filtered var
    yaw, bias, scale, var = (a.copy() for a in filtered)
    _smooth(1e-3, rate, gyro, False, s_wheel, 1e-6, 0.0, 1e-6, cov, yaw, bias, scale, var)
    mine = [a.copy() for a in filtered]
    _smooth_no_gyro(1e-3, rate, s_wheel, 1e-6, cov, 2, 5, mine[0], mine[2], mine[3])
    for got, want in zip(mine, (yaw, bias, scale, var), strict=True):
        assert np.array_equal(got, want)
    narrow = [a.copy() for a in filtered]  # the n x 2 layout (02, 22) gives the same
    _smooth_no_gyro(1e-3, rate, s_wheel, 1e-6, np.ascontiguousarray(cov[:, [2, 5]]), 0, 1,
                    narrow[0], narrow[2], narrow[3])  # fmt: skip
    for got, want in zip(narrow, mine, strict=True):
        assert np.array_equal(got, want)
    assert not np.any(mine[1]) and not np.any(np.signbit(mine[1]))  # b: +0 throughout
    assert not np.array_equal(mine[0], filtered[0])  # the smoother did move the yaw


@pytest.mark.parametrize("width", [2, 6])
def test_heading_filter_without_gyro_is_the_general_loop(width):
    """_filter_no_gyro (b's part as constants) against _filter with has_gyro False: equal
    values and sign bits, the filtered covariance in either layout, on inputs with exact zero
    rates and two poses on one sample; and the general loop's b, P01, P11, P12 are the
    constants the specialised one assumes."""
    n = 20_000
    rate, gyro, s_wheel, index, vo_yaw = _inputs(n, False, 9)
    head = (1e-3, rate, gyro, False, s_wheel, index, vo_yaw, 2e-5, 10.0, 1e-6, 0.0, 4e-4,
            1e-6, 0.09, True)  # fmt: skip
    general = [np.empty(n) for _ in range(4)]
    cov6 = np.empty((n, 6))
    nll = _filter(*head, *general, cov6)
    cov = np.empty((n, width))
    mine = [np.empty(n) for _ in range(3)]
    nll2 = _filter_no_gyro(1e-3, rate, gyro, s_wheel, index, vo_yaw, 2e-5, 10.0, 1e-6, 1e-6,
                           0.09, True, *mine, cov)  # fmt: skip
    assert nll2 == nll
    for got, want in zip(mine, (general[0], general[2], general[3]), strict=True):
        assert np.array_equal(got, want)
        assert np.array_equal(np.signbit(got), np.signbit(want))
    want_cov = cov6 if width == 6 else cov6[:, [2, 5]]
    assert np.array_equal(cov, want_cov) and np.array_equal(np.signbit(cov), np.signbit(want_cov))
    assert not np.any(cov6[:, [1, 4]]) and not np.any(np.signbit(cov6[:, [1, 4]]))
    assert np.all(cov6[:, 3] == 1.0)


def test_vo_yaw_noise_guess_sums_only_the_rates_it_needs():
    """The wheels' yaw at the poses from the rates before the last pose: the former whole-log
    cumsum's numbers (a running sum's prefix), bit for bit."""
    rng = np.random.default_rng(12)
    n, dt = 50_000, 1e-3
    rate = rng.normal(0.0, 0.3, n)
    index = np.sort(rng.choice(np.arange(n // 2), size=300, replace=False)).astype(np.int64)
    psi_whole = np.concatenate(([0.0], np.cumsum(rate[:-1]) * dt))[index]
    last = int(index[-1])
    psi_part = np.concatenate(([0.0], np.cumsum(rate[:last]) * dt))[index]
    assert np.array_equal(psi_part, psi_whole)
    vo_yaw = psi_whole + rng.normal(0.0, 3e-3, index.size)

    def former(dt_s, rate, index, vo_yaw):  # heading.vo_yaw_noise_guess before
        psi = np.concatenate(([0.0], np.cumsum(rate[:-1]) * dt_s))[index]
        wheel = np.diff(psi)
        d = wrap(np.diff(vo_yaw) - wheel)
        straight = np.abs(wheel) < STRAIGHT_RAD
        if np.count_nonzero(straight) >= 3:
            d = d[straight]
        mad = float(np.median(np.abs(d - np.median(d)))) if d.size else 0.0
        return float(np.clip(1.4826 * mad / np.sqrt(2.0), 1e-5, 0.5))

    assert vo_yaw_noise_guess(dt, rate, index, vo_yaw) == former(dt, rate, index, vo_yaw)
    one = index[:1]
    assert vo_yaw_noise_guess(dt, rate, one, vo_yaw[:1]) == former(dt, rate, one, vo_yaw[:1])


def test_heading_fit_sums_without_gyro_are_the_general_loops():
    """heading_fit's per-segment sums without a gyro (w_g = 0.0 written in) against the
    general loop with has_gyro False: columns 0-4 equal, sign bits too, on rates with exact
    zeros (0.0 + r keeps -0.0 from becoming a sum's sign)."""
    n = 20_000
    rate, _, _, index, _ = _inputs(n, False, 13)
    rate[100:140] = -0.0
    turn = rate * 0.9 + 0.01
    start, _ = segments(1e-3, n, index)
    want = np.empty((start.size, 11))
    _segment_sums(1e-3, start, rate, turn, np.zeros(1), False, 2e-3, 0.05, 1e-6, want)
    got = np.empty((start.size, 11))
    _segment_sums_no_gyro(1e-3, start, rate, turn, 2e-3, 0.05, got)
    assert np.array_equal(got[:, :5], want[:, :5])
    assert np.array_equal(np.signbit(got[:, :5]), np.signbit(want[:, :5]))
    assert np.array_equal(segment_sums(1e-3, start, rate, turn, np.zeros(1), False, 2e-3, 0.05,
                                       1e-6)[:, :5], want[:, :5])  # fmt: skip
