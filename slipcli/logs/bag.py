"""MCAP files and ROS 2 bags (a folder with metadata.yaml and .mcap files).

Messages are ROS 2 CDR (`ros2msg` schemas) or JSON (Foxglove schemas, or flat objects with
the CSV column names). A 1 kHz `/joint_states` topic is 3.6 M messages an hour, which a
generic decoder reads at well under 100 k msg/s, so uniform JointState messages take a fast
path: chunks are decompressed and walked here, and when a message has exactly the layout of
the topic's first one (same length, same frame_id, joint names and array sizes, checked
byte for byte) its numbers are read with numpy at fixed offsets. Any message that fails
the check goes through the general decoder (mcap-ros2-support) instead.
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import json
import struct
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from slipcli.data import Log, Truth, VoTrack
from slipcli.errors import LogFormatError
from slipcli.logs.convert import log_from_arrays
from slipcli.robot import McapMapping, Robot

MAGIC = b"\x89MCAP0\r\n"
CDR_LE = b"\x00\x01\x00\x00"
_MESSAGE_OP = 0x05
_SCHEMA_OP = 0x03
_CHANNEL_OP = 0x04
_CHUNK_OP = 0x06
_DATA_END_OP = 0x0F
_FOOTER_OP = 0x02
# Message record inside a chunk: op u8, length u64, channel u16, sequence u32, log_time u64,
# publish_time u64, then the payload.
_MESSAGE_HEADER = 1 + 8 + 2 + 4 + 8 + 8


@dataclass
class Channel:
    id: int
    topic: str
    message_encoding: str
    schema_name: str
    schema_encoding: str
    schema_data: bytes
    schema_id: int

    @classmethod
    def from_records(cls, channel: Any, schema: Any | None) -> Channel:
        """From mcap's Channel and Schema records (schema None for schemaless channels)."""
        return cls(
            channel.id,
            channel.topic,
            channel.message_encoding,
            schema.name if schema else "",
            schema.encoding if schema else "",
            schema.data if schema else b"",
            channel.schema_id,
        )


@dataclass
class Messages:
    """One channel's messages: payloads as (buffer, offsets, lengths) groups, in file order."""

    groups: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = field(default_factory=list)
    log_time_ns: list[np.ndarray] = field(default_factory=list)

    def payloads(self):
        """Every payload as bytes (the slow path)."""
        for buf, offs, lens in self.groups:
            for o, n in zip(offs.tolist(), lens.tolist(), strict=True):
                yield buf[o : o + n].tobytes()  # one message, not the whole chunk


@dataclass
class Scan:
    path: Path
    channels: dict[int, Channel]
    messages: dict[int, Messages]
    counts: dict[int, int]
    warnings: list[str]

    def by_topic(self, topic: str) -> Channel | None:
        for channel in self.channels.values():
            if channel.topic == topic:
                return channel
        return None

    def topic_list(self) -> str:
        rows = [
            f"{c.topic} ({c.schema_name or '?'}, {c.message_encoding},"
            f" {self.counts.get(c.id, 0)} msgs)"
            for c in sorted(self.channels.values(), key=lambda c: c.topic)
        ]
        return "; ".join(rows) or "none"


def mcap_files(path: Path) -> list[Path]:
    """The .mcap files of a bare file or a ROS 2 bag folder (metadata.yaml order)."""
    if path.is_dir():
        meta = path / "metadata.yaml"
        if not meta.exists():
            raise LogFormatError(f"{path}: a folder without metadata.yaml is not a ROS 2 bag")
        import yaml

        try:
            info = yaml.safe_load(meta.read_text()) or {}
            names = info.get("rosbag2_bagfile_information", {}).get("relative_file_paths", [])
        except (yaml.YAMLError, AttributeError):
            names = []
        files = [path / n for n in names if (path / n).suffix == ".mcap"] or sorted(
            path.glob("*.mcap")
        )
        if not files:
            storage = "sqlite3 (.db3)" if list(path.glob("*.db3")) else "none found"
            raise LogFormatError(
                f"{path}: ROS 2 bag without .mcap files (storage: {storage}); record with"
                " `ros2 bag record -s mcap` or convert it"
            )
        return files
    return [path]


