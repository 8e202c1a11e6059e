"""The rosbags and mcap internals gridmap relies on still exist and behave.

Every name here is one ``gridmap_cli/readers/dependency_internals.py`` uses past the
libraries' public API. When one of these tests fails after an upgrade, the message names
the pin in pyproject.toml to revisit: adapt the module to the new version (or keep the pin
below it) before widening the pin.
"""

from __future__ import annotations

import importlib.metadata
import inspect
import os
import struct
from pathlib import Path

import pytest
from mcap.writer import CompressionType, Writer
from rosbags.rosbag1 import Writer as Writer1
from rosbags.typesys import Stores, get_typestore

from gridmap_cli.readers import dependency_internals as internals

VERIFIED = {"rosbags": "0.11.9", "mcap": "1.6.0"}
ROS1 = get_typestore(Stores.ROS1_NOETIC)


def revisit(library: str, what: str) -> str:
    version = importlib.metadata.version(library)
    return (
        f"{library} {version}: {what}. gridmap_cli/readers/dependency_internals.py relies on "
        f"it: revisit the {library} pin in pyproject.toml (verified with {VERIFIED[library]})"
    )


# -- rosbags ----------------------------------------------------------------------------------


def write_bag(path: Path, n: int = 5) -> Path:
    writer = Writer1(path)
    writer.set_compression(Writer1.CompressionFormat.BZ2)
    msgtype = "std_msgs/msg/String"
    with writer:
        conn = writer.add_connection("/chatter", msgtype, typestore=ROS1)
        for i in range(n):
            msg = ROS1.types[msgtype](data=f"message {i}")
            writer.write(conn, 1_000_000_000 + i, ROS1.serialize_ros1(msg, msgtype))
    return path


def index_data_offsets(data: bytes) -> list[int]:
    """Byte offsets of each IDXDATA record's declared data length (after its 47-byte header:
    fields ver, conn, count, op=0x04)."""
    offsets = []
    start = data.find(b"op=\x04")
    while start >= 0:
        for begin in range(max(0, start - 47), start):
            if data[begin : begin + 4] == struct.pack("<I", 47) and start < begin + 51:
                offsets.append(begin + 51)
                break
        start = data.find(b"op=\x04", start + 1)
    return offsets


def test_rosbag1_private_names_exist() -> None:
    import rosbags.rosbag1.reader as reader

    for name in ("Header", "IndexData", "Reader", "ReaderError", "RecordType", "read_bytes",
                 "read_uint32"):
        assert hasattr(reader, name), revisit("rosbags", f"rosbag1.reader.{name} is gone")
    assert hasattr(reader.RecordType, "IDXDATA"), revisit("rosbags", "RecordType.IDXDATA is gone")
    params = list(inspect.signature(reader.Reader.read_index_data).parameters)
    assert params == ["self", "pos", "indexes"], revisit(
        "rosbags", f"Reader.read_index_data takes {params}, not (self, pos, indexes)"
    )
    assert "decompressor" in reader.Chunk._fields and hasattr(reader.Chunk, "_replace"), revisit(
        "rosbags", "rosbag1.reader.Chunk is no longer a NamedTuple with a decompressor"
    )


def test_tolerant_reader_reads_a_bag(tmp_path: Path) -> None:
    path = write_bag(tmp_path / "run.bag")
    reader = internals.open_tolerant_bag1(path)
    try:
        assert reader.index_notes == []
        assert all(callable(c.decompressor) for c in reader.chunks.values()), revisit(
            "rosbags", "Reader.chunks no longer maps positions to Chunk records"
        )
        texts = [ROS1.deserialize_ros1(raw, c.msgtype).data for c, _t, raw in reader.messages()]
    finally:
        reader.close()
    assert texts == [f"message {i}" for i in range(5)], revisit(
        "rosbags", "the ROS 1 reader subclass no longer reads a bag"
    )


def test_rosbag1_index_chunks_and_records_for_gridmaps_own_walk(tmp_path: Path) -> None:
    """What ros1_chunks takes from an open reader: index entries, chunk table, file, records."""
    path = write_bag(tmp_path / "run.bag")
    reader = internals.open_tolerant_bag1(path)
    try:
        (conn,) = reader.connections
        entries = internals.bag1_message_index(reader, conn.id)
        table = internals.bag1_chunk_table(reader)
        fileno = internals.bag1_fileno(reader)
        times = [time for time, _pos, _offset in entries]
        assert times == [1_000_000_000 + i for i in range(5)], revisit(
            "rosbags", "Reader.indexes no longer holds (time, chunk_pos, offset) entries")
        texts = []
        for time, chunk_pos, offset in entries:
            datapos, datasize, decompress = table[chunk_pos]
            chunk = decompress(os.pread(fileno, datasize, datapos))
            conn_id, data = internals.bag1_read_record(chunk, offset, time)
            assert conn_id == conn.id
            texts.append(ROS1.deserialize_ros1(data, conn.msgtype).data)
        assert texts == [f"message {i}" for i in range(5)], revisit(
            "rosbags", "Reader.chunks or the message record layout changed")
        with pytest.raises(AssertionError):  # the record's time is not the index's
            internals.bag1_read_record(chunk, offset, time + 1)
        assert "Got only 3 of requested 4 bytes" in str(
            internals.bag1_reader_error("Got only 3 of requested 4 bytes."))
    finally:
        reader.close()


