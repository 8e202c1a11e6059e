"""How to read each log of a build: the pose source, and the scans that pass the window.

:func:`plan_log` looks at an open log's description (:meth:`~LogReader.describe`: its
index, TF edges and first scan's frame) before any of its events is read, and makes a
:class:`LogPlan`: the pose source the user asked for or the best the log offers, what the
reader decodes for it, and how to make the pose resolver. :func:`scan_filter` counts the
scans as they stream and drops those outside the time window; :func:`reporting` tells a
callback how far the reader has got.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING

from gridmap_cli.errors import InputError, ParameterError, PoseError
from gridmap_cli.mapping.settings import BuildStats, PoseSettings, TimeWindow
from gridmap_cli.readers.base import LogReader, ReadOptions, ReadPlan, ReadProgress
from gridmap_cli.readers.foxglove_messages import SCAN_ORIGIN_TAG
from gridmap_cli.readers.registry import FORMATS

if TYPE_CHECKING:
    from gridmap_cli.core.pose_resolver import PoseResolver, TrajectorySample
    from gridmap_cli.core.records import LogEvent


REPORT_EVERY = 256
"""Events between two progress reports (a report asks the reader how far it has got)."""


def reporting(
    events: Iterator[LogEvent], reader: LogReader,
    report: Callable[[ReadProgress | None], None],
) -> Iterator[LogEvent]:
    """Pass events through, telling ``report`` the reader's progress now and then."""
    report(reader.progress())
    for count, event in enumerate(events, start=1):
        if count % REPORT_EVERY == 0:
            report(reader.progress())
        yield event
    report(reader.progress())


def scan_filter(
    events: Iterator[LogEvent], stats: BuildStats, window: TimeWindow | None = None,
    name: str = "",
) -> Iterator[LogEvent]:
    """Pass events through, counting the scans read and dropping those outside ``window``.

    Poses and transforms always pass: a scan just inside the window may need a pose
    sample from just outside it. With a ``name``, ``stats.scan_spans[name]`` records the
    first and last scan stamp, relative to the first when the window is.
    """
    from gridmap_cli.core.records import Scan

    window = window or TimeWindow()
    if window.start_ns is None and window.end_ns is None:
        for batch in _read_ahead(events):
            stats.scans_read += sum(isinstance(event, Scan) for event in batch)
            yield from batch
        return
    offset: int | None = None if window.relative else 0
    first = last = None
    for event in itertools.chain.from_iterable(_read_ahead(events)):
        if isinstance(event, Scan):
            stats.scans_read += 1
            if offset is None:
                offset = event.stamp_ns
            stamp = event.stamp_ns - offset
            first = stamp if first is None else min(first, stamp)
            last = stamp if last is None else max(last, stamp)
            if name:
                stats.scan_spans[name] = (first, last)
            if (window.start_ns is not None and stamp < window.start_ns) or (
                window.end_ns is not None and stamp >= window.end_ns
            ):
                stats.skip("outside_time_window")
                continue
        yield event


READ_AHEAD = 128
"""Events :func:`scan_filter` takes from the reader at a time before passing them on."""


def _read_ahead(events: Iterable[LogEvent]) -> Iterator[list[LogEvent]]:
    """``events`` in batches of at most :data:`READ_AHEAD`, in their order.

    The reader runs ahead of the consumer (the pose resolver) by at most that many, so
    each runs its own code a hundred events at a time instead of the two (and the
    reader's chain of generators) taking turns event by event. On the fleet's logs D
    (read, poses, batching) takes 10-15 % less CPU with it (issue 16; 64-512 all do, 128
    best; see benchmarks/README.md). An error of the reader reaches the consumer after
    the events read before it, as it did; the reader's own counts (progress, bad
    records) are ahead by as many. The first batches are of 1, 2, 4, ... events up to
    :data:`READ_AHEAD`: a log's first scans stream out as early as they did.
    """
    ahead: list[LogEvent] = []
    append = ahead.append
    size = 1
    try:
        for event in events:
            append(event)
            if len(ahead) == size:
                yield ahead
                ahead = []
                append = ahead.append
                size = min(2 * size, READ_AHEAD)
    except Exception:
        yield ahead
        raise
    if ahead:
        yield ahead


class TrajectoryFile:
    """A trajectory file's samples, read anew on each pass (a plan may be read twice).

    The format is told when it is made, so a file that is not a trajectory is refused
    before the log is read.

    Raises:
        InputError: the file is not a TUM or gridmap trajectory, or cannot be read.
    """

    def __init__(self, path: Path) -> None:
        from gridmap_cli.trajectories import read_trajectory

        self.path = path
        read_trajectory(path)  # tells the format now; the samples are read when iterated

    def __iter__(self) -> Iterator[TrajectorySample]:
        from gridmap_cli.trajectories import read_trajectory

        return read_trajectory(self.path)


