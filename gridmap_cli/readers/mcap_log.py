"""Bare MCAP files: ROS 2 CDR (ros2msg / ros2idl schemas), ROS 1 and Foxglove JSON channels.

Reading uses the ``mcap`` library. With a readable summary section the indexed reader
(:class:`mcap.reader.SeekingReader`) streams the chunks holding the wanted topics in log-time
order. Without one (a file cut short, or written without a summary) the file is read
linearly with :class:`mcap.stream_reader.StreamReader`, one chunk at a time; messages are
re-ordered by log time through a small buffer flushed at each new chunk's start time (the
library's own fallback would sort the whole file in memory). Damage stops the read: the
messages before it are yielded and a warning in ``stats.warnings`` says where it stopped.

Decoding: CDR and ROS 1 messages with a rosbags typestore built from the embedded schemas
(measured on the TurtleBot 4 MCAP, 2232 messages of /scan, /odom, /tf, /tf_static: rosbags
0.07 s against 0.20 s for ``mcap_ros2``'s DecoderFactory, which also cannot read ros2idl);
JSON with :func:`json.loads`.
"""

from __future__ import annotations

import heapq
import json
import os
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any, ClassVar

from gridmap_cli.core.records import LogEvent, TransformStamped
from gridmap_cli.errors import FormatError, InputError
from gridmap_cli.readers import ros_messages as rm
from gridmap_cli.readers.base import LogInfo, ReaderBase, ReadOptions, ReadStats, TopicInfo

MCAP_MAGIC = b"\x89MCAP0\r\n"
DESCRIBE_TF_MESSAGES = 50

_SCHEMA_FORMATS = {"ros2msg": "msg", "ros2idl": "idl", "ros1msg": "msg"}


