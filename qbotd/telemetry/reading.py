"""Read recordings back with the independent ``mcap`` reader (not foxglove-sdk's writer code).

A cleanly closed file is read through its summary (indexes, statistics).  A file whose writer was
killed has no summary: it is streamed record by record up to the last complete chunk, and
:attr:`Recording.truncated` says so.  JSON channels are decoded here; protobuf channels
(foxglove.PoseInFrame, foxglove.CompressedImage) with :mod:`qbotd.telemetry.protowire`.
"""

from __future__ import annotations

import json
import struct
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

from qbotd.core.errors import QbotdError


class RecordingError(QbotdError):
    """The file is missing, not MCAP, or unreadable from the start."""


@dataclass(frozen=True, slots=True)
class RecordedMessage:
    topic: str
    schema_name: str
    encoding: str
    log_time_ns: int
    data: bytes

    @property
    def stamp_s(self) -> float:
        return self.log_time_ns * 1e-9

    def json(self) -> dict[str, Any]:
        """The payload of a JSON channel."""
        value = json.loads(self.data)
        if not isinstance(value, dict):
            raise ValueError(f"{self.topic}: expected a JSON object")
        return value


@dataclass
class Recording:
    """Everything read from one MCAP file, messages in log-time order."""

    path: Path
    messages: list[RecordedMessage]
    channels: dict[str, tuple[str, str]]
    """topic → (message encoding, schema name)."""
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    truncated: bool = False
    """True when the file had no summary (writer killed) and was read up to its last whole record."""
    message_counts: dict[str, int] = field(default_factory=dict)

    def on(self, topic: str) -> list[RecordedMessage]:
        return [m for m in self.messages if m.topic == topic]

    def json_on(self, topic: str) -> list[tuple[float, dict[str, Any]]]:
        """(stamp_s, payload) of every message on a JSON topic; undecodable ones are skipped."""
        out = []
        for m in self.on(topic):
            try:
                out.append((m.stamp_s, m.json()))
            except ValueError:
                continue
        return out

    def robots(self) -> list[str]:
        """Robot ids that published a pose."""
        return sorted({t.split("/")[1] for t in self.channels if t.endswith("/pose") and not t.startswith("/world/")})

    def topics_ending(self, suffix: str) -> list[str]:
        return sorted(t for t in self.channels if t.endswith(suffix))


def open_recording(path: Path) -> Recording:
    """Read a whole recording (see module doc).  Raises :class:`RecordingError` when unreadable."""
    try:
        handle = open(path, "rb")
    except OSError as exc:
        raise RecordingError(f"{path}: {exc.strerror or exc}") from None
    with handle:
        try:
            return _read_indexed(path, handle)
        except (McapError, struct.error, ValueError, EOFError, KeyError, AssertionError) as exc:
            if isinstance(exc, McapError) and "magic" in str(exc).lower():
                raise RecordingError(f"{path}: not an MCAP file ({exc})") from None
        handle.seek(0)
        return _read_streamed(path, handle)


def _read_indexed(path: Path, handle: Any) -> Recording:
    reader = make_reader(handle)
    summary = reader.get_summary()
    if summary is None:
        raise McapError("no summary")
    channels = {c.topic: (c.message_encoding, summary.schemas[c.schema_id].name if c.schema_id else "") for c in summary.channels.values()}
    messages = [_message(schema, channel, msg) for schema, channel, msg in reader.iter_messages(log_time_order=True)]
    metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    counts: dict[str, int] = {}
    if summary.statistics is not None:
        counts = {summary.channels[cid].topic: n for cid, n in summary.statistics.channel_message_counts.items()}
    return Recording(path, messages, channels, metadata, False, counts)


def _message(schema: Schema | None, channel: Channel, msg: Message) -> RecordedMessage:
    return RecordedMessage(channel.topic, schema.name if schema else "", channel.message_encoding, msg.log_time, bytes(msg.data))


def _read_streamed(path: Path, handle: Any) -> Recording:
    schemas: dict[int, Schema] = {}
    chans: dict[int, Channel] = {}
    messages: list[RecordedMessage] = []
    metadata: dict[str, dict[str, str]] = {}
    truncated = True
    records: Iterator[Any] = StreamReader(handle).records
    try:
        for record in records:
            if isinstance(record, Schema):
                schemas[record.id] = record
            elif isinstance(record, Channel):
                chans[record.id] = record
            elif isinstance(record, Metadata):
                metadata[record.name] = dict(record.metadata)
            elif isinstance(record, Message) and record.channel_id in chans:
                channel = chans[record.channel_id]
                messages.append(_message(schemas.get(channel.schema_id), channel, record))
        truncated = False
    except (McapError, struct.error, ValueError, EOFError) as exc:
        if not messages and not chans:
            raise RecordingError(f"{path}: unreadable MCAP ({exc})") from None
    messages.sort(key=lambda m: m.log_time_ns)
    channels = {c.topic: (c.message_encoding, schemas[c.schema_id].name if c.schema_id in schemas else "") for c in chans.values()}
    counts: dict[str, int] = {}
    for m in messages:
        counts[m.topic] = counts.get(m.topic, 0) + 1
    return Recording(path, messages, channels, metadata, truncated, counts)
