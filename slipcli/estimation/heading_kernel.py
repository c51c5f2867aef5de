"""The heading filter's compiled loop on the time base (estimation.heading): the Kalman filter
and Rauch-Tung-Striebel smoother on [yaw, gyro bias b, wheel-rate scale error c]. numba, no
files.

The state and the symmetric covariance are kept in scalars (x0..x2; p00, p01, p02, p11, p12,
p22), not in 3x3 arrays: the arrays' loads and stores on every step were most of the loop's
time (0.22 s of an hour's causal filter, 0.66 s with the smoother). Every product and sum is
taken in the order the array form took it, terms with a zero or unit factor included, so
the results are bit-identical to it (tests/test_speed.py keeps the array form as the
reference); the covariance stays exactly symmetric in either form, which is what lets six
numbers stand for nine.

One exception, in the smoother's T = P_f F': its columns 1 and 2 are taken from P_f without
the former products by 0.0 (the RTS pass 0.30 -> 0.27 s on the hour log, kernel alone). A
product by 0.0 is a zero, and adding a zero to v != 0 gives v exactly, so the two forms can
differ only in the sign of a zero result; such a sign passes through +, - and * (and sin,
cos, sqrt downstream) as a zero and never becomes a non-zero difference unless divided by,
and the smoother divides only by P_p's determinant, which T does not enter. np.array_equal
(== per element) therefore holds, which tests/test_speed_kernels.py checks, with and without
a gyro; on the hour log even the sign bits are equal.
"""

from __future__ import annotations

import math

from slipcli.estimation.compiled import compiled


@compiled
def wrap_angle(a):
    """An angle [rad] in [-pi, pi)."""
    return (a + math.pi) % (2 * math.pi) - math.pi


@compiled
def wheel_density(turn, floor, ratio, out):
    """Into `out`: S_w = (floor + ratio |turn|)^2 per sample (estimation.heading), in one pass."""
    for k in range(turn.shape[0]):
        sw = floor + ratio * abs(turn[k])
        out[k] = sw * sw


@compiled
def _update(x0, x1, x2, p00, p01, p02, p11, p12, p22, h0, h1, h2, inn, r):  # noqa: PLR0913
    """A scalar measurement (row h, innovation inn, noise r): x = x + K inn, P = P - K S K'
    with K = P h' / S, S = h P h' + r. Returns the new x, P and S."""
    ph0 = p00 * h0 + p01 * h1 + p02 * h2  # P h'
    ph1 = p01 * h0 + p11 * h1 + p12 * h2
    ph2 = p02 * h0 + p12 * h1 + p22 * h2
    s = h0 * ph0 + h1 * ph1 + h2 * ph2 + r  # S = h P h' + R
    x0 += ph0 / s * inn
    x1 += ph1 / s * inn
    x2 += ph2 / s * inn
    p00 -= ph0 * ph0 / s
    p01 -= ph0 * ph1 / s
    p02 -= ph0 * ph2 / s
    p11 -= ph1 * ph1 / s
    p12 -= ph1 * ph2 / s
    p22 -= ph2 * ph2 / s
    return x0, x1, x2, p00, p01, p02, p11, p12, p22, s


@compiled
def _step(k, dt, rate, gyro, has_gyro, s_wheel, q_gyro, q_bias, q_scale):
    """Step k -> k+1 (estimation.heading's docstring): yaw' = w_g (g - b) + w_w (1 + c)
    Omega_w, without a gyro w_g = 0. Returns F's first row (f01, f02), diag(Q) and the input
    u: x0+ = x0 + u + f01 b + f02 c."""
    sw = s_wheel[k]
    wg = sw / (q_gyro + sw) if has_gyro else 0.0
    ww = 1.0 - wg
    f01, f02 = -wg * dt, ww * rate[k] * dt
    q0 = (wg * q_gyro if has_gyro else sw) * dt
    u = ((wg * gyro[k] if has_gyro else 0.0) + ww * rate[k]) * dt
    return f01, f02, q0, q_bias * dt, q_scale * dt, u