class McapReader(ReaderBase):
    """A bare MCAP file (see the module docstring)."""

    format_name: ClassVar[str] = "mcap"

    def __init__(self, path: Path, options: ReadOptions | None = None) -> None:
        self.path = Path(path)
        self.options = options or ReadOptions()
        self.stats = ReadStats()
        self._name = self.path.name
        try:
            self._stream: IO[bytes] | None = self.path.open("rb")
        except OSError as err:
            raise InputError(f"{self.path}: cannot read: {err.strerror or err}") from err
        try:
            head = self._stream.read(len(MCAP_MAGIC))
            if not head:
                raise InputError(f"{self.path}: empty file, not an MCAP file")
            if head != MCAP_MAGIC:
                raise FormatError(f"{self.path}: not an MCAP file (bad magic bytes)")
            self._size = os.fstat(self._stream.fileno()).st_size
            self._summary = self._read_summary()
            self._channels: dict[int, Any] = {}
            self._schemas: dict[int, Any] = {}
            self._counts: dict[int, int] | None = None
            self._span: tuple[int, int] | None = None
            if self._summary is not None:
                self._channels = dict(self._summary.channels)
                self._schemas = dict(self._summary.schemas)
                if self._summary.statistics is not None:
                    stats = self._summary.statistics
                    self._counts = dict(stats.channel_message_counts)
                    if stats.message_count:
                        self._span = (stats.message_start_time, stats.message_end_time)
            else:
                self._scan_linear()
        except BaseException:
            self.close()
            raise

    # -- lifecycle --------------------------------------------------------------------------

    def close(self) -> None:
        """Close the file."""
        stream, self._stream = self._stream, None
        if stream is not None:
            stream.close()

    def _file(self) -> IO[bytes]:
        if self._stream is None:
            raise InputError(f"{self.path}: the reader is closed")
        return self._stream

    # -- summary / linear index -------------------------------------------------------------

    def _read_summary(self) -> Any:
        from mcap.reader import SeekingReader

        stream = self._file()
        try:
            stream.seek(0)
            summary = SeekingReader(stream).get_summary()
        except Exception as err:
            self._summary_problem = f"no readable summary section ({_err_text(err)})"
            return None
        if summary is None or not summary.chunk_indexes:
            self._summary_problem = "no summary section or chunk index"
            return None
        return summary

    def _linear_records(self) -> Iterator[tuple[str, Any]]:
        """Yield ``("chunk", [records]) / ("record", record)`` in file order; stop at damage."""
        from mcap.records import Chunk
        from mcap.stream_reader import StreamReader, breakup_chunk

        stream = self._file()
        stream.seek(0)
        reader = StreamReader(stream, emit_chunks=True, record_size_limit=self._size + 1)
        records = reader.records
        while True:
            position = stream.tell()
            try:
                record = next(records)
                if isinstance(record, Chunk):
                    yield "chunk", (record, breakup_chunk(record))
                else:
                    yield "record", record
            except StopIteration:
                return
            except Exception as err:
                self._damage = (position, _err_text(err))
                return

    def _scan_linear(self) -> None:
        """Collect channels, schemas, counts and time span by reading the whole file once."""
        from mcap.records import Channel, Message, Schema

        self._damage: tuple[int, str] | None = None
        counts: dict[int, int] = {}
        first, last = None, None

        def visit(record: Any) -> None:
            nonlocal first, last
            if isinstance(record, Schema):
                self._schemas[record.id] = record
            elif isinstance(record, Channel):
                self._channels[record.id] = record
            elif isinstance(record, Message):
                counts[record.channel_id] = counts.get(record.channel_id, 0) + 1
                first = record.log_time if first is None else min(first, record.log_time)
                last = record.log_time if last is None else max(last, record.log_time)

        for kind, payload in self._linear_records():
            if kind == "chunk":
                for record in payload[1]:
                    visit(record)
            else:
                visit(payload)
        self._counts = counts
        if first is not None and last is not None:
            self._span = (first, last)

    # -- topics and decoding ----------------------------------------------------------------

    def _channel_type(self, channel: Any) -> str:
        schema = self._schemas.get(channel.schema_id)
        name = schema.name if schema is not None else ""
        return rm.normalize_msgtype(name) if channel.message_encoding != "json" else name

    def _types(self) -> dict[str, str]:
        types: dict[str, str] = {}
        for channel in sorted(self._channels.values(), key=lambda c: c.id):
            types.setdefault(channel.topic, self._channel_type(channel))
        return types

    def _decoders(self, topics: set[str]) -> dict[int, Any]:
        """A decode function per channel id of the wanted topics."""
        channels = [c for c in self._channels.values() if c.topic in topics]
        definitions, needed = [], set()
        for channel in channels:
            schema = self._schemas.get(channel.schema_id)
            if channel.message_encoding in ("cdr", "ros1") and schema is not None:
                msgtype = rm.normalize_msgtype(schema.name)
                needed.add(msgtype)
                fmt = _SCHEMA_FORMATS.get(schema.encoding)
                if fmt is not None:
                    definitions.append((msgtype, fmt, schema.data.decode("utf-8", "replace")))
        store = rm.build_typestore(self._name, definitions, needed) if needed else None
        decoders: dict[int, Any] = {}
        for channel in channels:
            encoding = channel.message_encoding
            msgtype = self._channel_type(channel)
            if encoding == "json":
                decoders[channel.id] = json.loads
            elif encoding == "cdr" and store is not None:
                decoders[channel.id] = _bind(store.deserialize_cdr, msgtype)
            elif encoding == "ros1" and store is not None:
                decoders[channel.id] = _bind(store.deserialize_ros1, msgtype)
            else:
                raise InputError(
                    f"{self._name}: channel {channel.topic} uses message encoding "
                    f"{encoding!r}, which gridmap cannot decode (cdr, ros1 or json)"
                )
        return decoders

    def _raw_messages(
        self, topics: set[str], window: tuple[int, int] | None = None
    ) -> Iterator[tuple[Any, Any]]:
        """Yield ``(channel, message)`` of ``topics`` in log-time order (within ``window``)."""
        if self._summary is not None:
            yield from self._indexed_messages(topics, window)
        else:
            yield from self._linear_messages(topics)

    def _indexed_messages(
        self, topics: set[str], window: tuple[int, int] | None = None
    ) -> Iterator[tuple[Any, Any]]:
        from mcap.reader import SeekingReader

        stream = self._file()
        stream.seek(0)
        reader = SeekingReader(stream)
        reader._summary = self._summary  # already read and checked in __init__
        start, end = window or (None, None)
        messages = reader.iter_messages(topics=sorted(topics), start_time=start, end_time=end,
                                        log_time_order=True)
        count = 0
        while True:
            try:
                _schema, channel, message = next(messages)
            except StopIteration:
                return
            except Exception as err:
                self.stats.warnings.append(
                    f"{self._name}: stopped reading after {count} messages (a chunk is "
                    f"damaged: {_err_text(err)})"
                )
                return
            count += 1
            yield channel, message

    def _linear_messages(self, topics: set[str]) -> Iterator[tuple[Any, Any]]:
        from mcap.records import Channel, Chunk, Message, Schema

        self._damage = None
        wanted = {c.id for c in self._channels.values() if c.topic in topics}
        heap: list[tuple[int, int, int, Any]] = []
        order = 0
        count = 0

        def register(record: Any) -> None:
            if isinstance(record, Schema):
                self._schemas.setdefault(record.id, record)
            elif isinstance(record, Channel):
                self._channels.setdefault(record.id, record)
                if record.topic in topics:
                    wanted.add(record.id)

        def flush(before: int | None) -> Iterator[tuple[Any, Any]]:
            nonlocal count
            while heap and (before is None or heap[0][0] < before):
                _, _, channel_id, message = heapq.heappop(heap)
                count += 1
                yield self._channels[channel_id], message

        for kind, payload in self._linear_records():
            if kind == "chunk":
                chunk, records = payload
                if isinstance(chunk, Chunk):
                    yield from flush(chunk.message_start_time)
                for record in records:
                    if isinstance(record, Message):
                        if record.channel_id in wanted:
                            heapq.heappush(heap, (record.log_time, order, record.channel_id,
                                                  record))
                            order += 1
                    else:
                        register(record)
            elif isinstance(payload, Message):
                yield from flush(payload.log_time)
                if payload.channel_id in wanted:
                    heapq.heappush(heap, (payload.log_time, order, payload.channel_id, payload))
                    order += 1
            else:
                register(payload)
        yield from flush(None)
        if self._damage is not None:
            position, text = self._damage
            self.stats.warnings.append(
                f"{self._name}: the file is damaged or truncated at byte {position} of "
                f"{self._size} ({text}); read the {count} wanted messages before it"
            )

    def _decoded(
        self, topics: set[str], limits: dict[str, int] | None = None,
        window: tuple[int, int] | None = None,
    ) -> Iterator[tuple[str, str, Any, str]]:
        decoders = self._decoders(topics)
        counters: dict[str, int] = {}
        for channel, message in self._raw_messages(topics, window):
            topic = channel.topic
            index = counters.get(topic, 0) + 1
            counters[topic] = index
            if limits is not None and index > limits.get(topic, 1 << 62):
                continue
            where = f"{self._name}: {topic} message {index}"
            msgtype = self._channel_type(channel)
            decoder = decoders.get(channel.id)
            if decoder is None:  # a channel first seen in a linear read
                decoders.update(self._decoders({topic}))
                decoder = decoders[channel.id]
            try:
                msg = decoder(message.data)
            except Exception as err:
                text = _err_text(err)
                self.skip_or_raise(InputError(f"{where}: cannot decode {msgtype}: {text}"))
                continue
            yield topic, msgtype, msg, where
            if limits is not None and all(counters.get(t, 0) >= n for t, n in limits.items()):
                return

    # -- the LogReader interface ------------------------------------------------------------

    def events(self) -> Iterator[LogEvent]:
        """Yield scans, transforms and pose samples in log-time order."""
        self._file()
        plan = rm.select_topics(self._name, self._types(), self.options)
        self.stats.warnings.extend(f"{self._name}: {note}" for note in plan.notes)
        if self._summary is None:
            self.stats.warnings.append(f"{self._name}: {self._summary_problem}; read linearly")
        topics = set(plan.all_topics)
        window = self.options.log_window_ns
        if window is None:
            yield from rm.records(self, self._decoded(topics))
            return
        static = {topic for topic in topics if rm.is_static_topic(topic)}
        if static:
            yield from rm.records(self, self._decoded(static))
        yield from rm.records(self, self._decoded(topics - static, window=window))

    def describe(self) -> LogInfo:
        """Topics, time span, TF edges and candidate scan/pose topics (from the summary)."""
        self._file()
        types = self._types()
        counts: dict[str, int] = {}
        for channel in self._channels.values():
            n = (self._counts or {}).get(channel.id, 0)
            counts[channel.topic] = counts.get(channel.topic, 0) + n
        info = LogInfo(path=self.path, format=self.format_name)
        info.topics = [TopicInfo(t, types[t], counts.get(t, 0)) for t in sorted(types)]
        if self._span is not None:
            info.start_ns, info.end_ns = self._span
        info.scan_topics = rm.scan_topics_of(types)
        if self._summary is None:
            info.notes.append(f"{self._summary_problem}; counts from a linear read")
            if getattr(self, "_damage", None) is not None:
                position, text = self._damage  # type: ignore[misc]
                info.notes.append(f"damaged or truncated at byte {position}: {text}")
        info.tf_edges = self._frames(types, counts, info.notes)
        info.frames = [f"{p} -> {c}" + (" (static)" if s else "") for p, c, s in info.tf_edges]
        auto_topic = rm.auto_pose_topic(types)
        info.pose_topics = sorted(rm.pose_topics_of(types), key=lambda t: t != auto_topic)
        parts = (["tf"] if info.frames else []) + (
            [f"odometry {auto}"] if (auto := rm.auto_pose_topic(types)) else []
        )
        info.pose_source = " + ".join(parts) or rm.NO_POSE_HINT
        if pose_topics := rm.pose_topics_of(types):
            info.notes.append(
                "odometry/pose topics: " + ", ".join(f"{t} ({types[t]})" for t in pose_topics)
            )
        if len(rm.odom_topics_of(types)) > 1:
            info.notes.append("several odometry topics: choose one with --odom-topic")
        if len(info.scan_topics) > 1:
            info.notes.append("several scan topics: choose with --scan-topic")
        return info

    def _frames(
        self, types: dict[str, str], counts: dict[str, int], notes: list[str]
    ) -> list[tuple[str, str, bool]]:
        tf_topics = [t for t, m in types.items() if m in rm.TF_TYPES]
        if not tf_topics:
            return []
        limits = {
            t: (counts.get(t) or 1 << 62) if rm.is_static_topic(t) else DESCRIBE_TF_MESSAGES
            for t in tf_topics
        }
        edges: dict[tuple[str, str], bool] = {}
        warnings = list(self.stats.warnings)
        try:
            for topic, msgtype, msg, where in self._decoded(set(tf_topics), limits):
                for record in rm.convert(msgtype, msg, topic, where):
                    if isinstance(record, TransformStamped):
                        key = (record.parent, record.child)
                        edges[key] = edges.get(key, False) or record.static
        except InputError as err:
            notes.append(f"TF frames incomplete: {err}")
        self.stats.warnings[:] = warnings
        return [(p, c, s) for (p, c), s in edges.items()]


def _bind(function: Any, msgtype: str) -> Any:
    def decode(data: bytes) -> Any:
        return function(data, msgtype)

    return decode


def _err_text(err: BaseException) -> str:
    text = str(err).strip()
    return f"{type(err).__name__}: {text}" if text else type(err).__name__