def _decompress(compression: str, data: bytes, size: int, path: Path) -> bytes:
    if compression == "":
        return data
    if compression == "zstd":
        import zstandard

        return zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
    if compression == "lz4":
        import lz4.frame

        return lz4.frame.decompress(data)
    raise LogFormatError(
        f"{path}: chunk compression '{compression}' is not supported (zstd, lz4, none)"
    )


def _index_chunk(buf: bytes) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(start, op, length) arrays of every record in a chunk's decompressed data, in order.

    Records of one topic usually repeat with a fixed stride (or a short cycle of strides
    when topics interleave); such runs are verified with numpy instead of walked one by one.
    """
    arr = np.frombuffer(buf, dtype=np.uint8)
    n = len(buf)
    singles: list[tuple[int, int, int]] = []
    runs: list[tuple[np.ndarray, int, int]] = []
    recent: list[tuple[int, int, int]] = []
    pos = 0
    while pos + 9 <= n:
        op = buf[pos]
        length = int.from_bytes(buf[pos + 1 : pos + 9], "little")
        if pos + 9 + length > n:
            break
        singles.append((pos, op, length))
        recent = [*recent[-2:], (pos, op, length)]
        pos += 9 + length
        for period in (1, 2, 3):
            cycle = recent[-period:]
            if len(cycle) < period or any(c[1] != _MESSAGE_OP for c in cycle):
                continue
            stride = sum(9 + c[2] for c in cycle)
            reps = (n - pos) // stride
            if reps < 4:
                continue
            base = pos + stride * np.arange(reps, dtype=np.int64)
            ok = np.ones(reps, dtype=bool)
            phase = 0
            for _, c_op, c_len in cycle:
                at = base + phase
                ok &= arr[at] == c_op
                ok &= arr[at[:, None] + np.arange(1, 9)].view("<u8")[:, 0] == c_len
                phase += 9 + c_len
            good = reps if ok.all() else int(np.argmin(ok))
            if good:
                phase = 0
                for _, c_op, c_len in cycle:
                    runs.append((base[:good] + phase, c_op, c_len))
                    phase += 9 + c_len
                pos += stride * good
                recent = []
            break
    starts = [np.array([r[0] for r in singles], dtype=np.int64)]
    ops = [np.array([r[1] for r in singles], dtype=np.int64)]
    lens = [np.array([r[2] for r in singles], dtype=np.int64)]
    for at, op, length in runs:
        starts.append(at)
        ops.append(np.full(at.size, op, dtype=np.int64))
        lens.append(np.full(at.size, length, dtype=np.int64))
    starts_all = np.concatenate(starts)
    order = np.argsort(starts_all, kind="stable")
    return starts_all[order], np.concatenate(ops)[order], np.concatenate(lens)[order]


class _Cut(Exception):
    """The file ends inside a record: recording cut off."""

    def __init__(self, at: int):
        self.at = at


def _top_records(data, size: int):
    """(op, content start, length) of the data section's records, up to DataEnd or Footer."""
    pos = len(MAGIC)
    while pos + 9 <= size:
        op = data[pos]
        length = int.from_bytes(data[pos + 1 : pos + 9], "little")
        if pos + 9 + length > size:
            raise _Cut(pos)
        yield op, pos + 9, length
        if op in (_DATA_END_OP, _FOOTER_OP):
            return
        pos += 9 + length
    raise _Cut(pos)


