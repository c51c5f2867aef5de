"""VO's clock against the wheels': one time offset estimated from the log (a temporal
calibration, as visual-inertial tools make between camera and IMU). Numpy only; no files.

A VO pose stamped t_k shows the body at the wheels' time t_k - d (d > 0: VO's stamps are
late, e.g. the time a frame took to process; d < 0: early). Wheel odometry x_wo (eq. (3):
r/G times the wheels' angle, from the encoders, with no filter lag) is on the wheels'
clock, so along the path

    z_k = a + g x_wo(t_k - d) + e_k

with a the frames' offset, g = 1 - lambda (a steady slip ratio, eq. (4)) and e_k VO's
noise. For each d on a grid (COARSE_S apart within +-MAX_OFFSET_S, then GRID_S apart
within a coarse step of its least sum) a and g follow by least squares; d is the grid's
least residual sum, refined by a parabola through its two neighbours; its standard error
from the linearised model (Jacobian column -g V_wo(t_k - d) beside [1, x_wo]), with the
residual scatter (at least VO's noise) as the noise.

A time offset shows only where the speed changes: at constant speed it cannot be told from
a frame offset a, and where the robot stands it shows not at all. It is also mimicked by
slip that follows traction (eqs. (4)-(5)): on the slip curve's linear part the ratio is
lambda (1 + M a / F_dr) (its secant through the cruise point, where traction is F_dr), so
the body trails the wheels by lambda M / F_dr int a V_w dt = lambda M V^2 / (2 F_dr) after
a start from rest, gone again after the stop, as a delay's g d V is: at the speed V it looks
like d_slip = |lambda| M V / (2 g F_dr). That is not the sensors' clock, so it counts as an
uncertainty beside the standard error se: e^2 = se^2 + d_slip^2 (V the RMS wheel speed at
the poses, lambda = 1 - g the fitted slip, F_dr as the force observer shows it (the caller,
run._fused: the mean driving force while the wheels turn, not the robot file's value, which
may be far off); about 25 ms on alumina with the paper's robot, under 1 ms on concrete).
As for the slip ratio's prior (fusion.slip_prior), only what exceeds SIGNIFICANCE such
errors counts (empirical Bayes: tau^2 = max(d^2 - (3 e)^2, 0), the offset
used w d with w = tau^2 / (tau^2 + e^2)); a log that cannot determine it (fewer than
MIN_POSES poses, the least sum at the grid's edge, no speed change) gets 0: VO's stamps as
logged. The report's noise levels give the d used.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

MAX_OFFSET_S = 0.5  # the largest |d| looked for (VO latencies are tens to hundreds of ms)
COARSE_S = 0.01  # the search grid's step, then GRID_S around its least sum
GRID_S = 0.001
MIN_POSES = 12  # fewest poses to estimate an offset from
SIGNIFICANCE = 3.0  # an offset counts only by what exceeds this many standard errors


class VoClock(NamedTuple):
    """The estimated offset of VO's stamps behind the wheels' clock."""

    offset_s: float  # the offset used (shrunk by its significance; 0: VO's stamps kept)
    fitted_s: float  # the least-squares offset (NaN where not determined)
    std_s: float  # its error: standard error and the traction slip's share (NaN: none)
    status: str  # "estimated", "not significant", or why it could not be: "few poses",
    # "at the search bound", "no speed change"


def vo_time_offset(
    time_s: np.ndarray,
    x_wo_m: np.ndarray,
    vo_time_s: np.ndarray,
    vo_x_m: np.ndarray,
    vo_std_m: float,
    mass_kg: float,
    fdr_n: float,
    max_offset_s: float = MAX_OFFSET_S,
) -> VoClock:
    """The offset d [s] of VO's stamps behind the wheels' clock (module docstring).

    time_s: the log's uniform time base [s]; x_wo_m: wheel odometry on it [m]; vo_time_s: the
    poses' stamps [s]; vo_x_m: their positions along the path [m]; vo_std_m: VO's noise
    (1-sigma, m; the least residual scatter used for the standard error); mass_kg, fdr_n:
    M [kg] and the resistance F_dr [N] (the traction slip's share; F_dr at least 1 % of the
    weight); max_offset_s: the search bound [s].
    """
    keep = (vo_time_s - max_offset_s >= time_s[0]) & (vo_time_s + max_offset_s <= time_s[-1])
    t, z = np.asarray(vo_time_s, float)[keep], np.asarray(vo_x_m, float)[keep]
    if t.size < MIN_POSES:
        return VoClock(0.0, np.nan, np.nan, "few poses")
    steps = int(round(max_offset_s / COARSE_S))
    grid = np.arange(-steps, steps + 1) * COARSE_S
    ssr = np.array([_fit(time_s, x_wo_m, t, z, d)[0] for d in grid])
    i = int(np.argmin(ssr))
    if i == 0 or i == grid.size - 1:
        return VoClock(0.0, np.nan, np.nan, "at the search bound")
    fine = int(round(COARSE_S / GRID_S))  # then GRID_S apart within a coarse step
    grid = grid[i] + np.arange(-fine, fine + 1) * GRID_S
    ssr = np.array([_fit(time_s, x_wo_m, t, z, d)[0] for d in grid])
    i = int(np.clip(np.argmin(ssr), 1, grid.size - 2))
    lo, mid, hi = ssr[i - 1], ssr[i], ssr[i + 1]
    curve = lo - 2.0 * mid + hi
    shift = 0.5 * (lo - hi) / curve if curve > 0 else 0.0
    d = float(grid[i] + np.clip(shift, -1.0, 1.0) * GRID_S)
    ssr_d, a, g = _fit(time_s, x_wo_m, t, z, d)
    x, v = _at(time_s, x_wo_m, t - d)
    jac = np.column_stack([np.ones(t.size), x, -g * v])
    noise2 = max(ssr_d / (t.size - 3), vo_std_m**2)
    info = jac.T @ jac
    if np.linalg.cond(info) > 1e12:
        return VoClock(0.0, np.nan, np.nan, "no speed change")
    se = float(np.sqrt(noise2 * np.linalg.inv(info)[2, 2]))
    speed = float(np.sqrt(np.mean(v * v)))
    force = max(fdr_n, 0.01 * mass_kg * 9.81)
    d_slip = abs(1.0 - g) * mass_kg * speed / (2.0 * max(g, 0.5) * force)
    err2 = se * se + d_slip * d_slip
    tau2 = max(d * d - SIGNIFICANCE**2 * err2, 0.0)
    w = tau2 / (tau2 + err2) if tau2 > 0 else 0.0
    return VoClock(w * d, d, float(np.sqrt(err2)), "estimated" if w > 0 else "not significant")


def _fit(
    time_s: np.ndarray, x_wo_m: np.ndarray, t: np.ndarray, z: np.ndarray, d: float
) -> tuple[float, float, float]:
    """(residual sum of squares, a, g) of z = a + g x_wo(t - d) by least squares."""
    x, _ = _at(time_s, x_wo_m, t - d)
    xc, zc = x - x.mean(), z - z.mean()
    sxx = float(xc @ xc)
    g = float(xc @ zc) / sxx if sxx > 0 else 0.0
    r = zc - g * xc
    return float(r @ r), float(z.mean() - g * x.mean()), g


def _at(time_s: np.ndarray, x_m: np.ndarray, q_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """x linearly interpolated at the times q_s (inside time_s, a uniform grid: the aligned
    log's) and its slope there; the sample found by arithmetic, as a search per query (or
    np.interp, which reads all of time_s per call) took 0.5-1 s for the grid on an hour at
    1 kHz, now 0.03 s in all."""
    step = (time_s[-1] - time_s[0]) / (time_s.size - 1)
    i = np.clip(((q_s - time_s[0]) / step).astype(np.int64), 0, time_s.size - 2)
    slope = (x_m[i + 1] - x_m[i]) / (time_s[i + 1] - time_s[i])
    return x_m[i] + (q_s - time_s[i]) * slope, slope
