"""Heading: a Kalman filter and RTS smoother on [yaw, gyro bias]; numpy and numba, no files.

Sources, all on the estimator's time base:
- the wheels' yaw rate, Omega_w = (V_w,r - V_w,l) / (chi W) (differential-drive kinematics
  with track width W and ICR factor chi; not slip-corrected, see estimation.planar), taken
  from the encoder angles' increments per step, so that it integrates to wheel odometry's
  yaw exactly (the observer's low-passed V_w lags by tau: 0.1 deg RMSE on a square of turns
  in place at 0.4 rad/s, where wheel odometry's own yaw was 0.016 deg off);
- VO yaw at the poses (innovations wrapped to +-pi; the output is continuous, unwrapped);
- a gyro, when the log has one, with a random-walk bias state.

Noise densities: the wheels' S_w = (a + k |Omega_w|)^2 (a: floor, k: error per unit of yaw
rate, taken on the observer's smooth V_w; robot file `heading`), the gyro's S_g.
Without a gyro the wheels drive the filter: yaw' = Omega_w with process noise S_w.
With a gyro, the two rates are two measurements of one yaw rate per step, g = Omega + b + e_g
and Omega_w = Omega + e_w. Their inverse-variance mean drives the yaw,

    yaw' = w_g (g - b) + w_w Omega_w,   w_g = S_w / (S_g + S_w),  w_w = S_g / (S_g + S_w),

with process noise S_g S_w / (S_g + S_w), and their difference measures the bias,
g - Omega_w = b + (e_g - e_w) with R = (S_g + S_w) / T_2; the mean's error and the
difference's are uncorrelated, so the filter is exact. A straight, unslipping stretch
calibrates the gyro, a turn on slipping wheels barely moves it, and where the wheels are the
better sensor (no slip, S_w < S_g) the yaw follows them instead of integrating gyro noise.

Noise levels: each of a, k, S_g and the VO yaw noise is a robot-file number or "auto".
Auto levels are fitted per log by maximising the likelihood of the VO yaw innovations of
the causal filter, with a log-normal prior (PRIOR_DECADES) around GUESSES: a coordinate
search over log-levels on the log's start up to its FIT_POSES-th VO pose. One set of levels
cannot suit every robot: on a differential drive on concrete the wheels' yaw was off by
0.016 deg over a run (k ~ 1e-4), on an uncalibrated skid-steer (chi = 1 for a true 1.6) by
100 deg (k ~ 0.6). Without VO (or with fewer than MIN_FIT_POSES poses) the guesses are used.
The first VO pose is VO's frame (its first keyframe), so it sets the yaw exactly.

`smooth=False` is the causal filter (A, B, kalman); `smooth=True` adds the Rauch-Tung-Striebel
backward pass over the whole log (smoothed).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from slipcli.estimation.compiled import compiled
from slipcli.robot import HeadingSettings

# Starting guesses and prior centres of the auto levels, and the prior's spread in decades.
GUESSES = {
    "wheel_yaw_rate_noise_rad_per_sqrt_s": 2.0e-3,
    "wheel_yaw_rate_error_ratio": 0.05,
    "gyro_noise_rad_per_sqrt_s": 1.0e-3,
    "vo_yaw_noise_rad": 5.0e-3,
}
PRIOR_DECADES = 1.0
FIT_POSES = 300  # auto levels are fitted on the log's start up to this VO pose
MIN_FIT_POSES = 4  # fewer VO poses: the guesses
STEPS_DECADES = (1.0, 0.5, 0.25, 0.125)


@dataclass(frozen=True)
class HeadingResult:
    yaw_rad: np.ndarray
    yaw_std_rad: np.ndarray
    gyro_bias_rad_s: np.ndarray | None  # None without a gyro
    levels: dict[str, float] = field(default_factory=dict)  # the noise levels used


def wheel_yaw_rate(
    v_l_mps: np.ndarray, v_r_mps: np.ndarray, track_width_m: float, factor: float
) -> np.ndarray:
    """Omega_w = (V_w,r - V_w,l) / (chi W): yaw rate of wheels that roll without slip."""
    return (v_r_mps - v_l_mps) / (factor * track_width_m)


def step_rate(angle_rad: np.ndarray, dt_s: float) -> np.ndarray:
    """The rate over each step k -> k+1 of an angle on the time base (the last step's
    repeated), so that integrating it step by step gives the angle back exactly."""
    d = np.diff(np.asarray(angle_rad, dtype=float)) / dt_s
    return np.concatenate((d, d[-1:])) if d.size else np.zeros_like(angle_rad, dtype=float)


def wrap(angle: np.ndarray | float) -> np.ndarray | float:
    """An angle in [-pi, pi)."""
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
    nll = 0.0  # -2 log likelihood of the VO yaw innovations after the first pose
    j = 0
    for k in range(n):
        if k > 0:
            if has_gyro:  # the inverse-variance mean of the two rates (module docstring)
                sw = s_wheel[k - 1]
                wg = sw / (q_gyro + sw)
                psi += (wg * (gyro[k - 1] - b) + (1.0 - wg) * rate[k - 1]) * dt
                f = wg * dt
                cyy = cyy - 2.0 * f * cyb + f * f * cbb + wg * q_gyro * dt
                cyb = cyb - f * cbb
                cbb = cbb + q_bias * dt
            else:
                psi += rate[k - 1] * dt
                cyy += s_wheel[k - 1] * dt
        if smooth:
            pyy[k], pyb[k], pbb[k] = cyy, cyb, cbb
        if has_gyro:  # their difference measures the bias: g - Omega_w = b + e_g - e_w
            s = cbb + (q_gyro + s_wheel[k]) / dt
            ky, kb = cyb / s, cbb / s
            inn = gyro[k] - rate[k] - b
            psi += ky * inn
            b += kb * inn
            cyy, cyb, cbb = cyy - ky * cyb, cyb - ky * cbb, cbb - kb * cbb
        while j < vo_index.shape[0] and vo_index[j] == k:
            s = cyy + (r_vo if j > 0 else 0.0)  # the first pose is VO's frame: exact
            ky, kb = cyy / s, cyb / s
            inn = _wrap(vo_yaw[j] - psi)
            if j > 0:
                nll += math.log(s) + inn * inn / s
            psi += ky * inn
            b += kb * inn
            cyy, cyb, cbb = cyy - ky * cyy, cyb - ky * cyb, cbb - kb * cyb
            j += 1
        yaw[k], bias[k], var[k] = psi, b, cyy
        if smooth:
            fyy[k], fyb[k], fbb[k] = cyy, cyb, cbb
    if not smooth:
        return yaw, bias, var, nll
    # Rauch-Tung-Striebel: x_s,k = x_f,k + C (x_s,k+1 - x_p,k+1), C = P_f F' P_p^-1.
    sbb = fbb[n - 1]
    syb = fyb[n - 1]
    for k in range(n - 2, -1, -1):
        if has_gyro:
            wg = s_wheel[k] / (q_gyro + s_wheel[k])
            f = wg * dt
            # P_f F' with F = [[1, -w_g dt], [0, 1]]
            a11, a12 = fyy[k] - f * fyb[k], fyb[k]
            a21, a22 = fyb[k] - f * fbb[k], fbb[k]
            det = pyy[k + 1] * pbb[k + 1] - pyb[k + 1] * pyb[k + 1]
            i11, i12, i22 = pbb[k + 1] / det, -pyb[k + 1] / det, pyy[k + 1] / det
            c11, c12 = a11 * i11 + a12 * i12, a11 * i12 + a12 * i22
            c21, c22 = a21 * i11 + a22 * i12, a21 * i12 + a22 * i22
            # filtered at k predicted to k + 1
            yp = yaw[k] + (wg * (gyro[k] - bias[k]) + (1.0 - wg) * rate[k]) * dt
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
    return yaw, bias, var, nll


def _levels(settings: HeadingSettings, has_gyro: bool) -> tuple[dict[str, float], list[str]]:
    """The robot file's levels (guesses where auto) and the names of the auto ones."""
    names = list(GUESSES) if has_gyro else [n for n in GUESSES if not n.startswith("gyro")]
    levels, free = {}, []
    for name in names:
        value = getattr(settings, name)
        if value == "auto":
            levels[name] = GUESSES[name]
            free.append(name)
        else:
            levels[name] = float(value)
    return levels, free