def scan(path: Path, topics: set[str] | None) -> Scan:
    """Read every message record of the wanted topics (all topics if None) in a bag/MCAP.

    Walks the file's records itself (the message indexes after each chunk are skipped, not
    parsed), so that reading costs little more than decompressing the chunks.
    """
    import io
    import mmap

    from mcap.data_stream import ReadDataStream
    from mcap.records import Channel as McapChannel
    from mcap.records import Schema

    schemas: dict[int, Any] = {}
    channels: dict[int, Channel] = {}
    messages: dict[int, Messages] = defaultdict(Messages)
    counts: dict[int, int] = defaultdict(int)
    warnings: list[str] = []
    corrupt: list[tuple[int, str]] = []

    def add_channel(rec) -> None:
        channels[rec.id] = Channel.from_records(rec, schemas.get(rec.schema_id))

    def wanted(channel_id: int) -> bool:
        ch = channels.get(channel_id)
        return ch is not None and (topics is None or ch.topic in topics)

    for file in mcap_files(path):
        size = file.stat().st_size
        with open(file, "rb") as stream:
            if stream.read(len(MAGIC)) != MAGIC:
                raise LogFormatError(f"{file}: not an MCAP file (no MCAP magic bytes at the start)")
            data = mmap.mmap(stream.fileno(), 0, access=mmap.ACCESS_READ)
        try:
            for op, at, length in _top_records(data, size):
                if op == _CHUNK_OP:
                    try:
                        _scan_chunk(data, at, file, schemas, add_channel, wanted, messages, counts)
                    except LogFormatError:
                        raise
                    except Exception as exc:  # corrupt chunk: skip it, say so below
                        corrupt.append((at, f"{type(exc).__name__}: {exc}"))
                elif op in (_SCHEMA_OP, _CHANNEL_OP):
                    record = ReadDataStream(io.BytesIO(data[at : at + length]))
                    try:
                        if op == _SCHEMA_OP:
                            schema = Schema.read(record)
                            schemas[schema.id] = schema
                        else:
                            add_channel(McapChannel.read(record))
                    except Exception as exc:
                        raise LogFormatError(
                            f"{file}: corrupt {'Schema' if op == _SCHEMA_OP else 'Channel'}"
                            f" record at byte {at} ({type(exc).__name__})"
                        ) from None
                elif op == _MESSAGE_OP:
                    channel_id = int.from_bytes(data[at : at + 2], "little")
                    counts[channel_id] += 1
                    if wanted(channel_id):
                        payload = np.frombuffer(data[at : at + length], dtype=np.uint8)
                        log_time = int.from_bytes(data[at + 6 : at + 14], "little")
                        m = messages[channel_id]
                        m.groups.append((payload, np.array([22]), np.array([length - 22])))
                        m.log_time_ns.append(np.array([log_time], dtype=np.int64))
        except _Cut as cut:
            lost = size - cut.at
            read = sum(counts.values())
            if read == 0 and not channels:
                raise LogFormatError(
                    f"{file}: not a readable MCAP file (no complete records)"
                ) from None
            warnings.append(
                f"{file}: recording cut off at byte {cut.at} of {size} (no summary, last record"
                f" truncated); read {read} messages, lost the last {lost} bytes"
                f" ({100 * lost / max(size, 1):.1f} % of the file)"
            )
        finally:
            data.close()
        if corrupt:
            warnings.append(
                f"{file}: {len(corrupt)} corrupt chunk(s) skipped, their messages lost (first"
                f" at byte {corrupt[0][0]}: {corrupt[0][1][:80]})"
            )
            corrupt.clear()
    return Scan(path, channels, dict(messages), dict(counts), warnings)


def _scan_chunk(data, at, file, schemas, add_channel, wanted, messages, counts) -> None:
    """Index one Chunk record (content at `at`) and keep the wanted channels' messages."""
    import io

    from mcap.data_stream import ReadDataStream
    from mcap.records import Channel as McapChannel
    from mcap.records import Schema

    uncompressed_size = int.from_bytes(data[at + 16 : at + 24], "little")
    name_len = int.from_bytes(data[at + 28 : at + 32], "little")
    compression = bytes(data[at + 32 : at + 32 + name_len]).decode("utf-8", "replace")
    pos = at + 32 + name_len
    records_len = int.from_bytes(data[pos : pos + 8], "little")
    buf = _decompress(compression, data[pos + 8 : pos + 8 + records_len], uncompressed_size, file)
    starts, ops, lengths = _index_chunk(buf)
    arr = np.frombuffer(buf, dtype=np.uint8)
    defining = np.flatnonzero((ops == _SCHEMA_OP) | (ops == _CHANNEL_OP))
    for i in defining.tolist():  # rare: records that define topics inside a chunk
        start, op, length = int(starts[i]), int(ops[i]), int(lengths[i])
        stream = ReadDataStream(io.BytesIO(buf[start + 9 : start + 9 + length]))
        if op == _SCHEMA_OP:
            schema = Schema.read(stream)
            schemas[schema.id] = schema
        else:
            add_channel(McapChannel.read(stream))
    is_msg = ops == _MESSAGE_OP
    m_starts, m_lens = starts[is_msg], lengths[is_msg]
    if not m_starts.size:
        return
    ids = arr[m_starts[:, None] + np.arange(9, 11)].view("<u2")[:, 0]
    for channel_id in np.unique(ids).tolist():
        mine = ids == channel_id
        counts[channel_id] += int(mine.sum())
        if not wanted(channel_id):
            continue
        at_msg = m_starts[mine]
        log_time = arr[at_msg[:, None] + np.arange(15, 23)].view("<u8")[:, 0].astype(np.int64)
        m = messages[channel_id]
        m.groups.append((arr, at_msg + _MESSAGE_HEADER, m_lens[mine] - (_MESSAGE_HEADER - 9)))
        m.log_time_ns.append(log_time)


