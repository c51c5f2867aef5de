"""Heading: a Kalman filter and RTS smoother on [yaw, gyro bias]; numpy and numba, no files.

Sources, all on the estimator's time base:
- the wheels' yaw rate, Omega_w = (V_w,r - V_w,l) / (chi W) (differential-drive kinematics
  with track width W and ICR factor chi; not slip-corrected, see estimation.planar);
- VO yaw at the poses (innovations wrapped to +-pi; the output is continuous, unwrapped);
- a gyro, when the log has one, with a random-walk bias state.

Without a gyro the wheels drive the filter: yaw' = Omega_w, with process noise density
S_w = (a + k |Omega_w|)^2 (a: floor, k: error per unit of yaw rate; robot file `heading`).
With a gyro, the gyro drives it: yaw' = g - b, b' = white (random walk), and the wheels
measure the bias, g - Omega_w = b + v with R = S_w / T_2, so a straight, unslipping stretch
calibrates the gyro and a turn on slipping wheels barely moves it.

`smooth=False` is the causal filter (A, B, kalman); `smooth=True` adds the Rauch-Tung-Striebel
backward pass over the whole log (smoothed).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from slipcli.estimation.compiled import compiled
from slipcli.robot import HeadingSettings


@dataclass(frozen=True)
class HeadingResult:
    yaw_rad: np.ndarray
    yaw_std_rad: np.ndarray
    gyro_bias_rad_s: np.ndarray | None  # None without a gyro


def wheel_yaw_rate(
    v_l_mps: np.ndarray, v_r_mps: np.ndarray, track_width_m: float, factor: float
) -> np.ndarray:
    """Omega_w = (V_w,r - V_w,l) / (chi W): yaw rate of wheels that roll without slip.

    v_l_mps, v_r_mps: the wheels' surface speeds; track_width_m: W;
    factor: chi, the effective track width over W [-].
    """
    return (v_r_mps - v_l_mps) / (factor * track_width_m)


def wrap(angle: np.ndarray | float) -> np.ndarray | float:
    """An angle in [-pi, pi): `angle` [rad], a number or an array."""
    return (np.asarray(angle) + np.pi) % (2 * np.pi) - np.pi


@compiled
def _wrap(a):
    return (a + math.pi) % (2 * math.pi) - math.pi


@compiled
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
    smooth,
):
    n = rate.shape[0]
    yaw = np.empty(n)
    bias = np.empty(n)
    var = np.empty(n)
    m = n if smooth else 1
    fyy, fyb, fbb = np.empty(m), np.empty(m), np.empty(m)  # filtered covariance
    pyy, pyb, pbb = np.empty(m), np.empty(m), np.empty(m)  # predicted covariance (k | k-1)
    psi, b = 0.0, 0.0
    cyy, cyb, cbb = p0_yaw, 0.0, p0_bias if has_gyro else 0.0
    j = 0
    for k in range(n):
        if k > 0:
            if has_gyro:
                psi += (gyro[k - 1] - b) * dt
                cyy = cyy - 2.0 * dt * cyb + dt * dt * cbb + q_gyro * dt
                cyb = cyb - dt * cbb
                cbb = cbb + q_bias * dt
            else:
                psi += rate[k - 1] * dt
                cyy += s_wheel[k - 1] * dt
        if smooth:
            pyy[k], pyb[k], pbb[k] = cyy, cyb, cbb
        if has_gyro:  # the wheels measure the bias: g - Omega_w = b + v
            s = cbb + s_wheel[k] / dt
            ky, kb = cyb / s, cbb / s
            inn = gyro[k] - rate[k] - b
            psi += ky * inn
            b += kb * inn
            cyy, cyb, cbb = cyy - ky * cyb, cyb - ky * cbb, cbb - kb * cbb
        while j < vo_index.shape[0] and vo_index[j] == k:
            s = cyy + r_vo
            ky, kb = cyy / s, cyb / s
            inn = _wrap(vo_yaw[j] - psi)
            psi += ky * inn
            b += kb * inn
            cyy, cyb, cbb = cyy - ky * cyy, cyb - ky * cyb, cbb - kb * cyb
            j += 1
        yaw[k], bias[k], var[k] = psi, b, cyy
        if smooth:
            fyy[k], fyb[k], fbb[k] = cyy, cyb, cbb
    if not smooth:
        return yaw, bias, var
    # Rauch-Tung-Striebel: x_s,k = x_f,k + C (x_s,k+1 - x_p,k+1), C = P_f F' P_p^-1.
    sbb = fbb[n - 1]
    syb = fyb[n - 1]
    for k in range(n - 2, -1, -1):
        if has_gyro:
            # P_f F' with F = [[1, -dt], [0, 1]]
            a11, a12 = fyy[k] - dt * fyb[k], fyb[k]
            a21, a22 = fyb[k] - dt * fbb[k], fbb[k]
            det = pyy[k + 1] * pbb[k + 1] - pyb[k + 1] * pyb[k + 1]
            i11, i12, i22 = pbb[k + 1] / det, -pyb[k + 1] / det, pyy[k + 1] / det
            c11, c12 = a11 * i11 + a12 * i12, a11 * i12 + a12 * i22
            c21, c22 = a21 * i11 + a22 * i12, a21 * i12 + a22 * i22
            yp = yaw[k] + (gyro[k] - bias[k]) * dt  # filtered at k predicted to k + 1
            bp = bias[k]
            dy, db = yaw[k + 1] - yp, bias[k + 1] - bp
            # covariance: P_s = P_f + C (P_s,k+1 - P_p,k+1) C'
            e11, e12, e22 = var[k + 1] - pyy[k + 1], syb - pyb[k + 1], sbb - pbb[k + 1]
            g11, g12 = c11 * e11 + c12 * e12, c11 * e12 + c12 * e22
            g21, g22 = c21 * e11 + c22 * e12, c21 * e12 + c22 * e22
            var[k] = fyy[k] + g11 * c11 + g12 * c12
            syb = fyb[k] + g11 * c21 + g12 * c22
            sbb = fbb[k] + g21 * c21 + g22 * c22
            yaw[k] += c11 * dy + c12 * db
            bias[k] += c21 * dy + c22 * db
        else:
            c = fyy[k] / pyy[k + 1] if pyy[k + 1] > 0 else 0.0
            yp = yaw[k] + rate[k] * dt
            var[k] = fyy[k] + c * c * (var[k + 1] - pyy[k + 1])
            yaw[k] += c * (yaw[k + 1] - yp)
    return yaw, bias, var


def estimate_heading(
    dt_s: float,
    wheel_rate_rad_s: np.ndarray,
    settings: HeadingSettings,
    *,
    gyro_rad_s: np.ndarray | None = None,
    vo_index: np.ndarray | None = None,
    vo_yaw_rad: np.ndarray | None = None,
    smooth: bool = False,
) -> HeadingResult:
    """Yaw on the time base from the wheels' yaw rate, VO yaw at `vo_index` samples (sorted)
    and, when given, a gyro on the time base (finite everywhere).

    Frame: with VO poses the first one sets the yaw (a diffuse prior, 10 rad^2); without, the
    start is yaw 0 (the start pose's frame).

    dt_s: the time base's step; wheel_rate_rad_s: `wheel_yaw_rate` on it; settings: the
    robot's `heading` section; gyro_rad_s: the gyro's yaw rate or None;
    vo_index: the pose samples [index] and vo_yaw_rad their yaw, or None; smooth: add the
    RTS backward pass.
    """
    rate = np.ascontiguousarray(wheel_rate_rad_s, dtype=float)
    a, ratio = settings.wheel_yaw_rate_noise_rad_per_sqrt_s, settings.wheel_yaw_rate_error_ratio
    s_wheel = (a + ratio * np.abs(rate)) ** 2
    has_vo = vo_index is not None and vo_index.size > 0
    index = np.asarray(vo_index if has_vo else np.zeros(0), dtype=np.int64)
    vo_yaw = np.asarray(vo_yaw_rad if has_vo else np.zeros(0), dtype=float)
    has_gyro = gyro_rad_s is not None
    gyro = np.ascontiguousarray(gyro_rad_s if has_gyro else np.zeros(1), dtype=float)
    yaw, bias, var = _heading_filter(
        dt_s,
        rate,
        gyro,
        has_gyro,
        s_wheel,
        index,
        vo_yaw,
        settings.vo_yaw_noise_rad**2,
        10.0 if has_vo else 0.0,
        settings.gyro_noise_rad_per_sqrt_s**2,
        settings.gyro_bias_walk_rad_s_per_sqrt_s**2,
        0.02**2,
        smooth,
    )
    return HeadingResult(yaw, np.sqrt(np.maximum(var, 0.0)), bias if has_gyro else None)
