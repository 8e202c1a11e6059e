"""ROS 1 bags (format 2.0) and ROS 2 bags (rosbag2 directory, bare ``.db3``).

ROS 1 bags and sqlite3 storage are opened with rosbags' own readers (connections, chunk
infos, index) and their messages decoded with a rosbags typestore: ROS 1 from the
connection records' definitions, ROS 2 from the embedded definitions or, for bags without
them (older sqlite3 bags), rosbags' built-in ROS 2 store. sqlite3 messages come from
rosbags' reader in log-time order; a ROS 1 bag's from :mod:`.ros1_chunks` (the same order,
its chunks decompressed ahead in threads), and its connections of the hot types with a
standard definition are decoded by :mod:`.raw_ros1`, a ROS 2 bag's by :mod:`.raw_cdr` (the
same checks and fallbacks as an MCAP channel's; rosbags for anything else). A rosbag2
directory with mcap storage is read with gridmap's MCAP reader
(:class:`~gridmap_cli.readers.mcap_log.McapFile`), so a damaged or truncated ``.mcap`` is
treated the same inside a directory as bare.

Quirks handled here:

* ROS 1 bags whose index records declare a wrong data length (rosbags asserts
  ``size == count * 12``) are read trusting the entry count, as ROS's own ``rosbag`` does,
  with a warning (see :mod:`.dependency_internals`).
* Legacy format 1.2 (``#ROSRECORD V1.2``) is refused with how to convert it.
* ``metadata.yaml`` is checked before rosbags reads it (:mod:`.rosbag2_metadata`); naming
  it instead of its directory opens the directory.
* sqlite3 storage is opened by rosbags read-only and ``immutable=1`` (apsw), so even a bag in
  WAL mode gets no ``-wal``/``-shm`` files created beside it.
"""

from __future__ import annotations

from collections.abc import Collection, Iterator
from pathlib import Path
from typing import TYPE_CHECKING, ClassVar

from gridmap_cli.errors import FormatError, InputError
from gridmap_cli.readers import dependency_internals as internals
from gridmap_cli.readers import raw_ros1
from gridmap_cli.readers.base import ReadOptions, TopicInfo
from gridmap_cli.readers.container import (
    Container,
    ContainerReader,
    MessageStream,
    RawConverter,
    describe_err,
)
from gridmap_cli.readers.message_types import ROS_TYPES, normalize_msgtype
from gridmap_cli.readers.raw_cdr import cdr_converter, cdr_types
from gridmap_cli.readers.ros1_chunks import bag1_messages
from gridmap_cli.readers.rosbag2_metadata import METADATA_FILE, read_metadata
from gridmap_cli.readers.typestore import bind, build_typestore

if TYPE_CHECKING:  # rosbags itself is imported when a bag is opened
    from rosbags.interfaces import Connection
    from rosbags.rosbag1 import Reader as Bag1Reader
    from rosbags.rosbag2 import Reader as Bag2Reader
    from rosbags.typesys.store import Typestore


