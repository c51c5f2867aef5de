"""Decoding sensor_msgs/Imu messages (ROS 2 CDR, or JSON shaped like the ROS message) into
forward acceleration and yaw rate.

slipcli reads `linear_acceleration.x` (the specific force along the robot's forward axis,
m/s^2) and `angular_velocity.z` (yaw rate, rad/s). As the message definition says, element
0 of a field's covariance set to -1 means the sensor does not give that field: it is then
absent (NaN) for that message. A message whose used covariance holds NaN, or whose reading
is not finite without that flag, is damaged: skipped and counted like a message that does
not decode (mcap_decode.Skipped); a topic none of whose messages are usable is an error.
Uniform CDR messages (same length and frame_id as the first) are read with numpy
(mcap_cdr.ImuLayout), the rest one by one with the general decoder.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from slipcli.errors import LogFormatError
from slipcli.logs.mcap_cdr import imu_layout, stamp_ns
from slipcli.logs.mcap_decode import (
    Skipped,
    _BadMessage,
    _field,
    _json_object,
    _json_stamp,
    _number,
    _stamp_of,
    check_encoding,
    general_decoder,
)
from slipcli.logs.mcap_types import Channel, Messages

IMU_TYPES = ("sensor_msgs/msg/Imu", "sensor_msgs/Imu")
NO_DATA = -1.0  # covariance[0] of a field the sensor does not give (sensor_msgs/Imu)


@dataclass
class ImuSeries:
    """Per usable message: header stamp, log time, accel_x [m/s^2] and gyro_z [rad/s]
    (NaN where the message flags the field as absent), in file order."""

    stamp_ns: np.ndarray
    log_ns: np.ndarray
    accel_x_mps2: np.ndarray
    gyro_z_rad_s: np.ndarray
    fast_count: int = 0
    warnings: tuple[str, ...] = ()


def check_imu_channel(channel: Channel, key: str) -> None:
    """A CDR topic (`channel`) must carry sensor_msgs/Imu (JSON schema names are free: its
    fields decide); `key` is the robot-file key that named the topic.
    """
    check_encoding(channel)
    name = channel.schema_name
    if channel.message_encoding == "cdr" and name not in IMU_TYPES:
        raise LogFormatError(
            f"topic '{channel.topic}' is {name or 'without a schema'}, not sensor_msgs/msg/Imu"
            f" (robot file: {key})"
        )


def _values(
    accel: np.ndarray, accel_cov: np.ndarray, gyro: np.ndarray, gyro_cov: np.ndarray
) -> tuple[np.ndarray, np.ndarray, dict[int, str]]:
    """accel_x and gyro_z with flagged fields set to NaN, and why each damaged message is
    damaged (by its index; the others are fine). Covariances are n x 9."""
    reasons: dict[int, str] = {}
    out = []
    for name, reading, cov, what in (
        ("linear_acceleration", accel, accel_cov, "x"),
        ("angular_velocity", gyro, gyro_cov, "z"),
    ):
        absent = cov[:, 0] == NO_DATA
        bad_cov = np.isnan(cov).any(axis=1)
        bad_value = ~absent & ~np.isfinite(reading)
        for i in np.flatnonzero(bad_cov | bad_value).tolist():
            reasons.setdefault(
                i,
                f"{name}_covariance holds NaN"
                if bad_cov[i]
                else f"{name}.{what} is {reading[i]} (covariance does not flag it absent)",
            )
        out.append(np.where(absent, np.nan, reading))
    return out[0], out[1], reasons


def _vector(obj: Any, path: str, what: str) -> float:
    return _number(_field(obj, path, what), f"{path}.{what}")


def _covariance(obj: Any, path: str) -> list[float]:
    """A field's 3x3 covariance (JSON may leave it out: unknown, zeros by ROS convention)."""
    name = f"{path}_covariance"
    if isinstance(obj, _Json) and not obj.has(name):
        return [0.0] * 9
    cov = _field(obj, name)
    if not isinstance(cov, list | tuple | np.ndarray):
        raise _BadMessage(f"{name} is {type(cov).__name__}, not a list of numbers")
    if len(cov) != 9:
        raise _BadMessage(f"{name} has {len(cov)} values, not 9")
    return [_number(v, name) for v in cov]


