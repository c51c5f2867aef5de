"""The heading level fit's likelihood on segments (estimation.heading.fit_levels): numba, no
files.

The fit evaluates -2 log L of the VO yaw innovations of the causal heading filter (module
estimation.heading) for many sets of levels over the log's start. On the time base each
evaluation is a 3x3 predict and update per sample; here the filter steps over segments of
FIT_STEP_S (kalman's 20 ms), cut also at every VO pose so that each pose falls on a
segment's start, and the samples inside a segment enter only as sums:

- the prediction over a segment: yaw gains sum_k u_k + F01 b + F02 c with F01 = -sum_k w_g,k
  T_2 and F02 = sum_k w_w,k Omega_w,k T_2, and the variance sum_k q_yaw,k T_2;
- the gyro-minus-wheels rows g_k - Omega_w,k = b + c Omega_w,k + e_k (R_k = (S_g + S_w,k) /
  T_2) in information form, I = sum_k h_k h_k' / R_k and i = sum_k h_k z_k / R_k over
  h_k = (1, Omega_w,k), applied as two scalar rows L' (b, c) = L^-1 i of unit noise
  (I = L L', Cholesky), each sample's row before the pose at or after it as on the time base.

With b and c constant inside a segment this is the time base's filter exactly (the quantized
wheel and gyro rates included, whose per-sample noise the levels must absorb: averaging the
rates per segment instead hides it, and on a gyro run it then fitted a gyro noise 60x too
small); their random walks are applied once per segment. Costs ~10 flops per sample.
"""

from __future__ import annotations

import math

import numpy as np

from slipcli.estimation.compiled import compiled

FIT_STEP_S = 0.02  # the level fit's filter steps (kalman's segments); the output's are T_2


