"""Decoding MCAP messages into arrays: JointState (CDR fast path, general CDR decoder, JSON /
foxglove.JointStates), poses (Odometry, PoseStamped, PoseWithCovarianceStamped,
foxglove.PoseInFrame, flat JSON) and [left, right] Float64MultiArray.

A message that does not decode is skipped and counted; the warning names the file, topic,
message index and log time of the first one. A topic none of whose messages decode is an
error.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import struct
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from slipcli.errors import LogFormatError
from slipcli.logs.mcap_cdr import gather_f64, joint_layout, stamp_ns
from slipcli.logs.mcap_types import Channel, Messages

# What mcap_ros2's generated decoders raise on bytes that do not fit the schema.
_DECODE_ERRORS = (struct.error, ValueError, RuntimeError, IndexError, OverflowError, TypeError)


class _BadMessage(Exception):
    """One message that does not decode (the reason is the message)."""


@dataclass
class Skipped:
    """The messages of one topic that did not decode: how many, and where the first was."""

    channel: Channel
    count: int = 0
    first: str = ""

    def add(self, file: Path, index: int, log_ns: int, reason: str) -> None:
        """Count one undecodable message: message `index` of `file` at log time `log_ns`, and why
        (`reason`); the first one is kept for the warning.
        """
        if not self.count:
            self.first = (
                f"{file}: topic '{self.channel.topic}', message {index} (log time"
                f" {log_ns * 1e-9:.6f} s): {reason}"
            )
        self.count += 1

    def warnings(self, total: int) -> tuple[str, ...]:
        """The warning, or the error if no message of the topic decoded (of `total` messages)."""
        if not self.count:
            return ()
        if self.count == total:
            more = f" (and all {total - 1} others)" if total > 1 else ""
            raise LogFormatError(f"{self.first}{more}")
        return (
            f"{self.count} of {total} messages on '{self.channel.topic}' skipped, they do not"
            f" decode; first: {self.first}",
        )


def check_encoding(channel: Channel) -> None:
    """Refuse a `channel` whose message encoding is neither cdr nor json (LogFormatError)."""
    if channel.message_encoding not in ("cdr", "json"):
        raise LogFormatError(
            f"topic '{channel.topic}' uses message encoding '{channel.message_encoding}'"
            f" (schema {channel.schema_name or '?'}); slipcli decodes: cdr (ROS 2, ros2msg"
            " schemas) and json"
        )


def general_decoder(channel: Channel) -> Callable[[bytes], Any]:
    """mcap_ros2's decoder for the channel's schema; it raises `_BadMessage` per message."""
    from mcap.exceptions import McapError
    from mcap.records import Schema
    from mcap_ros2._vendor.rosidl_adapter.parser import InvalidSpecification, InvalidValue
    from mcap_ros2.decoder import DecoderFactory

    schema = Schema(
        id=channel.schema_id,
        name=channel.schema_name,
        encoding=channel.schema_encoding,
        data=channel.schema_data,
    )
    try:
        # mcap_ros2 prints schema parse problems to stderr; they reach the user as one error
        with contextlib.redirect_stderr(io.StringIO()):
            decode = DecoderFactory().decoder_for(channel.message_encoding, schema)
    except (
        McapError,
        InvalidSpecification,
        InvalidValue,
        NameError,
        KeyError,
        *_DECODE_ERRORS,
    ) as exc:
        raise LogFormatError(
            f"topic '{channel.topic}': cannot build a decoder for schema"
            f" '{channel.schema_name}': {type(exc).__name__}: {exc}"
        ) from None
    if decode is None:
        raise LogFormatError(
            f"topic '{channel.topic}': no decoder for message encoding"
            f" '{channel.message_encoding}' with schema encoding '{channel.schema_encoding}';"
            " slipcli decodes cdr (ros2msg) and json"
        )

    def checked(data: bytes) -> Any:
        try:
            return decode(data)
        except _DECODE_ERRORS as exc:
            raise _BadMessage(
                f"does not decode as {channel.schema_name or 'its schema'}"
                f" ({type(exc).__name__}: {exc})"
            ) from None

    return checked


def _field(obj: Any, *path: str) -> Any:
    """obj.a.b of a decoded message; a missing field is a bad message (wrong schema)."""
    for name in path:
        if not hasattr(obj, name):
            raise _BadMessage(f"has no field '{'.'.join(path)}' (schema is not as expected)")
        obj = getattr(obj, name)
    return obj


def _number(value: Any, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise _BadMessage(f"{what} is {type(value).__name__} {str(value)[:30]!r}, not a number")
    return float(value)


def _numbers(value: Any, what: str) -> list[float]:
    if not isinstance(value, list | tuple):
        raise _BadMessage(f"{what} is {type(value).__name__}, not a list of numbers")
    return [_number(v, f"{what}[{i}]") for i, v in enumerate(value)]


def _names(value: Any) -> list[str]:
    if not isinstance(value, list | tuple) or not all(isinstance(n, str) for n in value):
        raise _BadMessage("joint names are not a list of strings")
    return list(value)


def _json_object(data: bytes) -> dict:
    try:
        obj = json.loads(data)
    except (ValueError, UnicodeDecodeError, RecursionError):
        raise _BadMessage("JSON does not parse") from None
    if not isinstance(obj, dict):
        raise _BadMessage("JSON message is not an object")
    return obj


def _ns(stamp: dict, nsec_keys: tuple[str, str]) -> int:
    sec = _number(stamp["sec"], "stamp sec")
    nsec = _number(stamp.get(nsec_keys[0], stamp.get(nsec_keys[1], 0)), "stamp nanosec")
    if not (math.isfinite(sec) and abs(sec) < 1e11 and 0 <= nsec < 1e10):
        raise _BadMessage(f"stamp {sec} s {nsec} ns is out of range")
    return int(sec) * 1_000_000_000 + int(nsec)


def _json_stamp(obj: dict, log_ns: int) -> int:
    for key in ("timestamp", "stamp"):
        ts = obj.get(key)
        if isinstance(ts, dict) and "sec" in ts:
            return _ns(ts, ("nsec", "nanosec"))
    header = obj.get("header")
    stamp = header.get("stamp") if isinstance(header, dict) else None
    if isinstance(stamp, dict) and "sec" in stamp:
        return _ns(stamp, ("nanosec", "nsec"))
    return log_ns


def _float(obj: Any, *path: str) -> float:
    """A numeric field of a decoded message (a schema may declare it as anything)."""
    return _number(_field(obj, *path), ".".join(path))


def _stamp_of(msg: Any) -> int:
    sec = _float(msg, "header", "stamp", "sec")
    return int(sec) * 1_000_000_000 + int(_float(msg, "header", "stamp", "nanosec"))


@dataclass
class JointSeries:
    stamp_ns: np.ndarray
    log_ns: np.ndarray
    position: dict[str, np.ndarray]
    effort: dict[str, np.ndarray]
    names_seen: tuple[str, ...]
    fast_count: int
    empty_count: int
    warnings: tuple[str, ...] = ()


@dataclass
class _JointRows:
    """JointState values gathered in pieces (bulk from the fast path, one by one otherwise)
    with each message's place in the file, to restore file order at the end."""

    joints: list[str]
    stamps: list[np.ndarray] = field(default_factory=list)
    logs: list[np.ndarray] = field(default_factory=list)
    order: list[np.ndarray] = field(default_factory=list)
    pos: dict[str, list[np.ndarray]] = field(default_factory=dict)
    eff: dict[str, list[np.ndarray]] = field(default_factory=dict)
    seen: set[str] = field(default_factory=set)
    empty: int = 0

    def __post_init__(self) -> None:
        self.pos = {j: [] for j in self.joints}
        self.eff = {j: [] for j in self.joints}

    def one(self, number: int, stamp: int, log: int, names, position, effort) -> None:
        self.seen.update(names)
        index = {n: i for i, n in enumerate(names)}
        if any(j not in index for j in self.joints) or len(position) < len(names):
            self.empty += 1
            return
        self.stamps.append(np.array([stamp]))
        self.logs.append(np.array([log]))
        self.order.append(np.array([number]))
        for j in self.joints:
            self.pos[j].append(np.array([position[index[j]]], dtype=float))
            e = effort[index[j]] if len(effort) > index[j] else np.nan
            self.eff[j].append(np.array([e], dtype=float))

    def series(self, fast_count: int, warnings: tuple[str, ...]) -> JointSeries:
        order = np.argsort(np.concatenate(self.order), kind="stable") if self.order else None

        def cat(parts: list[np.ndarray], dtype: Any = float) -> np.ndarray:
            if not parts:
                return np.zeros(0, dtype)
            return np.concatenate(parts).astype(dtype)[order]

        return JointSeries(
            cat(self.stamps, np.int64),
            cat(self.logs, np.int64),
            {j: cat(self.pos[j]) for j in self.joints},
            {j: cat(self.eff[j]) for j in self.joints},
            tuple(sorted(self.seen)),
            fast_count,
            self.empty,
            warnings,
        )


