"""The ROS 2 CDR fast paths for sensor_msgs/JointState and sensor_msgs/Imu.

A 1 kHz `/joint_states` topic is 3.6 M messages an hour, which a generic decoder reads at
well under 100 k msg/s. When a message has exactly the layout of the topic's first one
(same length, same frame_id, joint names and array sizes, checked byte for byte) its
numbers sit at the same offsets, so they are read with numpy for all such messages at once.
An Imu message is fixed-size after its frame_id, so the same check (length and frame_id)
fixes its layout.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

import numpy as np

CDR_LE = b"\x00\x01\x00\x00"


def _u32(data: bytes, pos: int) -> int:
    return struct.unpack_from("<I", data, pos)[0]


def _align(pos: int, n: int) -> int:
    # CDR aligns relative to the end of the 4-byte encapsulation header
    return 4 + (pos - 4 + n - 1) // n * n


@dataclass(frozen=True)
class JointLayout:
    """Where a JointState message's fields sit, read from one message."""

    length: int
    names: tuple[str, ...]
    fixed: np.ndarray  # byte offsets that must equal the reference message
    reference: np.ndarray  # their values
    position: tuple[int, int]  # (offset, count)
    velocity: tuple[int, int]
    effort: tuple[int, int]

    def matches(self, buf: np.ndarray, offsets: np.ndarray, lengths: np.ndarray) -> np.ndarray:
        """Which messages (payloads at `offsets` [bytes] in `buf` [uint8], `lengths` bytes long)
        have exactly this layout.
        """
        return _matching(self.length, self.fixed, self.reference, buf, offsets, lengths)


def _matching(
    length: int,
    fixed: np.ndarray,
    reference: np.ndarray,
    buf: np.ndarray,
    offsets: np.ndarray,
    lengths: np.ndarray,
) -> np.ndarray:
    """Which payloads are `length` bytes long with the `reference` bytes at `fixed`."""
    ok = lengths == length
    cand = offsets[ok]
    if cand.size:
        same = (buf[cand[:, None] + fixed] == reference).all(axis=1)
        ok[np.flatnonzero(ok)[~same]] = False
    return ok


def joint_layout(data: bytes) -> JointLayout | None:
    """Parse a JointState CDR message's layout from its bytes `data`, or None if it is not
    plain little-endian CDR.
    """
    if len(data) < 24 or data[:4] != CDR_LE:
        return None
    try:
        pos = 12
        fixed = [range(12, 16)]
        flen = _u32(data, pos)
        fixed.append(range(16, 16 + flen))
        pos = _align(16 + flen, 4)
        count = _u32(data, pos)
        fixed.append(range(pos, pos + 4))
        pos += 4
        names = []
        for _ in range(count):
            pos = _align(pos, 4)
            n = _u32(data, pos)
            fixed.append(range(pos, pos + 4 + n))
            names.append(data[pos + 4 : pos + 4 + n - 1].decode("utf-8"))
            pos += 4 + n
        arrays = []
        for _ in range(3):
            pos = _align(pos, 4)
            n = _u32(data, pos)
            fixed.append(range(pos, pos + 4))
            pos += 4
            if n:
                pos = _align(pos, 8)
            arrays.append((pos, n))
            pos += 8 * n
    except (struct.error, UnicodeDecodeError):
        return None
    if pos != len(data):
        return None
    offsets = np.concatenate([np.arange(r.start, r.stop) for r in fixed]).astype(np.int64)
    ref = np.frombuffer(data, dtype=np.uint8)[offsets]
    return JointLayout(len(data), tuple(names), offsets, ref, *arrays)


def gather_f64(buf: np.ndarray, offsets: np.ndarray, at: int) -> np.ndarray:
    """The float64 at byte `at` of every payload starting at `offsets` [bytes] in `buf` [uint8]."""
    return buf[offsets[:, None] + (at + np.arange(8))].view("<f8")[:, 0]


def stamp_ns(buf: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """header.stamp (sec, nanosec) of every payload at `offsets` [bytes] in `buf` [uint8], in
    nanoseconds.
    """
    sec = buf[offsets[:, None] + np.arange(4, 8)].view("<i4")[:, 0].astype(np.int64)
    nsec = buf[offsets[:, None] + np.arange(8, 12)].view("<u4")[:, 0].astype(np.int64)
    return sec * 1_000_000_000 + nsec


# sensor_msgs/Imu after its header, float64 throughout (8-aligned): orientation (4),
# orientation_covariance (9), angular_velocity (3), its covariance (9), linear_acceleration
# (3), its covariance (9).
IMU_BODY_BYTES = 8 * (4 + 9 + 3 + 9 + 3 + 9)
_GYRO_Z, _GYRO_COV = 8 * (4 + 9 + 2), 8 * (4 + 9 + 3)
_ACCEL_X, _ACCEL_COV = 8 * (4 + 9 + 3 + 9), 8 * (4 + 9 + 3 + 9 + 3)


@dataclass(frozen=True)
class ImuLayout:
    """Where an Imu message's numbers sit, read from one message (same length and frame_id:
    same offsets)."""

    length: int
    fixed: np.ndarray
    reference: np.ndarray
    body: int  # offset of orientation.x

    def matches(self, buf: np.ndarray, offsets: np.ndarray, lengths: np.ndarray) -> np.ndarray:
        """Which messages (payloads at `offsets` [bytes] in `buf` [uint8], `lengths` bytes long)
        have exactly this layout.
        """
        return _matching(self.length, self.fixed, self.reference, buf, offsets, lengths)

    def read(self, buf: np.ndarray, offsets: np.ndarray) -> dict[str, np.ndarray]:
        """gyro_z [rad/s], accel_x [m/s^2] and their 3x3 covariances (n x 9) per payload at
        `offsets` [bytes] in `buf` [uint8].
        """

        first, end = self.body + _GYRO_Z, self.body + IMU_BODY_BYTES  # the bytes read
        n = offsets.size
        if n and np.all(np.diff(offsets) == self.length):  # back to back (compacted chunk)
            rows = buf[offsets[0] : offsets[0] + n * self.length].reshape(n, self.length)
            raw = np.ascontiguousarray(rows[:, first:end])
        else:
            raw = buf[offsets[:, None] + np.arange(first, end)]
        values = raw.view("<f8").reshape(n, (end - first) // 8)

        def block(at: int, count: int) -> np.ndarray:
            i = (at - _GYRO_Z) // 8
            return values[:, i : i + count]

        return {
            "gyro_z": block(_GYRO_Z, 1)[:, 0],
            "gyro_cov": block(_GYRO_COV, 9),
            "accel_x": block(_ACCEL_X, 1)[:, 0],
            "accel_cov": block(_ACCEL_COV, 9),
        }


def imu_layout(data: bytes) -> ImuLayout | None:
    """An Imu CDR message's layout from its bytes `data`, or None if it is not plain
    little-endian CDR of it.
    """
    if len(data) < 20 or data[:4] != CDR_LE:
        return None
    flen = _u32(data, 12)
    body = _align(16 + flen, 8)
    if body + IMU_BODY_BYTES != len(data):
        return None
    fixed = np.arange(12, 16 + flen, dtype=np.int64)
    ref = np.frombuffer(data, dtype=np.uint8)[fixed]
    return ImuLayout(len(data), fixed, ref, body)
