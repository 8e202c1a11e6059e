"""Every use of rosbags' and mcap's internals, in one place, behind the pins that make it safe.

gridmap reaches past the public API of two libraries where the public API cannot do the job:

* rosbags (``rosbags.rosbag1.reader``): :func:`open_tolerant_bag1` subclasses the ROS 1
  reader, overriding its ``read_index_data(pos, indexes)`` with one built from the module's
  private ``Header``, ``IndexData``, ``RecordType``, ``read_bytes`` and ``read_uint32`` and
  the reader's ``bio`` (to trust an index record's entry count over its declared length, as
  ROS's ``rosbag`` does). :func:`bag1_open_problem` tells a truncated or unindexed bag by
  the text of rosbags' ``ReaderError`` ("not indexed", "Got only"). gridmap walks a ROS 1
  bag's messages itself (:mod:`.ros1_chunks`, to decompress chunks in threads), from the
  open reader's ``indexes`` (connection id -> sorted ``IndexData(time, chunk_pos, offset)``)
  and ``chunks`` (chunk position -> ``Chunk(datasize, datapos, decompressor)``) and its
  file ``bio``, through :func:`bag1_message_index`, :func:`bag1_chunk_table` and
  :func:`bag1_fileno` (the tolerant reader also keeps each index record's entries as numpy
  arrays, merged by :func:`bag1_index_arrays`); a message record it does not
  find in the usual shape is read by :func:`bag1_read_record`, which is rosbags' own code
  of ``Reader.messages`` for one record (its checks, its errors).
* mcap: :func:`chunk_records` calls ``mcap.stream_reader.breakup_chunk`` (undocumented) to
  split a chunk with its CRC checked; :func:`read_chunk` reads the Chunk record a chunk
  index points to with ``mcap.records.Chunk.read`` on a ``mcap.data_stream.ReadDataStream``
  (undocumented; what ``SeekingReader`` itself does).

pyproject.toml pins both to the minor versions these were verified with (rosbags 0.11,
mcap up to 1.6); ``tests/readers/test_dependency_internals.py`` checks that each internal
still exists and behaves, and names the pin to revisit when an upgrade breaks one.
"""

from __future__ import annotations

import contextlib
import itertools
from collections import defaultdict
from collections.abc import Callable
from io import BytesIO
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from mcap.records import Chunk, ChunkIndex, McapRecord


# --------------------------------------------------------------------------------------------
# rosbags: the ROS 1 reader


def open_tolerant_bag1(path: Path) -> Any:
    """Return an open rosbags ROS 1 reader that tolerates bad index lengths.

    Its ``index_notes`` lists the index records whose declared length was wrong. Raises what
    ``rosbags.rosbag1.Reader.open`` raises (see :func:`bag1_open_problem`), the file closed.
    """
    reader = _tolerant_bag1_class()(path)
    try:
        reader.open()
    except BaseException:
        with contextlib.suppress(Exception):  # it may have closed it, or never opened it
            reader.close()  # release the file rosbags opened before it failed
        raise
    return reader


def bag1_open_problem(err: BaseException) -> str | None:
    """What a failed ROS 1 open says about the bag: ``"unindexed"``, ``"truncated"`` or None.

    rosbags raises one ``ReaderError`` class for everything; only its text tells these apart.
    """
    text = str(err)
    if "not indexed" in text:
        return "unindexed"
    if "Got only" in text or "Could not read" in text or "Header could not" in text:
        return "truncated"
    return None


_TOLERANT_BAG1: list[type] = []


def _tolerant_bag1_class() -> type:
    """Build the rosbags ROS 1 reader subclass (once, lazily: rosbags loads only when used)."""
    if _TOLERANT_BAG1:
        return _TOLERANT_BAG1[0]
    from rosbags.rosbag1.reader import (
        Header,
        IndexData,
        Reader,
        ReaderError,
        RecordType,
        read_bytes,
        read_uint32,
    )

    class TolerantBag1Reader(Reader):
        """rosbags' ROS 1 reader, trusting an index record's entry count over its length.

        ROS's ``rosbag`` reads ``count`` entries of 12 bytes and ignores the declared data
        length; rosbags asserts they agree. Everything else is rosbags' code.
        """

        index_notes: list[str]
        #: Each connection's index records as read, ``(times_ns, offsets, chunk_pos)``
        #: arrays in file order (what ``indexes`` holds as sorted tuples), for
        #: :func:`bag1_index_arrays`.
        index_arrays: dict[int, list[tuple[Any, Any, int]]]

        def open(self) -> None:
            self.index_notes = []
            self.index_arrays = defaultdict(list)
            super().open()

        def read_index_data(self, pos: int, indexes: dict[int, list[Any]]) -> None:
            assert self.bio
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
            entries = np.frombuffer(read_bytes(self.bio, count * 12), "<u4").reshape(count, 3)
            times = entries[:, 0].astype(np.int64) * 1_000_000_000 + entries[:, 1]
            indexes[conn].extend(map(IndexData, times.tolist(), itertools.repeat(pos, count),
                                     entries[:, 2].tolist()))
            self.index_arrays[conn].append((times, entries[:, 2].astype(np.int64), pos))

    _TOLERANT_BAG1.append(TolerantBag1Reader)
    return TolerantBag1Reader