@compiled
def _predict(p00, p01, p02, p11, p12, p22, f01, f02, q0, q1, q2):
    """P = F P F' + diag(Q) for F = I except its first row (1, f01, f02)."""
    n01 = p01 + f01 * p11 + f02 * p12
    n02 = p02 + f01 * p12 + f02 * p22
    p00 += f01 * (p01 + n01) + f02 * (p02 + n02) + q0
    return p00, n01, n02, p11 + q1, p12, p22 + q2


@compiled
def heading_filter(  # noqa: PLR0913, PLR0915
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
    yaw,
    bias,
    scale,
    var,
    cov,
):
    """Kalman filter (and RTS smoother) on [yaw, gyro bias b, wheel-rate scale error c].
    Without a gyro b is inert (variance 1, never measured). Fills yaw, b (`bias`), c
    (`scale`) and var(yaw), one per sample, and returns -2 log likelihood of the VO yaw
    innovations after the first pose. `cov` (smooth, else unused) holds the filtered
    covariance for the smoother: n x 6 (00 01 02 11 12 22), or without a gyro n x 2 (02, 22:
    b is inert, its entries +0, 1, +0 throughout, and 00 is `var`'s), which is 115 MB less
    fresh memory on the hour log. Without a gyro `bias` is not written (b = +0, inert; it may
    have one element). The outputs come from the caller: numpy's large allocations are backed
    by huge pages, numba's are not (7000 page faults per hour-long array against 500)."""
    if has_gyro:
        nll = _filter(dt, rate, gyro, has_gyro, s_wheel, vo_index, vo_yaw, r_vo, p0_yaw,
                      q_gyro, q_bias, p0_bias, q_scale, p0_scale, smooth, yaw, bias, scale, var,
                      cov)  # fmt: skip
        if smooth:
            _smooth(dt, rate, gyro, has_gyro, s_wheel, q_gyro, q_bias, q_scale, cov, yaw, bias,
                    scale, var)  # fmt: skip
        return nll
    nll = _filter_no_gyro(dt, rate, gyro, s_wheel, vo_index, vo_yaw, r_vo, p0_yaw, q_gyro,
                          q_scale, p0_scale, smooth, yaw, scale, var, cov)  # fmt: skip
    if smooth:
        col02, col22 = (2, 5) if cov.shape[1] == 6 else (0, 1)
        _smooth_no_gyro(dt, rate, s_wheel, q_scale, cov, col02, col22, yaw, scale, var)
    return nll


@compiled
def _filter(  # noqa: PLR0913, PLR0915
    dt, rate, gyro, has_gyro, s_wheel, vo_index, vo_yaw, r_vo, p0_yaw, q_gyro, q_bias, p0_bias,
    q_scale, p0_scale, smooth, yaw, bias, scale, var, cov,
):  # fmt: skip
    """heading_filter's forward pass in general (with or without a gyro; heading_filter takes
    it with one): fills yaw, b (with a gyro), c, var and (smooth) `cov`; returns -2 log L."""
    n = rate.shape[0]
    x0 = x1 = x2 = 0.0
    p00, p01, p02 = p0_yaw, 0.0, 0.0
    p11, p12, p22 = (p0_bias if has_gyro else 1.0), 0.0, p0_scale
    qb = q_bias if has_gyro else 0.0
    wide = cov.shape[1] == 6  # all six of P (a gyro needs them), else 02 and 22
    nll = 0.0
    j = 0
    for k in range(n):
        if k > 0:
            f01, f02, q0, q1, q2, u = _step(k - 1, dt, rate, gyro, has_gyro, s_wheel, q_gyro,
                                            qb, q_scale)  # fmt: skip
            x0 += u + f01 * x1 + f02 * x2  # x = F x + u
            p00, p01, p02, p11, p12, p22 = _predict(p00, p01, p02, p11, p12, p22, f01, f02,
                                                    q0, q1, q2)  # fmt: skip
        if has_gyro:  # g - Omega_w = b + c Omega_w + e_g - e_w
            r = rate[k]
            inn = gyro[k] - r - x1 - r * x2
            x0, x1, x2, p00, p01, p02, p11, p12, p22, _ = _update(
                x0, x1, x2, p00, p01, p02, p11, p12, p22, 0.0, 1.0, r, inn,
                (q_gyro + s_wheel[k]) / dt,
            )  # fmt: skip
        while j < vo_index.shape[0] and vo_index[j] == k:
            r = r_vo if j > 0 else 0.0  # the first pose is VO's frame: exact
            inn = wrap_angle(vo_yaw[j] - x0)
            x0, x1, x2, p00, p01, p02, p11, p12, p22, s = _update(
                x0, x1, x2, p00, p01, p02, p11, p12, p22, 1.0, 0.0, 0.0, inn, r
            )
            if j > 0:
                nll += math.log(s) + inn * inn / s
            j += 1
        yaw[k], scale[k], var[k] = x0, x2, p00
        if has_gyro:
            bias[k] = x1
        if smooth and wide:  # filtered covariance: 00 01 02 11 12 22
            c = cov[k]
            c[0], c[1], c[2], c[3], c[4], c[5] = p00, p01, p02, p11, p12, p22
        elif smooth:  # without a gyro: 02, 22 (00 is var[k])
            c = cov[k]
            c[0], c[1] = p02, p22
    return nll


