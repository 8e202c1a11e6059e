"""ROS 1 bags (format 2.0) and ROS 2 bags (rosbag2 directory, bare ``.db3``), read with rosbags.

Both readers stream with rosbags' own readers (``rosbags.rosbag1.Reader``,
``rosbags.rosbag2.Reader``), which yield messages in log-time order, and decode only the
topics they need (see :func:`~gridmap_cli.readers.ros_messages.select_topics`) with a rosbags
typestore: ROS 1 from the connection records' definitions, ROS 2 from the embedded
definitions or, for bags without them (older sqlite3 bags), rosbags' built-in ROS 2 store.

Quirks handled here:

* ROS 1 bags whose index records declare a wrong data length (rosbags asserts
  ``size == count * 12``): :class:`_TolerantBag1Reader` overrides rosbags' index-record
  reader to trust the entry count, as ROS's own ``rosbag`` does, and records a warning.
* Legacy format 1.2 (``#ROSRECORD V1.2``) is refused with how to convert it.
* sqlite3 storage is opened by rosbags read-only and ``immutable=1`` (apsw), so even a bag in
  WAL mode gets no ``-wal``/``-shm`` files created beside it.
"""

from __future__ import annotations

import contextlib
import struct
from collections import OrderedDict
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, ClassVar

from gridmap_cli.core.records import LogEvent, TransformStamped
from gridmap_cli.errors import FormatError, InputError
from gridmap_cli.readers import ros_messages as rm
from gridmap_cli.readers.base import LogInfo, ReaderBase, ReadOptions, ReadStats, TopicInfo

#: How many messages of each non-static TF topic ``describe()`` reads to list frames.
DESCRIBE_TF_MESSAGES = 50
#: Decompressed ROS 1 chunks kept for reuse: at most this many, and this many bytes.
KEPT_CHUNKS = 8
KEPT_CHUNK_BYTES = 64 << 20


def _tolerant_bag1_reader_class() -> type:
    """Build the rosbags ROS 1 reader subclass (lazily, so rosbags loads only when used)."""
    from rosbags.rosbag1.reader import (
        Header,
        IndexData,
        Reader,
        ReaderError,
        RecordType,
        read_bytes,
        read_uint32,
    )

    entry = struct.Struct("<LLL")

    class _TolerantBag1Reader(Reader):  # type: ignore[misc]
        """rosbags' ROS 1 reader, trusting an index record's entry count over its length.

        ROS's ``rosbag`` reads ``count`` entries of 12 bytes and ignores the declared data
        length; rosbags asserts they agree. Also, the last few decompressed chunks are
        kept (see :meth:`open`). Everything else is rosbags' code.
        """

        index_notes: list[str]

        def open(self) -> None:
            super().open()
            # rosbags yields messages in time order across connections; where chunks
            # overlap in time it switches back and forth between them and decompresses
            # each again (intel.orig.bag: 68 bz2 decompressions of 45 chunks). The last
            # few chunks used are kept, within a memory bound.
            recent: OrderedDict[int, bytes] = OrderedDict()

            def memoised(pos: int, decompress: Callable[[bytes], bytes]) -> Callable:
                def run(data: bytes) -> bytes:
                    raw = recent.get(pos)
                    if raw is None:
                        raw = recent[pos] = decompress(data)
                        while len(recent) > 1 and (
                            len(recent) > KEPT_CHUNKS
                            or sum(map(len, recent.values())) > KEPT_CHUNK_BYTES
                        ):
                            recent.popitem(last=False)
                    else:
                        recent.move_to_end(pos)
                    return raw

                return run

            self.chunks = {
                pos: chunk._replace(decompressor=memoised(pos, chunk.decompressor))
                for pos, chunk in self.chunks.items()
            }

        def read_index_data(self, pos: int, indexes: dict[int, list[Any]]) -> None:
            assert self.bio
            if not hasattr(self, "index_notes"):
                self.index_notes = []
            header = Header.read(self.bio, RecordType.IDXDATA)
            if (ver := header.get_uint32("ver")) != 1:
                raise ReaderError(f"IDXDATA version {ver} is not supported.")
            conn = header.get_uint32("conn")
            count = header.get_uint32("count")
            declared = read_uint32(self.bio)
            if declared != count * 12:
                self.index_notes.append(
                    f"index record of connection {conn} in the chunk at byte {pos} declares "
                    f"{declared} bytes for {count} entries (expected {count * 12}); "
                    "trusted the entry count, as ROS's rosbag does"
                )
            data = read_bytes(self.bio, count * 12)
            index = indexes[conn]
            for sec, nsec, offset in entry.iter_unpack(data):
                index.append(IndexData(sec * 1_000_000_000 + nsec, pos, offset))

    return _TolerantBag1Reader


