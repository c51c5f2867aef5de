"""Put a Log on the estimator's uniform time base (sample time from the robot file, or `auto`:
chosen from the log's median sample period, see `choose_rates`).

Torque commands are held (a drive keeps a command until the next one), encoder angles are
interpolated linearly; VO, truth and the IMU stay sparse at their own times.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from slipcli.choices import table_suffix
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
# A median step this long (under 2 Hz) is no wheel logger's (or a wrong time unit): auto
# rates refuse it rather than pick a tau of seconds.
_SLOWEST_PLAUSIBLE_STEP_S = 0.5


def _time_unit_hint(log_source: str, median_step_s: float, robot: Robot, tau_s: float) -> str:
    """A hint to set log.time_unit when another unit gives a plausible median step.

    Only for tables: MCAP files and bags carry their own time unit.
    """
    if table_suffix(log_source) is None:  # read by logs.table
        return ""
    declared = robot.log.time_unit
    for unit, scale in _TIME_SCALE.items():
        step_s = median_step_s * scale / _TIME_SCALE[declared]
        if unit != declared and 1e-4 <= step_s <= min(0.05, tau_s / 2):
            return (
                f"; the time column looks like {unit} (median step {step_s * 1e3:.3g} ms):"
                f" set log.time_unit: {unit} in the robot file (now {declared})"
            )
    return ""


# auto rates: the paper's tau (10 ms at 1 kHz) unless the log is slower than a third of it;
# its T_2 = tau / 10; gaps bridged up to 0.1 s or 5 sample periods.
_TAU_MIN_S = 1.0e-2
_TAU_PERIODS = 3.0
_STEPS_PER_TAU = 10.0
_GAP_MIN_S = 0.1
_GAP_PERIODS = 5.0


@dataclass(frozen=True)
class Rates:
    """The estimator's time base for one log, and whether each value was chosen automatically."""

    sample_time_s: float
    filter_tau_s: float
    max_gap_s: float
    auto: tuple[str, ...]  # the keys that were `auto`

    def note(self, source: str, median_step_s: float) -> str:
        """The warning line naming the auto settings picked for the log `source`, whose median
        sample period is median_step_s.
        """
        picked = ", ".join(f"{k} = {getattr(self, k):.3g} s" for k in self.auto)
        return (
            f"{source}: log at {1 / median_step_s:.3g} Hz (median): auto estimator settings"
            f" {picked} (set them in the robot file's estimator section to override)"
        )


def choose_rates(median_step_s: float, robot: Robot) -> Rates:
    """Resolve `auto` in estimator.sample_time_s / filter_tau_s / max_gap_s of `robot` from
    the log's median sample period median_step_s. A 1 kHz log gets the paper's tau = 10 ms
    and T_2 = 1 ms.
    """
    est = robot.estimator
    auto = tuple(
        k for k in ("sample_time_s", "filter_tau_s", "max_gap_s") if getattr(est, k) == "auto"
    )
    tau = est.filter_tau_s
    if tau == "auto":
        tau = max(_TAU_MIN_S, _TAU_PERIODS * median_step_s)
        if est.sample_time_s != "auto":
            tau = max(tau, 2.0 * est.sample_time_s)
    dt = tau / _STEPS_PER_TAU if est.sample_time_s == "auto" else est.sample_time_s
    gap = (
        max(_GAP_MIN_S, _GAP_PERIODS * median_step_s) if est.max_gap_s == "auto" else est.max_gap_s
    )
    return Rates(float(dt), float(tau), float(gap), auto)