@compiled
def _filter_no_gyro(  # noqa: PLR0913
    dt, rate, gyro, s_wheel, vo_index, vo_yaw, r_vo, p0_yaw, q_gyro, q_scale, p0_scale, smooth,
    yaw, scale, var, cov,
):  # fmt: skip
    """_filter without a gyro, b's part held as the constants it is: b = +0, P's 01 and 12
    +0 and 11 exactly 1 throughout (F's f01 = -0.0, Q's q1 = 0.0 dt = +0, every update's h =
    (1, 0, 0); each new value of those four, worked out from the constants, is the constant
    again: e.g. 01 <- +0 + (-0.0)(1) + f02 (+0) = +0, 11 <- 1 + 0 = 1, and the update's
    +0 - ph0 (+0) / S = +0 for S > 0). The same helpers run with those constants in place of
    the four variables, so every other product and sum is the general loop's, in its order;
    the compiler folds only what is exact (x * 1.0, x + (-0.0)), and drops the four, which
    nothing else reads: the hour's causal filter 0.046 -> 0.012 s, same values and signs
    (tests/test_speed_kernels.py checks it against _filter and the array form)."""
    n = rate.shape[0]
    x0 = x2 = 0.0
    p00, p02, p22 = p0_yaw, 0.0, p0_scale
    wide = cov.shape[1] == 6
    nll = 0.0
    j = 0
    for k in range(n):
        if k > 0:
            f01, f02, q0, q1, q2, u = _step(k - 1, dt, rate, gyro, False, s_wheel, q_gyro, 0.0,
                                            q_scale)  # fmt: skip
            x0 += u + f01 * 0.0 + f02 * x2  # x = F x + u, b = +0
            p00, _, p02, _, _, p22 = _predict(p00, 0.0, p02, 1.0, 0.0, p22, f01, f02, q0, q1, q2)
        while j < vo_index.shape[0] and vo_index[j] == k:
            r = r_vo if j > 0 else 0.0  # the first pose is VO's frame: exact
            inn = wrap_angle(vo_yaw[j] - x0)
            x0, _, x2, p00, _, p02, _, _, p22, s = _update(
                x0, 0.0, x2, p00, 0.0, p02, 1.0, 0.0, p22, 1.0, 0.0, 0.0, inn, r
            )
            if j > 0:
                nll += math.log(s) + inn * inn / s
            j += 1
        yaw[k], scale[k], var[k] = x0, x2, p00
        if smooth and wide:  # _filter's layouts
            c = cov[k]
            c[0], c[1], c[2], c[3], c[4], c[5] = p00, 0.0, p02, 1.0, 0.0, p22
        elif smooth:
            c = cov[k]
            c[0], c[1] = p02, p22
    return nll


