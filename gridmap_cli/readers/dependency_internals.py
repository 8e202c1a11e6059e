"""Every use of rosbags' and mcap's internals, in one place, behind the pins that make it safe.

gridmap reaches past the public API of two libraries where the public API cannot do the job:

* rosbags (``rosbags.rosbag1.reader``): :func:`open_tolerant_bag1` subclasses the ROS 1
  reader, overriding its ``read_index_data(pos, indexes)`` with one built from the module's
  private ``Header``, ``IndexData``, ``RecordType``, ``read_bytes`` and ``read_uint32`` and
  the reader's ``bio`` (to trust an index record's entry count over its declared length, as
  ROS's ``rosbag`` does), and wraps each ``Chunk.decompressor`` with ``Chunk._replace`` (to
  keep recently decompressed chunks). :func:`bag1_open_problem` tells a truncated or
  unindexed bag by the text of rosbags' ``ReaderError`` ("not indexed", "Got only").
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
import struct
from collections import OrderedDict
from collections.abc import Callable
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

if TYPE_CHECKING:
    from mcap.records import Chunk, ChunkIndex, McapRecord

#: Decompressed ROS 1 chunks kept for reuse: at most this many, and this many bytes.
KEPT_CHUNKS = 8
KEPT_CHUNK_BYTES = 64 << 20

_INDEX_ENTRY = struct.Struct("<LLL")  # sec, nsec, offset of one ROS 1 index entry


# --------------------------------------------------------------------------------------------
# rosbags: the ROS 1 reader


def open_tolerant_bag1(path: Path) -> Any:
    """Return an open rosbags ROS 1 reader that tolerates bad index lengths and keeps chunks.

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
        length; rosbags asserts they agree. Also, the last few decompressed chunks are
        kept (see :meth:`open`). Everything else is rosbags' code.
        """

        index_notes: list[str]

        def open(self) -> None:
            self.index_notes = []
            super().open()
            # rosbags yields messages in time order across connections; where chunks
            # overlap in time it switches back and forth between them and decompresses
            # each again (intel.orig.bag: 68 bz2 decompressions of 45 chunks). The last
            # few chunks used are kept, within a memory bound.
            recent: OrderedDict[int, bytes] = OrderedDict()
            self.chunks = {
                pos: chunk._replace(decompressor=_memoised(recent, pos, chunk.decompressor))
                for pos, chunk in self.chunks.items()
            }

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
            data = read_bytes(self.bio, count * 12)
            index = indexes[conn]
            for sec, nsec, offset in _INDEX_ENTRY.iter_unpack(data):
                index.append(IndexData(sec * 1_000_000_000 + nsec, pos, offset))

    _TOLERANT_BAG1.append(TolerantBag1Reader)
    return TolerantBag1Reader


def _memoised(
    recent: OrderedDict[int, bytes], pos: int, decompress: Callable[[bytes], bytes]
) -> Callable[[bytes], bytes]:
    """``decompress`` for the chunk at ``pos``, remembering its result in ``recent``."""

    def run(data: bytes) -> bytes:
        raw = recent.get(pos)
        if raw is None:
            raw = recent[pos] = decompress(data)
            while len(recent) > 1 and (
                len(recent) > KEPT_CHUNKS or sum(map(len, recent.values())) > KEPT_CHUNK_BYTES
            ):
                recent.popitem(last=False)
        else:
            recent.move_to_end(pos)
        return raw

    return run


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
