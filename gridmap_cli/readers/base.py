"""The one small interface every log reader implements, and the options they share.

A reader is a context manager over one log (a file, or a rosbag2 directory). Its
:meth:`LogReader.events` yields :data:`~gridmap_cli.core.records.LogEvent` items in log
order (time order for bags and MCAP, file order for text logs), streaming: it never holds
more than a record or a chunk in memory. :meth:`LogReader.describe` tells what the log
holds without decoding every message, for ``gridmap info LOG``.

Errors: a reader wraps every foreign error (``csv.Error``, ``json.JSONDecodeError``,
rosbags' ``ReaderError``, ``McapError``, ``OSError``...) once, here at the edge, into an
:class:`~gridmap_cli.errors.InputError` whose message names the file and the line or
record: ``"run.csv: line 12: expected 6 columns (timestamp,x,y,theta,angle,distance), got 4"``.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING, ClassVar, Protocol

if TYPE_CHECKING:
    from typing_extensions import Self

from gridmap_cli.core.records import LogEvent
from gridmap_cli.errors import InputError


@dataclass(frozen=True)
class ReadOptions:
    """What a user told gridmap about how to read a log; each reader uses the fields it needs.

    Where the poses come from is not here: the build plans it per log
    (:class:`ReadPlan`, given to :meth:`LogReader.events`).

    Attributes:
        angle_unit: ``"rad"`` or ``"deg"``, for text logs whose angles carry no unit.
        range_unit: ``"m"`` or ``"mm"``, for text logs whose ranges carry no unit.
        scan_topics: topics to read scans from (empty: the reader picks the only one, or
            fails listing them all).
        carmen_angles: beam-angle convention for CARMEN FLASER lines (see carmen_log).
        skip_bad: count and skip malformed records instead of stopping at the first one.
        log_window_ns: read only the messages whose log (receive) time is in
            ``[start, stop)``, plus every static transform of the log (``/tf_static``
            holds for all times); None reads everything. Bags and indexed MCAP seek to
            it; other readers ignore it (a parallel build's time windows, see
            :mod:`gridmap_cli.mapping.parts`).
    """

    angle_unit: str = "rad"
    range_unit: str = "m"
    scan_topics: tuple[str, ...] = ()
    carmen_angles: str = "carmen"
    skip_bad: bool = False
    log_window_ns: tuple[int, int] | None = None


@dataclass(frozen=True)
class ReadPlan:
    """The pose messages a read decodes, as the build planned them for this log.

    :func:`~gridmap_cli.mapping.planning.plan_log` decides them from :meth:`LogReader.describe`
    and hands them to :meth:`LogReader.events`; a reader skips decoding what the pose source
    does not use (no odometry for a TF build).

    Attributes:
        pose_source: ``"auto"`` (not planned: odometry too, when the log has one topic of
            it), ``"inline"``, ``"tf"``, ``"odom"``, ``"trajectory"`` or ``"fixed"``.
        odom_topic: the odometry / pose topic to read (None: the log's only one, when the
            source may use it).
    """

    pose_source: str = "auto"
    odom_topic: str | None = None


@dataclass
class TopicInfo:
    """One topic or channel of a container log."""

    name: str
    msgtype: str
    count: int


@dataclass
class LogInfo:
    """What a log holds, as :meth:`LogReader.describe` reports it (cheap: from indexes).

    ``frames`` is for people (``"base_link -> laser (static)"``); ``tf_edges`` holds the
    same edges as ``(parent, child, static)`` for code. ``pose_topics`` lists the
    odometry/pose topics, the one the reader would pick first; ``pose_sources_available``
    says in words where poses can come from (``"tf + odometry /odom"``).
    ``first_scan_frame`` is the ``frame_id`` of the first scan a read yields (container
    logs; None when not looked at or not found, and then ``first_scan_problem`` says why
    when a read would fail: the message of its error).
    """

    path: Path
    format: str
    topics: list[TopicInfo] = field(default_factory=list)
    start_ns: int | None = None
    end_ns: int | None = None
    frames: list[str] = field(default_factory=list)
    tf_edges: list[tuple[str, str, bool]] = field(default_factory=list)
    scan_topics: list[str] = field(default_factory=list)
    pose_topics: list[str] = field(default_factory=list)
    pose_sources_available: str = ""
    notes: list[str] = field(default_factory=list)
    first_scan_frame: str | None = None
    first_scan_problem: str = ""


@dataclass(frozen=True)
class ReadProgress:
    """How far :meth:`LogReader.events` has got, for a progress line.

    ``unit`` is ``"messages"`` (containers: ``total`` from the index, the messages the read
    will visit) or ``"bytes"`` (text logs: ``total`` is the file size, ``done`` the bytes
    consumed, compressed bytes for gzip). ``total`` is None when it cannot be known cheaply.
    """

    done: int
    total: int | None
    unit: str


@dataclass
class ReadStats:
    """Counts a reader keeps while streaming, for the build summary."""

    records: int = 0
    skipped_bad: int = 0
    warnings: list[str] = field(default_factory=list)


class LogReader(Protocol):
    """A log opened for reading; see the module docstring for the contract.

    Implementations take ``(path, options)`` in ``__init__`` and may read headers there
    (to fail early with a clear message), and decode records only in :meth:`describe`
    (a peek at the first messages, for planning) and :meth:`events`. The build calls
    :meth:`describe`, plans the read from it, then calls :meth:`events` with the plan.
    """

    format_name: ClassVar[str]
    path: Path
    options: ReadOptions
    read_stats: ReadStats

    def __enter__(self) -> LogReader: ...

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None: ...

    def events(self, plan: ReadPlan | None = None) -> Iterator[LogEvent]:
        """Yield the log's scans, transforms and pose samples in log order.

        ``plan`` says which pose messages to decode (None: ``ReadPlan()``).
        """
        ...

    def describe(self) -> LogInfo:
        """Return what the log holds (topics, time span, frames) without a full decode."""
        ...

    def progress(self) -> ReadProgress | None:
        """How far :meth:`events` has got (cheap: called between records), or None."""
        ...


class ReaderBase:
    """Plumbing shared by the readers: ``with`` closes, bad records raise or are counted."""

    options: ReadOptions
    read_stats: ReadStats
    NOTED_BAD_RECORDS = 5  # skipped records quoted in full in the warnings

    def skip_or_raise(self, err: InputError) -> None:
        """Raise ``err``, or with ``--skip-bad`` count it (quoting the first few)."""
        if not self.options.skip_bad:
            raise err
        self.read_stats.skipped_bad += 1
        if self.read_stats.skipped_bad <= self.NOTED_BAD_RECORDS:
            self.read_stats.warnings.append(f"skipped: {err}")

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def progress(self) -> ReadProgress | None:
        """How far :meth:`events` has got; readers that can tell override this."""
        return None

    def close(self) -> None:
        """Release the files the reader holds (this base holds none)."""