def align(log: Log, robot: Robot) -> Aligned:
    """Resample `log` onto a uniform grid of `estimator.sample_time_s` (auto: see choose_rates),
    with `robot`'s estimator settings (rates, max_gap_s).
    """
    t = log.time_s
    steps = np.diff(t)
    median_step = float(np.median(steps))
    rates = choose_rates(median_step, robot)
    hint = _time_unit_hint(log.source, median_step, robot, rates.filter_tau_s)
    if "filter_tau_s" in rates.auto and median_step >= _SLOWEST_PLAUSIBLE_STEP_S:
        raise LogFormatError(
            f"{log.source}: sample rate {1 / median_step:.3g} Hz is too low for the observer"
            f" (below {1 / _SLOWEST_PLAUSIBLE_STEP_S:g} Hz no filter_tau_s is picked"
            f" automatically: set estimator.filter_tau_s to at least"
            f" {_round_up(2 * median_step)} s in the robot file to run it anyway){hint}"
        )
    if median_step > rates.filter_tau_s / 2:
        raise LogFormatError(
            f"{log.source}: sample rate {1 / median_step:.3g} Hz is too low for the observer"
            f" filter tau = {rates.filter_tau_s * 1e3:g} ms (need at least"
            f" {2 / rates.filter_tau_s:.3g} Hz); set estimator.filter_tau_s to auto or to at"
            f" least {_round_up(2 * median_step)} s in the robot file{hint}"
        )
    worst = int(np.argmax(steps))
    if steps[worst] > rates.max_gap_s:
        raise LogFormatError(
            f"{log.source}: gap of {steps[worst]:.3g} s in the samples at t = {t[worst]:.6g} s,"
            f" longer than estimator.max_gap_s = {rates.max_gap_s:.3g} s; refusing to bridge it"
            f" (split the log there, or set estimator.max_gap_s to {_round_up(steps[worst])}"
            f" in the robot file)"
        )
    warnings = list(log.warnings) + _unit_warnings(log, robot)
    paper = abs(rates.filter_tau_s - _TAU_MIN_S) < 1e-12 and abs(rates.sample_time_s - 1e-3) < 1e-12
    if rates.auto and not paper:
        warnings.append(rates.note(log.source, median_step))
    warnings += _held_notes(log)
    long_gaps = int(np.count_nonzero(steps > 5 * max(median_step, rates.sample_time_s)))
    if long_gaps:
        warnings.append(
            f"{log.source}: {long_gaps} gap(s) longer than 5 sample times (longest"
            f" {steps[worst] * 1e3:.3g} ms at t = {t[worst]:.6g} s), bridged by interpolation"
        )
    dt = rates.sample_time_s
    n = int(np.floor((t[-1] - t[0]) / dt + 1e-9)) + 1
    if n - 1 > MAX_ESTIMATOR_SAMPLES:
        raise LogFormatError(
            f"{log.source}: log spans {t[-1] - t[0]:.6g} s, {n - 1:.3g} estimator steps at"
            f" estimator.sample_time_s = {dt:g} s; at most {MAX_ESTIMATOR_SAMPLES:.0e} fit in"
            f" memory (raise estimator.sample_time_s, or split the log)"
            f"{hint}"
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
        imu=log.imu,
        filter_tau_s=rates.filter_tau_s,
        rates={
            "log_rate_hz": 1 / median_step,
            "sample_time_s": rates.sample_time_s,
            "filter_tau_s": rates.filter_tau_s,
            "max_gap_s": rates.max_gap_s,
            "auto": list(rates.auto),
            "signals": log.signals,
        },
    )


def _round_up(value: float) -> str:
    """A value a little above `value`, with two significant digits, for a message."""
    exponent = int(np.floor(np.log10(value))) - 1
    return f"{np.ceil(value * 1.05 / 10.0**exponent) * 10.0**exponent:.2g}"


def _held_notes(log: Log) -> list[str]:
    """One line per held signal: its real update rate against the rows'."""
    return [  # a table's column, or a bag's joint or torque element (logs.mcap_log._signals)
        f"{log.source}: input '{name}' holds its value between updates: updated at"
        f" {s['update_hz']:.3g} Hz in {s['rows_hz']:.3g} Hz samples; its real update times are"
        " used"
        for name, s in log.signals.items()
        if s["held"]
    ]
