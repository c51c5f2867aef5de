"""From raw columns in the log's units to a `Log` in SI units, motor side.

Every reader ends here, so wheel-side joints, motor currents, encoder counts, angular
velocities, wrapped angles and time units are handled once, the same way for all formats.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from slipcli.data import Imu, Log, Truth, VoTrack
from slipcli.errors import ConfigError, LogFormatError
from slipcli.robot import Robot

_TIME_SCALE = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9}
_UNIT_NS = {"s": 10**9, "ms": 10**6, "us": 10**3, "ns": 1}
# Units per second: dividing by these exact integers rounds correctly, where multiplying by
# 1e-9 (not exact in binary) can land one ulp off (1_000_000_001 ns * 1e-9 != 1.000000001).
_PER_S = {"s": 1, "ms": 10**3, "us": 10**6, "ns": 10**9}


def relative_time(raw: np.ndarray, unit: str) -> tuple[np.ndarray, int]:
    """Seconds since the first stamp, and that stamp in integer nanoseconds.

    The difference is taken before converting, in integers when the column is integer, so
    epoch stamps in ns keep their full precision.
    raw: the time column as logged [unit]; unit: its unit (s, ms, us or ns).
    """
    if raw.size == 0:
        return raw.astype(float), 0
    if np.issubdtype(raw.dtype, np.integer):
        origin = int(raw[0])
        return (raw - origin).astype(np.float64) / _PER_S[unit], origin * _UNIT_NS[unit]
    origin = float(raw[0])
    if not np.isfinite(origin):
        return raw.astype(float), 0
    return (raw - origin) / _PER_S[unit], int(round(origin * _UNIT_NS[unit]))


def check_time(time_s: np.ndarray, source: str, what: str = "time") -> None:
    """Refuse decreasing or repeated time stamps in `time_s`, naming the first offending
    sample of the log `source` and the column (`what`).
    """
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


def update_rows(raw: np.ndarray) -> tuple[np.ndarray, int]:
    """Rows at which a held signal was really updated, and its rows per update (1: not held).

    A logger faster than its source repeats the last value until the next update (current
    changing once a second in a 20 Hz log): its runs of equal values are all at least the
    update interval L rows long. So the signal counts as held when even its short runs (10th
    percentile, first and last run left out) span 2 rows or more. A signal that merely stays
    put at times (at rest, or quantized like the Husky's wheel speeds) also changes on
    consecutive rows, and is not held. A run longer than L is a value that really stayed, so
    the row L before the run's end is an update too (the change seen at the run's end
    happened within the last L rows). raw: the signal as logged [its own unit].
    """
    n = raw.size
    if n < 3:
        return np.arange(n), 1
    changes = np.flatnonzero(raw[1:] != raw[:-1])
    if changes.size > 0.9 * n:  # most runs are one row long: not held (the common case, fast)
        return np.arange(n), 1
    starts = np.concatenate(([0], changes + 1))
    lengths = np.diff(np.append(starts, n))
    inner = lengths[1:-1]
    typical = int(np.percentile(inner, 10)) if inner.size >= 3 else 1
    if typical < 2:
        return np.arange(n), 1
    late = starts[lengths > typical] + lengths[lengths > typical] - typical
    rows = np.unique(np.concatenate((starts, late, [n - 1])))
    return rows, typical


def _at_updates(values: np.ndarray, rows: np.ndarray, time_s: np.ndarray) -> np.ndarray:
    """A held signal linearly interpolated between its real updates, back on every row."""
    if rows.size == values.size:
        return values
    return np.interp(time_s, time_s[rows], values[rows])


def motor_angle_rad(raw: np.ndarray, time_s: np.ndarray, robot: Robot) -> np.ndarray:
    """Encoder reading -> cumulative motor-side angle, unwrapped, between its real updates.

    raw: the encoder column [robot.log.encoder_input's unit]; time_s: its stamps; robot:
    the log mapping (input, side, counts per turn) and the gear ratio.
    """
    m = robot.log
    rows, _ = update_rows(raw)
    if m.encoder_input in ("velocity_rad_s", "velocity_mps"):
        speed = _at_updates(raw, rows, time_s)
        if m.encoder_input == "velocity_mps":
            speed = speed / robot.plant.wheel_radius_m
        steps = 0.5 * (speed[1:] + speed[:-1]) * np.diff(time_s)
        angle = np.concatenate(([0.0], np.cumsum(steps)))
    elif m.encoder_input == "counts":
        counts = _unwrap(raw, _counter_period(raw, m.counts_per_rev))
        angle = _at_updates(counts, rows, time_s) * (2.0 * np.pi / m.counts_per_rev)
    else:
        angle = _at_updates(_unwrap(raw, 2.0 * np.pi), rows, time_s)
    if m.encoder_side == "wheel" or m.encoder_input == "velocity_mps":
        angle = angle * robot.plant.gear_ratio
    return angle


# Below this wheel speed power says little about torque (P = T omega): it is faded out.
POWER_MIN_SPEED_MPS = 0.05


def direction(omega_rad_s: np.ndarray) -> np.ndarray:
    """+1 / -1 by the sign of the motor speed omega_rad_s; at rest, the direction of the next
    motion (current flows before a wheel moves), else of the last one; +1 if it never moves.
    """
    sign = np.sign(omega_rad_s)
    moving = np.flatnonzero(sign != 0)
    if moving.size == 0:
        return np.ones_like(sign)
    nxt = np.clip(np.searchsorted(moving, np.arange(sign.size)), 0, moving.size - 1)
    return sign[moving[nxt]]


def motor_torque_nm(
    raw: np.ndarray,
    robot: Robot,
    omega_rad_s: np.ndarray | None = None,
    voltage_v: np.ndarray | None = None,
) -> np.ndarray:
    """Torque, current or power reading -> motor-side torque.

    raw: the reading [robot.log.torque_input's unit]; robot: the log mapping (input, side,
    k_t) and the gear ratio. `omega_rad_s` (the motor speed of the wheel it drives) signs
    unsigned current and the no-load current, and divides power; `voltage_v` multiplies the
    current for power.
    """
    m = robot.log
    if m.torque_input == "torque":
        torque = raw
    else:
        omega = np.zeros_like(raw) if omega_rad_s is None else omega_rad_s
        if m.torque_input == "power":
            if voltage_v is None:
                raise ConfigError(
                    "log.torque_input: power needs a voltage column (log.voltage); this log"
                    " has none to read"
                )
            # T = eta V I / omega, faded out towards rest: omega / (omega^2 + omega_0^2)
            omega_0 = POWER_MIN_SPEED_MPS / robot.plant.r_over_g_m
            return m.efficiency * voltage_v * raw * omega / (omega**2 + omega_0**2)
        current = np.abs(raw) * direction(omega) if m.torque_input == "current_unsigned" else raw
        current = current - m.no_load_current_a * np.sign(omega)
        torque = current * m.torque_constant_nm_per_a
    if m.torque_side == "wheel":
        torque = torque / robot.plant.gear_ratio
    return torque


EXTRA_TRUTH_COLUMNS = ("gt_slip_l", "gt_slip_r", "gt_fdr", "gt_y", "gt_yaw")


def _names(columns: str | tuple[str, ...]) -> tuple[str, ...]:
    return (columns,) if isinstance(columns, str) else tuple(columns)


def signal_columns(robot: Robot) -> dict[str, tuple[str, ...]]:
    """Torque and encoder columns per input of `robot`'s log mapping: per side, or the one
    motor's (drive: single).
    """
    m = robot.log
    if m.drive == "single":
        return {"torque": (m.motor_torque,), "encoder": (m.motor_encoder,)}
    return {
        "torque_left": _names(m.torque_left),
        "torque_right": _names(m.torque_right),
        "encoder_left": _names(m.encoder_left),
        "encoder_right": _names(m.encoder_right),
    }


def required_columns(robot: Robot) -> list[str]:
    """The time column first, then every torque/encoder column (and voltage for power) of
    `robot`'s log mapping.
    """
    m = robot.log
    out = [m.time]
    for names in signal_columns(robot).values():
        out += [c for c in names if c not in out]
    if m.torque_input == "power" and m.voltage not in out:
        out.append(m.voltage)
    return out


def optional_columns(robot: Robot) -> list[str]:
    """The columns of `robot`'s log mapping a log may lack: VO, truth, IMU."""
    m = robot.log
    return [
        m.vo_x,
        m.vo_y,
        m.vo_yaw,
        m.truth_x,
        m.truth_v,
        *EXTRA_TRUTH_COLUMNS,
        m.imu_accel_x,
        m.imu_gyro_z,
    ]


# Beyond these magnitudes a value is corrupt, not physics (and products would overflow).
_LIMITS = {"time": 1e11, "torque": 1e6, "angle": 1e12, "vo": 1e9}


def _check_magnitude(values: np.ndarray, limit: float, source: str, what: str) -> None:
    big = np.flatnonzero(np.abs(values) > limit)
    if big.size:
        raise LogFormatError(
            f"{source}: {what} at sample {int(big[0]) + 1} is {float(values[big[0]]):.6g},"
            f" beyond any plausible value (|{what}| <= {limit:g}); is the log corrupt?"
        )


Raw = np.ndarray | tuple[np.ndarray, ...] | list[np.ndarray]


def _columns(raw: Raw) -> list[np.ndarray]:
    return [raw] if isinstance(raw, np.ndarray) else list(raw)


def signal_rates(
    time_s: np.ndarray, named: dict[str, np.ndarray]
) -> dict[str, dict[str, float | bool]]:
    """Each signal's row rate, effective update rate (rows per real update, see update_rows)
    and how often its value changes (a quantized or steady signal changes rarely, not held).

    time_s: the rows' stamps; named: each signal's values by its column name [own units].
    """
    span_s = float(time_s[-1] - time_s[0])
    rows_hz = 1.0 / float(np.median(np.diff(time_s)))
    out: dict[str, dict[str, float | bool]] = {}
    for name, raw in named.items():
        _, per_update = update_rows(raw)
        out[name] = {
            "rows_hz": rows_hz,
            "update_hz": rows_hz / per_update,
            "held": per_update > 1,
            "changes_hz": float(np.count_nonzero(raw[1:] != raw[:-1])) / span_s,
        }
    return out


def _drive(
    torque: Raw, encoder: Raw, robot: Robot, time_s: np.ndarray, voltage_v: np.ndarray | None
) -> tuple[np.ndarray, np.ndarray]:
    """One side (or the single motor): encoder angles averaged over its wheels, torques summed
    over its motors (eq. (2) sums F_x over the driven wheels; one column per motor)."""
    angle = np.mean([motor_angle_rad(e, time_s, robot) for e in _columns(encoder)], axis=0)
    omega = None if robot.log.torque_input == "torque" else np.gradient(angle, time_s)
    total = sum(motor_torque_nm(c, robot, omega, voltage_v) for c in _columns(torque))
    return np.asarray(total, dtype=float), angle


def log_from_arrays(
    source: str,
    robot: Robot,
    time_s: np.ndarray,
    torque: tuple[Raw, Raw | None],
    encoder: tuple[Raw, Raw | None],
    vo: VoTrack | None = None,
    truth: Truth | None = None,
    warnings: tuple[str, ...] = (),
    start_ns: int = 0,
    voltage_v: np.ndarray | None = None,
    imu: Imu | None = None,
    signals: dict[str, dict[str, float | bool]] | None = None,
) -> Log:
    """A Log from raw (left, right) torque and encoder readings in the units `robot.log` names.

    Each side may be one array or several (summed torques, averaged encoders). A right side of
    None means one motor driving every wheel (drive: single): its torque is split evenly over
    the two sides, both of which see its encoder, so that eq. (2)'s sum of F_x is the motor's
    whole force. `time_s` counts from the first sample (`start_ns`).
    source: the log's name in messages; vo, truth, imu: the optional tracks (None: absent);
    warnings: the reader's warnings so far; voltage_v: the supply voltage (power input);
    signals: `signal_rates` of the inputs, or None.
    """
    _check_magnitude(time_s, _LIMITS["time"], source, "time [s]")
    check_time(time_s, source)
    for side, values in zip(("left", "right"), torque, strict=True):
        for column in _columns(values) if values is not None else ():
            _check_magnitude(column, _LIMITS["torque"], source, f"{side} torque")
    for side, values in zip(("left", "right"), encoder, strict=True):
        for column in _columns(values) if values is not None else ():
            _check_magnitude(column, _LIMITS["angle"], source, f"{side} encoder")
    if vo is not None:
        _check_magnitude(np.concatenate([vo.x_m, vo.y_m]), _LIMITS["vo"], source, "VO position")
    torque_l, angle_l = _drive(torque[0], encoder[0], robot, time_s, voltage_v)
    if torque[1] is None or encoder[1] is None:
        torque_l = torque_r = 0.5 * torque_l
        angle_r = angle_l
    else:
        torque_r, angle_r = _drive(torque[1], encoder[1], robot, time_s, voltage_v)
    return Log(
        source=source,
        time_s=time_s,
        torque_l_nm=torque_l,
        torque_r_nm=torque_r,
        angle_l_rad=angle_l,
        angle_r_rad=angle_r,
        vo=vo,
        truth=truth,
        warnings=tuple(warnings),
        start_ns=start_ns,
        imu=imu,
        signals=signals or {},
    )


# IMU bias: the median forward acceleration while both wheels stand (at least this many rows).
_MIN_STILL_ROWS = 10
_STILL_SPEED_MPS = 0.003  # below half a Husky speed quantum (1/127 m/s)


def imu_track(
    time_s: np.ndarray,
    accel: np.ndarray | None,
    gyro: np.ndarray | None,
    wheel_speed_mps: np.ndarray,
    source: str,
    warnings: list[str],
) -> Imu | None:
    """The IMU rows of a log (rows with neither reading are skipped), with the accelerometer's
    bias taken from the rows where the wheels stand still.

    A standing robot's forward specific force is bias plus g sin(pitch): both go into the bias,
    so on level ground what is left is dV/dt; on a slope that changes, it is not (no attitude).
    time_s: the rows' stamps; accel: forward specific force [m/s^2] or None; gyro: yaw rate
    [rad/s] or None; wheel_speed_mps: the mean wheel speed on the same rows; source: the
    log's name in messages; warnings: appended to.
    """
    if accel is None and gyro is None:
        return None
    nan = np.full(time_s.size, np.nan)
    accel = nan if accel is None else accel
    gyro = nan if gyro is None else gyro
    rows = np.isfinite(accel) | np.isfinite(gyro)
    if not rows.any():
        return None
    still = rows & np.isfinite(accel) & (np.abs(wheel_speed_mps) < _STILL_SPEED_MPS)
    bias = 0.0
    if np.count_nonzero(still) >= _MIN_STILL_ROWS:
        bias = float(np.median(accel[still]))
    elif np.isfinite(accel).any():
        warnings.append(
            f"{source}: IMU accelerometer bias unknown (fewer than {_MIN_STILL_ROWS} IMU rows"
            " with the wheels still); taken as 0"
        )
    return Imu(time_s[rows], accel[rows], gyro[rows], bias)


def log_from_columns(source: str, robot: Robot, columns: dict[str, np.ndarray]) -> Log:
    """Assemble a Log from float columns named as in `robot.log` (optional ones may be absent).

    Required columns must be present and finite (readers check and say where they are not).
    source: the log's name in messages; columns: by name [the units robot.log names].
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
    extra = ("slip_l", "slip_r", "fdr_n", "y_m", "yaw_rad")
    names.update(zip(extra, EXTRA_TRUTH_COLUMNS, strict=True))
    present = {
        k: optional[c] for k, c in names.items() if c in optional and np.isfinite(optional[c]).any()
    }
    if "x_m" in present or "v_mps" in present:
        truth = Truth(time_s=time_s, **present)
    groups = signal_columns(robot)

    def raw(key: str) -> list[np.ndarray]:
        return [required[c] for c in groups[key]]

    if m.drive == "single":
        torque, encoder = (raw("torque"), None), (raw("encoder"), None)
    else:
        torque = (raw("torque_left"), raw("torque_right"))
        encoder = (raw("encoder_left"), raw("encoder_right"))
    signal_names = [c for names in groups.values() for c in names]
    if m.torque_input == "power":
        signal_names.append(m.voltage)
    warnings: list[str] = []
    log = log_from_arrays(
        source,
        robot,
        time_s,
        torque,
        encoder,
        vo,
        truth,
        start_ns=start_ns,
        voltage_v=required.get(m.voltage) if m.torque_input == "power" else None,
    )
    signals = signal_rates(time_s, {c: required[c] for c in dict.fromkeys(signal_names)})
    log = dataclasses.replace(log, signals=signals)
    accel, gyro = optional.get(m.imu_accel_x), optional.get(m.imu_gyro_z)
    if accel is None and gyro is None:
        return log
    imu = imu_track(time_s, accel, gyro, row_wheel_speed_mps(log, robot), source, warnings)
    return dataclasses.replace(log, imu=imu, warnings=log.warnings + tuple(warnings))


def row_wheel_speed_mps(log: Log, robot: Robot) -> np.ndarray:
    """Per log row of `log`, the faster wheel's surface speed [m/s] over the intervals on either
    side of it (r/G from `robot`): a row is still (for the IMU bias) when neither wheel turns
    next to it.
    """
    step = np.zeros(log.time_s.size + 1)
    step[1:-1] = np.maximum(np.abs(np.diff(log.angle_l_rad)), np.abs(np.diff(log.angle_r_rad)))
    step[1:-1] *= robot.plant.r_over_g_m / np.diff(log.time_s)
    return np.maximum(step[:-1], step[1:])
