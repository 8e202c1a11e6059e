"""An MCAP file's messages through its chunk index, read at the speed of decompression.

``mcap``'s ``SeekingReader.iter_messages`` parses each record of a chunk into an object and
orders them through a heap of Python wrappers whose comparison is Python code; on the
simulated fleet that is 0.1 s of a 0.1 s read, where decompression and CRC cost 16 ms.
:func:`indexed_messages` yields the same messages, in the same order, with less: the
summary (chunk index, channels) and each Chunk record come from ``mcap``; the chunk is
decompressed with the codec ``mcap`` uses and its CRC checked as ``mcap`` does; inside it
only the Message records' fixed header (the MCAP spec's ``opcode 0x05``: channel id
``uint16``, sequence ``uint32``, log and publish time ``uint64``, then the data) is read
with :mod:`struct`, and Schema/Channel records are skipped by their length.

Order: as ``mcap``'s log-time queue, messages by ``(log time, offset of their chunk,
place in the chunk)``, a chunk opened when its start time comes up. Anything unexpected in
a chunk (a CRC mismatch, a record running past the chunk's end, an unknown compression)
hands that chunk to ``mcap``'s own parser (:func:`~.dependency_internals.chunk_records`),
which raises its own error, so a damaged file stops the read with the library's words,
after the same messages.
"""

from __future__ import annotations

import heapq
import importlib
import itertools
import struct
import zlib
from collections.abc import Collection, Iterator
from typing import IO, TYPE_CHECKING, Any

from gridmap_cli.readers import dependency_internals as internals

if TYPE_CHECKING:
    from mcap.records import Chunk, ChunkIndex
    from mcap.summary import Summary

_RECORD_HEAD = struct.Struct("<BQ")  # opcode, record length
_MESSAGE_HEAD = struct.Struct("<HIQ")  # channel id, sequence, log time (publish time follows)
_MESSAGE = 0x05
_MESSAGE_DATA = 2 + 4 + 8 + 8  # where a Message record's data starts in its body


class _OddChunk(Exception):
    """The fast path cannot read this chunk: ``mcap``'s parser reads it (or raises)."""


def chunks_for(summary: Summary, channel_ids: Collection[int],
               window: tuple[int, int] | None) -> list[ChunkIndex]:
    """The chunk indexes ``mcap`` would open for these channels.

    As ``mcap.reader._chunks_matching_topics``: those overlapping ``window`` that index one
    of the channels, or index no channel at all.
    """
    start, end = window or (None, None)
    out = []
    for index in summary.chunk_indexes:
        if start is not None and index.message_end_time < start:
            continue
        if end is not None and index.message_start_time >= end:
            continue
        offsets = index.message_index_offsets
        if not offsets or any(c in channel_ids for c in offsets):
            out.append(index)
    return out


def _decompressed(chunk: Chunk) -> bytes:
    """The chunk's records, decompressed as ``mcap`` does, CRC checked."""
    if chunk.compression == "zstd":
        import zstandard

        data: bytes = zstandard.decompress(chunk.data, chunk.uncompressed_size)
    elif chunk.compression == "lz4":
        data = importlib.import_module("lz4.frame").decompress(chunk.data)
    elif chunk.compression == "":
        data = bytes(chunk.data)
    else:
        raise _OddChunk(chunk.compression)
    if chunk.uncompressed_crc != 0 and zlib.crc32(data) != chunk.uncompressed_crc:
        raise _OddChunk("CRC")
    return data


def chunk_messages(chunk: Chunk, offset: int, channel_ids: Collection[int],
                   known: Collection[int], window: tuple[int, int]
                   ) -> list[tuple[int, int, int, int, bytes]]:
    """``(log time, offset, place, channel id, data)`` of the chunk's wanted messages.

    ``known``: every channel id of the summary (``mcap`` fails on a message of another,
    and so does this, with the same ``KeyError``).
    """
    start, end = window
    try:
        data = _decompressed(chunk)
        out = []
        pos, size = 0, len(data)
        place = 0
        head, message_head = _RECORD_HEAD.unpack_from, _MESSAGE_HEAD.unpack_from
        while pos < size:
            opcode, length = head(data, pos)
            body = pos + 9
            pos = body + length
            if pos > size:
                raise _OddChunk("record past the chunk's end")
            if opcode == _MESSAGE:
                if length < _MESSAGE_DATA:
                    raise _OddChunk("short message record")
                channel, _, log_time = message_head(data, body)
                if channel in channel_ids:
                    if start <= log_time < end:
                        out.append((log_time, offset, place, channel,
                                    data[body + _MESSAGE_DATA:pos]))
                elif channel not in known:
                    raise KeyError(channel)
            place += 1
        return out
    except (_OddChunk, struct.error):
        return _library_messages(chunk, offset, channel_ids, known, window)


def _library_messages(chunk: Chunk, offset: int, channel_ids: Collection[int],
                      known: Collection[int], window: tuple[int, int]
                      ) -> list[tuple[int, int, int, int, bytes]]:
    """:func:`chunk_messages` through ``mcap``'s own chunk parser (it raises on damage)."""
    from mcap.records import Message

    start, end = window
    out = []
    for place, record in enumerate(internals.chunk_records(chunk)):
        if isinstance(record, Message):
            channel = record.channel_id
            if channel in channel_ids:
                if start <= record.log_time < end:
                    out.append((record.log_time, offset, place, channel, record.data))
            elif channel not in known:
                raise KeyError(channel)
    return out


def indexed_messages(stream: IO[bytes], summary: Summary, channel_ids: Collection[int],
                     window: tuple[int, int] | None = None) -> Iterator[tuple[int, bytes]]:
    """``(channel id, data)`` of the channels' messages in log-time order (module docstring).

    ``window``: log times ``[start, end)``.
    """
    wanted = frozenset(channel_ids)
    known = frozenset(summary.channels)
    bounds = window or (-1, 1 << 64)
    # chunks enter the queue as (start time, offset, -1, index): before their own messages
    queue: list[tuple[int, int, int, Any, Any]] = [
        (index.message_start_time, index.chunk_start_offset, -1, 0, index)
        for index in chunks_for(summary, wanted, window)
    ]
    heapq.heapify(queue)
    pop, push = heapq.heappop, heapq.heappush
    while queue:
        item = pop(queue)
        if item[2] >= 0:
            yield item[3], item[4]
            continue
        chunk_offset = item[1]
        chunk = internals.read_chunk(stream, item[4])
        messages = chunk_messages(chunk, chunk_offset, wanted, known, bounds)
        if not messages:
            continue
        if any(a[0] > b[0] for a, b in itertools.pairwise(messages)):
            messages.sort()  # (time, offset, place) are unique: the data is never compared
        if not queue or queue[0] > messages[-1]:
            # the usual case: the chunk's messages all come before anything still queued
            for message in messages:
                yield message[3], message[4]
        else:
            for message in messages:
                push(queue, message)
