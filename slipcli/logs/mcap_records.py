"""MCAP records and chunks: walk a file's data section, check and decompress its chunks, and
keep the message records of the wanted topics (their payloads stay in the decompressed
chunk buffers; nothing is decoded here).

Every chunk is checked before its records are used: the declared uncompressed size must fit
slipcli's limit and match what decompresses, the records must tile the chunk exactly, and
its CRC (where the writer stored one) must match; so must the data section's CRC. A chunk
that fails is an error naming the file and its byte offset, or with `skip_damaged` is left
out with a warning counting what was lost.
"""

from __future__ import annotations

import mmap
import struct
import zlib
from collections import defaultdict
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from slipcli.errors import LogFormatError
from slipcli.logs.mcap_files import mcap_files
from slipcli.logs.mcap_types import Channel, Group, Messages, Scan
from slipcli.logs.options import DEFAULT_OPTIONS, ReadOptions  # noqa: F401 (also named here)

MAGIC = b"\x89MCAP0\r\n"
FOOTER_OP = 0x02
SCHEMA_OP = 0x03
CHANNEL_OP = 0x04
MESSAGE_OP = 0x05
CHUNK_OP = 0x06
DATA_END_OP = 0x0F
# Opcodes 0x01-0x0F are the spec's records, 0x80-0xFF private ones readers may skip; anything
# else in the data section is a damaged opcode, which could hide a whole chunk.
PRIVATE_OPS_FROM = 0x80
# Message record: op u8, length u64, channel u16, sequence u32, log_time u64, publish_time u64,
# then the payload.
MESSAGE_HEADER = 1 + 8 + 2 + 4 + 8 + 8
# Writers use chunks of about 1 MiB (mcap, rosbag2); a chunk must hold at least one whole
# message, so a camera or lidar topic may need tens of MB. Above this a chunk is refused.
MAX_CHUNK_BYTES = 128 * 1024 * 1024
# Decompressed bytes kept for the wanted topics, all files together: an hour of 1 kHz
# JointState is about 0.4 GB.
MEMORY_BUDGET_BYTES = 4 * 1024 * 1024 * 1024


class DamagedChunkError(LogFormatError):
    """A chunk whose size, compression, record structure or CRC is wrong."""


@dataclass(frozen=True)
class _SchemaRecord:
    id: int
    name: str
    encoding: str
    data: bytes


@dataclass(frozen=True)
class _ChannelRecord:
    id: int
    schema_id: int
    topic: str
    message_encoding: str


class _RecordError(Exception):
    """A Schema or Channel record whose fields run past its end or are not UTF-8."""


class _Cut(Exception):
    """The file ends inside a record: recording cut off."""

    def __init__(self, at: int):
        self.at = at


def _fields(data: bytes, layout: str) -> list[Any]:
    """Fields of a record: 'H' u16, 's' string (u32 length), 'b' bytes (u32 length)."""
    out: list[Any] = []
    pos = 0
    try:
        for kind in layout:
            if kind == "H":
                out.append(struct.unpack_from("<H", data, pos)[0])
                pos += 2
                continue
            (n,) = struct.unpack_from("<I", data, pos)
            if pos + 4 + n > len(data):
                raise _RecordError(f"a field of {n} bytes runs past the record's end")
            raw = bytes(data[pos + 4 : pos + 4 + n])
            out.append(raw.decode("utf-8") if kind == "s" else raw)
            pos += 4 + n
    except struct.error:
        raise _RecordError("the record ends inside a field") from None
    except UnicodeDecodeError:
        raise _RecordError("a name is not UTF-8") from None
    return out


def parse_schema(data: bytes) -> _SchemaRecord:
    """A Schema record from its content bytes `data` (id, name, encoding, data)."""
    return _SchemaRecord(*_fields(data, "Hssb"))


def parse_channel(data: bytes) -> _ChannelRecord:
    """A Channel record from its content bytes `data` (id, schema id, topic, encoding)."""
    return _ChannelRecord(*_fields(data, "HHss"))


