"""What the text-log readers (CSV, JSON, CARMEN) share beyond numbers: streams and describe.

A text log is read in passes (the header check, :meth:`events`, :meth:`describe`), each
with its own stream; :meth:`TextReaderBase.progress` reports the bytes the current pass
has consumed (compressed bytes for gzip) of the file's size.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO, ClassVar

from gridmap_cli.core.records import LogEvent, Scan
from gridmap_cli.errors import InputError
from gridmap_cli.readers.base import (
    LogInfo,
    ReaderBase,
    ReadPlan,
    ReadProgress,
    ReadStats,
    TopicInfo,
)


def skipped_notes(stats: ReadStats, unit: str) -> list[str]:
    """The notes on a describe pass's skipped records (``unit`` names one), and its warnings."""
    notes = [f"{stats.skipped_bad} bad {unit} skipped"] if stats.skipped_bad else []
    return notes + stats.warnings


def _byte_position(stream: IO[str]) -> Callable[[], int] | None:
    """A cheap ``tell`` of the file bytes beneath a text stream, or None when there are none.

    A text stream's ``buffer`` is the binary file; a gzip stream's buffer is the
    ``GzipFile``, whose ``fileobj`` is the compressed file beneath.
    """
    buffer = getattr(stream, "buffer", None)
    source = getattr(buffer, "fileobj", None) or buffer
    tell = getattr(source, "tell", None)
    return tell if callable(tell) else None


class TextReaderBase(ReaderBase):
    """A text-log reader: every pass opens its own stream; ``close`` ends those left open.

    ``opener`` opens the file as text (a module-level function, so tests can spy on it).
    """

    path: Path
    format_name: ClassVar[str]

    def __init__(self, opener: Callable[[Path], IO[str]]) -> None:
        self._opener = opener
        self._streams: list[IO[str]] = []
        try:
            self._size: int | None = os.stat(self.path).st_size
        except OSError:
            self._size = None  # _open() names the problem
        self._tell: Callable[[], int] | None = None
        self._done = 0

    def close(self) -> None:
        """Close the streams that events() or describe() left open."""
        for stream in self._streams:
            stream.close()
        self._streams.clear()

    def progress(self) -> ReadProgress | None:
        """Bytes of the file the current (or last) pass has consumed, of the file size."""
        if self._tell is not None:
            try:
                self._done = self._tell()
            except (OSError, ValueError):  # closed under us: keep the last figure
                self._tell = None
        return ReadProgress(done=self._done, total=self._size, unit="bytes")

    def events(self, plan: ReadPlan | None = None) -> Iterator[LogEvent]:
        """Yield the log's events (each text reader defines its own)."""
        raise NotImplementedError

    @contextmanager
    def _own_stats(self) -> Iterator[ReadStats]:
        """Statistics for a ``describe`` pass, kept apart from (and not added to) the reader's."""
        saved, self.read_stats = self.read_stats, ReadStats()
        try:
            yield self.read_stats
        finally:
            self.read_stats = saved

    def _describe_by_reading(self, notes: list[str], unit: str) -> LogInfo:
        """``describe()`` of a text log: one streaming pass counting scans, beams, time span.

        The pass's bad-record count and warnings become notes, after ``notes``.
        """
        count = beams = 0
        start: int | None = None
        end: int | None = None
        with self._own_stats() as stats:
            for scan in self.events():
                if not isinstance(scan, Scan):
                    continue
                count += 1
                beams += len(scan.ranges)
                start = scan.stamp_ns if start is None else min(start, scan.stamp_ns)
                end = scan.stamp_ns if end is None else max(end, scan.stamp_ns)
        return LogInfo(
            path=self.path,
            format=self.format_name,
            topics=[TopicInfo(name="", msgtype="scan", count=count)],
            start_ns=start,
            end_ns=end,
            pose_sources_available="inline",
            notes=[f"{count} scans, {beams} beams", *notes, *skipped_notes(stats, unit)],
        )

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
        self._tell, self._done = _byte_position(stream), 0
        try:
            yield stream
            self.progress()  # the pass ended: done stays where the stream stopped (EOF)
        finally:
            self._tell = None
            stream.close()
            if stream in self._streams:
                self._streams.remove(stream)