class _RosbagReaderBase(ReaderBase):
    """What the ROS 1 and ROS 2 readers share: topic choice, decoding, describe()."""

    format_name: ClassVar[str] = ""
    kind: ClassVar[str] = ""

    def __init__(self, path: Path, options: ReadOptions | None = None) -> None:
        self.path = Path(path)
        self.options = options or ReadOptions()
        self.stats = ReadStats()
        self._reader: Any = None
        self._open()

    # -- subclass hooks ---------------------------------------------------------------------

    def _open_reader(self) -> Any:
        raise NotImplementedError

    def _deserialize(self, typestore: Any, raw: bytes, msgtype: str) -> Any:
        raise NotImplementedError

    def _ros_distro(self) -> str | None:
        return None

    # -- lifecycle --------------------------------------------------------------------------

    def _open(self) -> None:
        try:
            self._reader = self._open_reader()
        except InputError:
            raise
        except Exception as err:  # rosbags ReaderError, AssertionError, struct.error, apsw...
            raise InputError(f"{self.path}: cannot read {self.kind}: {_describe_err(err)}") from err

    def close(self) -> None:
        """Close the underlying rosbags reader."""
        reader, self._reader = self._reader, None
        if reader is not None:
            try:
                reader.close()
            except Exception as err:
                self.stats.warnings.append(f"{self.path.name}: error while closing: {err}")

    # -- shared -----------------------------------------------------------------------------

    def _require_open(self) -> Any:
        if self._reader is None:
            raise InputError(f"{self.path}: the reader is closed")
        return self._reader

    def _types(self) -> dict[str, str]:
        """``topic -> normalized msgtype`` (first connection wins)."""
        types: dict[str, str] = {}
        for conn in self._require_open().connections:
            types.setdefault(conn.topic, rm.normalize_msgtype(conn.msgtype))
        return types

    def _typestore(self, connections: list[Any]) -> Any:
        """Return one typestore for every convertible type of the bag.

        ``describe`` and ``events`` then share it (``build_typestore`` caches it).
        """
        from rosbags.interfaces import MessageDefinitionFormat

        fmt = {MessageDefinitionFormat.MSG: "msg", MessageDefinitionFormat.IDL: "idl"}
        wanted = {rm.normalize_msgtype(c.msgtype) for c in connections}
        convertible = [
            c for c in self._require_open().connections
            if rm.normalize_msgtype(c.msgtype) in rm.ROS_TYPES | wanted
        ]
        definitions = [
            (rm.normalize_msgtype(c.msgtype), fmt[c.msgdef.format], c.msgdef.data)
            for c in convertible
            if c.msgdef.format in fmt
        ]
        needed = {rm.normalize_msgtype(c.msgtype) for c in convertible}
        return rm.build_typestore(self.path.name, definitions, needed, self._ros_distro())

    def _stream(
        self, connections: list[Any], limit_per_topic: dict[str, int] | None = None,
        window: tuple[int, int] | None = None,
    ) -> Iterator[tuple[str, str, Any, str]]:
        """Yield ``(topic, msgtype, decoded message, where)`` in log order, errors wrapped."""
        reader = self._require_open()
        if not connections:
            return
        typestore = self._typestore(connections)
        counters: dict[str, int] = {}
        name = self.path.name
        last = "the first message"
        start, stop = window or (None, None)
        messages = reader.messages(connections=connections, start=start, stop=stop)
        done = False
        while not done:
            try:
                item = next(messages)
            except StopIteration:
                return
            except Exception as err:
                self.stats.warnings.append(
                    f"{name}: stopped reading after {last}: {_describe_err(err)}"
                )
                return
            conn, _log_time, raw = item
            topic = conn.topic
            index = counters.get(topic, 0) + 1
            counters[topic] = index
            if limit_per_topic is not None:
                if index > limit_per_topic.get(topic, 1 << 62):
                    continue
                if all(counters.get(t, 0) >= n for t, n in limit_per_topic.items()):
                    done = True  # this message is the last one wanted
            where = f"{name}: {topic} message {index}"
            last = f"{topic} message {index}"
            msgtype = rm.normalize_msgtype(conn.msgtype)
            try:
                msg = self._deserialize(typestore, raw, conn.msgtype)
            except Exception as err:
                text = _describe_err(err)
                self.skip_or_raise(InputError(f"{where}: cannot decode {msgtype}: {text}"))
                continue
            yield topic, msgtype, msg, where

    def _head(self, size: int) -> bytes:
        """The file's first ``size`` bytes, to tell its format before rosbags opens it."""
        try:
            with self.path.open("rb") as stream:
                head = stream.read(size)
        except OSError as err:
            raise InputError(f"{self.path}: cannot read: {err.strerror or err}") from err
        if not head:
            raise InputError(f"{self.path}: empty file, not a {self.kind}")
        return head

    def events(self) -> Iterator[LogEvent]:
        """Yield scans, transforms and pose samples in log-time order."""
        reader = self._require_open()
        plan = rm.select_topics(self.path.name, self._types(), self.options)
        self.stats.warnings.extend(f"{self.path.name}: {note}" for note in plan.notes)
        self.stats.warnings.extend(
            f"{self.path.name}: {note}" for note in getattr(reader, "index_notes", [])
        )
        wanted = set(plan.all_topics)
        connections = [c for c in reader.connections if c.topic in wanted]
        window = self.options.log_window_ns
        if window is None:
            yield from rm.records(self, self._stream(connections))
            return
        static = [c for c in connections if rm.is_static_topic(c.topic)]
        yield from rm.records(self, self._stream(static))
        others = [c for c in connections if not rm.is_static_topic(c.topic)]
        yield from rm.records(self, self._stream(others, window=window))

    def describe(self) -> LogInfo:
        """Topics, time span, TF edges and candidate scan/pose topics."""
        reader = self._require_open()
        counts: dict[str, int] = {}
        for conn in reader.connections:
            counts[conn.topic] = counts.get(conn.topic, 0) + int(conn.msgcount)
        types = self._types()
        info = LogInfo(path=self.path, format=self.format_name)
        info.topics = [TopicInfo(t, types[t], counts[t]) for t in sorted(types)]
        if sum(counts.values()):
            info.start_ns = int(reader.start_time)
            info.end_ns = int(reader.end_time) - 1  # rosbags' end_time is one past the last
        info.scan_topics = rm.scan_topics_of(types)
        info.tf_edges = self._frames(types, info.notes)
        info.frames = [f"{p} -> {c}" + (" (static)" if s else "") for p, c, s in info.tf_edges]
        auto_topic = rm.auto_pose_topic(types)
        info.pose_topics = sorted(rm.pose_topics_of(types), key=lambda t: t != auto_topic)
        info.pose_source = _pose_summary(types, info.frames)
        pose_topics = rm.pose_topics_of(types)
        if pose_topics:
            info.notes.append(
                "odometry/pose topics: "
                + ", ".join(f"{t} ({types[t]})" for t in pose_topics)
            )
        if len(rm.odom_topics_of(types)) > 1:
            info.notes.append("several odometry topics: choose one with --odom-topic")
        if len(info.scan_topics) > 1:
            info.notes.append("several scan topics: choose with --scan-topic")
        info.notes.extend(getattr(reader, "index_notes", []))
        return info

    def _frames(self, types: dict[str, str], notes: list[str]) -> list[tuple[str, str, bool]]:
        tf_topics = [t for t, m in types.items() if m in rm.TF_TYPES]
        if not tf_topics:
            return []
        reader = self._require_open()
        counts: dict[str, int] = {}
        for conn in reader.connections:
            counts[conn.topic] = counts.get(conn.topic, 0) + int(conn.msgcount)
        limits = {
            t: counts[t] if rm.is_static_topic(t) else min(counts[t], DESCRIBE_TF_MESSAGES)
            for t in tf_topics
        }
        connections = [c for c in reader.connections if c.topic in limits]
        edges: dict[tuple[str, str], bool] = {}
        try:
            for topic, msgtype, msg, where in self._stream(connections, limits):
                for record in rm.convert(msgtype, msg, topic, where):
                    if isinstance(record, TransformStamped):
                        key = (record.parent, record.child)
                        edges[key] = edges.get(key, False) or record.static
        except InputError as err:
            notes.append(f"TF frames incomplete: {err}")
        return [(p, c, s) for (p, c), s in edges.items()]