def decompress(compression: str, data: bytes, size: int, where: str) -> bytes:
    """A chunk's records, never more than the `size` it declares (a bomb stops there).

    compression: the chunk's ("", zstd or lz4); data: its compressed bytes; where: the
    chunk's place, for the error message.
    """
    if compression == "":
        out = bytes(data)
    elif compression == "zstd":
        import zstandard

        try:
            reader = zstandard.ZstdDecompressor().stream_reader(data, read_across_frames=True)
            parts, total = [], 0
            while total <= size:
                part = reader.read(size + 1 - total)
                if not part:
                    break
                parts.append(part)
                total += len(part)
            out = b"".join(parts)
        except zstandard.ZstdError as exc:
            raise DamagedChunkError(f"{where}: zstd data does not decompress ({exc})") from None
    elif compression == "lz4":
        import lz4.frame

        try:
            out = lz4.frame.LZ4FrameDecompressor().decompress(data, max_length=size + 1)
        except RuntimeError as exc:
            raise DamagedChunkError(f"{where}: lz4 data does not decompress ({exc})") from None
    else:
        raise LogFormatError(
            f"{where}: chunk compression '{compression}' is not supported (zstd, lz4, none)"
        )
    if len(out) != size:
        more = "more than" if len(out) > size else f"{len(out)} bytes, not"
        raise DamagedChunkError(f"{where}: records decompress to {more} the {size} bytes declared")
    return out


def _top_records(data: Any, size: int) -> Iterator[tuple[int, int, int]]:
    """(op, content start, length) of the data section's records, up to DataEnd or Footer."""
    pos = len(MAGIC)
    while pos + 9 <= size:
        op = data[pos]
        length = int.from_bytes(data[pos + 1 : pos + 9], "little")
        if pos + 9 + length > size:
            raise _Cut(pos)
        yield op, pos + 9, length
        if op in (DATA_END_OP, FOOTER_OP):
            return
        pos += 9 + length
    raise _Cut(pos)


@dataclass
class _State:
    """What the scan has gathered so far, across the files of a bag."""

    topics: set[str] | None
    schemas: dict[int, _SchemaRecord] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    messages: dict[int, Messages] = field(default_factory=lambda: defaultdict(Messages))
    counts: dict[int, int] = field(default_factory=lambda: defaultdict(int))
    kept_bytes: int = 0

    def define(self, op: int, content: bytes, where: str) -> None:
        try:
            if op == SCHEMA_OP:
                schema = parse_schema(content)
                self.schemas[schema.id] = schema
            else:
                rec = parse_channel(content)
                self.channels[rec.id] = Channel.from_records(rec, self.schemas.get(rec.schema_id))
        except _RecordError as exc:
            kind = "Schema" if op == SCHEMA_OP else "Channel"
            raise DamagedChunkError(f"{where}: corrupt {kind} record ({exc})") from None

    def wanted(self, channel_id: int) -> bool:
        ch = self.channels.get(channel_id)
        return ch is not None and (self.topics is None or ch.topic in self.topics)

    def keep(self, nbytes: int, file: Path) -> None:
        self.kept_bytes += nbytes
        if self.kept_bytes > MEMORY_BUDGET_BYTES:
            raise LogFormatError(
                f"{file}: the wanted topics hold more than {MEMORY_BUDGET_BYTES >> 30} GiB of"
                " messages, slipcli's memory limit for one log; split the recording"
            )


def _chunk_records(data: Any, at: int, length: int, file: Path) -> tuple[bytes, int, str]:
    """The decompressed records (size checked), stored CRC and place of the Chunk record
    whose content starts at `at`."""
    where = f"{file}: chunk at byte {at - 9}"
    try:
        _, _, size, crc, name_len = struct.unpack_from("<QQQII", data, at)
        compression = bytes(data[at + 32 : at + 32 + name_len]).decode("utf-8")
        pos = at + 32 + name_len
        (records_len,) = struct.unpack_from("<Q", data, pos)
    except (struct.error, UnicodeDecodeError):
        raise DamagedChunkError(f"{where}: corrupt chunk header") from None
    if pos + 8 + records_len > at + length:
        raise DamagedChunkError(f"{where}: its records run past the chunk's end")
    if size > MAX_CHUNK_BYTES:
        raise DamagedChunkError(
            f"{where}: declares {size / 1e6:.0f} MB of records, above slipcli's limit of"
            f" {MAX_CHUNK_BYTES >> 20} MiB per chunk"
        )
    return decompress(compression, data[pos + 8 : pos + 8 + records_len], size, where), crc, where