def _wheel_density(levels: dict[str, float], turn: np.ndarray) -> np.ndarray:
    """S_w = (a + k |Omega|)^2 (module docstring)."""
    a, k = levels["wheel_yaw_rate_noise_rad_per_sqrt_s"], levels["wheel_yaw_rate_error_ratio"]
    return np.ascontiguousarray((a + k * np.abs(turn)) ** 2, dtype=float)


def _run(dt, rate, turn, gyro, has_gyro, index, vo_yaw, levels, bias_walk, p0_yaw, smooth):
    return _heading_filter(
        dt,
        rate,
        gyro,
        has_gyro,
        _wheel_density(levels, turn),
        index,
        vo_yaw,
        levels["vo_yaw_noise_rad"] ** 2,
        p0_yaw,
        levels.get("gyro_noise_rad_per_sqrt_s", 1.0) ** 2,
        bias_walk**2,
        0.02**2,
        smooth,
    )


def fit_levels(
    dt_s: float,
    rate: np.ndarray,
    turn: np.ndarray,
    gyro: np.ndarray,
    has_gyro: bool,
    index: np.ndarray,
    vo_yaw: np.ndarray,
    settings: HeadingSettings,
) -> dict[str, float]:
    """The noise levels: the robot file's numbers, the auto ones fitted (module docstring)."""
    levels, free = _levels(settings, has_gyro)
    if not free or index.size < MIN_FIT_POSES:
        return levels
    m = min(index.size, FIT_POSES)
    n = int(index[m - 1]) + 1
    part = (rate[:n], turn[:n], gyro[:n] if has_gyro else gyro)
    walk = settings.gyro_bias_walk_rad_s_per_sqrt_s
    centre = np.log10([GUESSES[name] for name in free])

    def objective(x: np.ndarray) -> float:
        trial = {**levels, **dict(zip(free, 10.0**x, strict=True))}
        nll = _run(dt_s, *part[:2], part[2], has_gyro, index[:m], vo_yaw[:m], trial, walk,
                   10.0, False)[3]  # fmt: skip
        return nll + float(np.sum(((x - centre) / PRIOR_DECADES) ** 2))

    x = centre.copy()
    best = objective(x)
    for step in STEPS_DECADES:
        improved = True
        while improved:
            improved = False
            for i in range(x.size):
                for d in (step, -step):
                    trial = x.copy()
                    trial[i] += d
                    value = objective(trial)
                    if value < best - 1e-9:
                        x, best, improved = trial, value, True
                        break
    return {**levels, **dict(zip(free, (float(v) for v in 10.0**x), strict=True))}


