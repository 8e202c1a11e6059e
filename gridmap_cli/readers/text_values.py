"""Values shared by the text-log readers: exact decimal timestamps and the unit options."""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO

from gridmap_cli.core.records import Scan
from gridmap_cli.errors import InputError, ParameterError
from gridmap_cli.readers.base import (
    LogInfo,
    LogReader,
    ReaderBase,
    ReadOptions,
    ReadStats,
    TopicInfo,
)


def check_units(options: ReadOptions) -> tuple[float, float]:
    """Return ``(angle_factor, range_divisor)``: radians = value * factor, m = value / divisor.

    Raises:
        ParameterError: an unknown unit name.
    """
    if options.angle_unit not in ("rad", "deg"):
        raise ParameterError(f"unknown angle unit {options.angle_unit!r}; use 'rad' or 'deg'")
    if options.range_unit not in ("m", "mm"):
        raise ParameterError(f"unknown range unit {options.range_unit!r}; use 'm' or 'mm'")
    return (
        math.pi / 180.0 if options.angle_unit == "deg" else 1.0,
        1000.0 if options.range_unit == "mm" else 1.0,
    )


def describe_by_reading(reader: LogReader, notes: list[str], unit: str) -> LogInfo:
    """``describe()`` of a text log: one streaming pass counting scans, beams, time span.

    The pass keeps its own statistics (the reader's are restored after it); its bad-record
    count and warnings become notes. ``notes`` come first; ``unit`` names a bad record.
    """
    saved = reader.stats
    reader.stats = ReadStats()
    count = beams = 0
    start: int | None = None
    end: int | None = None
    try:
        for scan in reader.events():
            if not isinstance(scan, Scan):
                continue
            count += 1
            beams += len(scan.ranges)
            start = scan.stamp_ns if start is None else min(start, scan.stamp_ns)
            end = scan.stamp_ns if end is None else max(end, scan.stamp_ns)
        stats = reader.stats
    finally:
        reader.stats = saved
    notes = [f"{count} scans, {beams} beams", *notes]
    if stats.skipped_bad:
        notes.append(f"{stats.skipped_bad} bad {unit} skipped")
    notes.extend(stats.warnings)
    return LogInfo(
        path=reader.path,
        format=reader.format_name,
        topics=[TopicInfo(name="", msgtype="scan", count=count)],
        start_ns=start,
        end_ns=end,
        pose_source="inline",
        notes=notes,
    )


class TextReaderBase(ReaderBase):
    """A text-log reader: every pass opens its own stream; ``close`` ends those left open.

    ``opener`` opens the file as text (a module-level function, so tests can spy on it).
    """

    path: Path

    def __init__(self, opener: Callable[[Path], IO[str]]) -> None:
        self._opener = opener
        self._streams: list[IO[str]] = []

    def close(self) -> None:
        """Close the streams that events() or describe() left open."""
        for stream in self._streams:
            stream.close()
        self._streams.clear()

    def _open(self) -> IO[str]:
        try:
            return self._opener(self.path)
        except OSError as err:
            raise InputError(f"{self.path}: cannot read: {err.strerror or err}") from err

    @contextmanager
    def _pass(self) -> Iterator[IO[str]]:
        """A stream for one pass over the file, closed when the pass ends or is abandoned."""
        stream = self._open()
        self._streams.append(stream)
        try:
            yield stream
        finally:
            stream.close()
            if stream in self._streams:
                self._streams.remove(stream)
