"""scan_filter's read-ahead: the reader runs ahead of the resolver by a bounded batch."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest

from gridmap_cli.core.records import LogEvent, PoseStamped, Scan, Transform3D
from gridmap_cli.errors import InputError
from gridmap_cli.mapping import planning
from gridmap_cli.mapping.planning import scan_filter
from gridmap_cli.mapping.settings import BuildStats, TimeWindow


def _events(count: int) -> list[LogEvent]:
    """Every third event a scan, the others pose samples, stamped 0, 1, 2, ..."""
    angles = np.zeros(2)
    still = Transform3D((0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0))
    out: list[LogEvent] = []
    for stamp in range(count):
        if stamp % 3 == 0:
            out.append(Scan(stamp, angles, np.ones(2), 0.0, 10.0, "laser", None, "/scan", ""))
        else:
            out.append(PoseStamped(stamp, "odom", "base", still, "/odom", ""))
    return out


def _recording(events: list[LogEvent], produced: list[int]) -> Iterator[LogEvent]:
    """``events``, noting in ``produced`` the stamp of each as it is read."""
    for event in events:
        produced.append(event.stamp_ns)
        yield event


def test_the_reader_runs_ahead_by_a_doubling_batch_up_to_read_ahead() -> None:
    produced: list[int] = []
    ahead = []
    stats = BuildStats()
    for event in scan_filter(_recording(_events(600), produced), stats):
        ahead.append(len(produced) - event.stamp_ns - 1)
    # batches of 1, 2, 4, ..., 128, 128, ...: the first event of a batch of n waits for
    # n - 1 more read after it; the first events pass at once
    assert ahead[:8] == [0, 1, 0, 3, 2, 1, 0, 7]
    assert max(ahead) == planning.READ_AHEAD - 1
    assert ahead[255] == 127 and ahead[383] == 127 and ahead[382] == 0
    assert stats.scans_read == 200


def test_a_reader_s_error_comes_after_the_events_read_before_it() -> None:
    events = _events(300)

    produced: list[int] = []

    def reader() -> Iterator[LogEvent]:
        for event in events[:200]:
            produced.append(event.stamp_ns)
            yield event
        raise InputError("damaged")

    got: list[LogEvent] = []
    seen_at: dict[int, int] = {}
    stats = BuildStats()
    with pytest.raises(InputError, match="damaged"):
        for event in scan_filter(reader(), stats):
            seen_at[event.stamp_ns] = len(produced)
            got.append(event)
    assert got == events[:200]
    # events 127-254 make one batch: the error was met reading it, its events came first
    assert seen_at[126] == 127 and seen_at[127] == seen_at[199] == 200
    assert stats.scans_read == 67


def test_a_time_window_reads_ahead_too_and_drops_the_scans_outside_it() -> None:
    produced: list[int] = []
    stats = BuildStats()
    ahead, got = [], []
    window = TimeWindow(start_ns=30, end_ns=300)  # absolute: stamps are 0, 1, 2, ...
    for event in scan_filter(_recording(_events(600), produced), stats, window, name="log"):
        ahead.append(len(produced) - event.stamp_ns - 1)
        got.append(event)
    # every pose passes (a scan near the edge may need one), scans only inside [30, 300)
    assert [e.stamp_ns for e in got if isinstance(e, Scan)] == list(range(30, 300, 3))
    assert sum(not isinstance(e, Scan) for e in got) == 400
    assert max(ahead) == planning.READ_AHEAD - 1
    assert stats.scans_read == 200
    assert stats.scan_spans["log"] == (0, 597)
