"""A progress line on stderr for long commands, redrawn on a timer, only on a terminal.

The library reports where it is through callbacks (:meth:`ProgressLine.update` takes a
build's :class:`~gridmap_cli.mapping.settings.BuildStats`, :meth:`ProgressLine.read` a
reader's :class:`~gridmap_cli.readers.base.ReadProgress`); a background thread redraws the
line five times a second from the latest report, so the line keeps moving (elapsed time)
even while the library waits in one long step, and the library pays nothing for drawing.
"""

from __future__ import annotations

import shutil
import sys
import threading
import time
from types import TracebackType
from typing import TYPE_CHECKING, TextIO

if TYPE_CHECKING:  # for the annotations only: this module stays free of numpy
    from gridmap_cli.mapping.settings import BuildStats
    from gridmap_cli.readers.base import ReadProgress

REDRAW_SECONDS = 0.2
ETA_AFTER_SECONDS = 1.0  # a time left is shown once the rate has been measured this long


def describe_read(read: ReadProgress | None) -> str:
    """``45% (6021/13631 messages)``, ``12% (3.1/26.8 MB)``, or just what has been done."""
    if read is None:
        return ""
    if read.unit == "bytes":
        done, total, unit = f"{read.done / 1e6:.1f}", read.total and f"{read.total / 1e6:.1f}", "MB"
    else:
        done, total, unit = str(read.done), read.total and str(read.total), read.unit
    if not read.total:
        return f"{done} {unit}"
    return f"{min(100.0, 100.0 * read.done / read.total):.0f}% ({done}/{total} {unit})"


def seconds_left(read: ReadProgress | None, elapsed: float) -> float | None:
    """The time left at the rate so far (None until it can be told)."""
    if read is None or not read.total or read.done <= 0 or elapsed < ETA_AFTER_SECONDS:
        return None
    return max(0.0, elapsed * (read.total - read.done) / read.done)


class ProgressLine:
    """One self-redrawing status line, as a context manager; does nothing when disabled.

    Args:
        enabled: draw at all (callers pass "stderr is a terminal and not --quiet").
        stream: where to draw (default ``sys.stderr``).
    """

    def __init__(self, enabled: bool, stream: TextIO | None = None) -> None:
        self.enabled = enabled
        self.stream = stream if stream is not None else sys.stderr
        self.started = time.monotonic()
        self._stats: BuildStats | None = None
        self._read: ReadProgress | None = None
        self._stage = ""
        self._log_started = self.started
        self._log_key: tuple[str, int, str] | None = None
        self._shown = False
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def __enter__(self) -> ProgressLine:
        if self.enabled:
            self._thread = threading.Thread(target=self._run, name="gridmap-progress",
                                            daemon=True)
            self._thread.start()
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    # -- the callbacks ---------------------------------------------------------------

    def update(self, stats: BuildStats) -> None:
        """A build's statistics (``on_progress`` of ``build_map``)."""
        self._stats = stats

    def read(self, progress: ReadProgress | None) -> None:
        """A reader's progress (``on_progress`` of ``inspect_log``)."""
        self._read = progress

    def stage(self, text: str) -> None:
        """Show ``text`` (``writing map.*``) instead of the reading progress from now on."""
        self._stage = text

    def note(self, text: str) -> None:
        """Print ``text`` on a line of its own, also when the line is disabled (then plain)."""
        self.stream.write(("\r\033[K" if self._shown else "") + text + "\n")
        self.stream.flush()

    # -- drawing ---------------------------------------------------------------------

    def text(self, now: float | None = None) -> str:
        """The line as it would be drawn now."""
        now = time.monotonic() if now is None else now
        elapsed = f"{now - self.started:.1f} s"
        if self._stage:
            return f"  {self._stage}  {elapsed}"
        stats = self._stats
        read = stats.read if stats is not None else self._read
        parts = []
        if stats is not None and stats.log_name:
            key = (stats.log_name, stats.log_number, stats.phase)
            if key != self._log_key:  # a new log or pass: its time left counts from now
                if self._log_key is not None:
                    self._log_started = now
                self._log_key = key
            log = stats.log_name
            if stats.log_count > 1:
                log += f" ({stats.log_number}/{stats.log_count})"
            parts.append(log)
            if stats.phase:
                parts.append(stats.phase)
        parts.append(describe_read(read))
        if stats is not None:
            if stats.stage != "reading":
                parts.append(stats.stage)
            if stats.phase in ("", "map"):  # none are used while the poses are corrected
                parts.append(f"{stats.scans_used} scans used")
        parts.append(elapsed)
        left = seconds_left(read, now - self._log_started)
        if left is not None:
            parts.append(f"about {left:.0f} s left")
        return "  " + ", ".join(part for part in parts if part)

    def draw(self) -> None:
        """Redraw the line now (the timer thread calls this)."""
        width = shutil.get_terminal_size((80, 24)).columns - 1
        self.stream.write("\r\033[K" + self.text()[:width])
        self.stream.flush()
        self._shown = True

    def _run(self) -> None:
        while not self._stop.wait(REDRAW_SECONDS):
            self.draw()

    def close(self) -> None:
        """Stop redrawing and clear the line."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
            self._thread = None
        if self._shown:
            self.stream.write("\r\033[K")
            self.stream.flush()
            self._shown = False