def _json_joints(obj: dict, log_ns: int) -> tuple[int, list[str], list[float], list[float]]:
    """(stamp, names, position, effort) of a foxglove.JointStates or flat JSON message."""
    if "joints" in obj:
        js = obj["joints"]
        if not isinstance(js, list) or not all(isinstance(d, dict) for d in js):
            raise _BadMessage("'joints' is not a list of objects")
        names = _names([d.get("name", "") for d in js])
        position = [_number(d.get("position", math.nan), "a joint's position") for d in js]
        effort = [_number(d.get("effort", math.nan), "a joint's effort") for d in js]
    else:
        names = _names(obj.get("name", []))
        position = _numbers(obj.get("position", []), "position")
        effort = _numbers(obj.get("effort", []), "effort")
    return _json_stamp(obj, log_ns), names, position, effort


def decode_joint_states(
    channel: Channel, msgs: Messages, joints: list[str], fast: bool = True
) -> JointSeries:
    """Position and effort of the named joints; CDR via the fast path where the layout holds.

    channel: the JointState topic; msgs: its messages; joints: the joint names wanted;
    fast: use the CDR fast path.
    """
    check_encoding(channel)
    rows = _JointRows(joints)
    skipped = Skipped(channel)
    number = 0  # the message's index on the topic, in file order
    fast_count = 0
    layout = None
    decode = None
    for g in msgs.groups:
        buf, offs, lens = g.buf, g.offsets, g.lengths
        ok = np.zeros(offs.size, dtype=bool)
        if channel.message_encoding == "cdr" and fast:
            if layout is None:
                layout = joint_layout(buf[offs[0] : offs[0] + lens[0]].tobytes()) or False
            if (
                layout
                and all(j in layout.names for j in joints)
                and layout.position[1] == len(layout.names)
            ):
                ok = layout.matches(buf, offs, lens)
        if ok.any():
            good = offs[ok]
            fast_count += good.size
            rows.seen.update(layout.names)
            rows.stamps.append(stamp_ns(buf, good))
            rows.logs.append(g.log_time_ns[ok])
            rows.order.append(number + np.flatnonzero(ok))
            for j in joints:
                i = layout.names.index(j)
                rows.pos[j].append(gather_f64(buf, good, layout.position[0] + 8 * i))
                if layout.effort[1] > i:
                    rows.eff[j].append(gather_f64(buf, good, layout.effort[0] + 8 * i))
                else:
                    rows.eff[j].append(np.full(good.size, np.nan))
        for r in np.flatnonzero(~ok).tolist():
            data = buf[offs[r] : offs[r] + lens[r]].tobytes()
            log_ns = int(g.log_time_ns[r])
            try:
                if channel.message_encoding == "json":
                    values = _json_joints(_json_object(data), log_ns)
                else:
                    decode = decode or general_decoder(channel)
                    msg = decode(data)
                    values = (
                        _stamp_of(msg),
                        _names(list(_field(msg, "name"))),
                        _numbers(list(_field(msg, "position")), "position"),
                        _numbers(list(_field(msg, "effort")), "effort"),
                    )
            except _BadMessage as exc:
                skipped.add(g.file, number + r, log_ns, str(exc))
                continue
            rows.one(number + r, values[0], log_ns, *values[1:])
        number += offs.size
    return rows.series(fast_count, skipped.warnings(number))


