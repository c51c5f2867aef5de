"""Turning for tune-fdr (issue 15): the skid-steer effective track width factor chi from
the heading, and the term the turning resistance c adds to the force balance.

chi (robot.track_width_factor) sets the wheels' yaw rate Omega_w = (V_w,r - V_w,l) / (chi W)
(estimation.heading.wheel_yaw_rate). It is fitted on the heading alone: over each interval
of the reference (truth yaw, or VO yaw, every ~INTERVAL_S), the wheels' yaw change at
chi = 1, a, against the reference's, b; a = chi b, least squares chi = sum ab / sum b^2.
Its interval: a sandwich (sum b^2 e^2 / (sum b^2)^2, e = a - chi b, times n / (n - 1))
with t quantiles on n - 1 degrees of freedom; intervals are taken as independent (each
interval's yaw error is that interval's slip and skid). Without a gyro chi and c appear on
the force balance only as c / chi (c |Omega_w| = (c / chi) |V_w,r - V_w,l| / W), so chi must
come from the heading, and then c is a parameter of the position fit like F_dr's speed coefficient
(tune.py): the force the estimator integrates is sum F_x_hat - c |Omega| sgn V_w
(estimation.run.build_problem), linear in c, with Omega the gyro's yaw rate when the log has
a gyro (estimation.turning: the body's; Omega_w at one chi is 18 % high on arcs), else
Omega_w.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from scipy.special import stdtrit

from slipcli.choices import TuneReference
from slipcli.data import Aligned
from slipcli.errors import LogFormatError
from slipcli.estimation.methods import Method
from slipcli.estimation.planar import heading_of, wheel_yaw
from slipcli.estimation.run import observe
from slipcli.estimation.turning import turn_rate_rad_s
from slipcli.robot import Robot

INTERVAL_S = 1.0  # truth yaw is compared over intervals of this (VO: between its poses)
MIN_TURN_RAD = 1.0  # the wheels must turn by at least this much in all (about 57 deg)


@dataclass(frozen=True)
class ChiFit:
    value: float
    low: float  # 95 % interval
    high: float
    intervals: int
    turned_rad: float  # sum of |yaw change| of the wheels (at chi = 1)


def _yaw_pairs(
    aligned: Aligned, robot: Robot, reference: TuneReference
) -> tuple[np.ndarray, np.ndarray]:
    """(a, b): the wheels' yaw change at chi = 1 and the reference's, per interval."""
    t = aligned.time_s
    if reference == "truth":
        truth = aligned.truth
        if truth is None or truth.yaw_rad is None:
            raise LogFormatError(
                f"{aligned.source}: no truth yaw to fit track_width_factor against; use"
                " --reference vo"
            )
        ok = np.isfinite(truth.yaw_rad)
        times = np.arange(max(t[0], truth.time_s[ok][0]), min(t[-1], truth.time_s[ok][-1]),
                          INTERVAL_S)  # fmt: skip
        ref = np.interp(times, truth.time_s[ok], np.unwrap(truth.yaw_rad[ok]))
    else:
        vo = aligned.vo
        ok = (
            np.isfinite(vo.yaw_rad) & (vo.time_s >= t[0]) & (vo.time_s <= t[-1])
            if vo is not None
            else np.zeros(0, dtype=bool)
        )
        if np.count_nonzero(ok) < 3:
            raise LogFormatError(
                f"{aligned.source}: fewer than 3 VO poses with a yaw: cannot fit track_width_factor"
            )
        times, ref = vo.time_s[ok], np.unwrap(vo.yaw_rad[ok])
    unit = robot_with_chi(robot, 1.0)
    wheels = np.interp(times, t, wheel_yaw(aligned, unit))
    return np.diff(wheels), np.diff(ref)


def robot_with_chi(robot: Robot, chi: float) -> Robot:
    """`robot` with track_width_factor `chi` [-]."""
    return dataclasses.replace(
        robot, plant=dataclasses.replace(robot.plant, track_width_factor=chi)
    )


def fit_track_width_factor(
    logs: list[tuple[str, Aligned]], robot: Robot, reference: TuneReference
) -> ChiFit:
    """chi from all logs together (module docstring), with `robot`'s plant, against the
    `reference` (truth or vo); refused when they barely turn.
    """
    pairs = [_yaw_pairs(a, robot, reference) for _, a in logs]
    a = np.concatenate([p[0] for p in pairs])
    b = np.concatenate([p[1] for p in pairs])
    turned = float(np.sum(np.abs(a)))  # the wheels' (the reference's yaw noise adds up)
    if turned < MIN_TURN_RAD or a.size < 3:
        raise LogFormatError(
            f"{', '.join(n for n, _ in logs)}: the wheels turned by only"
            f" {np.degrees(turned):.0f} deg in all (at least {np.degrees(MIN_TURN_RAD):.0f}"
            " deg needed): cannot fit track_width_factor; drop --turning or add turning logs"
        )
    sbb = float(b @ b)
    chi = float(a @ b) / sbb
    e = a - chi * b
    n = a.size
    var = float(np.sum(b * b * e * e)) / sbb**2 * n / (n - 1)
    half = float(stdtrit(n - 1, 0.975)) * np.sqrt(var)
    return ChiFit(chi, chi - half, chi + half, n, turned)


def turn_force_per_coeff(aligned: Aligned, robot: Robot, method: Method) -> np.ndarray:
    """d(force sum)/dc: -|Omega| sgn V_w on the time base of `aligned`, Omega the gyro's
    (less `method`'s heading bias estimate) when the log has one, else the wheels' at the
    robot's chi (what build_problem subtracts per N s/rad of turning resistance;
    estimation.turning).
    """
    left, right = observe(aligned, robot)
    speeds = (left.wheel_speed_mps, right.wheel_speed_mps)
    heading = None
    if aligned.imu is not None:
        heading = heading_of(aligned, robot, *speeds, fused_vo=method is Method.B, smooth=False)
    return -turn_rate_rad_s(aligned, robot, *speeds, heading)