def estimate_heading(
    dt_s: float,
    wheel_rate_rad_s: np.ndarray,
    settings: HeadingSettings,
    *,
    gyro_rad_s: np.ndarray | None = None,
    vo_index: np.ndarray | None = None,
    vo_yaw_rad: np.ndarray | None = None,
    turn_rate_rad_s: np.ndarray | None = None,
    smooth: bool = False,
) -> HeadingResult:
    """Yaw on the time base from the wheels' yaw rate (`wheel_rate_rad_s[k]`: over step
    k -> k+1), VO yaw at `vo_index` samples (sorted) and, when given, a gyro on the time base
    (finite everywhere). The wheels' noise S_w scales with |`turn_rate_rad_s`| (default: the
    wheels' rate; estimation.planar passes the observer's smooth one).

    Frame: with VO poses the first one sets the yaw (a diffuse prior, 10 rad^2); without, the
    start is yaw 0 (the start pose's frame).
    """
    rate = np.ascontiguousarray(wheel_rate_rad_s, dtype=float)
    turn = rate if turn_rate_rad_s is None else np.asarray(turn_rate_rad_s, dtype=float)
    has_vo = vo_index is not None and vo_index.size > 0
    index = np.asarray(vo_index if has_vo else np.zeros(0), dtype=np.int64)
    vo_yaw = np.asarray(vo_yaw_rad if has_vo else np.zeros(0), dtype=float)
    has_gyro = gyro_rad_s is not None
    gyro = np.ascontiguousarray(gyro_rad_s if has_gyro else np.zeros(1), dtype=float)
    levels = fit_levels(dt_s, rate, turn, gyro, has_gyro, index, vo_yaw, settings)
    walk = settings.gyro_bias_walk_rad_s_per_sqrt_s
    p0 = 10.0 if has_vo else 0.0
    yaw, bias, var, _ = _run(dt_s, rate, turn, gyro, has_gyro, index, vo_yaw, levels, walk, p0,
                             smooth)  # fmt: skip
    return HeadingResult(yaw, np.sqrt(np.maximum(var, 0.0)), bias if has_gyro else None, levels)
