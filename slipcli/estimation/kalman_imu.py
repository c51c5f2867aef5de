"""The IMU's forward acceleration in `kalman` / `smoothed` (issue 14). Numpy + numba only; no
files.

The process is eq. (2), M dV/dt = sum F_x_hat - s F_dr, plus the force model's error: over a
segment of length T, the mean acceleration is

    a = (u - s F_dr) / M + W,        W ~ N(0, q_a / T)   (white acceleration, density q_a)

and the IMU (its rest bias removed, logs.convert.imu_track) reads the same acceleration plus
its own noise:

    y = a + E = (u - s F_dr) / M + W + E,    E ~ N(0, q_i / T)   (white, density q_i)

So y observes F_dr given the observer's force, with noise e = W + E, and that noise shares W
with the process. Split W = kappa e + W' with kappa = q_a / (q_a + q_i) and W' independent
of e (variance (1 - kappa) q_a / T). Then, exactly (for segment means):

1. measurement, at the segment's start: y - u/M = -(s/M) F_dr + e, variance (q_a + q_i) / T;
2. propagation: a = (1 - kappa) (u - s F_dr) / M + kappa y + W', i.e. the force model and
   the IMU share the input in the ratio of their noises, and the process noise falls to
   (1 - kappa) q_a.

An accurate IMU (q_i << q_a) carries V through where the force model is poor; a noisy one
(q_i >> q_a) leaves eq. (2) as it was. The smoother (rts.py) and the fine rebuild use the
same shares (Pass.imu_w), so they stay the filter's.

No bias state: the accelerometer's bias plus g sin(pitch) where the robot stood is its median
at rest (logs.convert); a slope that changes, or a bias that drifts, is not modelled, and the
level fit (fusion) then raises q_i until the IMU no longer misleads the VO innovations.
"""

from __future__ import annotations

import numpy as np

from slipcli.data import Imu
from slipcli.estimation.compiled import compiled

# The IMU is used on a fine sample only within this many of its own median periods of a reading.
IMU_GAP_PERIODS = 2.5


@compiled
def imu_update(m, P, h, ph, t, sgn, mass, mean_u, imu_mean, qa, qi):
    """Step 1 of the module docstring for a segment of length t [s]: the IMU's mean
    acceleration imu_mean [m/s^2] against the force model's (mean_u - sgn F_dr) / mass,
    updating m and P in place (h, ph: scratch). Returns kappa, the IMU's share of the
    segment's input (0 when the segment has no IMU or q_i is infinite)."""
    if imu_mean != imu_mean or not (qi < np.inf) or t <= 0.0:
        return 0.0
    qw, qn = qa / t, qi / t
    if qw + qn <= 0.0:
        return 0.0
    h[:] = 0.0
    h[2] = -sgn / mass
    n = m.size
    for a in range(n):  # P H'
        ph[a] = P[a, 2] * h[2]
    s = h[2] * ph[2] + qw + qn
    nu = imu_mean - mean_u / mass - h[2] * m[2]
    for a in range(n):
        m[a] += ph[a] / s * nu
    for a in range(n):
        for b in range(n):
            P[a, b] -= ph[a] * ph[b] / s
    if m[2] < 0.0:
        m[2] = 0.0  # F_dr >= 0
    return qw / (qw + qn)


def imu_on_grid(time_s: np.ndarray, imu: Imu | None) -> np.ndarray | None:
    """The IMU's dV/dt (forward specific force less its rest bias) [m/s^2] on the estimator's
    grid `time_s` [s]: each reading is taken as the mean acceleration since the one before
    (an IMU averages over its period), so it is held backwards over that interval; NaN where
    that interval is longer than IMU_GAP_PERIODS of the IMU's median period, and outside the
    readings' span. None without an accelerometer (`imu` None or < 2 finite readings)."""
    if imu is None:
        return None
    ok = np.isfinite(imu.accel_x_mps2)
    if np.count_nonzero(ok) < 2:
        return None
    t_imu = imu.time_s[ok]
    accel = imu.accel_x_mps2[ok] - imu.accel_bias_mps2
    period = float(np.median(np.diff(t_imu)))
    at = np.searchsorted(t_imu, time_s, side="right")  # the first reading after t: the
    # step from t on (the grid's sample k drives k -> k + 1) lies in its interval
    inside = (at > 0) & (at < t_imu.size)
    at = np.clip(at, 1, t_imu.size - 1)
    out = accel[at]
    out[~inside | (t_imu[at] - t_imu[at - 1] > IMU_GAP_PERIODS * period)] = np.nan
    return out


def imu_noise_guess(imu: Imu, time_s: np.ndarray, still: np.ndarray) -> float:
    """A start for the IMU's noise density [m/s^2/sqrt(Hz)]: the robust scatter of the
    forward readings of `imu` where the wheels are still (`still` [bool] on the grid `time_s` [s]:
    sensor noise only, the level fit raises it for vibration while driving) times the square
    root of its median period [s]; 1e-3 m/s^2 floor. With fewer than 10 readings at rest, the
    scatter of its reading-to-reading changes over sqrt(2)."""
    ok = np.isfinite(imu.accel_x_mps2)
    t, a = imu.time_s[ok], imu.accel_x_mps2[ok]
    period = float(np.median(np.diff(t))) if t.size >= 2 else float(time_s[1] - time_s[0])
    at = np.clip(np.searchsorted(time_s, t), 0, time_s.size - 1)
    rest = a[still[at]]
    if rest.size >= 10:
        std = 1.4826 * float(np.median(np.abs(rest - np.median(rest))))
    else:
        d = np.diff(a)
        std = 1.4826 * float(np.median(np.abs(d))) / np.sqrt(2.0) if d.size else 0.0
    return max(std, 1e-3) * np.sqrt(period)
