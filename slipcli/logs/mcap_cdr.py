"""The ROS 2 CDR fast path for sensor_msgs/JointState.

A 1 kHz `/joint_states` topic is 3.6 M messages an hour, which a generic decoder reads at
well under 100 k msg/s. When a message has exactly the layout of the topic's first one
(same length, same frame_id, joint names and array sizes, checked byte for byte) its
numbers sit at the same offsets, so they are read with numpy for all such messages at once.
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
        ok = lengths == self.length
        cand = offsets[ok]
        if cand.size:
            same = (buf[cand[:, None] + self.fixed] == self.reference).all(axis=1)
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