@dataclass
class Series:
    stamp_ns: np.ndarray
    log_ns: np.ndarray
    values: dict[str, np.ndarray]
    warnings: tuple[str, ...] = ()


def _series(rows: list[tuple[int, int, dict[str, float]]], keys: tuple[str, ...]) -> Series:
    return Series(
        np.array([r[0] for r in rows], dtype=np.int64),
        np.array([r[1] for r in rows], dtype=np.int64),
        {k: np.array([r[2].get(k, np.nan) for r in rows], dtype=float) for k in keys},
    )


def _yaw(x: float, y: float, z: float, w: float) -> float:
    """Heading of the quaternion (x, y, z, w), rad."""
    return math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def _json_pose(obj: dict, log_ns: int, flat_keys: tuple[str, str, str]) -> tuple:
    inner = obj.get("pose")
    pose = inner.get("pose") if isinstance(inner, dict) and "pose" in inner else inner
    if isinstance(pose, dict) and "position" in pose:
        p = pose["position"]
        q = pose.get("orientation", {"x": 0, "y": 0, "z": 0, "w": 1})
        if not isinstance(p, dict) or not isinstance(q, dict):
            raise _BadMessage("pose position/orientation are not objects")
        quat = [_number(q.get(k, 1.0 if k == "w" else 0.0), f"orientation {k}") for k in "xyzw"]
        values = {
            "x": _number(p.get("x", math.nan), "position x"),
            "y": _number(p.get("y", 0.0), "position y"),
            "yaw": _yaw(*quat),
        }
    else:
        kx, ky, kyaw = flat_keys
        values = {
            "x": _number(obj.get(kx, math.nan), kx),
            "y": _number(obj.get(ky, 0.0), ky),
            "yaw": _number(obj.get(kyaw, 0.0), kyaw),
        }
    return _json_stamp(obj, log_ns), log_ns, values