# --- CDR layouts -------------------------------------------------------------------------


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


def joint_layout(data: bytes) -> JointLayout | None:
    """Parse a JointState CDR message's layout, or None if it is not plain little-endian CDR."""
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


def _gather_f64(buf: np.ndarray, offs: np.ndarray, at: int) -> np.ndarray:
    return buf[offs[:, None] + (at + np.arange(8))].view("<f8")[:, 0]


def _stamp_ns(buf: np.ndarray, offs: np.ndarray) -> np.ndarray:
    sec = buf[offs[:, None] + np.arange(4, 8)].view("<i4")[:, 0].astype(np.int64)
    nsec = buf[offs[:, None] + np.arange(8, 12)].view("<u4")[:, 0].astype(np.int64)
    return sec * 1_000_000_000 + nsec


@dataclass
class JointSeries:
    stamp_ns: np.ndarray
    log_ns: np.ndarray
    position: dict[str, np.ndarray]
    effort: dict[str, np.ndarray]
    names_seen: tuple[str, ...]
    fast_count: int
    empty_count: int


def _general_decoder(channel: Channel):
    from mcap.records import Schema
    from mcap_ros2.decoder import DecoderFactory

    schema = Schema(
        id=channel.schema_id,
        name=channel.schema_name,
        encoding=channel.schema_encoding,
        data=channel.schema_data,
    )
    try:
        with contextlib.redirect_stderr(io.StringIO()):
            decode = DecoderFactory().decoder_for(channel.message_encoding, schema)
    except Exception as exc:
        raise LogFormatError(
            f"{channel.topic}: cannot build a decoder for schema '{channel.schema_name}': {exc}"
        ) from None
    if decode is None:
        raise LogFormatError(
            f"{channel.topic}: no decoder for message encoding '{channel.message_encoding}'"
            f" with schema encoding '{channel.schema_encoding}'; slipcli decodes cdr (ros2msg)"
            " and json"
        )

    def checked(data: bytes):
        try:
            # mcap_ros2 prints schema parse problems to stderr (it parses on first use);
            # they reach the user as one error instead
            with contextlib.redirect_stderr(io.StringIO()):
                return decode(data)
        except Exception as exc:
            raise LogFormatError(
                f"topic '{channel.topic}': a message does not decode as"
                f" {channel.schema_name or 'its schema'} ({type(exc).__name__}: {exc})"
            ) from None

    return checked


def check_encoding(channel: Channel) -> None:
    if channel.message_encoding not in ("cdr", "json"):
        raise LogFormatError(
            f"topic '{channel.topic}' uses message encoding '{channel.message_encoding}'"
            f" (schema {channel.schema_name or '?'}); slipcli decodes: cdr (ROS 2, ros2msg"
            " schemas) and json"
        )


def _stamp_of(header: Any) -> int:
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


def _json_stamp(obj: dict, log_ns: int) -> int:
    for key in ("timestamp", "stamp"):
        ts = obj.get(key)
        if isinstance(ts, dict) and "sec" in ts:
            return int(ts["sec"]) * 1_000_000_000 + int(ts.get("nsec", ts.get("nanosec", 0)))
    header = obj.get("header")
    if isinstance(header, dict) and isinstance(header.get("stamp"), dict):
        st = header["stamp"]
        return int(st["sec"]) * 1_000_000_000 + int(st.get("nanosec", st.get("nsec", 0)))
    return log_ns


