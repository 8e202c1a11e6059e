"""MCAP files: ROS 2 CDR (ros2msg / ros2idl schemas), ROS 1 and Foxglove JSON channels.

:class:`McapFile` is the :class:`~gridmap_cli.readers.container.Container` of one MCAP file,
bare (:class:`McapReader`) or inside a rosbag2 directory. Reading uses the ``mcap`` library.
With a readable summary section the chunks holding the wanted topics are streamed in
log-time order through the chunk index (:mod:`.mcap_chunks`: mcap's summary and Chunk
records, gridmap's loop over the Message records inside, in mcap's own order). Without one
(a file cut short, or written without a summary) the file is read linearly, one chunk at a
time, the same way inside a rosbag2 directory as bare;
messages are re-ordered by log time through a small buffer flushed at each new chunk's start
time (the library's own fallback would sort the whole file in memory). Every chunk's CRC is
checked: a chunk that fails it is damage like a truncation (the read stops before it, with a
warning).

Decoding: LaserScan, TFMessage and Odometry channels whose schema is the standard one are
read from the raw little-endian CDR bytes (:mod:`.raw_cdr`), anything else, and any message
the raw decoder refuses, with a rosbags typestore built from the embedded schemas
(measured on the TurtleBot 4 MCAP, 2232 messages of /scan, /odom, /tf, /tf_static: rosbags
0.07 s against 0.20 s for ``mcap_ros2``'s DecoderFactory, which also cannot read ros2idl);
JSON with :func:`json.loads`.
"""

from __future__ import annotations

import heapq
import json
import os
from collections.abc import Collection, Iterator
from pathlib import Path
from typing import IO, TYPE_CHECKING, ClassVar, NamedTuple

from gridmap_cli.errors import FormatError, InputError, excerpt, quoted
from gridmap_cli.readers import dependency_internals as internals
from gridmap_cli.readers.base import ReadOptions, TopicInfo
from gridmap_cli.readers.container import (
    ContainerReader,
    Decoder,
    MessageStream,
    RawConverter,
    describe_err,
)
from gridmap_cli.readers.mcap_chunks import indexed_messages
from gridmap_cli.readers.message_types import normalize_msgtype
from gridmap_cli.readers.raw_cdr import raw_converter
from gridmap_cli.readers.typestore import bind, build_typestore

if TYPE_CHECKING:  # mcap itself is imported when a file is read
    from mcap.records import Channel, McapRecord, Message, Schema
    from mcap.summary import Summary

MCAP_MAGIC = b"\x89MCAP0\r\n"

_SCHEMA_FORMATS = {"ros2msg": "msg", "ros2idl": "idl", "ros1msg": "msg"}


class McapDamage(Exception):
    """Where a linear read of an MCAP file found it damaged or truncated."""


class _OlderComplete(NamedTuple):
    """In a linear read: a chunk (or a message outside chunks) starts at ``log_time``.

    The buffered messages older than that are released (a file written in time order has
    no older message after this point).
    """

    log_time: int