def bag1_message_index(reader: Any, connection_id: int) -> list[tuple[int, int, int]]:
    """A connection's index entries ``(time_ns, chunk_pos, offset)`` in time order."""
    return reader.indexes[connection_id]


def bag1_index_arrays(reader: Any, connection_ids: list[int]) -> Any:
    """Index entries of the connections, an ``(N, 3)`` int64 array ``time, chunk_pos, offset``.

    Each connection's entries in file order, the connections one after the other in the
    order given (so that one stable sort by time gives rosbags' order: ``indexes`` holds
    each connection's entries stably sorted by time, and ``Reader.messages`` merges them
    with ``heapq.merge``, whose ties keep the connections' order). From the arrays the
    tolerant reader kept, else (another reader) from ``indexes``.
    """
    kept = getattr(reader, "index_arrays", None)
    parts = []
    for cid in connection_ids:
        if kept is None:
            entries = bag1_message_index(reader, cid)
            parts.append(np.array(entries, dtype=np.int64).reshape(len(entries), 3))
            continue
        for times, offsets, pos in kept.get(cid, ()):
            part = np.empty((len(times), 3), dtype=np.int64)
            part[:, 0], part[:, 1], part[:, 2] = times, pos, offsets
            parts.append(part)
    return np.concatenate(parts) if parts else np.empty((0, 3), dtype=np.int64)


def bag1_fileno(reader: Any) -> int:
    """The descriptor of the open reader's file (chunks are read from it with ``pread``)."""
    return reader.bio.fileno()


def bag1_chunk_table(reader: Any) -> dict[int, tuple[int, int, Callable[[bytes], bytes]]]:
    """Each chunk's ``(datapos, datasize, decompressor)`` by the chunk's file position."""
    return {pos: (chunk.datapos, chunk.datasize, chunk.decompressor)
            for pos, chunk in reader.chunks.items()}


def bag1_reader_error(text: str) -> Exception:
    """A rosbags ``ReaderError`` with ``text`` (what its own reads raise on a short file)."""
    from rosbags.rosbag1.reader import ReaderError

    return ReaderError(text)


def bag1_read_record(chunk: bytes, offset: int, time: int) -> tuple[int, bytes]:
    """The message record at ``offset`` of a decompressed chunk: its connection id and data.

    rosbags' ``Reader.messages`` for one index entry (skipping connection records, checking
    the op and the time), with its errors: ``ReaderError``, ``AssertionError``.
    """
    from rosbags.rosbag1.reader import Header, ReaderError, RecordType, read_bytes, read_uint32

    stream = BytesIO(chunk)
    stream.seek(offset)
    while True:
        header = Header.read(stream)
        have = header.get_uint8("op")
        if have != RecordType.CONNECTION:
            break
        stream.seek(read_uint32(stream), 1)
    if have != RecordType.MSGDATA:
        raise ReaderError("Expected to find message data.")
    data = read_bytes(stream, read_uint32(stream))
    assert time == header.get_time("time")
    return header.get_uint32("conn"), data


# --------------------------------------------------------------------------------------------
# mcap


def chunk_records(chunk: Chunk) -> list[McapRecord]:
    """The Schema, Channel and Message records of an MCAP chunk, its CRC checked.

    Raises ``mcap.stream_reader.CRCValidationError`` (a ValueError) on a CRC mismatch, and
    what decompression raises on damaged data.
    """
    from mcap.stream_reader import breakup_chunk

    return breakup_chunk(chunk, validate_crc=True)


def read_chunk(stream: IO[bytes], index: ChunkIndex) -> Chunk:
    """The Chunk record at ``index.chunk_start_offset`` (past its opcode and length)."""
    from mcap.data_stream import ReadDataStream
    from mcap.records import Chunk

    stream.seek(index.chunk_start_offset + 1 + 8)
    return Chunk.read(ReadDataStream(stream))