def decode_joint_states(
    channel: Channel, msgs: Messages, joints: list[str], fast: bool = True
) -> JointSeries:
    """Position and effort of the named joints; CDR via the fast path where the layout holds."""
    check_encoding(channel)
    stamps, logs, order, empty = [], [], [], 0
    number = 0  # the message's place in the file, to restore file order at the end
    pos = {j: [] for j in joints}
    eff = {j: [] for j in joints}
    seen: set[str] = set()
    fast_count = 0
    layout = None
    slow_decode = None
    current = 0

    def take(stamp: int, log: int, names, position, effort) -> None:
        nonlocal empty
        seen.update(names)
        index = {n: i for i, n in enumerate(names)}
        if any(j not in index for j in joints) or len(position) < len(names):
            empty += 1
            return
        stamps.append(np.array([stamp]))
        logs.append(np.array([log]))
        order.append(np.array([current]))
        for j in joints:
            pos[j].append(np.array([position[index[j]]], dtype=float))
            eff[j].append(np.array([effort[index[j]] if len(effort) > index[j] else np.nan]))

    for (buf, offs, lens), group_logs in zip(msgs.groups, msgs.log_time_ns, strict=True):
        if channel.message_encoding == "json":
            for o, n, lg in zip(offs.tolist(), lens.tolist(), group_logs.tolist(), strict=True):
                current = number
                number += 1
                obj = _json_object(buf[o : o + n].tobytes(), channel)
                if "joints" in obj:
                    js = obj["joints"]
                    names = [d.get("name", "") for d in js]
                    take(
                        _json_stamp(obj, lg),
                        lg,
                        names,
                        [d.get("position", np.nan) for d in js],
                        [d.get("effort", np.nan) for d in js],
                    )
                else:
                    take(
                        _json_stamp(obj, lg),
                        lg,
                        obj.get("name", []),
                        obj.get("position", []),
                        obj.get("effort", []),
                    )
            continue
        if layout is None and fast:
            first = buf[offs[0] : offs[0] + lens[0]].tobytes()
            layout = joint_layout(first) or False
        ok = np.zeros(offs.size, dtype=bool)
        if (
            layout
            and all(j in layout.names for j in joints)
            and layout.position[1] == len(layout.names)
        ):
            ok = lens == layout.length
            cand = offs[ok]
            if cand.size:
                same = (buf[cand[:, None] + layout.fixed] == layout.reference).all(axis=1)
                ok[np.flatnonzero(ok)[~same]] = False
        if ok.any():
            good = offs[ok]
            fast_count += good.size
            seen.update(layout.names)
            stamps.append(_stamp_ns(buf, good))
            logs.append(group_logs[ok])
            order.append(number + np.flatnonzero(ok))
            for j in joints:
                i = layout.names.index(j)
                pos[j].append(_gather_f64(buf, good, layout.position[0] + 8 * i))
                if layout.effort[1] > i:
                    eff[j].append(_gather_f64(buf, good, layout.effort[0] + 8 * i))
                else:
                    eff[j].append(np.full(good.size, np.nan))
        rest = np.flatnonzero(~ok)
        if rest.size:
            slow_decode = slow_decode or _general_decoder(channel)
            for r in rest.tolist():
                current = number + r
                msg = slow_decode(buf[offs[r] : offs[r] + lens[r]].tobytes())
                take(
                    _stamp_of(msg.header),
                    int(group_logs[r]),
                    list(msg.name),
                    list(msg.position),
                    list(msg.effort),
                )
        number += offs.size

    file_order = np.argsort(np.concatenate(order), kind="stable") if order else np.zeros(0, int)

    def cat(parts, dtype=float):
        if not parts:
            return np.zeros(0, dtype)
        return np.concatenate(parts).astype(dtype)[file_order]

    return JointSeries(
        cat(stamps, np.int64),
        cat(logs, np.int64),
        {j: cat(pos[j]) for j in joints},
        {j: cat(eff[j]) for j in joints},
        tuple(sorted(seen)),
        fast_count,
        empty,
    )


def _json_object(data: bytes, channel: Channel) -> dict:
    try:
        obj = json.loads(data)
    except (ValueError, UnicodeDecodeError):
        raise LogFormatError(f"topic '{channel.topic}': a JSON message does not parse") from None
    if not isinstance(obj, dict):
        raise LogFormatError(f"topic '{channel.topic}': JSON messages must be objects")
    return obj


