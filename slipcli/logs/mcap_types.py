"""What reading an MCAP file hands on: its channels, and each channel's messages as
positions in the decompressed chunk buffers (nothing decoded yet)."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np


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
        """From the Channel record `channel` and its Schema record `schema` (None for schemaless
        channels).
        """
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
class Group:
    """Messages of one channel from one chunk: payloads at `offsets` (length `lengths`) in
    `buf`, with their log times, from `file`."""

    buf: np.ndarray
    offsets: np.ndarray
    lengths: np.ndarray
    log_time_ns: np.ndarray
    file: Path


@dataclass
class Messages:
    """One channel's messages, in file order."""

    groups: list[Group] = field(default_factory=list)

    def log_times_ns(self) -> np.ndarray:
        """Every message's log time in integer nanoseconds, in file order."""
        if not self.groups:
            return np.zeros(0, np.int64)
        return np.concatenate([g.log_time_ns for g in self.groups])

    def each(self) -> Iterator[tuple[bytes, int, Path]]:
        """(payload, log time ns, file) of every message, in file order (the slow path)."""
        for g in self.groups:
            for o, n, lg in zip(
                g.offsets.tolist(), g.lengths.tolist(), g.log_time_ns.tolist(), strict=True
            ):
                yield g.buf[o : o + n].tobytes(), lg, g.file


@dataclass
class Scan:
    path: Path
    channels: dict[int, Channel]
    messages: dict[int, Messages]
    counts: dict[int, int]
    warnings: list[str]

    def by_topic(self, topic: str) -> Channel | None:
        """The channel of `topic`, or None when the file has no such topic."""
        for channel in self.channels.values():
            if channel.topic == topic:
                return channel
        return None

    def topic_list(self) -> str:
        """The topics with their schema, encoding and message count, one per line (for messages)."""
        rows = [
            f"{c.topic} ({c.schema_name or '?'}, {c.message_encoding},"
            f" {self.counts.get(c.id, 0)} msgs)"
            for c in sorted(self.channels.values(), key=lambda c: c.topic)
        ]
        return "; ".join(rows) or "none"
