"""From raw columns in the log's units to a `Log` in SI units, motor side.

Every reader ends here, so wheel-side joints, motor currents, encoder counts, angular
velocities, wrapped angles and time units are handled once, the same way for all formats.
"""

from __future__ import annotations

import numpy as np

from slipcli.data import Log, Truth, VoTrack
from slipcli.errors import LogFormatError
from slipcli.robot import Robot

_TIME_SCALE = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9}
_UNIT_NS = {"s": 10**9, "ms": 10**6, "us": 10**3, "ns": 1}


def relative_time(raw: np.ndarray, unit: str) -> tuple[np.ndarray, int]:
    """Seconds since the first stamp, and that stamp in integer nanoseconds.

    The difference is taken before converting, in integers when the column is integer, so
    epoch stamps in ns keep their full precision.
    """
    if raw.size == 0:
        return raw.astype(float), 0
    if np.issubdtype(raw.dtype, np.integer):
        origin = int(raw[0])
        return (raw - origin).astype(np.float64) * _TIME_SCALE[unit], origin * _UNIT_NS[unit]
    origin = float(raw[0])
    if not np.isfinite(origin):
        return raw.astype(float), 0
    return (raw - origin) * _TIME_SCALE[unit], int(round(origin * _UNIT_NS[unit]))


def check_time(time_s: np.ndarray, source: str, what: str = "time") -> None:
    """Refuse decreasing or repeated time stamps, naming the first offending sample."""
    if time_s.size < 2:
        raise LogFormatError(f"{source}: only {time_s.size} sample(s); need at least 2")
    steps = np.diff(time_s)
    bad = np.flatnonzero(steps <= 0)
    if bad.size:
        i = int(bad[0]) + 1
        kind = "repeated" if steps[bad[0]] == 0 else "decreasing"
        raise LogFormatError(
            f"{source}: {kind} {what} at sample {i + 1}: {float(time_s[i - 1]):.9g} then"
            f" {float(time_s[i]):.9g}"
            f" ({bad.size} such samples; time stamps must increase)"
        )


def _unwrap(raw: np.ndarray, period: float) -> np.ndarray:
    """Undo wrapping, but only for a reading confined to one period that jumps by about it.

    A cumulative reading (or one in the wrong unit, such as degrees) is left alone, so
    the unit check downstream still sees it as it is.
    """
    if raw.size < 2 or np.ptp(raw) > period * (1 + 1e-9):
        return raw
    if np.max(np.abs(np.diff(raw))) <= period / 2:
        return raw
    return np.unwrap(raw, period=period)


def _counter_period(raw: np.ndarray, counts_per_rev: float) -> float:
    """Counts wrap once per revolution, or at a power-of-two counter size."""
    span = float(np.ptp(raw))
    if span <= counts_per_rev:
        return counts_per_rev
    return float(2 ** int(np.ceil(np.log2(span + 1))))


def motor_angle_rad(raw: np.ndarray, time_s: np.ndarray, robot: Robot) -> np.ndarray:
    """Encoder reading -> cumulative motor-side angle, unwrapped."""
    m = robot.log
    if m.encoder_input == "velocity_rad_s":
        steps = 0.5 * (raw[1:] + raw[:-1]) * np.diff(time_s)
        angle = np.concatenate(([0.0], np.cumsum(steps)))
    elif m.encoder_input == "counts":
        counts = _unwrap(raw, _counter_period(raw, m.counts_per_rev))
        angle = counts * (2.0 * np.pi / m.counts_per_rev)
    else:
        angle = _unwrap(raw, 2.0 * np.pi)
    if m.encoder_side == "wheel":
        angle = angle * robot.plant.gear_ratio
    return angle


def motor_torque_nm(raw: np.ndarray, robot: Robot) -> np.ndarray:
    """Torque or current reading -> motor-side torque."""
    m = robot.log
    torque = raw * m.torque_constant_nm_per_a if m.torque_input == "current" else raw
    if m.torque_side == "wheel":
        torque = torque / robot.plant.gear_ratio
    return torque


EXTRA_TRUTH_COLUMNS = ("gt_slip_l", "gt_slip_r", "gt_fdr")


def required_columns(robot: Robot) -> list[str]:
    m = robot.log
    return [m.time, m.torque_left, m.torque_right, m.encoder_left, m.encoder_right]


