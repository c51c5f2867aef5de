"""ROS 2 sqlite3 bags and ROS 1 bags, read with the `rosbags` library.

The wanted topics' raw messages are gathered into the same `Scan` an MCAP file gives (ROS 1
payloads converted to CDR by rosbags byte for byte), so the MCAP reader's mapping, checks,
fast JointState path and error messages apply unchanged. No temporary file is written.

Inputs: a `.bag` file (ROS 1), a `.db3` file, or a bag folder whose metadata.yaml names
`sqlite3` storage (ROS 2, e.g. Humble's default).
"""

from __future__ import annotations

import sqlite3
import struct
from pathlib import Path
from typing import Any

import numpy as np

from slipcli.errors import LogFormatError
from slipcli.logs.mcap_types import Channel, Group, Messages, Scan
from slipcli.robot import Robot

MAX_METADATA_BYTES = 10_000_000


def _storage_identifier(meta: Path) -> str:
    """`storage_identifier` of a ROS 2 metadata.yaml ('' if unreadable: the MCAP reader then
    reports what is wrong with it)."""
    import yaml

    try:
        if meta.stat().st_size > MAX_METADATA_BYTES:
            return ""
        text = meta.read_text(encoding="utf-8")
        if any(isinstance(e, yaml.AliasEvent) for e in yaml.parse(text, Loader=yaml.SafeLoader)):
            return ""
        info = yaml.safe_load(text)
    except (OSError, yaml.YAMLError, UnicodeDecodeError):
        return ""
    bag = info.get("rosbag2_bagfile_information") if isinstance(info, dict) else None
    storage = bag.get("storage_identifier") if isinstance(bag, dict) else None
    return storage if isinstance(storage, str) else ""


def is_rosbags_input(path: Path) -> bool:
    """Whether `path` is a ROS 1 `.bag`, a `.db3` file, or a ROS 2 bag folder with sqlite3
    storage.
    """
    if path.is_dir():
        meta = path / "metadata.yaml"
        return meta.is_file() and _storage_identifier(meta) == "sqlite3"
    return path.name.lower().endswith((".bag", ".db3"))


def kind_of(path: Path) -> str:
    """The kind of the bag at `path`, for messages: "ROS 1 bag" or "ROS 2 bag (sqlite3)"."""
    return "ROS 1 bag" if path.name.lower().endswith(".bag") else "ROS 2 bag (sqlite3)"


def _errors() -> tuple[type[BaseException], ...]:
    from rosbags.highlevel import AnyReaderError
    from rosbags.rosbag1 import ReaderError as ReaderError1
    from rosbags.rosbag2 import ReaderError as ReaderError2
    from rosbags.serde import SerdeError
    from rosbags.typesys import TypesysError

    return (
        AnyReaderError,
        ReaderError1,
        ReaderError2,
        SerdeError,
        TypesysError,
        sqlite3.Error,
        struct.error,
        OSError,
        ValueError,
        KeyError,
        TypeError,
        AssertionError,
        EOFError,
    )


def _failure(path: Path, exc: BaseException) -> LogFormatError:
    text = (str(exc).splitlines() or [""])[0] or type(exc).__name__
    hint = ""
    if "index" in text.lower() and kind_of(path) == "ROS 1 bag":
        hint = " (recording cut off? `rosbag reindex` rebuilds the index)"
    elif isinstance(exc, sqlite3.DatabaseError):
        hint = " (not an SQLite database, or a damaged one)"
    return LogFormatError(f"{path}: cannot read the {kind_of(path)}: {text}{hint}")