class _Json:
    """A JSON object seen through attribute access, so one field walk serves CDR and JSON."""

    def __init__(self, obj: dict):
        self._obj = obj

    def has(self, name: str) -> bool:
        return name in self._obj

    def __getattr__(self, name: str) -> Any:
        if name.startswith("_") or name not in self._obj:
            raise AttributeError(name)
        value = self._obj[name]
        return _Json(value) if isinstance(value, dict) else value


def _one(msg: Any) -> dict[str, np.ndarray]:
    """One decoded message's readings and covariances, as one-row arrays (ImuLayout.read)."""
    return {
        "accel_x": np.array([_vector(msg, "linear_acceleration", "x")]),
        "accel_cov": np.array([_covariance(msg, "linear_acceleration")]),
        "gyro_z": np.array([_vector(msg, "angular_velocity", "z")]),
        "gyro_cov": np.array([_covariance(msg, "angular_velocity")]),
    }


def decode_imu(channel: Channel, msgs: Messages, fast: bool = True) -> ImuSeries:
    """Forward acceleration and yaw rate of every usable Imu message of `msgs` on `channel`
    (module docstring); `fast`: the CDR fast path where the layout holds.
    """
    check_encoding(channel)
    skipped = Skipped(channel)
    parts: dict[str, list[np.ndarray]] = {k: [] for k in ("stamp", "log", "order", "ax", "wz")}
    number = fast_count = 0
    layout = None
    decode = None

    def keep(order: np.ndarray, stamps: np.ndarray, logs: np.ndarray, v: dict, file) -> None:
        ax, wz, reasons = _values(v["accel_x"], v["accel_cov"], v["gyro_z"], v["gyro_cov"])
        good = np.ones(ax.size, dtype=bool)
        for i in sorted(reasons):
            good[i] = False
            skipped.add(file, int(order[i]), int(logs[i]), reasons[i])
        for key, values in zip(
            ("stamp", "log", "order", "ax", "wz"), (stamps, logs, order, ax, wz), strict=True
        ):
            parts[key].append(np.asarray(values)[good])

    for g in msgs.groups:
        buf, offs, lens = g.buf, g.offsets, g.lengths
        ok = np.zeros(offs.size, dtype=bool)
        if channel.message_encoding == "cdr" and fast:
            if layout is None:
                layout = imu_layout(buf[offs[0] : offs[0] + lens[0]].tobytes()) or False
            if layout:
                ok = layout.matches(buf, offs, lens)
        if ok.any():
            good = offs[ok]
            fast_count += good.size
            order = number + np.flatnonzero(ok)
            keep(order, stamp_ns(buf, good), g.log_time_ns[ok], layout.read(buf, good), g.file)
        for r in np.flatnonzero(~ok).tolist():
            data = buf[offs[r] : offs[r] + lens[r]].tobytes()
            log_ns = int(g.log_time_ns[r])
            try:
                if channel.message_encoding == "json":
                    obj = _json_object(data)
                    stamp, values = _json_stamp(obj, log_ns), _one(_Json(obj))
                else:
                    decode = decode or general_decoder(channel)
                    msg = decode(data)
                    stamp, values = _stamp_of(msg), _one(msg)
            except _BadMessage as exc:
                skipped.add(g.file, number + r, log_ns, str(exc))
                continue
            keep(np.array([number + r]), np.array([stamp]), np.array([log_ns]), values, g.file)
        number += offs.size
    warnings = skipped.warnings(number)

    def cat(key: str, dtype: Any) -> np.ndarray:
        if not parts[key]:
            return np.zeros(0, dtype)
        return np.concatenate(parts[key]).astype(dtype)

    order = np.argsort(cat("order", np.int64), kind="stable")
    return ImuSeries(
        cat("stamp", np.int64)[order],
        cat("log", np.int64)[order],
        cat("ax", float)[order],
        cat("wz", float)[order],
        fast_count,
        warnings,
    )