def _cdr_pose(msg: Any, log_ns: int) -> tuple:
    pose = _field(msg, "pose")
    if hasattr(pose, "pose"):  # Odometry and PoseWithCovarianceStamped nest PoseWithCovariance
        pose = pose.pose
    q = [_float(pose, "orientation", a) for a in "xyzw"]
    values = {
        "x": _float(pose, "position", "x"),
        "y": _float(pose, "position", "y"),
        "yaw": _yaw(*q),
    }
    twist = getattr(msg, "twist", None)
    if twist is not None and hasattr(twist, "twist"):
        values["v"] = _float(twist, "twist", "linear", "x")
    return _stamp_of(msg), log_ns, values


def _decode_each(
    channel: Channel, msgs: Messages, one: Callable[[Any, int], tuple | None]
) -> tuple[list[tuple], tuple[str, ...]]:
    """`one(message, log_ns)` -> (stamp, log, values) or None for every message (JSON
    objects or decoded CDR), bad ones skipped and counted."""
    check_encoding(channel)
    decode = general_decoder(channel) if channel.message_encoding == "cdr" else _json_object
    skipped = Skipped(channel)
    rows = []
    total = 0
    for index, (data, log_ns, file) in enumerate(msgs.each()):
        total += 1
        try:
            row = one(decode(data), log_ns)
        except _BadMessage as exc:
            skipped.add(file, index, log_ns, str(exc))
            continue
        if row is not None:
            rows.append(row)
    return rows, skipped.warnings(total)


def decode_poses(channel: Channel, msgs: Messages, flat_keys: tuple[str, str, str]) -> Series:
    """x, y, yaw and speed v (NaN if absent) from Odometry, PoseStamped,
    PoseWithCovarianceStamped, foxglove.PoseInFrame (JSON) or flat JSON {vo_x, vo_y, vo_yaw}.

    channel: the topic; msgs: its messages; flat_keys: the x, y, yaw keys of flat JSON.
    """
    if channel.message_encoding == "json":
        rows, warnings = _decode_each(channel, msgs, lambda o, lg: _json_pose(o, lg, flat_keys))
    else:
        rows, warnings = _decode_each(channel, msgs, _cdr_pose)
    series = _series(rows, ("x", "y", "yaw", "v"))
    series.warnings = warnings
    return series


def decode_float_arrays(channel: Channel, msgs: Messages) -> Series:
    """[left, right] from std_msgs/Float64MultiArray (CDR) or JSON {data: [...]}, at log time,
    of the messages `msgs` of `channel`.
    """

    def one(msg: Any, log_ns: int) -> tuple | None:
        if isinstance(msg, dict):
            values = _numbers(msg.get("data", []), "data")
        else:
            values = _numbers(list(_field(msg, "data")), "data")
        if len(values) < 2:
            return None
        return log_ns, log_ns, {"left": values[0], "right": values[1]}

    rows, warnings = _decode_each(channel, msgs, one)
    series = _series(rows, ("left", "right"))
    series.warnings = warnings
    return series
