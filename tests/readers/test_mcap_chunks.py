"""gridmap's chunk-index read of MCAP files gives mcap's own messages, in mcap's own order."""

from __future__ import annotations

import tempfile
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mcap.reader import SeekingReader
from mcap.writer import CompressionType, Writer

from gridmap_cli.readers.mcap_chunks import indexed_messages

TOPICS = ("/a", "/b", "/c")


def write(path: Path, messages: list[tuple[int, int]], compression: CompressionType,
          chunk_size: int) -> Path:
    """``(channel number, log time)`` in file order; each message's data names it uniquely."""
    with path.open("wb") as stream:
        writer = Writer(stream, chunk_size=chunk_size, compression=compression)
        writer.start(profile="", library="test")
        channels = [writer.register_channel(t, "json", 0) for t in TOPICS]
        for i, (channel, log_time) in enumerate(messages):
            writer.add_message(channels[channel], log_time, b'{"i": %d}' % i, log_time)
        writer.finish()
    return path


def both(path: Path, topics: set[str], window: tuple[int, int] | None):
    """(mcap's, gridmap's) ``(topic, data)`` lists of the same read."""
    with path.open("rb") as stream:
        summary = SeekingReader(stream).get_summary()
        assert summary is not None
        start, end = window or (None, None)
        theirs = [(c.topic, m.data) for _s, c, m in SeekingReader(stream).iter_messages(
            topics=sorted(topics), starting_at=start, ending_before=end, log_time_order=True)]
        ids = [c.id for c in summary.channels.values() if c.topic in topics]
        ours = [(summary.channels[c].topic, data)
                for c, data in indexed_messages(stream, summary, ids, window)]
    return theirs, ours


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    messages=st.lists(st.tuples(st.integers(0, 2), st.integers(0, 40)), min_size=0,
                      max_size=80),
    compression=st.sampled_from([CompressionType.ZSTD, CompressionType.LZ4,
                                 CompressionType.NONE]),
    chunk_size=st.sampled_from([64, 200, 1 << 20]),
    topics=st.sets(st.sampled_from(TOPICS), min_size=1),
    window=st.none() | st.tuples(st.integers(0, 40), st.integers(0, 10)).map(
        lambda w: (w[0], w[0] + w[1])),
)
def test_the_same_messages_in_the_same_order_as_mcap(messages, compression, chunk_size, topics,
                                                     window) -> None:
    """Times out of order, equal times, overlapping chunks, windows: as mcap's queue."""
    with tempfile.TemporaryDirectory() as tmp:
        path = write(Path(tmp) / "m.mcap", messages, compression, chunk_size)
        theirs, ours = both(path, topics, window)
    assert ours == theirs
    expected = sorted(
        (t, i) for i, (c, t) in enumerate(messages) if TOPICS[c] in topics
        and (window is None or window[0] <= t < window[1])
    )
    # from first principles: by log time, equal times in file order (chunks are in file
    # order and so are the messages inside each)
    assert [data for _topic, data in ours] == [b'{"i": %d}' % i for _t, i in expected]


def test_a_damaged_chunk_raises_mcap_s_own_error_after_the_earlier_messages(
        tmp_path: Path) -> None:
    path = write(tmp_path / "m.mcap", [(0, t) for t in range(60)], CompressionType.ZSTD, 200)
    with path.open("rb") as stream:
        summary = SeekingReader(stream).get_summary()
    assert summary is not None and len(summary.chunk_indexes) >= 3
    data = bytearray(path.read_bytes())
    # the third chunk's uncompressed CRC (opcode, length, start, end, size, then the CRC)
    data[summary.chunk_indexes[2].chunk_start_offset + 1 + 8 * 4] ^= 0x5A
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    got = []
    with bad.open("rb") as stream, pytest.raises(ValueError, match="crc validation failed"):
        for _channel, message in indexed_messages(stream, summary, list(summary.channels),
                                                  None):
            got.append(message)
    first_bad = summary.chunk_indexes[2].message_start_time
    assert got == [b'{"i": %d}' % i for i in range(first_bad)]