def check_trajectories(poses: PoseSettings, log_count: int) -> str | None:
    """Refuse trajectory files that would pose the logs of a build wrongly, before reading.

    Per-log trajectories must be one per log. One file for several logs must be one run
    (stamps never going back): a corrected build's ``PREFIX.trajectory.csv`` of robots
    recorded at the same time holds their runs one after the other, and each log would be
    posed from the first run at its stamps, a wrong map with no error. One log may take
    such a file (the first robot's log rebuilt from it), with the warning returned: it is
    posed from the first run, right only if it is the first robot's.

    Returns:
        The warning for one log posed from a file of several runs, else None.

    Raises:
        ParameterError: the count is wrong, or the one file's stamps go back for several
            logs (the message names the file and line and says to pass one
            ``--trajectory`` per log).
        InputError: the file is not a trajectory, or cannot be read.
    """
    from gridmap_cli.trajectories import first_step_back

    poses.check_log_count(log_count)
    if poses.trajectory is None:
        return None
    step = first_step_back(poses.trajectory)
    if step is None:
        return None
    line, stamp, previous = step
    where = f"{poses.trajectory}: line {line}: time goes back ({stamp} ns after {previous} ns)"
    if log_count == 1:
        return (f"{where}: several runs one after the other; the log is posed from the "
                "first run at its stamps (another robot's log needs its own "
                "PREFIX.<log stem>.trajectory.csv)")
    raise ParameterError(
        f"{where}: several runs one after the other (robots recorded at the same time) "
        f"cannot pose {log_count} logs from one file; pass one --trajectory per log, "
        "in the order of the logs (a corrected build's PREFIX.<log stem>.trajectory.csv)")


@dataclass(frozen=True)
class LogPlan:
    """How one log is read, decided before its events are: the pose source and its inputs.

    :func:`plan_log` makes it from the reader's :meth:`~LogReader.describe`;
    :attr:`read` goes to :meth:`~LogReader.events`, :meth:`resolver` makes the pose
    resolver for that stream. A plan is plain data: a second pass over the same log (pose
    correction: the corrected trajectory as the poses, see :meth:`with_trajectory`) is
    another plan.

    Attributes:
        source: the pose source (one of :data:`~gridmap_cli.core.pose_resolver.SOURCES`).
        fixed_frame: ``tf``: the frame the map is built in (None: ``map``, else ``odom``).
        odom_topic: ``odom``: the topic of the pose samples (None: the first seen).
        trajectory: ``trajectory``: the time-sorted ``(stamp_ns, pose)`` samples, which
            each pass iterates from the start (a list, or a :class:`TrajectoryFile`).
        log_edges: the TF edges the log's index lists, ``(parent, child, static)``.
        note: how the source was chosen, for the summary ('' when it says nothing new).
        poses: the user's pose settings (base frame, fixed pose, sensor offset, gap).
    """

    source: str
    poses: PoseSettings
    fixed_frame: str | None = None
    odom_topic: str | None = None
    trajectory: Iterable[TrajectorySample] | None = None
    log_edges: tuple[tuple[str, str, bool], ...] = ()
    note: str = ""

    @property
    def read(self) -> ReadPlan:
        """What the reader decodes for these poses (no odometry for a TF build)."""
        return ReadPlan(pose_source=self.source, odom_topic=self.odom_topic)

    def resolver(self) -> PoseResolver:
        """A new pose resolver for one pass over the log's events."""
        from gridmap_cli.core.pose_sources import pose_resolver

        return pose_resolver(
            self.source,
            fixed_frame=self.fixed_frame,
            base_frame=self.poses.base_frame,
            odom_topic=self.odom_topic,
            trajectory=self.trajectory,
            fixed_pose=self.poses.fixed_pose,
            sensor_offset=self.poses.sensor_offset,
            max_gap_ns=round(self.poses.max_gap_s * 1e9),
            log_edges=self.log_edges,
        )

    def with_trajectory(self, trajectory: Sequence[TrajectorySample]) -> LogPlan:
        """The same log posed from ``trajectory`` (base poses), as ``--trajectory`` does.

        The mount of the laser stays what this plan's log gives (TF static transforms or
        the sensor offset).
        """
        return replace(self, source="trajectory", trajectory=trajectory, odom_topic=None,
                       fixed_frame=None, note="")

    def describe(self) -> str:
        """How the scans get their poses, for the summary: ``tf (fixed frame odom)``."""
        from gridmap_cli.core.tf_buffer import frame_name

        if self.source == "tf" and self.fixed_frame:
            note = f": {self.note}" if self.note else ""
            return f"tf (fixed frame {frame_name(self.fixed_frame)}{note})"
        if self.source == "odom" and self.odom_topic:
            return f"odom ({self.odom_topic})"
        return self.source