def _open(path: Path) -> Any:
    """An open rosbags AnyReader (ROS 1 bags carry their definitions; ROS 2 sqlite3 bags
    before Iron do not, so Humble's standard types are the default)."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    ros1 = path.name.lower().endswith(".bag")
    store = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    reader = AnyReader([path], default_typestore=store)
    reader.open()
    return reader


def _cdr_store(reader: Any) -> Any:
    """The typestore of the CDR payloads: the bag's own for ROS 2; for ROS 1 the bag's
    definitions with ROS 2's Header (no `seq`), which rosbags' ROS 1 -> CDR conversion
    writes (the way `rosbags-convert` does it)."""
    from rosbags.typesys import Stores, get_typestore

    if reader.is2:
        return reader.typestore
    store = get_typestore(Stores.EMPTY)
    header = get_typestore(Stores.ROS2_HUMBLE).fielddefs["std_msgs/msg/Header"]
    store.register({**reader.typestore.fielddefs, "std_msgs/msg/Header": header})
    return store


def rosbags_scan(path: Path, topics: set[str] | None) -> Scan:
    """Every topic of the bag as a channel (one per topic, counts from the bag's index) and
    the messages of `topics` (all if None) as CDR, in time order; errors name `path`."""
    try:
        reader = _open(path)
    except _errors() as exc:
        raise _failure(path, exc) from None
    try:
        return _scan(path, reader, topics)
    except _errors() as exc:
        raise _failure(path, exc) from None
    finally:
        reader.close()


def _scan(path: Path, reader: Any, topics: set[str] | None) -> Scan:
    ros1 = not reader.is2
    store = _cdr_store(reader)
    by_topic: dict[str, list[Any]] = {}
    for conn in reader.connections:
        by_topic.setdefault(conn.topic, []).append(conn)
    channels: dict[int, Channel] = {}
    counts: dict[int, int] = {}
    ids: dict[str, int] = {}
    for cid, (topic, conns) in enumerate(sorted(by_topic.items()), start=1):
        msgtype = conns[0].msgtype
        wanted = topics is None or topic in topics
        schema = store.generate_msgdef(msgtype, ros_version=2)[0].encode() if wanted else b""
        channels[cid] = Channel(cid, topic, "cdr", msgtype, "ros2msg", schema, cid)
        counts[cid] = sum(c.msgcount for c in conns)
        ids[topic] = cid
    wanted_conns = [c for c in reader.connections if topics is None or c.topic in topics]
    payloads: dict[int, list[bytes]] = {ids[c.topic]: [] for c in wanted_conns}
    stamps: dict[int, list[int]] = {cid: [] for cid in payloads}
    if wanted_conns:
        for conn, log_ns, data in reader.messages(connections=wanted_conns):
            cid = ids[conn.topic]
            payloads[cid].append(data)
            stamps[cid].append(log_ns)
    messages: dict[int, Messages] = {}
    for cid, parts in payloads.items():
        if not parts:
            continue
        buf, offsets, lengths = _packed(parts)
        if ros1:
            buf, offsets, lengths = to_cdr(buf, offsets, lengths, channels[cid].schema_name, store)
        log_ns = np.array(stamps[cid], dtype=np.int64)
        messages[cid] = Messages([Group(buf, offsets, lengths, log_ns, path)])
        counts[cid] = len(parts)
    return Scan(path, channels, messages, counts, [])


def _packed(parts: list[bytes]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Payloads as one uint8 buffer with each one's offset and length."""
    lengths = np.fromiter(map(len, parts), dtype=np.int64, count=len(parts))
    offsets = np.zeros(len(parts), dtype=np.int64)
    np.cumsum(lengths[:-1], out=offsets[1:])
    return np.frombuffer(b"".join(parts), dtype=np.uint8), offsets, lengths


def to_cdr(
    buf: np.ndarray, offsets: np.ndarray, lengths: np.ndarray, msgtype: str, store: Any
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """ROS 1 payloads as CDR: JointState messages laid out like the first one (checked byte
    for byte, as the CDR fast path does) by moving their bytes with numpy, every other one
    by rosbags' converter.

    buf: the payloads' bytes; offsets, lengths: each payload's place in it [bytes];
    msgtype: the ROS message type; store: rosbags' type store.
    """
    cdr = np.zeros(offsets.size, dtype=object)
    done = np.zeros(offsets.size, dtype=bool)
    bulk = {"sensor_msgs/msg/JointState": _joint_states_to_cdr, "sensor_msgs/msg/Imu": _imu_to_cdr}
    if msgtype in bulk:
        done, rows = bulk[msgtype](buf, offsets, lengths, store)
        if done.all():
            size = rows.shape[1]
            return rows.reshape(-1), np.arange(done.size) * size, np.full(done.size, size)
        cdr[done] = [r.tobytes() for r in rows]
    for i in np.flatnonzero(~done).tolist():
        raw = buf[offsets[i] : offsets[i] + lengths[i]].tobytes()
        cdr[i] = bytes(store.ros1_to_cdr(raw, msgtype))
    return _packed(cdr.tolist())


def _ros1_joint_layout(raw: bytes) -> tuple[np.ndarray, list[tuple[int, int]]] | None:
    """Offsets of a ROS 1 JointState's fixed bytes (frame_id, names, array sizes) and its
    three arrays as (offset, count); None if it does not parse exactly."""
    try:
        fixed = [range(12, 16 + struct.unpack_from("<I", raw, 12)[0])]
        pos = fixed[0].stop
        count = struct.unpack_from("<I", raw, pos)[0]
        start = pos
        pos += 4
        for _ in range(count):
            pos += 4 + struct.unpack_from("<I", raw, pos)[0]
        fixed.append(range(start, pos))
        arrays = []
        for _ in range(3):
            n = struct.unpack_from("<I", raw, pos)[0]
            fixed.append(range(pos, pos + 4))
            arrays.append((pos + 4, n))
            pos += 4 + 8 * n
    except struct.error:
        return None
    if pos != len(raw):
        return None
    return np.concatenate([np.arange(r.start, r.stop) for r in fixed]), arrays


def _joint_states_to_cdr(
    buf: np.ndarray, offsets: np.ndarray, lengths: np.ndarray, store: Any
) -> tuple[np.ndarray, np.ndarray]:
    """Which messages are shaped like the first, and their CDR (one row each)."""
    from slipcli.logs.mcap_cdr import joint_layout

    done = np.zeros(offsets.size, dtype=bool)
    none = np.zeros((0, 0), dtype=np.uint8)
    first = buf[offsets[0] : offsets[0] + lengths[0]].tobytes()
    parsed = _ros1_joint_layout(first)
    template = bytes(store.ros1_to_cdr(first, "sensor_msgs/msg/JointState"))
    layout = joint_layout(template)
    if parsed is None or layout is None:
        return done, none
    fixed, arrays = parsed
    cdr_arrays = (layout.position, layout.velocity, layout.effort)
    if [n for _, n in arrays] != [n for _, n in cdr_arrays]:
        return done, none
    # CDR byte <- ROS 1 byte: the stamp, then the arrays' values
    dst = [np.arange(4, 12)] + [np.arange(at, at + 8 * n) for at, n in cdr_arrays]
    src = [np.arange(4, 12)] + [np.arange(at, at + 8 * n) for at, n in arrays]
    dst_i, src_i = np.concatenate(dst), np.concatenate(src)
    same = lengths == lengths[0]
    cand = offsets[same]
    reference = np.frombuffer(first, dtype=np.uint8)[fixed]
    match = (buf[cand[:, None] + fixed] == reference).all(axis=1)
    done[np.flatnonzero(same)[match]] = True
    rows = np.tile(np.frombuffer(template, dtype=np.uint8), (int(done.sum()), 1))
    rows[:, dst_i] = buf[offsets[done][:, None] + src_i]
    return done, rows


def _imu_to_cdr(
    buf: np.ndarray, offsets: np.ndarray, lengths: np.ndarray, store: Any
) -> tuple[np.ndarray, np.ndarray]:
    """Which Imu messages have the first one's length and frame_id, and their CDR: ROS 1
    packs the float64s right after the frame_id, CDR 8-aligned after its NUL."""
    from slipcli.logs.mcap_cdr import IMU_BODY_BYTES, imu_layout

    done = np.zeros(offsets.size, dtype=bool)
    first = buf[offsets[0] : offsets[0] + lengths[0]].tobytes()
    template = bytes(store.ros1_to_cdr(first, "sensor_msgs/msg/Imu"))
    layout = imu_layout(template)
    tail = len(first) - IMU_BODY_BYTES  # ROS 1: seq, stamp, frame_id, then the numbers
    if layout is None or tail < 16 or tail != 16 + struct.unpack_from("<I", first, 12)[0]:
        return done, np.zeros((0, 0), dtype=np.uint8)
    fixed = np.arange(12, tail, dtype=np.int64)  # frame_id's length and bytes
    same = lengths == lengths[0]
    cand = offsets[same]
    reference = np.frombuffer(first, dtype=np.uint8)[fixed]
    done[np.flatnonzero(same)[(buf[cand[:, None] + fixed] == reference).all(axis=1)]] = True
    dst = np.concatenate([np.arange(4, 12), layout.body + np.arange(IMU_BODY_BYTES)])
    src = np.concatenate([np.arange(4, 12), tail + np.arange(IMU_BODY_BYTES)])
    rows = np.tile(np.frombuffer(template, dtype=np.uint8), (int(done.sum()), 1))
    rows[:, dst] = buf[offsets[done][:, None] + src]
    return done, rows


def read_rosbag(path: Path, robot: Robot) -> Any:
    """The ROS 1 / ROS 2 sqlite3 bag at `path` as a `Log`, mapped by `robot.mcap` like an
    MCAP file.
    """
    from slipcli.logs.mcap_log import bag_topics, read_bag

    return read_bag(path, robot, scanned=rosbags_scan(path, bag_topics(robot)))


def rosbag_summary(path: Path, joint_topic: str) -> dict[str, Any]:
    """For `slipcli info`: time span, topics with types and counts, and the joint names of
    the joint topic's first message (read from the bag's index; one message decoded).
    path: the bag; joint_topic: the topic whose joint names are wanted.
    """
    try:
        reader = _open(path)
    except _errors() as exc:
        raise _failure(path, exc) from None
    try:
        topics: dict[str, dict[str, Any]] = {}
        for conn in reader.connections:
            encoding = "cdr" if reader.is2 else "ros1"
            entry = topics.setdefault(
                conn.topic, {"type": conn.msgtype, "encoding": encoding, "count": 0}
            )
            entry["count"] += conn.msgcount
        count = sum(t["count"] for t in topics.values())
        start = reader.start_time if count else 0
        end = max(start, reader.end_time - 1) if count else 0
        names: tuple[str, ...] = ()
        joint_conns = [c for c in reader.connections if c.topic == joint_topic]
        if joint_conns and joint_conns[0].msgtype.endswith("JointState"):
            for conn, _, data in reader.messages(connections=joint_conns):
                names = tuple(reader.deserialize(data, conn.msgtype).name)
                break
    except _errors() as exc:
        raise _failure(path, exc) from None
    finally:
        reader.close()
    files = [path] if path.is_file() else sorted(path.glob("*.db3"))
    return {"topics": topics, "start_ns": start, "end_ns": end, "names": names, "files": files}
