"""A ROS 1 bag's messages in log-time order, its chunks decompressed ahead in threads.

rosbags' ``Reader.messages`` decompresses each chunk in the reading thread when its first
message is due (and again each time the time order switches back to a chunk it left),
then parses every record header with its generic header class. Here, from the same
index rosbags read when opening the bag (:func:`~.dependency_internals.bag1_index_arrays`):

* the index entries of the wanted connections are merged in time order as rosbags merges
  them (``heapq.merge``: ties keep the connections' order; one stable sort here);
* chunks are read (``os.pread``) and decompressed in a small thread pool, a few chunks
  ahead of the one being read (bz2 and lz4 release the GIL), within
  :data:`READ_AHEAD_BYTES`, each chunk kept until its last message is read, within
  :data:`KEPT_BYTES` (past it, the chunk used longest ago is dropped and decompressed again
  if needed: memory stays bounded whatever the chunk size and the overlap of the chunks'
  time ranges);
* a message record in its usual shape (header fields ``op``, ``conn``, ``time``) is sliced
  directly, the headers of a run of records in one chunk read at once with numpy; any
  other (connection records before it, other fields, a mismatch) is read by rosbags' own
  code (:func:`~.dependency_internals.bag1_read_record`), with its errors.

The result is what ``Reader.messages(connections, start, stop)`` yields: the connection id
of each message record and its bytes.
"""

from __future__ import annotations

import itertools
import os
import struct
from collections import OrderedDict
from collections.abc import Callable, Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Any

import numpy as np

from gridmap_cli.readers import dependency_internals as internals

#: Decompressed chunks kept at once for their messages still to come, bytes (a chunk
#: dropped past it is decompressed again when one of its messages comes).
KEPT_BYTES = 64 << 20
#: Chunks decompressed ahead: at most this many bytes (estimated from the largest
#: decompressed / compressed ratio so far), besides the one being read.
READ_AHEAD_BYTES = 64 << 20
#: Threads decompressing chunks (at most; fewer on a machine with fewer cores).
THREADS = 4

_U32 = struct.Struct("<I")


def _threads() -> int:
    return max(1, min(THREADS, os.cpu_count() or 1))


def _merged(reader: Any, connection_ids: list[int], window: tuple[int, int] | None
            ) -> tuple[list[int], list[int], list[int]]:
    """Times, chunk positions and offsets of the wanted messages, in rosbags' order."""
    flat = internals.bag1_index_arrays(reader, connection_ids)
    flat = flat[np.argsort(flat[:, 0], kind="stable")]
    if window is not None:
        start, stop = window
        flat = flat[(flat[:, 0] >= start) & (flat[:, 0] < stop)]
    return flat[:, 0].tolist(), flat[:, 1].tolist(), flat[:, 2].tolist()


class _Shape:
    """The byte layout of the usual message record header, learned from the first one.

    A bag writer writes every message record header alike (the fields ``op``, ``conn`` and
    ``time`` in one order, only their values change): one packed numpy record type then
    reads the headers of a chunk's records at once (:meth:`read_run`), and a record whose
    fixed bytes (lengths, names) match the learned ones is sliced directly.
    """

    def __init__(self, names: tuple[bytes, ...]) -> None:
        kinds = {b"op": [("op", "u1")], b"conn": [("conn", "<u4")],
                 b"time": [("sec", "<u4"), ("nsec", "<u4")]}
        sizes = {b"op": 1, b"conn": 4, b"time": 8}
        layout: list[tuple[str, str]] = [("header", "<u4")]
        self.fixed_fields: list[tuple[str, int | bytes]] = [
            ("header", sum(4 + len(n) + 1 + sizes[n] for n in names))]
        for k, name in enumerate(names):
            layout += [(f"size{k}", "<u4"), (f"name{k}", f"S{len(name) + 1}"), *kinds[name]]
            self.fixed_fields += [(f"size{k}", len(name) + 1 + sizes[name]),
                                  (f"name{k}", name + b"=")]
        self.dtype = np.dtype([*layout, ("length", "<u4")])  # packed: no alignment

    def read_run(self, chunk: bytes, offsets: list[int], times: list[int]
                 ) -> tuple[list[int], list[int], list[int]]:
        """The message records at ``offsets`` of one chunk, their headers read at once.

        Connection ids, data begins and ends, one each an offset; the connection id is -1
        where the record is not a message record of this shape at its index entry's time
        whose data lies inside the chunk (another layout or op, a connection record,
        another time, a cut record): the caller reads that one with rosbags' code.
        """
        size, count = self.dtype.itemsize, len(offsets)
        at = np.asarray(offsets, dtype=np.int64)
        if len(chunk) < size:
            return [-1] * count, [0] * count, [0] * count
        inside = at + size <= len(chunk)
        rows = np.frombuffer(chunk, np.uint8)[
            np.where(inside, at, 0)[:, None] + np.arange(size)]
        fields = rows.view(self.dtype).reshape(count)
        good = inside & (fields["op"] == 2)
        for name, value in self.fixed_fields:
            good &= fields[name] == value
        stamps = fields["sec"].astype(np.int64) * 1_000_000_000 + fields["nsec"]
        good &= stamps == np.asarray(times, dtype=np.int64)
        begins = at + size
        ends = begins + fields["length"]
        good &= ends <= len(chunk)
        conns = np.where(good, fields["conn"].astype(np.int64), -1)
        return conns.tolist(), begins.tolist(), ends.tolist()