def plan_log(reader: LogReader, poses: PoseSettings, options: ReadOptions) -> LogPlan:
    """Decide how to read one open log, from what :meth:`~LogReader.describe` tells.

    The pose source is the one asked for, or the log's best (inline poses, else TF,
    else odometry). Nothing of the log's events is read here, and the reader is not
    changed: the plan's :attr:`~LogPlan.read` is given to :meth:`~LogReader.events`.

    Raises:
        PoseError: no source gives poses (the message says how to give them).
        InputError: several odometry topics and none chosen, or the first scan cannot be
            read (the error a read would stop with).
        ParameterError: ``--pose-source trajectory`` without a trajectory file, or
            ``poses`` with per-log trajectories (give :meth:`PoseSettings.for_log`'s).
    """
    from gridmap_cli.core.pose_resolver import choose_pose_source

    if poses.trajectories:
        raise ParameterError(f"{reader.path}: plan_log takes one log's pose settings "
                             "(PoseSettings.for_log), not one trajectory per log")

    source, fixed_frame, odom_topic = poses.source, poses.fixed_frame, poses.odom_topic
    note = ""
    if options.scan_topics and reader.format_name in ("csv", "json"):
        reader.read_stats.warnings.append(
            f"{reader.path.name}: has one scan stream; --scan-topic "
            f"{', '.join(options.scan_topics)} ignored"
        )
    inline_format = FORMATS[reader.format_name].inline_poses
    if source == "auto" and inline_format:
        source = "inline"
    # The index's TF edges: the static mounts every scan waits for, whatever the source.
    wants_tf = source == "odom" or not (inline_format or source == "inline")
    info = reader.describe() if wants_tf else None
    log_edges = tuple(info.tf_edges) if info is not None else ()
    if source == "auto" and info is not None:
        if info.first_scan_frame is None and info.first_scan_problem:
            raise InputError(info.first_scan_problem)
        scan_frame = info.first_scan_frame or ""
        edges = list(info.tf_edges)
        if SCAN_ORIGIN_TAG in scan_frame:
            # A Foxglove LaserScan carrying its own pose: the reader turns that pose into
            # a transform from the scan's frame_id, on the fly; plan with that edge too.
            edges.append((scan_frame.split(SCAN_ORIGIN_TAG)[0], scan_frame, False))
            fixed_frame = fixed_frame or _tree_root(edges, scan_frame)
        try:
            source, chosen_frame = choose_pose_source(
                scans_have_pose=False, scan_frame=scan_frame, tf_edges=edges,
                odom_topics=info.pose_topics, fixed_frame=fixed_frame,
            )
        except PoseError as err:
            raise PoseError(f"{reader.path}: {err}") from None
        if chosen_frame and not fixed_frame and chosen_frame not in ("map", "odom"):
            note = "the root of the scan frame's static TF tree, a scanner standing still"
        fixed_frame = chosen_frame or fixed_frame
    if info is not None and source == "odom" and odom_topic is None:
        if len(info.pose_topics) > 1:  # as for several scan topics: say which
            raise InputError(
                f"{reader.path}: several odometry/pose topics "
                f"({', '.join(info.pose_topics)}); choose one with --odom-topic"
            )
        odom_topic = info.pose_topics[0] if info.pose_topics else None
    trajectory = None
    if source == "trajectory":
        if poses.trajectory is None:
            raise ParameterError("--pose-source trajectory needs --trajectory FILE")
        trajectory = TrajectoryFile(poses.trajectory)
    return LogPlan(source, poses, fixed_frame=fixed_frame, odom_topic=odom_topic,
                   trajectory=trajectory, log_edges=log_edges, note=note)


def _tree_root(edges: Sequence[tuple[str, str, bool]], frame: str) -> str:
    """The top of ``frame``'s branch of a TF tree given as ``(parent, child, static)`` edges."""
    parent_of = {child.lstrip("/"): parent.lstrip("/") for parent, child, _static in edges}
    seen = {frame.lstrip("/")}
    current = frame.lstrip("/")
    while current in parent_of and parent_of[current] not in seen:
        current = parent_of[current]
        seen.add(current)
    return current
