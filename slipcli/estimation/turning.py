"""The yaw rate the turning resistance acts on (skid-steer): the body's, from the gyro.

A skid-steer's turning resistance is F_dr + c |Omega| with Omega the body's yaw rate
(robot.turning_resistance_ns_per_rad; sim.planar's plant); it enters eq. (2) on the force
side, sum F_x_hat - c |Omega| sgn V_w (estimation.run.build_problem). The wheels' yaw rate
Omega_w = (V_w,r - V_w,l) / (chi W) is not that rate: a single chi makes the wheels' and the
body's yaw agree over the log, but the body turns at a different share of Omega_w on arcs
than in place. Measured on simulated skid_turns runs 850-851 (truth yaw, chi 1.349 fitted on
both): the body turned at 0.83-0.87 Omega_w on arcs and at 1.25 Omega_w in place, so on the
arcs, where the resistance acts, c |Omega_w| was 18 % too large and tune-fdr --turning fitted
c 7.25 [5.1, 9.4] N s/rad for a true 10 (9.28 [7.56, 11.00] on the gyro's rate). So with a
gyro the rate is the gyro's less the heading filter's bias estimate (estimation.heading);
without one, the wheels' Omega_w and its bias (the same runs without the gyro: c 6.99
[4.84, 9.14]). numpy only.
"""

from __future__ import annotations

import numpy as np

from slipcli.data import Aligned
from slipcli.estimation.heading import HeadingResult, wheel_yaw_rate
from slipcli.estimation.planar import gyro_on_grid
from slipcli.robot import Robot


def turn_rate_rad_s(
    aligned: Aligned,
    robot: Robot,
    v_l_mps: np.ndarray,
    v_r_mps: np.ndarray,
    heading: HeadingResult | None,
) -> np.ndarray:
    """|Omega| sgn V_w [rad/s] on the time base of `aligned`: what the force sum loses per
    N s/rad of turning resistance (module docstring).

    aligned: the log on its sample grid (its gyro column, if any); robot: the robot file
    (track width W [m] and factor chi for the wheels' rate); v_l_mps, v_r_mps: the
    observer's wheel surface speeds V_w [m/s]; heading: the estimator's heading (its gyro
    bias [rad/s] is used), or None to use the wheels' rate.
    """
    gyro = gyro_on_grid(aligned)
    if gyro is not None and heading is not None and heading.gyro_bias_rad_s is not None:
        rate = gyro - heading.gyro_bias_rad_s
    else:
        p = robot.plant
        rate = wheel_yaw_rate(v_l_mps, v_r_mps, p.track_width_m, p.track_width_factor)
    return np.abs(rate) * np.sign(0.5 * (v_l_mps + v_r_mps))