@dataclass
class Series:
    stamp_ns: np.ndarray
    log_ns: np.ndarray
    values: dict[str, np.ndarray]


def _series(rows: list[tuple[int, int, dict[str, float]]], keys: tuple[str, ...]) -> Series:
    return Series(
        np.array([r[0] for r in rows], dtype=np.int64),
        np.array([r[1] for r in rows], dtype=np.int64),
        {k: np.array([r[2].get(k, np.nan) for r in rows], dtype=float) for k in keys},
    )


def _yaw(q: Any) -> float:
    x, y, z, w = (float(getattr(q, a)) for a in "xyzw")
    return float(np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)))


def _dict_get(obj: Any, *path: str) -> Any:
    for key in path:
        if not isinstance(obj, dict) or key not in obj:
            return None
        obj = obj[key]
    return obj


def decode_poses(channel: Channel, msgs: Messages, flat_keys: tuple[str, str, str]) -> Series:
    """x, y, yaw and speed v (NaN if absent) from Odometry, PoseStamped,
    PoseWithCovarianceStamped, foxglove.PoseInFrame (JSON) or flat JSON {vo_x, vo_y, vo_yaw}."""
    check_encoding(channel)
    rows = []
    logs = np.concatenate(msgs.log_time_ns).tolist() if msgs.log_time_ns else []
    if channel.message_encoding == "json":
        for data, lg in zip(msgs.payloads(), logs, strict=True):
            obj = _json_object(data, channel)
            pose = _dict_get(obj, "pose", "pose") or obj.get("pose")
            if isinstance(pose, dict) and "position" in pose:
                p, q = pose["position"], pose.get("orientation", {"x": 0, "y": 0, "z": 0, "w": 1})
                qn = type("Q", (), {k: q.get(k, 0.0 if k != "w" else 1.0) for k in "xyzw"})
                rows.append(
                    (
                        _json_stamp(obj, lg),
                        lg,
                        {"x": p.get("x", np.nan), "y": p.get("y", 0.0), "yaw": _yaw(qn)},
                    )
                )
            else:
                kx, ky, kyaw = flat_keys
                rows.append(
                    (
                        _json_stamp(obj, lg),
                        lg,
                        {
                            "x": obj.get(kx, np.nan),
                            "y": obj.get(ky, 0.0),
                            "yaw": obj.get(kyaw, 0.0),
                        },
                    )
                )
        return _series(rows, ("x", "y", "yaw", "v"))
    decode = _general_decoder(channel)
    for data, lg in zip(msgs.payloads(), logs, strict=True):
        msg = decode(data)
        pose = msg.pose
        if hasattr(pose, "pose"):  # Odometry and PoseWithCovarianceStamped nest PoseWithCovariance
            pose = pose.pose
        values = {"x": pose.position.x, "y": pose.position.y, "yaw": _yaw(pose.orientation)}
        twist = getattr(msg, "twist", None)
        if twist is not None and hasattr(twist, "twist"):
            values["v"] = twist.twist.linear.x
        rows.append((_stamp_of(msg.header), lg, values))
    return _series(rows, ("x", "y", "yaw", "v"))


def decode_float_arrays(channel: Channel, msgs: Messages) -> Series:
    """[left, right] from std_msgs/Float64MultiArray (CDR) or JSON {data: [...]}, at log time."""
    check_encoding(channel)
    rows = []
    logs = np.concatenate(msgs.log_time_ns).tolist() if msgs.log_time_ns else []
    decode = _general_decoder(channel) if channel.message_encoding == "cdr" else None
    for data, lg in zip(msgs.payloads(), logs, strict=True):
        values = list(decode(data).data) if decode else _json_object(data, channel).get("data", [])
        if len(values) < 2:
            continue
        rows.append((lg, lg, {"left": values[0], "right": values[1]}))
    return _series(rows, ("left", "right"))


# --- from a bag to a Log ------------------------------------------------------------------