def optional_columns(robot: Robot) -> list[str]:
    m = robot.log
    return [m.vo_x, m.vo_y, m.vo_yaw, m.truth_x, m.truth_v, *EXTRA_TRUTH_COLUMNS]


# Beyond these magnitudes a value is corrupt, not physics (and products would overflow).
_LIMITS = {"time": 1e11, "torque": 1e6, "angle": 1e12, "vo": 1e9}


def _check_magnitude(values: np.ndarray, limit: float, source: str, what: str) -> None:
    big = np.flatnonzero(np.abs(values) > limit)
    if big.size:
        raise LogFormatError(
            f"{source}: {what} at sample {int(big[0]) + 1} is {float(values[big[0]]):.6g},"
            f" beyond any plausible value (|{what}| <= {limit:g}); is the log corrupt?"
        )


def log_from_arrays(
    source: str,
    robot: Robot,
    time_s: np.ndarray,
    torque: tuple[np.ndarray, np.ndarray],
    encoder: tuple[np.ndarray, np.ndarray],
    vo: VoTrack | None = None,
    truth: Truth | None = None,
    warnings: tuple[str, ...] = (),
    start_ns: int = 0,
) -> Log:
    """A Log from raw (left, right) torque and encoder readings in the units `robot.log` names.

    `time_s` counts from the first sample (`start_ns`).
    """
    _check_magnitude(time_s, _LIMITS["time"], source, "time [s]")
    check_time(time_s, source)
    for side, values in zip(("left", "right"), torque, strict=True):
        _check_magnitude(values, _LIMITS["torque"], source, f"{side} torque")
    for side, values in zip(("left", "right"), encoder, strict=True):
        _check_magnitude(values, _LIMITS["angle"], source, f"{side} encoder")
    if vo is not None:
        _check_magnitude(np.concatenate([vo.x_m, vo.y_m]), _LIMITS["vo"], source, "VO position")
    return Log(
        source=source,
        time_s=time_s,
        torque_l_nm=motor_torque_nm(torque[0], robot),
        torque_r_nm=motor_torque_nm(torque[1], robot),
        angle_l_rad=motor_angle_rad(encoder[0], time_s, robot),
        angle_r_rad=motor_angle_rad(encoder[1], time_s, robot),
        vo=vo,
        truth=truth,
        warnings=tuple(warnings),
        start_ns=start_ns,
    )


def log_from_columns(source: str, robot: Robot, columns: dict[str, np.ndarray]) -> Log:
    """Assemble a Log from float columns named as in `robot.log` (optional ones may be absent).

    Required columns must be present and finite (readers check and say where they are not).
    """
    m = robot.log
    required = {c: np.asarray(columns[c], dtype=float) for c in required_columns(robot)[1:]}
    optional = {
        c: np.asarray(columns[c], dtype=float) for c in optional_columns(robot) if c in columns
    }
    raw_time = np.asarray(columns[m.time])
    if np.issubdtype(raw_time.dtype, np.integer):
        _check_magnitude(raw_time * _TIME_SCALE[m.time_unit], _LIMITS["time"], source, "time [s]")
    time_s, start_ns = relative_time(raw_time, m.time_unit)
    vo = None
    if m.vo_x in optional:
        rows = np.isfinite(optional[m.vo_x])
        if rows.any():
            vy = optional.get(m.vo_y, np.zeros_like(time_s))[rows]
            yaw = optional.get(m.vo_yaw, np.zeros_like(time_s))[rows]
            vo = VoTrack(time_s[rows], optional[m.vo_x][rows], np.nan_to_num(vy), yaw)
    truth = None
    names = {"x_m": m.truth_x, "v_mps": m.truth_v}
    names.update(zip(("slip_l", "slip_r", "fdr_n"), EXTRA_TRUTH_COLUMNS, strict=True))
    present = {
        k: optional[c] for k, c in names.items() if c in optional and np.isfinite(optional[c]).any()
    }
    if "x_m" in present or "v_mps" in present:
        truth = Truth(time_s=time_s, **present)
    return log_from_arrays(
        source,
        robot,
        time_s,
        (required[m.torque_left], required[m.torque_right]),
        (required[m.encoder_left], required[m.encoder_right]),
        vo,
        truth,
        start_ns=start_ns,
    )