def segments(dt_s: float, n: int, index: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The segments' first samples (every FIT_STEP_S and at every pose) and each pose's
    segment.

    dt_s: the time base's step; n: its samples [-]; index: the poses' samples [index], sorted.
    """
    seg = max(1, round(FIT_STEP_S / dt_s))
    start = np.union1d(np.arange(0, n, seg), index).astype(np.int64)
    return start, np.searchsorted(start, index).astype(np.int64)


@compiled
def _row(x, p, h0, h1, h2, inn, r):
    """A scalar measurement (row h, innovation inn, noise r) into x, p in place."""
    ph0 = p[0, 0] * h0 + p[0, 1] * h1 + p[0, 2] * h2
    ph1 = p[1, 0] * h0 + p[1, 1] * h1 + p[1, 2] * h2
    ph2 = p[2, 0] * h0 + p[2, 1] * h1 + p[2, 2] * h2
    s = h0 * ph0 + h1 * ph1 + h2 * ph2 + r
    x[0] += ph0 / s * inn
    x[1] += ph1 / s * inn
    x[2] += ph2 / s * inn
    ph = (ph0, ph1, ph2)
    for i in range(3):
        for j in range(3):
            p[i, j] -= ph[i] * ph[j] / s
    return s


@compiled
def segment_nll(  # noqa: PLR0913
    dt,
    start,
    rate,
    turn,
    gyro,
    has_gyro,
    wheel_floor,
    wheel_ratio,
    q_gyro,
    q_bias,
    q_scale,
    p0_yaw,
    p0_bias,
    p0_scale,
    pose_segment,
    vo_yaw,
    r_vo,
):
    """-2 log L of the VO yaw innovations after the first pose (module docstring) of the
    heading filter on [yaw, b, c]: dt the time base's step, start the segments' first samples,
    rate Omega_w, turn the rate that scales S_w = (wheel_floor + wheel_ratio |turn|)^2, gyro
    (used when has_gyro), the densities q_* and prior variances p0_* as the time base's
    filter has them, each pose's segment and yaw, r_vo VO's yaw variance. The per-sample sums
    (segment_sums) depend on S_w and S_g only, so a fit that changes other levels reuses
    them (estimation.heading.fit_levels)."""
    sums = segment_sums(dt, start, rate, turn, gyro, has_gyro, wheel_floor, wheel_ratio, q_gyro)
    return segment_filter(sums, has_gyro, q_bias, q_scale, p0_yaw, p0_bias, p0_scale,
                          pose_segment, vo_yaw, r_vo)  # fmt: skip


@compiled
def segment_sums(dt, start, rate, turn, gyro, has_gyro, wheel_floor, wheel_ratio, q_gyro):
    """Per segment (rows) the inputs of segment_filter: the prediction over it (u, F01, F02,
    q_yaw, its width) and the gyro rows before its start (L' (b, c) = L^-1 i: l11, l21, v1,
    whether c is seen apart from b, l22, its right-hand side). Parameters as segment_nll's."""
    out = np.empty((start.shape[0], 11))
    if has_gyro:
        _segment_sums(dt, start, rate, turn, gyro, has_gyro, wheel_floor, wheel_ratio, q_gyro,
                      out)  # fmt: skip
    else:
        _segment_sums_no_gyro(dt, start, rate, turn, wheel_floor, wheel_ratio, out)
    return out


@compiled
def _segment_sums_no_gyro(dt, start, rate, turn, wheel_floor, wheel_ratio, out):
    """_segment_sums without a gyro: its loop with has_gyro False and w_g = 0.0 written in
    (w_w = 1.0 - 0.0), each expression otherwise as there, so the compiler folds only exact
    operations (1.0 * r = r, f01 - 0.0 = f01) and keeps 0.0 + r: the same sums (the gyro
    rows, columns 5-10, are not written; segment_filter reads them only with a gyro). The
    fit's sums an hour: 36 calls, 0.025 -> 0.019 s."""
    n = rate.shape[0]
    nseg = start.shape[0]
    for i in range(nseg):
        o = out[i]
        end = start[i + 1] if i + 1 < nseg else n
        u = f01 = f02 = q0 = 0.0
        for k in range(start[i], end):  # the sums of segment i's steps
            sw = wheel_floor + wheel_ratio * abs(turn[k])
            sw *= sw
            wg = 0.0
            ww = 1.0 - wg
            u += 0.0 + ww * rate[k]
            f01 -= wg
            f02 += ww * rate[k]
            q0 += sw
        o[0], o[1], o[2], o[3] = u * dt, f01 * dt, f02 * dt, q0 * dt
        o[4] = (end - start[i]) * dt


@compiled
def _segment_sums(dt, start, rate, turn, gyro, has_gyro, wheel_floor, wheel_ratio, q_gyro, out):
    n = rate.shape[0]
    nseg = start.shape[0]
    for i in range(nseg):
        o = out[i]
        if has_gyro:  # rows of the samples after the previous segment's start up to this one's
            ibb = ibc = icc = ib = ic = 0.0
            for k in range(start[i - 1] + 1 if i > 0 else 0, start[i] + 1):
                sw = wheel_floor + wheel_ratio * abs(turn[k])
                w = dt / (q_gyro + sw * sw)
                r = rate[k]
                z = gyro[k] - r
                ibb += w
                ibc += w * r
                icc += w * r * r
                ib += w * z
                ic += w * r * z
            l11 = math.sqrt(ibb)
            l21 = ibc / l11
            v1 = ib / l11
            o[5], o[6], o[7] = l11, l21, v1
            l22sq = icc - l21 * l21
            o[8] = 1.0 if l22sq > 1e-12 * icc else 0.0  # c seen apart from b (the rate varied)
            if o[8] > 0.0:
                l22 = math.sqrt(l22sq)
                o[9], o[10] = l22, (ic - l21 * v1) / l22
        end = start[i + 1] if i + 1 < nseg else n
        u = f01 = f02 = q0 = 0.0
        for k in range(start[i], end):  # the sums of segment i's steps
            sw = wheel_floor + wheel_ratio * abs(turn[k])
            sw *= sw
            wg = sw / (q_gyro + sw) if has_gyro else 0.0
            ww = 1.0 - wg
            u += (wg * gyro[k] if has_gyro else 0.0) + ww * rate[k]
            f01 -= wg
            f02 += ww * rate[k]
            q0 += wg * q_gyro if has_gyro else sw
        o[0], o[1], o[2], o[3] = u * dt, f01 * dt, f02 * dt, q0 * dt
        o[4] = (end - start[i]) * dt


@compiled
def segment_filter(  # noqa: PLR0913
    sums,
    has_gyro,
    q_bias,
    q_scale,
    p0_yaw,
    p0_bias,
    p0_scale,
    pose_segment,
    vo_yaw,
    r_vo,
):
    """-2 log L of segment_nll from the segments' `sums` (segment_sums)."""
    nseg = sums.shape[0]
    x = np.zeros(3)
    p = np.zeros((3, 3))
    p[0, 0], p[1, 1], p[2, 2] = p0_yaw, p0_bias if has_gyro else 1.0, p0_scale
    qb = q_bias if has_gyro else 0.0
    nll = 0.0
    j = 0
    for i in range(nseg):
        if i > 0:  # predict over segment i - 1
            o = sums[i - 1]
            u, f01, f02, q0, width = o[0], o[1], o[2], o[3], o[4]
            x[0] += u + f01 * x[1] + f02 * x[2]
            p01 = p[0, 1] + f01 * p[1, 1] + f02 * p[1, 2]
            p02 = p[0, 2] + f01 * p[1, 2] + f02 * p[2, 2]
            p[0, 0] += f01 * (p[0, 1] + p01) + f02 * (p[0, 2] + p02) + q0
            p[0, 1] = p[1, 0] = p01
            p[0, 2] = p[2, 0] = p02
            p[1, 1] += qb * width
            p[2, 2] += q_scale * width
        if has_gyro:  # the gyro-minus-wheels rows as two unit-noise rows
            o = sums[i]
            l11, l21, v1 = o[5], o[6], o[7]
            _row(x, p, 0.0, l11, l21, v1 - l11 * x[1] - l21 * x[2], 1.0)
            if o[8] > 0.0:
                l22 = o[9]
                _row(x, p, 0.0, 0.0, l22, o[10] - l22 * x[2], 1.0)
        while j < pose_segment.shape[0] and pose_segment[j] == i:
            inn = (vo_yaw[j] - x[0] + math.pi) % (2 * math.pi) - math.pi
            s = _row(x, p, 1.0, 0.0, 0.0, inn, r_vo if j > 0 else 0.0)  # first pose: VO's frame
            if j > 0:
                nll += math.log(s) + inn * inn / s
            j += 1
    return nll
