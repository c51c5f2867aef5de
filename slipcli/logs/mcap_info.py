"""`slipcli info` of MCAP files and ROS 2 bag folders: from the files' summary sections (no
chunk is read but the first one of the joint topic, to list its joint names); a file without
a summary is scanned. Imported by `logs.info` only for such a log, so `info` on a table
loads none of the MCAP readers.
"""

from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any, BinaryIO

from slipcli.errors import LogFormatError
from slipcli.logs.mcap_decode import decode_joint_states
from slipcli.logs.mcap_files import mcap_files
from slipcli.logs.mcap_log import joint_names
from slipcli.logs.mcap_records import (
    DEFAULT_OPTIONS,
    MAGIC,
    DamagedChunkError,
    ReadOptions,
    scan,
    scan_chunk,
)
from slipcli.logs.mcap_types import Channel
from slipcli.robot import Robot


@dataclass
class _Summary:
    """What an MCAP file's summary section says."""

    start_ns: int
    end_ns: int
    topics: dict[str, dict[str, Any]]
    channels: dict[int, Channel]
    first_chunk: dict[int, int]  # channel id -> byte offset of the first chunk holding it


_FOOTER_BYTES = 1 + 8 + 8 + 8 + 4  # op, length, summary_start, summary_offset_start, crc


def _summary_crc_ok(f: BinaryIO, size: int) -> bool:
    """Whether the summary section matches the Footer's CRC of it (True if the file has no
    Footer, no summary, or no stored CRC: mcap's reader then decides)."""
    footer_at = size - len(MAGIC) - _FOOTER_BYTES
    if footer_at < len(MAGIC):
        return True
    f.seek(footer_at)
    footer = f.read(_FOOTER_BYTES)
    if footer[0] != 0x02 or f.read(len(MAGIC)) != MAGIC:
        return True
    start, _, crc = struct.unpack_from("<QQI", footer, 9)
    if start == 0 or crc == 0:
        return True
    if not len(MAGIC) <= start <= footer_at:
        return False
    f.seek(start)
    # the CRC covers the summary and the Footer up to its own crc field
    return zlib.crc32(f.read(footer_at + _FOOTER_BYTES - 4 - start)) == crc


def _mcap_summary(file: Path) -> tuple[_Summary | None, str]:
    """The file's summary, or None and why not (no summary, or one that does not read)."""
    from mcap.exceptions import McapError
    from mcap.reader import make_reader

    with open(file, "rb") as f:
        if f.read(len(MAGIC)) != MAGIC:
            raise LogFormatError(f"{file}: not an MCAP file (no MCAP magic bytes at the start)")
        if not _summary_crc_ok(f, file.stat().st_size):
            return None, "summary section damaged (CRC mismatch or offsets outside the file)"
        f.seek(0)
        try:
            summary = make_reader(f).get_summary()
        except (McapError, struct.error, ValueError, EOFError, OSError, MemoryError) as exc:
            # MemoryError: mcap's reader allocates what a damaged length field says
            return None, f"summary section unreadable ({type(exc).__name__})"
    if summary is None or summary.statistics is None:
        return None, "no summary section (recording cut off?)"
    stats = summary.statistics
    topics = {}
    channels = {}
    for cid, ch in summary.channels.items():
        schema = summary.schemas.get(ch.schema_id)
        channels[cid] = Channel.from_records(ch, schema)
        topics[ch.topic] = {
            "type": schema.name if schema else "",
            "encoding": ch.message_encoding,
            "count": int(stats.channel_message_counts.get(cid, 0)),
        }
    first_chunk: dict[int, int] = {}
    for index in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
        for cid in index.message_index_offsets:
            first_chunk.setdefault(cid, index.chunk_start_offset)
    summ = _Summary(stats.message_start_time, stats.message_end_time, topics, channels, first_chunk)
    return summ, ""


def _joint_names(files: list[Path], summaries: list[_Summary], topic: str) -> tuple[str, ...]:
    """Joint names of the joint topic, from the first chunk that holds it (checked like any
    chunk, so a damaged one is an error), or from the records of a file without chunks."""
    for file, summary in zip(files, summaries, strict=True):
        for cid, ch in summary.channels.items():
            if ch.topic != topic:
                continue
            if cid in summary.first_chunk:
                msgs = scan_chunk(file, summary.first_chunk[cid], summary.channels, {topic})
            elif not summary.first_chunk and summary.topics[topic]["count"]:
                msgs = scan(file, {topic}).messages  # no chunks: messages are plain records
            else:
                continue
            if cid in msgs:
                return decode_joint_states(ch, msgs[cid], []).names_seen
    return ()