class McapFile:
    """One MCAP file, opened: its summary (or a linear pass's), channels and messages.

    ``label`` names it in messages; ``ros_distro`` chooses the built-in message store for
    types the file does not define (a rosbag2 directory's metadata names it).
    """

    def __init__(self, path: Path, label: str, ros_distro: str | None = None,
                 head: bytes | None = None) -> None:
        self.path = path
        self.label = label
        self.ros_distro = ros_distro
        self.notes: list[str] = []
        self._damage: tuple[int, str] | None = None
        self._channels: dict[int, Channel] = {}
        self._schemas: dict[int, Schema] = {}
        self._counts: dict[int, int] = {}
        self._span: tuple[int, int] | None = None
        try:
            self._stream: IO[bytes] | None = path.open("rb")
        except OSError as err:
            raise InputError(f"{path}: cannot read: {err.strerror or err}") from err
        try:
            # the first bytes the format's detection read, if it did: checked once
            head = (self._stream.read(len(MCAP_MAGIC)) if head is None
                    else head[: len(MCAP_MAGIC)])
            self._stream.seek(len(head))
            if not head:
                raise InputError(f"{path}: empty file, not an MCAP file")
            if head != MCAP_MAGIC:
                raise FormatError(f"{path}: not an MCAP file (bad magic bytes)")
            self._size = os.fstat(self._stream.fileno()).st_size
            self._summary = self._read_summary()
            if self._summary is None:
                self._scan_linear()
        except BaseException:
            self.close()
            raise

    def close(self) -> None:
        """Close the file."""
        stream, self._stream = self._stream, None
        if stream is not None:
            stream.close()

    def _file(self) -> IO[bytes]:
        if self._stream is None:
            raise InputError(f"{self.path}: the reader is closed")
        return self._stream

    # -- the Container interface ------------------------------------------------------------

    def topics(self) -> list[TopicInfo]:
        """Every topic once (lowest channel id's type), counts summed over its channels."""
        found: dict[str, TopicInfo] = {}
        for channel in sorted(self._channels.values(), key=lambda c: c.id):
            info = found.setdefault(
                channel.topic, TopicInfo(channel.topic, self._channel_type(channel), 0)
            )
            info.count += self._counts.get(channel.id, 0)
        return list(found.values())

    def span(self) -> tuple[int, int] | None:
        """Log times of the first and last message (summary statistics or the linear pass)."""
        return self._span

    def damage(self) -> str | None:
        """Where the linear pass found the file damaged or truncated, or None."""
        if self._damage is None:
            return None
        position, text = self._damage
        return f"the file is damaged or truncated at byte {position} of {self._size} ({text})"

    def messages(self, topics: Collection[str], window: tuple[int, int] | None = None
                 ) -> Iterator[tuple[MessageStream, bytes]]:
        """Raw messages of ``topics`` in log-time order, each with its channel's decoder."""
        streams = self._streams(topics)
        if self._summary is not None:
            for channel_id, data in indexed_messages(self._file(), self._summary, streams,
                                                     window):
                yield streams[channel_id], data
        else:
            start, end = window or (-1, 1 << 64)
            for channel_id, message in self._linear_messages(topics):
                if start <= message.log_time < end:
                    yield streams[channel_id], message.data

    # -- summary / linear pass --------------------------------------------------------------

    def _read_summary(self) -> Summary | None:
        from mcap.reader import SeekingReader

        stream = self._file()
        stream.seek(-len(MCAP_MAGIC), os.SEEK_END)
        if stream.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
            self.notes.append("no summary: the file does not end with the MCAP magic bytes "
                              "(was it cut short?); read linearly")
            return None
        try:
            stream.seek(0)
            summary = SeekingReader(stream).get_summary()
        except Exception as err:
            self.notes.append(f"no readable summary section ({describe_err(err)}); read linearly")
            return None
        if summary is None or not summary.chunk_indexes:
            self.notes.append("no summary section or chunk index; read linearly")
            return None
        self._channels = dict(summary.channels)
        self._schemas = dict(summary.schemas)
        if summary.statistics is not None:
            stats = summary.statistics
            self._counts = dict(stats.channel_message_counts)
            if stats.message_count:
                self._span = (stats.message_start_time, stats.message_end_time)
        return summary

    def _linear_records(self) -> Iterator[McapRecord | _OlderComplete]:
        """Yield the file's Schema, Channel and Message records in file order.

        Chunks are split (their CRC checked). Before each chunk and each message outside a
        chunk comes an :class:`_OlderComplete` with its first log time: the messages before
        it that are older than that come before any that follow. Damage ends the records
        and is kept in ``self._damage``.
        """
        from mcap.records import Chunk, Message
        from mcap.stream_reader import StreamReader

        stream = self._file()
        stream.seek(0)
        reader = StreamReader(stream, emit_chunks=True, record_size_limit=self._size + 1)
        records = reader.records
        self._damage = None
        while True:
            position = stream.tell()
            try:
                record = next(records)
                if isinstance(record, Chunk):
                    inner = internals.chunk_records(record)
                    yield _OlderComplete(record.message_start_time)
                    yield from inner
                else:
                    if isinstance(record, Message):
                        yield _OlderComplete(record.log_time)
                    yield record
            except StopIteration:
                return
            except Exception as err:
                from mcap.exceptions import EndOfFile

                ends = isinstance(err, EndOfFile)
                text = "it ends inside a record" if ends else describe_err(err)
                self._damage = (max(position, len(MCAP_MAGIC)), text)
                return

    def _scan_linear(self) -> None:
        """Collect channels, schemas, counts and time span by reading the whole file once."""
        from mcap.records import Channel, Message, Schema

        first = last = None
        for record in self._linear_records():
            if isinstance(record, Message):
                self._counts[record.channel_id] = self._counts.get(record.channel_id, 0) + 1
                first = record.log_time if first is None else min(first, record.log_time)
                last = record.log_time if last is None else max(last, record.log_time)
            elif isinstance(record, Schema):
                self._schemas[record.id] = record
            elif isinstance(record, Channel):
                self._channels[record.id] = record
        if first is not None and last is not None:
            self._span = (first, last)

    def _linear_messages(self, topics: Collection[str]) -> Iterator[tuple[int, Message]]:
        """``(channel id, message)`` of ``topics`` in log-time order, read linearly.

        The channels are those of the linear pass at opening. Raises :class:`McapDamage`
        after the messages before the damage.
        """
        from mcap.records import Message

        wanted = {c.id for c in self._channels.values() if c.topic in topics}
        heap: list[tuple[int, int, Message]] = []
        order = 0
        for record in self._linear_records():
            if isinstance(record, Message):
                if record.channel_id in wanted:
                    heapq.heappush(heap, (record.log_time, order, record))
                    order += 1
            elif isinstance(record, _OlderComplete):
                while heap and heap[0][0] < record.log_time:
                    message = heapq.heappop(heap)[2]
                    yield message.channel_id, message
        while heap:
            message = heapq.heappop(heap)[2]
            yield message.channel_id, message
        if (damage := self.damage()) is not None:
            raise McapDamage(damage)

    # -- decoding ---------------------------------------------------------------------------

    def _channel_type(self, channel: Channel) -> str:
        schema = self._schemas.get(channel.schema_id)
        name = schema.name if schema is not None else ""
        return normalize_msgtype(name) if channel.message_encoding != "json" else name

    def _streams(self, topics: Collection[str]) -> dict[int, MessageStream]:
        """A :class:`MessageStream` per channel id of ``topics``."""
        channels = [c for c in self._channels.values() if c.topic in topics]
        definitions, needed = [], set()
        for channel in channels:
            schema = self._schemas.get(channel.schema_id)
            if channel.message_encoding in ("cdr", "ros1") and schema is not None:
                msgtype = normalize_msgtype(schema.name)
                needed.add(msgtype)
                fmt = _SCHEMA_FORMATS.get(schema.encoding)
                if fmt is not None:
                    definitions.append((msgtype, fmt, schema.data.decode("utf-8", "replace")))
        store = (
            build_typestore(self.label, definitions, needed, self.ros_distro) if needed else None
        )
        streams: dict[int, MessageStream] = {}
        for channel in channels:
            encoding = channel.message_encoding
            msgtype = self._channel_type(channel)
            decode: Decoder
            raw: RawConverter | None = None
            if encoding == "json":
                decode = json.loads
            elif encoding == "cdr" and store is not None:
                decode = bind(store.deserialize_cdr, msgtype)
                raw = raw_converter(store.fielddefs, msgtype)
            elif encoding == "ros1" and store is not None:
                decode = bind(store.deserialize_ros1, msgtype)
            else:
                raise InputError(
                    f"{self.label}: channel {excerpt(channel.topic)} uses message encoding "
                    f"{quoted(encoding)}, which gridmap cannot decode (cdr, ros1 or json)"
                )
            streams[channel.id] = MessageStream(channel.topic, msgtype, decode, raw)
        return streams


class McapReader(ContainerReader):
    """A bare MCAP file (see the module docstring)."""

    format_name: ClassVar[str] = "mcap"

    def __init__(self, path: Path, options: ReadOptions | None = None, *,
                 head: bytes | None = None) -> None:
        self._head = head  # the file's first bytes, when the format's detection read them
        super().__init__(path, options)

    def _open_container(self) -> McapFile:
        return McapFile(self.path, self._name, head=self._head)