def _times(
    series_stamp: np.ndarray, series_log: np.ndarray, robot: Robot, origin_ns: int
) -> np.ndarray:
    """Seconds since `origin_ns`, differenced in integer nanoseconds (epoch stamps keep
    their precision)."""
    ns = series_log if robot.mcap.time_source == "log" else series_stamp
    return (ns - origin_ns).astype(np.float64) * 1e-9


def _sorted_unique(time_s: np.ndarray, what: str, source: str, warnings: list[str]) -> np.ndarray:
    """Indices that put messages in time order, dropping repeated stamps (with a warning)."""
    order = np.argsort(time_s, kind="stable")
    if np.any(np.diff(time_s) < 0):
        late = int(np.count_nonzero(np.diff(time_s) < 0))
        warnings.append(f"{source}: {late} {what} message(s) out of time order; sorted")
    keep = np.ones(order.size, dtype=bool)
    keep[1:] = np.diff(time_s[order]) > 0
    if not keep.all():
        warnings.append(
            f"{source}: {int((~keep).sum())} {what} message(s) repeat an earlier stamp; dropped"
        )
    return order[keep]


def read_bag(path: Path, robot: Robot) -> Log:
    """Read an MCAP file or ROS 2 bag folder into a Log, mapped by `robot.mcap`."""
    mm = robot.mcap
    source = str(path)
    topics = {mm.joint_topic, mm.vo_topic} | {t for t in (mm.torque_topic, mm.truth_topic) if t}
    sc = scan(path, topics)
    warnings = list(sc.warnings)
    joint_ch = sc.by_topic(mm.joint_topic)
    if joint_ch is None:
        raise LogFormatError(
            f"{path}: topic '{mm.joint_topic}' not found (robot file: mcap.joint_topic);"
            f" topics are: {sc.topic_list()}"
        )
    joints = [mm.left_joint, mm.right_joint]
    js = decode_joint_states(joint_ch, sc.messages.get(joint_ch.id, Messages()), joints)
    missing = [j for j in joints if j not in js.names_seen]
    if missing:
        raise LogFormatError(
            f"{path}: joint(s) {', '.join(repr(j) for j in missing)} not in {mm.joint_topic}"
            f" (robot file: mcap.left_joint/right_joint); joint names are:"
            f" {', '.join(js.names_seen) or 'none'}"
        )
    if js.empty_count:
        what = "all" if js.stamp_ns.size == 0 else str(js.empty_count)
        message = (
            f"{path}: {what} {mm.joint_topic} message(s) lack position values for the wheel"
            " joints (empty arrays)"
        )
        if js.stamp_ns.size < 2:
            raise LogFormatError(message)
        warnings.append(message + "; skipped")
    chosen = js.log_ns if mm.time_source == "log" else js.stamp_ns
    origin = int(chosen.min())
    time_s = _times(js.stamp_ns, js.log_ns, robot, origin)
    keep = _sorted_unique(time_s, mm.joint_topic, source, warnings)
    time_s = time_s[keep]
    angles = (js.position[mm.left_joint][keep], js.position[mm.right_joint][keep])
    if mm.torque_topic:
        torque_ch = sc.by_topic(mm.torque_topic)
        if torque_ch is None:
            raise LogFormatError(
                f"{path}: topic '{mm.torque_topic}' not found (robot file: mcap.torque_topic);"
                f" topics are: {sc.topic_list()}"
            )
        tq = decode_float_arrays(torque_ch, sc.messages.get(torque_ch.id, Messages()))
        if tq.log_ns.size == 0:
            raise LogFormatError(f"{path}: no [left, right] values on {mm.torque_topic}")
        t_tq = (tq.log_ns - origin) * 1e-9
        order = _sorted_unique(t_tq, mm.torque_topic, source, warnings)
        held = np.clip(np.searchsorted(t_tq[order], time_s + 1e-9, side="right") - 1, 0, None)
        torque = (tq.values["left"][order][held], tq.values["right"][order][held])
        torque_side = mm.torque_side
    else:
        torque = (js.effort[mm.left_joint][keep], js.effort[mm.right_joint][keep])
        if not np.isfinite(torque[0]).any():
            raise LogFormatError(
                f"{path}: {mm.joint_topic} has no effort for the wheel joints; give the torque"
                " command topic in the robot file (mcap.torque_topic)"
            )
        torque_side = mm.joint_side
    bad = ~(
        np.isfinite(torque[0])
        & np.isfinite(torque[1])
        & np.isfinite(angles[0])
        & np.isfinite(angles[1])
    )
    if bad.any():
        raise LogFormatError(
            f"{path}: {int(bad.sum())} {mm.joint_topic} sample(s) with NaN/inf position or"
            f" effort, first at t = {time_s[np.argmax(bad)]:.6f} s"
        )
    vo = _vo(sc, robot, source, warnings, origin)
    truth = _truth(sc, robot, source, warnings, origin)
    conv = dataclasses.replace(
        robot,
        log=dataclasses.replace(
            robot.log,
            torque_side=torque_side,
            encoder_side=mm.joint_side,
            encoder_input="angle_rad",
        ),
    )
    return log_from_arrays(
        source, conv, time_s, torque, angles, vo, truth, tuple(warnings), start_ns=origin
    )