@compiled
def _smooth(dt, rate, gyro, has_gyro, s_wheel, q_gyro, qb, q_scale, cov, yaw, bias, scale, var):  # noqa: PLR0913, PLR0915
    """Rauch-Tung-Striebel backward pass in place of the filtered yaw, bias, scale and var:
    x_s,k = x_f,k + C (x_s,k+1 - x_p,k+1), P_s,k = P_f,k + C (P_s,k+1 - P_p,k+1) C',
    C = P_f,k F' P_p,k+1^-1 (`cov` holds P_f; P_s,k+1 is carried from step to step)."""
    n = yaw.shape[0]
    last = cov[n - 1]  # P_s at the end is P_f
    s0, s1, s2, s3, s4, s5 = last[0], last[1], last[2], last[3], last[4], last[5]
    for k in range(n - 2, -1, -1):
        f01, f02, q0, q1, q2, u = _step(k, dt, rate, gyro, has_gyro, s_wheel, q_gyro, qb,
                                        q_scale)  # fmt: skip
        c = cov[k]
        f00, f01_, f02_, f11, f12, f22 = c[0], c[1], c[2], c[3], c[4], c[5]  # P_f
        a00, a01, a02, a11, a12, a22 = _predict(f00, f01_, f02_, f11, f12, f22, f01, f02,
                                                q0, q1, q2)  # P_p  # fmt: skip
        # P_p^-1 by cofactors
        c00 = a11 * a22 - a12 * a12
        c01 = a02 * a12 - a01 * a22
        c02 = a01 * a12 - a02 * a11
        c11 = a00 * a22 - a02 * a02
        c12 = a01 * a02 - a00 * a12
        c22 = a00 * a11 - a01 * a01
        det = a00 * c00 + a01 * c01 + a02 * c02
        i00, i01, i02 = c00 / det, c01 / det, c02 / det
        i11, i12, i22 = c11 / det, c12 / det, c22 / det
        # T = P_f F' (F = I but its first row (1, f01, f02)); T's column 0 is P_f F's row 0
        t00 = f00 * 1.0 + f01_ * f01 + f02_ * f02
        t10 = f01_ * 1.0 + f11 * f01 + f12 * f02
        t20 = f02_ * 1.0 + f12 * f01 + f22 * f02
        # T's columns 1 and 2 are P_f's (F's rows 1, 2 are I's). The array form added
        # products by 0.0 here; dropping them changes at most the sign of a zero (finite P_f:
        # v + (+-0) = v for v != 0), which only +, -, * follow, never a division (det is
        # P_p's), so every value stays equal (==; the module docstring)
        t01, t11, t21, t02, t12, t22 = f01_, f11, f12, f02_, f12, f22
        g00 = t00 * i00 + t01 * i01 + t02 * i02  # C = T P_p^-1
        g01 = t00 * i01 + t01 * i11 + t02 * i12
        g02 = t00 * i02 + t01 * i12 + t02 * i22
        g10 = t10 * i00 + t11 * i01 + t12 * i02
        g11 = t10 * i01 + t11 * i11 + t12 * i12
        g12 = t10 * i02 + t11 * i12 + t12 * i22
        g20 = t20 * i00 + t21 * i01 + t22 * i02
        g21 = t20 * i01 + t21 * i11 + t22 * i12
        g22 = t20 * i02 + t21 * i12 + t22 * i22
        xp0 = yaw[k] + u + f01 * bias[k] + f02 * scale[k]
        d0, d1, d2 = yaw[k + 1] - xp0, bias[k + 1] - bias[k], scale[k + 1] - scale[k]
        y0 = yaw[k] + (g00 * d0 + g01 * d1 + g02 * d2)
        y1 = bias[k] + (g10 * d0 + g11 * d1 + g12 * d2)
        y2 = scale[k] + (g20 * d0 + g21 * d1 + g22 * d2)
        yaw[k], bias[k], scale[k] = y0, y1, y2
        d00, d01, d02 = s0 - a00, s1 - a01, s2 - a02  # D = P_s,k+1 - P_p,k+1
        d11, d12, d22 = s3 - a11, s4 - a12, s5 - a22
        e00 = g00 * d00 + g01 * d01 + g02 * d02  # E = C D
        e01 = g00 * d01 + g01 * d11 + g02 * d12
        e02 = g00 * d02 + g01 * d12 + g02 * d22
        e11 = g10 * d01 + g11 * d11 + g12 * d12
        e12 = g10 * d02 + g11 * d12 + g12 * d22
        e10 = g10 * d00 + g11 * d01 + g12 * d02
        e20 = g20 * d00 + g21 * d01 + g22 * d02
        e21 = g20 * d01 + g21 * d11 + g22 * d12
        e22 = g20 * d02 + g21 * d12 + g22 * d22
        s0 = f00 + (e00 * g00 + e01 * g01 + e02 * g02)  # P_s = P_f + E C'
        s1 = f01_ + (e00 * g10 + e01 * g11 + e02 * g12)
        s2 = f02_ + (e00 * g20 + e01 * g21 + e02 * g22)
        s3 = f11 + (e10 * g10 + e11 * g11 + e12 * g12)
        s4 = f12 + (e10 * g20 + e11 * g21 + e12 * g22)
        s5 = f22 + (e20 * g20 + e21 * g21 + e22 * g22)
        var[k] = s0