class RosbagsContainer:
    """A :class:`~gridmap_cli.readers.container.Container` over an open rosbags reader."""

    def __init__(self, reader: Bag1Reader | Bag2Reader, label: str, ros1: bool) -> None:
        self.reader = reader
        self.label = label
        self.ros1 = ros1
        self.notes: list[str] = list(getattr(reader, "index_notes", []))

    def close(self) -> None:
        """Close the rosbags reader."""
        self.reader.close()

    def topics(self) -> list[TopicInfo]:
        """Every topic once (first connection's type), counts summed over its connections."""
        found: dict[str, TopicInfo] = {}
        for conn in self.reader.connections:
            info = found.setdefault(
                conn.topic, TopicInfo(conn.topic, normalize_msgtype(conn.msgtype), 0)
            )
            info.count += conn.msgcount
        return list(found.values())

    def span(self) -> tuple[int, int] | None:
        """Log times of the first and last message (from the index or the metadata)."""
        if not any(conn.msgcount for conn in self.reader.connections):
            return None
        # rosbags' end_time is one past the last message
        return int(self.reader.start_time), int(self.reader.end_time) - 1

    def damage(self) -> None:
        """Rosbags refuses a damaged index when opening: nothing is known damaged here."""
        return None

    def messages(self, topics: Collection[str], window: tuple[int, int] | None = None
                 ) -> Iterator[tuple[MessageStream, bytes]]:
        """Raw messages of ``topics`` in log-time order, each with its decoder."""
        connections = [c for c in self.reader.connections if c.topic in topics]
        if not connections:
            return
        definitions, needed = self._definitions(connections)
        if self.ros1:
            store = build_typestore(self.label, definitions, needed)
            streams = {
                c.id: MessageStream(c.topic, normalize_msgtype(c.msgtype),
                                    bind(store.deserialize_ros1, c.msgtype),
                                    self._raw_converter(c, store))
                for c in connections
            }
        else:  # the built-in store deferred where the raw converters may never need it
            types = cdr_types(self.label, definitions, needed,
                              getattr(self.reader, "ros_distro", None))
            streams = {
                c.id: MessageStream(c.topic, normalize_msgtype(c.msgtype),
                                    bind(types.deserialize_cdr, c.msgtype),
                                    cdr_converter(types, normalize_msgtype(c.msgtype)))
                for c in connections
            }
        if self.ros1:  # chunks decompressed ahead in threads, from rosbags' index
            for conn_id, raw in bag1_messages(self.reader, [c.id for c in connections],
                                              window):
                yield streams[conn_id], raw
            return
        start, stop = window or (None, None)
        for conn, _log_time, raw in self.reader.messages(connections=connections, start=start,
                                                         stop=stop):
            yield streams[conn.id], raw

    @staticmethod
    def _raw_converter(conn: Connection, store: Typestore) -> RawConverter | None:
        """The raw converter of a ROS 1 connection, when its definition is standard."""
        try:
            used_md5 = store.generate_msgdef(conn.msgtype, ros_version=1)[1]
        except Exception:  # a definition rosbags cannot restate: the library decodes
            used_md5 = None
        return raw_ros1.converter_for(normalize_msgtype(conn.msgtype), conn.digest, used_md5)

    def _definitions(self, connections: list[Connection]
                     ) -> tuple[list[tuple[str, str, str]], set[str]]:
        """The definitions and types of one typestore for the bag's convertible types.

        :func:`build_typestore`'s arguments: the embedded definitions and the types.

        ``describe`` and ``events`` then share the store (``build_typestore`` caches it).
        """
        from rosbags.interfaces import MessageDefinitionFormat

        fmt = {MessageDefinitionFormat.MSG: "msg", MessageDefinitionFormat.IDL: "idl"}
        wanted = {normalize_msgtype(c.msgtype) for c in connections}
        convertible = [
            c for c in self.reader.connections
            if normalize_msgtype(c.msgtype) in ROS_TYPES | wanted
        ]
        definitions = [
            (normalize_msgtype(c.msgtype), fmt[c.msgdef.format], c.msgdef.data)
            for c in convertible
            if c.msgdef.format in fmt
        ]
        needed = {normalize_msgtype(c.msgtype) for c in convertible}
        return definitions, needed


class _Chained:
    """Several containers read one after another: a rosbag2 bag split into files."""

    def __init__(self, parts: list[Container]) -> None:
        self.parts = parts
        self.notes = [note for part in parts for note in part.notes]

    def close(self) -> None:
        """Close every part."""
        for part in self.parts:
            part.close()

    def topics(self) -> list[TopicInfo]:
        """Every topic once (the first part's type), counts summed over the parts."""
        found: dict[str, TopicInfo] = {}
        for part in self.parts:
            for topic in part.topics():
                found.setdefault(topic.name, TopicInfo(topic.name, topic.msgtype, 0))
                found[topic.name].count += topic.count
        return list(found.values())

    def span(self) -> tuple[int, int] | None:
        """From the first part's first message to the last part's last."""
        spans = [span for part in self.parts if (span := part.span()) is not None]
        return (min(s[0] for s in spans), max(s[1] for s in spans)) if spans else None

    def damage(self) -> str | None:
        """The first part's damage."""
        return next((d for part in self.parts if (d := part.damage()) is not None), None)

    def messages(self, topics: Collection[str], window: tuple[int, int] | None = None
                 ) -> Iterator[tuple[MessageStream, bytes]]:
        """The parts' messages, part after part (each split file follows the one before)."""
        for part in self.parts:
            yield from part.messages(topics, window)