def _pose_series(sc: Scan, topic: str, robot: Robot) -> Series | None:
    channel = sc.by_topic(topic)
    if channel is None:
        return None
    m = robot.log
    return decode_poses(
        channel, sc.messages.get(channel.id, Messages()), (m.vo_x, m.vo_y, m.vo_yaw)
    )


def _vo(sc: Scan, robot: Robot, source: str, warnings: list[str], origin: int) -> VoTrack | None:
    series = _pose_series(sc, robot.mcap.vo_topic, robot)
    if series is None or series.stamp_ns.size == 0:
        if robot.mcap.vo_topic != McapMapping().vo_topic:
            warnings.append(
                f"{source}: VO topic '{robot.mcap.vo_topic}' not found; topics are:"
                f" {sc.topic_list()}"
            )
        return None
    t = _times(series.stamp_ns, series.log_ns, robot, origin)
    keep = _sorted_unique(t, robot.mcap.vo_topic, source, warnings)
    v = series.values
    ok = keep[np.isfinite(v["x"][keep])]
    return VoTrack(t[ok], v["x"][ok], np.nan_to_num(v["y"][ok]), np.nan_to_num(v["yaw"][ok]))


def _truth(sc: Scan, robot: Robot, source: str, warnings: list[str], origin: int) -> Truth | None:
    mm = robot.mcap
    if not mm.truth_topic:
        return None
    channel = sc.by_topic(mm.truth_topic)
    if channel is None and mm.truth_topic == McapMapping().truth_topic:
        return None  # the default truth topic is optional
    if channel is None:
        raise LogFormatError(
            f"{source}: topic '{mm.truth_topic}' not found (robot file: mcap.truth_topic);"
            f" topics are: {sc.topic_list()}"
        )
    msgs = sc.messages.get(channel.id, Messages())
    if channel.schema_name.endswith("JointState"):
        if not mm.truth_joint or mm.truth_wheel_radius_m <= 0:
            raise LogFormatError(
                f"{source}: truth from JointState needs mcap.truth_joint and"
                " mcap.truth_wheel_radius_m in the robot file"
            )
        js = decode_joint_states(channel, msgs, [mm.truth_joint])
        if mm.truth_joint not in js.names_seen:
            raise LogFormatError(
                f"{source}: joint '{mm.truth_joint}' not in {mm.truth_topic}; joint names are:"
                f" {', '.join(js.names_seen)}"
            )
        t = _times(js.stamp_ns, js.log_ns, robot, origin)
        keep = _sorted_unique(t, mm.truth_topic, source, warnings)
        x = np.unwrap(js.position[mm.truth_joint][keep]) * mm.truth_wheel_radius_m
        return Truth(time_s=t[keep], x_m=x - x[0], v_mps=np.gradient(x, t[keep]))
    series = _pose_series(sc, mm.truth_topic, robot)
    t = _times(series.stamp_ns, series.log_ns, robot, origin)
    keep = _sorted_unique(t, mm.truth_topic, source, warnings)
    v = series.values
    track = VoTrack(t[keep], v["x"][keep], np.nan_to_num(v["y"][keep]), v["yaw"][keep])
    speed = v["v"][keep]
    return Truth(
        time_s=t[keep],
        x_m=track.along_track_m(),
        v_mps=speed if np.isfinite(speed).all() else None,
    )