def _check_chunk_crc(buf: bytes, crc: int, where: str) -> None:
    """The CRC32 of a chunk's decompressed records (0: the writer stored none)."""
    computed = zlib.crc32(buf)
    if crc and computed != crc:
        raise DamagedChunkError(
            f"{where}: CRC mismatch (stored {crc:08x}, computed {computed:08x})"
        )


def _scan_chunk(state: _State, buf: bytes, where: str, file: Path) -> None:
    """Index one chunk's records and keep the wanted channels' messages."""
    arr = np.frombuffer(buf, dtype=np.uint8)
    from slipcli.logs.mcap_walk import gather_slices, walk_records  # numba: once a chunk is walked

    starts, ops, lengths, end = walk_records(arr)
    if end != len(buf):
        raise DamagedChunkError(f"{where}: a record at byte {end} of its records runs past them")
    if (ops == 0).any():
        bad = int(starts[np.argmax(ops == 0)])
        raise DamagedChunkError(f"{where}: invalid record (op 0) at byte {bad} of its records")
    for i in np.flatnonzero((ops == SCHEMA_OP) | (ops == CHANNEL_OP)).tolist():
        start, length = int(starts[i]), int(lengths[i])
        state.define(int(ops[i]), buf[start + 9 : start + 9 + length], where)
    is_msg = ops == MESSAGE_OP
    m_starts, m_lens = starts[is_msg], lengths[is_msg]
    if not m_starts.size:
        return
    if (m_lens < MESSAGE_HEADER - 9).any():
        raise DamagedChunkError(f"{where}: a Message record shorter than its header")
    ids = arr[m_starts[:, None] + np.arange(9, 11)].view("<u2")[:, 0]
    kept: list[tuple[int, np.ndarray, np.ndarray, np.ndarray]] = []
    for channel_id in np.unique(ids).tolist():
        mine = ids == channel_id
        state.counts[channel_id] += int(mine.sum())
        if state.wanted(channel_id):
            at = m_starts[mine]
            log_time = arr[at[:, None] + np.arange(15, 23)].view("<u8")[:, 0].astype(np.int64)
            kept.append(
                (channel_id, at + MESSAGE_HEADER, m_lens[mine] - (MESSAGE_HEADER - 9), log_time)
            )
    if not kept:
        return
    total = sum(int(lens.sum()) for _, _, lens, _ in kept)
    if 2 * total < arr.size:  # a few small topics in a big chunk: keep only their bytes
        flat = np.concatenate([offs for _, offs, _, _ in kept])
        lens = np.concatenate([n for _, _, n, _ in kept])
        new_offs = np.concatenate([[0], np.cumsum(lens)[:-1]]).astype(np.int64)
        arr = gather_slices(arr, flat, lens)
        split = np.cumsum([offs.size for _, offs, _, _ in kept])[:-1]
        kept = [
            (cid, o, n, lg)
            for (cid, _, n, lg), o in zip(kept, np.split(new_offs, split), strict=True)
        ]
    state.keep(arr.size, file)
    for channel_id, offs, lens, log_time in kept:
        state.messages[channel_id].groups.append(Group(arr, offs, lens, log_time, file))


def _message_record(state: _State, data: Any, at: int, length: int, file: Path) -> None:
    """A Message record outside any chunk (unchunked files)."""
    if length < MESSAGE_HEADER - 9:
        raise DamagedChunkError(f"{file}: Message record at byte {at - 9} shorter than its header")
    channel_id = int.from_bytes(data[at : at + 2], "little")
    state.counts[channel_id] += 1
    if state.wanted(channel_id):
        payload = np.frombuffer(data[at : at + length], dtype=np.uint8)
        log_time = int.from_bytes(data[at + 6 : at + 14], "little")
        state.keep(payload.size, file)
        state.messages[channel_id].groups.append(
            Group(payload, np.array([22]), np.array([length - 22]), np.array([log_time]), file)
        )


def _count_messages(buf: bytes) -> int:
    """Message records in a damaged chunk's records, as far as they can be walked."""
    from slipcli.logs.mcap_walk import walk_records

    _, ops, _, _ = walk_records(np.frombuffer(buf, dtype=np.uint8))
    return int((ops == MESSAGE_OP).sum())