@compiled
def _smooth_no_gyro(dt, rate, s_wheel, q_scale, cov, col02, col22, yaw, scale, var):  # noqa: PLR0913
    """_smooth without a gyro, on the terms that are not zeros. Then b is inert: the filter
    keeps b = +0, P's 01 and 12 entries +0 and its 11 entry 1 exactly (F's f01 = -0.0, Q's
    q1 = 0, every update's h = (1, 0, 0)), so in _smooth's products t10, g01, g10, g12, g21,
    P_p's 01 and 12 are zeros, g11 is 1 and the smoothed b stays +0. Each term left out is a
    zero (finite inputs), and a zero added to v != 0 gives v exactly, so the values kept
    are equal (==) to _smooth's, at most the sign of a zero apart, which only +, - and *
    see after (the one division is by det, the same non-zero number in both: here
    a00 a22 - a02^2, there a00 (a11 a22 - a12^2) + a01 c01 + a02 (a01 a12 - a02 a11)).
    tests/test_speed_kernels.py compares both with the array form. P_f's 02 and 22 are
    `cov`'s columns col02 and col22 (heading_filter's n x 6 or n x 2 layout), its 00 the
    filtered var[k] (read before the smoothed one is written there)."""
    n = yaw.shape[0]
    e = n - 1  # P_s at the end is P_f
    s0, s2, s5 = var[e], cov[e, col02], cov[e, col22]
    for k in range(n - 2, -1, -1):
        sw = s_wheel[k]
        f02 = 1.0 * rate[k] * dt  # _step's ww * rate * dt, ww = 1 - 0
        q0, q2, u = sw * dt, q_scale * dt, (0.0 + 1.0 * rate[k]) * dt  # _step's q0, q2, u
        f00, f02_, f22 = var[k], cov[k, col02], cov[k, col22]  # P_f
        n02 = f02_ + f02 * f22  # P_p = F P_f F' + Q (_predict)
        a00 = f00 + (f02 * (f02_ + n02) + q0)
        a02, a22 = n02, f22 + q2
        det = a00 * a22 - a02 * a02
        i00, i02, i22 = a22 / det, -a02 / det, a00 / det
        t00 = f00 + f02_ * f02  # T = P_f F'
        t20 = f02_ + f22 * f02
        g00 = t00 * i00 + f02_ * i02  # C = T P_p^-1
        g02 = t00 * i02 + f02_ * i22
        g20 = t20 * i00 + f22 * i02
        g22 = t20 * i02 + f22 * i22
        xp0 = yaw[k] + u + f02 * scale[k]
        d0, d2 = yaw[k + 1] - xp0, scale[k + 1] - scale[k]
        y0 = yaw[k] + (g00 * d0 + g02 * d2)
        y2 = scale[k] + (g20 * d0 + g22 * d2)
        yaw[k], scale[k] = y0, y2
        d00, d02, d22 = s0 - a00, s2 - a02, s5 - a22  # D = P_s,k+1 - P_p,k+1
        e00 = g00 * d00 + g02 * d02  # E = C D
        e02 = g00 * d02 + g02 * d22
        e20 = g20 * d00 + g22 * d02
        e22 = g20 * d02 + g22 * d22
        s0 = f00 + (e00 * g00 + e02 * g02)  # P_s = P_f + E C'
        s2 = f02_ + (e00 * g20 + e02 * g22)
        s5 = f22 + (e20 * g20 + e22 * g22)
        var[k] = s0