def bag_info(path: Path, robot: Robot, options: ReadOptions = DEFAULT_OPTIONS) -> dict[str, Any]:
    """`log_info` of an MCAP file or ROS 2 bag folder at `path`, mapped by `robot.mcap`: from
    the files' summaries, or by a scan (`options`) where a file has none.
    """
    files = mcap_files(path)
    read = [_mcap_summary(f) for f in files]
    summaries = [s for s, _ in read if s is not None]
    note = None
    if len(summaries) == len(files):
        topics: dict[str, dict[str, Any]] = {}
        for s in summaries:
            for name, t in s.topics.items():
                entry = topics.setdefault(name, {**t, "count": 0})
                entry["count"] += t["count"]
        start = min(s.start_ns for s in summaries)
        end = max(s.end_ns for s in summaries)
        try:
            names = _joint_names(files, summaries, robot.mcap.joint_topic)
        except DamagedChunkError as exc:
            if not options.skip_damaged:
                raise
            names, note = (), f"joint names unknown (--skip-damaged): {exc}"
    else:
        note = f"{next(why for s, why in read if s is None)}: scanned the whole file"
        sc = scan(path, None, options)
        if sc.warnings:
            note += "; " + "; ".join(sc.warnings)
        topics = {
            c.topic: {
                "type": c.schema_name,
                "encoding": c.message_encoding,
                "count": sc.counts.get(c.id, 0),
            }
            for c in sc.channels.values()
        }
        logs = [m.log_times_ns() for m in sc.messages.values() if m.groups]
        start = int(min(x.min() for x in logs)) if logs else 0
        end = int(max(x.max() for x in logs)) if logs else 0
        ch = sc.by_topic(robot.mcap.joint_topic)
        names = (
            decode_joint_states(ch, sc.messages[ch.id], []).names_seen
            if ch is not None and ch.id in sc.messages
            else ()
        )
    duration = max(0.0, (end - start) * 1e-9)
    for t in topics.values():
        t["rate_hz"] = t["count"] / duration if duration > 0 else 0.0
    mm = robot.mcap
    inputs = bag_inputs(topics, names, robot)
    return {
        "log": str(path),
        "kind": "ROS 2 bag" if path.is_dir() else "MCAP",
        "files": [str(f) for f in files],
        "start_s": start * 1e-9,
        "end_s": end * 1e-9,
        "duration_s": duration,
        "topics": topics,
        "joint_names": list(names),
        "inputs": inputs,
        "time_source": f"{mm.time_source} (robot file mcap.time_source)",
        "note": note,
    }


def bag_inputs(
    topics: dict[str, dict[str, Any]], names: tuple[str, ...], robot: Robot
) -> dict[str, dict[str, Any]]:
    """Which topic (and joint) feeds each slipcli input, and whether it is there.

    topics: the bag's topics (type, count) by name; names: the joint names of the joint
    topic; robot: its `mcap` section names the topics and joints.
    """
    mm = robot.mcap
    inputs = {}

    def feed(name: str, topic: str, detail: str, required: bool) -> None:
        if not topic:
            inputs[name] = {"source": None, "status": "not configured"}
            return
        present = topic in topics
        status = "ok" if present else ("MISSING" if required else "absent (optional)")
        inputs[name] = {"source": f"{topic} {detail}".strip(), "status": status}

    for side, joints in zip(("left", "right"), joint_names(robot), strict=True):
        joint = "', '".join(joints)  # several: positions averaged, efforts summed
        feed(f"encoder_{side}", mm.joint_topic, f"position['{joint}'] ({mm.joint_side} side)", True)
        if mm.joint_topic in topics and names and not set(joints) <= set(names):
            inputs[f"encoder_{side}"]["status"] = f"MISSING joint; names are: {', '.join(names)}"
        if mm.torque_topic:
            feed(
                f"torque_{side}",
                mm.torque_topic,
                f"data[{0 if side == 'left' else 1}] ({mm.torque_side} side)",
                True,
            )
        else:
            feed(
                f"torque_{side}", mm.joint_topic, f"effort['{joint}'] ({mm.joint_side} side)", True
            )
    feed("vo", mm.vo_topic, "pose (x, y, yaw)", False)
    feed("truth", mm.truth_topic, "", False)
    feed("imu", mm.imu_topic, "linear_acceleration.x, angular_velocity.z", False)
    return inputs