def test_tolerant_reader_trusts_the_entry_count(tmp_path: Path) -> None:
    path = write_bag(tmp_path / "run.bag")
    data = bytearray(path.read_bytes())
    (offset,) = index_data_offsets(bytes(data))
    (declared,) = struct.unpack_from("<I", data, offset)
    assert declared == 5 * 12  # the record this test is about
    struct.pack_into("<I", data, offset, declared + 12)
    bad = tmp_path / "bad-index.bag"
    bad.write_bytes(bytes(data))
    reader = internals.open_tolerant_bag1(bad)
    try:
        count = sum(1 for _ in reader.messages())
        notes = list(reader.index_notes)
    finally:
        reader.close()
    assert count == 5, revisit("rosbags", "the overridden read_index_data no longer reads")
    assert len(notes) == 1 and "declares 72 bytes for 5 entries (expected 60)" in notes[0]


def test_open_errors_are_told_apart_by_their_text(tmp_path: Path) -> None:
    path = write_bag(tmp_path / "run.bag")
    data = path.read_bytes()
    cut = tmp_path / "cut.bag"
    cut.write_bytes(data[: len(data) - 40])
    with pytest.raises(Exception) as truncated:
        internals.open_tolerant_bag1(cut)
    assert internals.bag1_open_problem(truncated.value) == "truncated", revisit(
        "rosbags", f"a truncated bag now fails with {truncated.value!r}"
    )
    at = data.find(b"index_pos=") + len(b"index_pos=")
    unindexed = tmp_path / "unindexed.bag"
    unindexed.write_bytes(data[:at] + bytes(8) + data[at + 8 :])
    with pytest.raises(Exception) as no_index:
        internals.open_tolerant_bag1(unindexed)
    assert internals.bag1_open_problem(no_index.value) == "unindexed", revisit(
        "rosbags", f"a bag without index now fails with {no_index.value!r}"
    )
    assert internals.bag1_open_problem(ValueError("something else")) is None


# -- mcap -------------------------------------------------------------------------------------


def write_mcap(path: Path) -> Path:
    with path.open("wb") as stream:
        writer = Writer(stream, compression=CompressionType.NONE)
        writer.start(profile="", library="test")
        schema = writer.register_schema("s", "jsonschema", b"{}")
        channel = writer.register_channel("/t", "json", schema)
        for i in range(3):
            writer.add_message(channel, 10 + i, b'{"i": %d}' % i, 10 + i)
        writer.finish()
    return path


def corrupt_chunk_crc(path: Path) -> Path:
    from mcap.reader import SeekingReader

    with path.open("rb") as stream:
        (index,) = SeekingReader(stream).get_summary().chunk_indexes
    data = bytearray(path.read_bytes())
    # opcode, record length, message start and end time, uncompressed size: then the CRC
    crc_at = index.chunk_start_offset + 1 + 8 + 8 + 8 + 8
    data[crc_at] ^= 0xFF
    bad = path.with_name("bad-crc.mcap")
    bad.write_bytes(bytes(data))
    return bad


def test_breakup_chunk_checks_the_crc(tmp_path: Path) -> None:
    from mcap.records import Chunk, Message
    from mcap.stream_reader import StreamReader, breakup_chunk

    assert "validate_crc" in inspect.signature(breakup_chunk).parameters, revisit(
        "mcap", "stream_reader.breakup_chunk lost its validate_crc parameter"
    )
    for path, crc_ok in ((write_mcap(tmp_path / "ok.mcap"), True),
                         (corrupt_chunk_crc(tmp_path / "ok.mcap"), False)):
        with path.open("rb") as stream:
            chunks = [r for r in StreamReader(stream, emit_chunks=True).records
                      if isinstance(r, Chunk)]
        assert len(chunks) == 1
        if crc_ok:
            records = internals.chunk_records(chunks[0])
            assert [r.data for r in records if isinstance(r, Message)] == [
                b'{"i": 0}', b'{"i": 1}', b'{"i": 2}'
            ], revisit("mcap", "breakup_chunk no longer returns a chunk's records")
        else:
            with pytest.raises(ValueError, match="crc"):
                internals.chunk_records(chunks[0])


def test_chunk_read_reads_the_chunk_an_index_points_to(tmp_path: Path) -> None:
    from mcap.data_stream import ReadDataStream
    from mcap.reader import SeekingReader
    from mcap.records import Chunk

    assert hasattr(Chunk, "read") and callable(ReadDataStream), revisit(
        "mcap", "records.Chunk.read or data_stream.ReadDataStream is gone")
    path = write_mcap(tmp_path / "ok.mcap")
    with path.open("rb") as stream:
        summary = SeekingReader(stream).get_summary()
        assert summary is not None
        (index,) = summary.chunk_indexes
        chunk = internals.read_chunk(stream, index)
    assert isinstance(chunk, Chunk), revisit("mcap", "Chunk.read no longer returns a Chunk")
    assert (chunk.message_start_time, chunk.message_end_time) == (10, 12)
    assert chunk.compression == "" and chunk.uncompressed_size == len(chunk.data)
    assert b'{"i": 1}' in chunk.data