def _learn_shape(chunk: bytes, offset: int) -> _Shape | None:
    """The shape of the message record header at ``offset`` if it is the usual one."""
    try:
        (size,) = _U32.unpack_from(chunk, offset)
        pos, end, names = offset + 4, offset + 4 + size, []
        while pos < end:
            (length,) = _U32.unpack_from(chunk, pos)
            equals = chunk.find(b"=", pos + 4, pos + 4 + length)
            if equals < 0:
                return None
            names.append(chunk[pos + 4:equals])
            pos += 4 + length
    except struct.error:
        return None
    if sorted(names) != [b"conn", b"op", b"time"]:
        return None
    return _Shape(tuple(names))


def _load(fileno: int, datapos: int, datasize: int,
          decompress: Callable[[bytes], bytes]) -> bytes:
    """Read and decompress one chunk (in a pool thread)."""
    data = os.pread(fileno, datasize, datapos)
    if len(data) != datasize:
        raise internals.bag1_reader_error(f"Got only {len(data)} of requested {datasize} bytes.")
    return decompress(data)


def bag1_messages(reader: Any, connection_ids: list[int],
                  window: tuple[int, int] | None = None) -> Iterator[tuple[int, bytes]]:
    """``(connection id, raw message)`` of the wanted connections, in rosbags' order.

    ``reader`` is an open rosbags ROS 1 reader; ``window`` keeps log times in
    ``[start, stop)``. Raises what rosbags would raise reading the same messages (a damaged
    chunk, a record that is not a message).
    """
    times, positions, offsets = _merged(reader, connection_ids, window)
    if not times:
        return
    table = internals.bag1_chunk_table(reader)
    fileno = internals.bag1_fileno(reader)
    last_use = {pos: index for index, pos in enumerate(positions)}
    order = list(dict.fromkeys(positions))  # chunks by first use
    ahead = 2 * _threads()
    pool = ThreadPoolExecutor(max_workers=_threads(), thread_name_prefix="gridmap-bag1")
    pending: dict[int, Future[bytes]] = {}
    kept: OrderedDict[int, bytes] = OrderedDict()
    submitted = 0  # chunks of ``order`` submitted so far
    loaded: set[int] = set()  # chunks decompressed so far
    ratio = [8.0]  # decompressed / compressed size: the largest seen (bz2's usual at first)

    def estimate(pos: int) -> float:
        return table[pos][1] * ratio[0]

    def chunk_at(pos: int) -> bytes:
        nonlocal submitted
        data = kept.get(pos)
        if data is not None:
            return data
        # A short read (describe()'s peek) needs a chunk or two: the read-ahead grows
        # with the chunks read, up to ``ahead``.
        while submitted < len(order) and len(pending) < min(ahead, 1 + len(loaded)) and (
                not pending or sum(map(estimate, pending)) + estimate(order[submitted])
                <= READ_AHEAD_BYTES):
            nxt = order[submitted]
            submitted += 1
            if nxt not in kept:
                pending[nxt] = pool.submit(_load, fileno, *table[nxt])
        future = pending.pop(pos, None)
        data = future.result() if future is not None else _load(fileno, *table[pos])
        ratio[0] = max(ratio[0], len(data) / max(1, table[pos][1]))
        kept[pos] = data
        loaded.add(pos)
        while len(kept) > 1 and sum(map(len, kept.values())) > KEPT_BYTES:
            kept.popitem(last=False)
        return data

    shape: _Shape | None = None
    try:
        for first, stop in _runs(positions):
            pos = positions[first]
            chunk = chunk_at(pos)
            kept.move_to_end(pos)
            shape = shape or _learn_shape(chunk, offsets[first])
            run_offsets, run_times = offsets[first:stop], times[first:stop]
            if shape is None:  # no usual record yet: rosbags reads each
                conns, begins, ends = [-1] * (stop - first), run_offsets, run_offsets
            else:
                conns, begins, ends = shape.read_run(chunk, run_offsets, run_times)
            for conn, begin, end, offset, time in zip(conns, begins, ends, run_offsets,
                                                      run_times, strict=True):
                if conn < 0:
                    yield internals.bag1_read_record(chunk, offset, time)
                    shape = shape or _learn_shape(chunk, offset)
                else:
                    yield conn, chunk[begin:end]
            if last_use[pos] == stop - 1:
                del kept[pos]
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def _runs(positions: list[int]) -> Iterator[tuple[int, int]]:
    """``[first, stop)`` of each run of consecutive messages in one chunk."""
    at = np.asarray(positions, dtype=np.int64)
    starts = np.flatnonzero(np.diff(at)) + 1
    bounds = [0, *starts.tolist(), len(positions)]
    return itertools.pairwise(bounds)
