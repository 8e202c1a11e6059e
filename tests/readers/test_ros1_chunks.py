"""ros1_chunks: the headers of a chunk's records read at once, odd records left to rosbags.

The reference is rosbags' own ``Reader.messages`` on the same file: the same connection
ids and bytes in the same order, and where rosbags raises on a damaged record, the same
exception after the same messages. The bags are written uncompressed by rosbags' writer,
then single records are edited in place (their lengths kept, so every index entry still
points where it did).
"""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import pytest
from rosbags.rosbag1 import Writer as Writer1
from rosbags.typesys import Stores, get_typestore

from gridmap_cli.readers import dependency_internals as internals
from gridmap_cli.readers import ros1_chunks

STORE = get_typestore(Stores.ROS1_NOETIC)
STRING = "std_msgs/msg/String"
COUNT = 12


def _bag(path: Path) -> Path:
    """One uncompressed chunk of ``COUNT`` messages on two connections."""
    with Writer1(path) as writer:
        conns = [writer.add_connection(topic, STRING, typestore=STORE) for topic in "ab"]
        for i in range(COUNT):
            msg = STORE.types[STRING](data=f"message {i:02d}")
            writer.write(conns[i % 2], 10**9 + i * 1000, STORE.serialize_ros1(msg, STRING))
    return path


def _record_at(path: Path, index: int) -> int:
    """File position of the ``index``-th message record (log-time order)."""
    reader = internals.open_tolerant_bag1(path)
    try:
        entries = sorted(e for c in reader.connections
                         for e in internals.bag1_message_index(reader, c.id))
        _time, chunk_pos, offset = entries[index]
        datapos, _size, _decompress = internals.bag1_chunk_table(reader)[chunk_pos]
        return datapos + offset
    finally:
        reader.close()


def _header_fields(blob: bytearray, at: int) -> list[tuple[int, int]]:
    """``(position, length)`` of each field of the record header at ``at`` (length-prefixed)."""
    (size,) = struct.unpack_from("<I", blob, at)
    fields, pos = [], at + 4
    while pos < at + 4 + size:
        (length,) = struct.unpack_from("<I", blob, pos)
        fields.append((pos, 4 + length))
        pos += 4 + length
    return fields


def _outcome(messages) -> tuple[list[tuple[int, bytes]], str | None]:
    """The messages until the first error, and that error's type and text."""
    got = []
    try:
        for conn, raw in messages:
            got.append((conn, bytes(raw)))
    except Exception as err:  # rosbags' own: compared with gridmap's
        return got, f"{type(err).__name__}: {err}"
    return got, None


def _both(path: Path) -> tuple[tuple[list, str | None], tuple[list, str | None]]:
    """(rosbags', gridmap's) outcome of reading every message of the bag."""
    reader = internals.open_tolerant_bag1(path)
    try:
        expected = _outcome((c.id, raw) for c, _t, raw in reader.messages())
        mine = _outcome(ros1_chunks.bag1_messages(reader, [c.id for c in reader.connections]))
    finally:
        reader.close()
    return expected, mine


def test_a_record_with_its_header_fields_reordered_reads_as_rosbags(tmp_path: Path) -> None:
    """Mid-chunk, a header whose fields come in another order: rosbags' code reads it."""
    path = _bag(tmp_path / "reordered.bag")
    at = _record_at(path, 5)
    blob = bytearray(path.read_bytes())
    fields = _header_fields(blob, at)
    start, end = fields[0][0], fields[-1][0] + fields[-1][1]
    blob[start:end] = b"".join(bytes(blob[p:p + n]) for p, n in reversed(fields))
    path.write_bytes(bytes(blob))
    expected, mine = _both(path)
    assert expected[1] is None and len(expected[0]) == COUNT
    assert mine == expected
    assert mine[0][5] == (1, b"\x0a\x00\x00\x00message 05")  # std_msgs/String on /b


def test_a_record_whose_time_differs_from_its_index_fails_where_rosbags_does(
        tmp_path: Path) -> None:
    """Mid-chunk, a record whose header time is not its index entry's: rosbags' error."""
    path = _bag(tmp_path / "time.bag")
    at = _record_at(path, 7)
    blob = bytearray(path.read_bytes())
    for pos, _length in _header_fields(blob, at):
        if bytes(blob[pos + 4:pos + 9]) == b"time=":
            sec, nsec = struct.unpack_from("<II", blob, pos + 9)
            struct.pack_into("<II", blob, pos + 9, sec, nsec + 1)
    path.write_bytes(bytes(blob))
    expected, mine = _both(path)
    assert expected[1] is not None and len(expected[0]) == 7
    assert mine == expected


@pytest.mark.parametrize("index", [0, 6, COUNT - 1])
def test_a_record_that_is_not_a_message_fails_where_rosbags_does(tmp_path: Path,
                                                                  index: int) -> None:
    """A message record's op turned into a chunk-info op (not a message, not a connection)."""
    path = _bag(tmp_path / "op.bag")
    at = _record_at(path, index)
    blob = bytearray(path.read_bytes())
    for pos, _length in _header_fields(blob, at):
        if bytes(blob[pos + 4:pos + 7]) == b"op=":
            blob[pos + 7] = 6
    path.write_bytes(bytes(blob))
    expected, mine = _both(path)
    assert expected[1] is not None and "Expected to find message data" in expected[1]
    assert len(expected[0]) == index
    assert mine == expected


def test_a_record_with_a_field_renamed_fails_where_rosbags_does(tmp_path: Path) -> None:
    """Mid-chunk, ``conn=`` spelled ``cony=`` (every byte where it was): rosbags' error."""
    path = _bag(tmp_path / "renamed.bag")
    at = _record_at(path, 4)
    blob = bytearray(path.read_bytes())
    for pos, _length in _header_fields(blob, at):
        if bytes(blob[pos + 4:pos + 9]) == b"conn=":
            blob[pos + 7] = ord("y")
    path.write_bytes(bytes(blob))
    expected, mine = _both(path)
    assert expected[1] is not None and len(expected[0]) == 4
    assert mine == expected


def test_the_index_arrays_hold_rosbags_index(tmp_path: Path) -> None:
    """The tolerant reader's arrays, stably sorted, are rosbags' merged index entries."""
    import heapq

    from rosbags.rosbag1 import Reader

    path = tmp_path / "overlap.bag"
    writer = Writer1(path)
    writer.chunk_threshold = 200
    with writer:
        conns = [writer.add_connection(topic, STRING, typestore=STORE) for topic in "abc"]
        for i in range(40):  # log times repeat and go back: chunks overlap, ties across topics
            msg = STORE.types[STRING](data="x" * (i % 7))
            writer.write(conns[i % 3], 10**9 + (i * 7919) % 13 * 1000,
                         STORE.serialize_ros1(msg, STRING))
    with Reader(path) as plain:
        ids = [c.id for c in plain.connections]
        expected = [tuple(e) for e in heapq.merge(*(plain.indexes[c] for c in ids))]
        from_plain = internals.bag1_index_arrays(plain, ids)
    tolerant = internals.open_tolerant_bag1(path)
    try:
        arrays = internals.bag1_index_arrays(tolerant, ids)
    finally:
        tolerant.close()
    for flat in (arrays, from_plain):
        ordered = flat[np.argsort(flat[:, 0], kind="stable")]
        assert [tuple(row) for row in ordered.tolist()] == expected
    assert len(expected) == 40 and len({t for t, _p, _o in expected}) == 13