def _pose_summary(types: dict[str, str], frames: list[str]) -> str:
    auto = rm.auto_pose_topic(types)
    parts = []
    if frames:
        parts.append("tf")
    if auto:
        parts.append(f"odometry {auto}")
    return " + ".join(parts) if parts else rm.NO_POSE_HINT


def _describe_err(err: BaseException) -> str:
    text = str(err).strip()
    if isinstance(err, AssertionError) or not text:
        text = f"{type(err).__name__} inside the bag library (the file looks damaged)"
    return text


class Rosbag1Reader(_RosbagReaderBase):
    """A ROS 1 bag, format 2.0 (uncompressed, bz2 or lz4 chunks)."""

    format_name: ClassVar[str] = "rosbag1"
    kind: ClassVar[str] = "ROS 1 bag"

    def _open_reader(self) -> Any:
        head = self._head(64)
        if head.startswith(b"#ROSRECORD V1.2"):
            raise FormatError(
                f"{self.path}: ROS bag format 1.2 (#ROSRECORD V1.2) is not supported; "
                "convert it to format 2.0 with ROS 1: `rosbag fix old.bag new.bag` "
                "(or `rosbag filter old.bag new.bag True`)"
            )
        if not head.startswith(b"#ROSBAG V2.0"):
            shown = head[:20].decode("ascii", "backslashreplace").strip()
            raise FormatError(
                f"{self.path}: not a ROS 1 bag (expected '#ROSBAG V2.0' at the start, "
                f"found {shown!r})"
            )
        reader = _tolerant_bag1_reader_class()(self.path)
        try:
            reader.open()
        except Exception as err:
            with contextlib.suppress(Exception):
                reader.close()  # release the file rosbags opened before it failed
            text = str(err)
            if "not indexed" in text:
                raise InputError(
                    f"{self.path}: the bag has no index (was the recording cut short?); "
                    "rebuild it with ROS 1: `rosbag reindex` "
                ) from err
            if "Got only" in text or "Could not read" in text or "Header could not" in text:
                raise InputError(
                    f"{self.path}: the bag is truncated or its index is damaged ({text}); "
                    "try `rosbag reindex` in ROS 1"
                ) from err
            raise
        return reader

    def _deserialize(self, typestore: Any, raw: bytes, msgtype: str) -> Any:
        return typestore.deserialize_ros1(raw, msgtype)


class Rosbag2Reader(_RosbagReaderBase):
    """A ROS 2 bag: a rosbag2 directory (sqlite3 or mcap storage) or a bare ``.db3``."""

    format_name: ClassVar[str] = "rosbag2"
    kind: ClassVar[str] = "ROS 2 bag"

    def _open_reader(self) -> Any:
        from rosbags.rosbag2 import Reader

        if self.path.is_file():
            head = self._head(16)
            if head.startswith(b"\x89MCAP"):
                raise FormatError(
                    f"{self.path}: a bare MCAP file; read it with --format mcap"
                )
            if not head.startswith(b"SQLite format 3\x00"):
                raise FormatError(f"{self.path}: not an sqlite3 database (rosbag2 .db3)")
        elif self.path.is_dir() and not (self.path / "metadata.yaml").exists():
            raise InputError(f"{self.path}: not a rosbag2 directory (no metadata.yaml)")
        reader = Reader(self.path)
        reader.open()
        return reader

    def _ros_distro(self) -> str | None:
        try:
            return self._require_open().ros_distro  # type: ignore[no-any-return]
        except Exception:
            return None

    def _deserialize(self, typestore: Any, raw: bytes, msgtype: str) -> Any:
        return typestore.deserialize_cdr(raw, msgtype)
