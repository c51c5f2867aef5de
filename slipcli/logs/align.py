"""Put a Log on the estimator's uniform time base (sample time from the robot file).

Torque commands are held (a drive keeps a command until the next one), encoder angles are
interpolated linearly; VO and truth stay sparse at their own times.
"""

from __future__ import annotations

import numpy as np

from slipcli.data import Aligned, Log
from slipcli.errors import LogFormatError
from slipcli.robot import Robot

_STANDARD_GRAVITY = 9.80665


def _unit_warnings(log: Log, robot: Robot) -> list[str]:
    """Evidence that declared units are off: implausible speeds or forces."""
    out = []
    p = robot.plant
    dt = np.diff(log.time_s)
    for side, angle in (("left", log.angle_l_rad), ("right", log.angle_r_rad)):
        speed = np.abs(np.diff(angle)) / dt * p.r_over_g_m
        fast = float(np.percentile(speed, 99)) if speed.size else 0.0
        if fast > 10.0:
            out.append(
                f"{log.source}: {side} encoder implies a wheel speed of {fast:.3g} m/s (99th"
                f" percentile); are the angles in degrees or counts, or on the wrong side?"
                f" (robot file: log.encoder_input={robot.log.encoder_input},"
                f" log.encoder_side={robot.log.encoder_side})"
            )
    weight = p.mass_kg * _STANDARD_GRAVITY
    for side, torque in (("left", log.torque_l_nm), ("right", log.torque_r_nm)):
        force = float(np.max(np.abs(torque))) / p.r_over_g_m
        if force > 5.0 * weight:
            out.append(
                f"{log.source}: {side} torque up to {np.max(np.abs(torque)):.3g} N m means"
                f" {force:.3g} N at the wheel, over 5x the robot's weight; is it wheel side or"
                f" current? (robot file: log.torque_side={robot.log.torque_side},"
                f" log.torque_input={robot.log.torque_input})"
            )
    return out


# ~2.8 h at 1 kHz; measured ~390 B per step end to end (estimate, CSV, plots): ~4 GB.
MAX_ESTIMATOR_SAMPLES = 10_000_000
_TIME_SCALE = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9}


def _time_unit_hint(log_source: str, median_step_s: float, robot: Robot) -> str:
    """A hint to set log.time_unit when another unit gives a plausible median step.

    Only for tables: MCAP files and bags carry their own time unit.
    """
    from slipcli.logs.table import TABLE_SUFFIXES  # the reader that read the log

    if not log_source.lower().endswith(TABLE_SUFFIXES):
        return ""
    declared = robot.log.time_unit
    for unit, scale in _TIME_SCALE.items():
        step_s = median_step_s * scale / _TIME_SCALE[declared]
        if unit != declared and 1e-4 <= step_s <= min(0.05, robot.estimator.filter_tau_s / 2):
            return (
                f"; the time column looks like {unit} (median step {step_s * 1e3:.3g} ms):"
                f" set log.time_unit: {unit} in the robot file (now {declared})"
            )
    return ""


def align(log: Log, robot: Robot) -> Aligned:
    """Resample `log` onto a uniform grid of `robot.estimator.sample_time_s`."""
    est = robot.estimator
    t = log.time_s
    steps = np.diff(t)
    median_step = float(np.median(steps))
    if median_step > est.filter_tau_s / 2:
        raise LogFormatError(
            f"{log.source}: sample rate {1 / median_step:.3g} Hz is too low for the observer"
            f" filter tau = {est.filter_tau_s * 1e3:g} ms (need at least"
            f" {2 / est.filter_tau_s:.3g} Hz){_time_unit_hint(log.source, median_step, robot)}"
        )
    worst = int(np.argmax(steps))
    if steps[worst] > est.max_gap_s:
        raise LogFormatError(
            f"{log.source}: gap of {steps[worst]:.3g} s in the samples at t = {t[worst]:.6g} s,"
            f" longer than estimator.max_gap_s = {est.max_gap_s:g} s; refusing to bridge it"
            f" (split the log there, or raise max_gap_s in the robot file)"
        )
    warnings = list(log.warnings) + _unit_warnings(log, robot)
    long_gaps = int(np.count_nonzero(steps > 5 * max(median_step, est.sample_time_s)))
    if long_gaps:
        warnings.append(
            f"{log.source}: {long_gaps} gap(s) longer than 5 sample times (longest"
            f" {steps[worst] * 1e3:.3g} ms at t = {t[worst]:.6g} s), bridged by interpolation"
        )
    dt = est.sample_time_s
    n = int(np.floor((t[-1] - t[0]) / dt + 1e-9)) + 1
    if n - 1 > MAX_ESTIMATOR_SAMPLES:
        raise LogFormatError(
            f"{log.source}: log spans {t[-1] - t[0]:.6g} s, {n - 1:.3g} estimator steps at"
            f" estimator.sample_time_s = {dt:g} s; at most {MAX_ESTIMATOR_SAMPLES:.0e} fit in"
            f" memory (raise estimator.sample_time_s, or split the log)"
            f"{_time_unit_hint(log.source, median_step, robot)}"
        )
    if n < 2:
        raise LogFormatError(f"{log.source}: log spans {t[-1] - t[0]:.3g} s, shorter than one step")
    grid = t[0] + dt * np.arange(n)
    # A sample stamped within rounding of a grid point counts as at it: the log's absolute
    # stamps (e.g. epoch seconds as floats) resolve only so finely.
    rounding = max(1e-9, 4 * float(np.spacing(log.start_ns * 1e-9)))
    held = np.clip(np.searchsorted(t, grid + rounding, side="right") - 1, 0, t.size - 1)
    return Aligned(
        source=log.source,
        time_s=grid,
        dt_s=dt,
        torque_l_nm=log.torque_l_nm[held],
        torque_r_nm=log.torque_r_nm[held],
        angle_l_rad=np.interp(grid, t, log.angle_l_rad),
        angle_r_rad=np.interp(grid, t, log.angle_r_rad),
        vo=log.vo,
        truth=log.truth,
        warnings=tuple(warnings),
        start_ns=log.start_ns,
    )