def _scan_file(state: _State, file: Path, options: ReadOptions, warnings: list[str]) -> None:
    size = file.stat().st_size
    with open(file, "rb") as stream:
        if stream.read(len(MAGIC)) != MAGIC:
            raise LogFormatError(f"{file}: not an MCAP file (no MCAP magic bytes at the start)")
        data = mmap.mmap(stream.fileno(), 0, access=mmap.ACCESS_READ)
    damaged: list[str] = []
    lost_messages = uncounted = 0
    try:
        for op, at, length in _top_records(data, size):
            try:
                if op == CHUNK_OP:
                    buf, crc, where = _chunk_records(data, at, length, file)
                    try:
                        _check_chunk_crc(buf, crc, where)
                        _scan_chunk(state, buf, where, file)
                    except DamagedChunkError:
                        lost_messages += _count_messages(buf)
                        raise
                elif op in (SCHEMA_OP, CHANNEL_OP):
                    state.define(op, data[at : at + length], f"{file}: record at byte {at - 9}")
                elif op == MESSAGE_OP:
                    _message_record(state, data, at, length, file)
                elif op == DATA_END_OP:
                    _check_data_crc(data, at, length, file)
                elif op == 0 or DATA_END_OP < op < PRIVATE_OPS_FROM:
                    uncounted += 1  # what it held cannot be told
                    raise DamagedChunkError(
                        f"{file}: record at byte {at - 9} ({length} bytes) has opcode 0x{op:02x},"
                        " which MCAP does not define (a damaged opcode can hide a chunk)"
                    )
            except DamagedChunkError as exc:
                if not options.skip_damaged:
                    raise DamagedChunkError(
                        f"{exc}; the file is damaged (--skip-damaged reads past it)"
                    ) from None
                damaged.append(str(exc))
    except _Cut as cut:
        lost = size - cut.at
        read = sum(state.counts.values())
        if read == 0 and not state.channels:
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
    if damaged:
        more = f" plus what {uncounted} unreadable record(s) held" if uncounted else ""
        warnings.append(
            f"{file}: {len(damaged)} damaged record(s) skipped (--skip-damaged), about"
            f" {lost_messages} messages lost{more}; first: {damaged[0].removeprefix(f'{file}: ')}"
        )


def _check_data_crc(data: Any, at: int, length: int, file: Path) -> None:
    """The DataEnd record's CRC of every byte before it (0: the writer stored none)."""
    if length < 4:
        raise DamagedChunkError(f"{file}: DataEnd record at byte {at - 9} too short")
    (stored,) = struct.unpack_from("<I", data, at)
    if not stored:
        return
    view = memoryview(data)
    try:
        computed = zlib.crc32(view[: at - 9])
    finally:
        view.release()
    if computed != stored:
        raise DamagedChunkError(
            f"{file}: data section CRC mismatch (stored {stored:08x}, computed {computed:08x})"
        )


def scan(path: Path, topics: set[str] | None, options: ReadOptions = DEFAULT_OPTIONS) -> Scan:
    """Every message record of the wanted topics (all topics if None) in the MCAP file or the
    files of the ROS 2 bag folder at `path`; `options.skip_damaged` reads past damaged
    chunks.

    Walks the records itself (the message indexes after each chunk are skipped, not parsed),
    so that reading costs little more than decompressing the chunks.
    """
    state = _State(topics)
    warnings: list[str] = []
    for file in mcap_files(path):
        _scan_file(state, file, options, warnings)
    return Scan(path, state.channels, dict(state.messages), dict(state.counts), warnings)


def scan_chunk(
    file: Path, offset: int, channels: dict[int, Channel], topics: set[str]
) -> dict[int, Messages]:
    """The messages of `topics` in the one Chunk record at byte `offset` of `file` (from a
    summary's chunk index), checked like every chunk; `channels` from the summary."""
    state = _State(topics, channels=dict(channels))
    with open(file, "rb") as stream:
        data = mmap.mmap(stream.fileno(), 0, access=mmap.ACCESS_READ)
    try:
        if offset + 9 > len(data) or data[offset] != CHUNK_OP:
            raise DamagedChunkError(f"{file}: no chunk at byte {offset} (summary is wrong)")
        length = int.from_bytes(data[offset + 1 : offset + 9], "little")
        if offset + 9 + length > len(data):
            raise DamagedChunkError(f"{file}: chunk at byte {offset} runs past the file's end")
        buf, crc, where = _chunk_records(data, offset + 9, length, file)
    finally:
        data.close()
    _check_chunk_crc(buf, crc, where)
    _scan_chunk(state, buf, where, file)
    return dict(state.messages)