class _RosbagReader(ContainerReader):
    """Opening shared by the two bag readers: foreign errors wrapped once."""

    kind: ClassVar[str] = ""

    def _open_container(self) -> Container:
        try:
            return self._open_bag()
        except InputError:
            raise
        except Exception as err:  # rosbags ReaderError, AssertionError, struct.error, apsw...
            raise InputError(f"{self.path}: cannot read {self.kind}: {describe_err(err)}") from err

    def _open_bag(self) -> Container:
        raise NotImplementedError

    def _head(self, size: int) -> bytes:
        """The file's first ``size`` bytes, to tell its format before a library opens it."""
        try:
            with self.path.open("rb") as stream:
                head = stream.read(size)
        except OSError as err:
            raise InputError(f"{self.path}: cannot read: {err.strerror or err}") from err
        if not head:
            raise InputError(f"{self.path}: empty file, not a {self.kind}")
        return head


class Rosbag1Reader(_RosbagReader):
    """A ROS 1 bag, format 2.0 (uncompressed, bz2 or lz4 chunks)."""

    format_name: ClassVar[str] = "rosbag1"
    kind: ClassVar[str] = "ROS 1 bag"

    def _open_bag(self) -> Container:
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
        try:
            reader = internals.open_tolerant_bag1(self.path)
        except Exception as err:
            problem = internals.bag1_open_problem(err)
            if problem == "unindexed":
                raise InputError(
                    f"{self.path}: the bag has no index (was the recording cut short?); "
                    "rebuild it with ROS 1: `rosbag reindex` "
                ) from err
            if problem == "truncated":
                raise InputError(
                    f"{self.path}: the bag is truncated or its index is damaged "
                    f"({describe_err(err)}); try `rosbag reindex` in ROS 1"
                ) from err
            raise
        return RosbagsContainer(reader, self._name, ros1=True)


class Rosbag2Reader(_RosbagReader):
    """A ROS 2 bag: a rosbag2 directory (sqlite3 or mcap storage) or a bare ``.db3``.

    Given the directory's ``metadata.yaml``, it reads the directory.
    """

    format_name: ClassVar[str] = "rosbag2"
    kind: ClassVar[str] = "ROS 2 bag"

    def __init__(self, path: Path, options: ReadOptions | None = None) -> None:
        path = Path(path)
        if path.name == METADATA_FILE and path.is_file():
            path = path.parent
        super().__init__(path, options)

    def _open_bag(self) -> Container:
        if self.path.is_file():
            head = self._head(16)
            if head.startswith(b"\x89MCAP"):
                raise FormatError(f"{self.path}: a bare MCAP file; read it with --format mcap")
            if not head.startswith(b"SQLite format 3\x00"):
                raise FormatError(f"{self.path}: not an sqlite3 database (rosbag2 .db3)")
        elif self.path.is_dir():
            if not (self.path / METADATA_FILE).exists():
                raise InputError(f"{self.path}: not a rosbag2 directory (no {METADATA_FILE})")
            metadata = read_metadata(self.path)
            if metadata.storage == "mcap" and metadata.compression_mode in ("", "none"):
                return self._open_mcap_files(metadata.files, metadata.ros_distro)
        # imported here: mcap storage needs none of it (its import, ruamel.yaml's with it,
        # is 50-60 ms of a small build)
        from rosbags.rosbag2 import Reader

        reader = Reader(self.path)
        reader.open()
        return RosbagsContainer(reader, self._name, ros1=False)

    def _open_mcap_files(self, files: tuple[Path, ...], ros_distro: str | None) -> Container:
        from gridmap_cli.readers.mcap_log import McapFile

        parts: list[Container] = []
        try:
            for file in files:
                parts.append(McapFile(file, self._name, ros_distro))
        except BaseException:
            for part in parts:
                part.close()
            raise
        return parts[0] if len(parts) == 1 else _Chained(parts)
