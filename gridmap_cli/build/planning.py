"""How to read each log of a build: the pose source, and the scans that pass the window.

:func:`plan_log` looks at an open log (its description and first scan) and chooses the
pose source the user asked for or the best the log offers; :func:`scan_filter` counts the
scans as they stream and drops those outside the time window; :func:`reporting` tells a
callback how far the reader has got.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from dataclasses import replace
from typing import Any

from gridmap_cli.build.settings import BuildStats, PoseSettings, TimeWindow
from gridmap_cli.errors import InputError, ParameterError, PoseError
from gridmap_cli.readers.base import LogReader, ReadOptions, ReadProgress
from gridmap_cli.readers.foxglove_messages import SCAN_ORIGIN_TAG
from gridmap_cli.readers.registry import FORMATS


def describe_source(resolver: Any) -> str:
    """How a log's scans got their poses, for the summary: ``tf (fixed frame odom)``."""
    if resolver.source == "tf" and resolver.fixed_frame:
        note = f": {resolver.note}" if resolver.note else ""
        return f"tf (fixed frame {resolver.fixed_frame}{note})"
    if resolver.source == "odom" and resolver.odom_topic:
        return f"odom ({resolver.odom_topic})"
    return str(resolver.source)


REPORT_EVERY = 256
"""Events between two progress reports (a report asks the reader how far it has got)."""


def reporting(
    events: Iterator, reader: LogReader, report: Callable[[ReadProgress | None], None]
) -> Iterator:
    """Pass events through, telling ``report`` the reader's progress now and then."""
    report(reader.progress())
    for count, event in enumerate(events, start=1):
        if count % REPORT_EVERY == 0:
            report(reader.progress())
        yield event
    report(reader.progress())


def scan_filter(
    events: Iterator, stats: BuildStats, window: TimeWindow | None = None, name: str = ""
) -> Iterator:
    """Pass events through, counting the scans read and dropping those outside ``window``.

    Poses and transforms always pass: a scan just inside the window may need a pose
    sample from just outside it. With a ``name``, ``stats.scan_spans[name]`` records the
    first and last scan stamp, relative to the first when the window is.
    """
    from gridmap_cli.core.records import Scan

    window = window or TimeWindow()
    if window.start_ns is None and window.end_ns is None:
        for event in events:
            if isinstance(event, Scan):
                stats.scans_read += 1
            yield event
        return
    offset: int | None = None if window.relative else 0
    first = last = None
    for event in events:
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


def plan_log(
    reader: LogReader, poses: PoseSettings, options: ReadOptions
) -> tuple[ReadOptions, Any]:
    """Decide how to read one open log: the reader options and the pose resolver.

    The pose source is the one asked for, or the log's best (inline poses, else TF,
    else odometry). The returned options name the source, so the reader, given them
    before :meth:`~LogReader.events`, decodes only the pose messages that source needs
    (no odometry for a TF build).
    """
    from gridmap_cli.core.pose_resolver import PoseResolver, choose_pose_source

    source, fixed_frame = poses.source, poses.fixed_frame
    odom_topic = poses.odom_topic or options.odom_topic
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
    log_edges = list(info.tf_edges) if info is not None else []
    if source == "auto" and info is not None:
        scan_frame = _first_scan_frame(reader)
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
        from gridmap_cli.trajectories import read_trajectory

        trajectory = read_trajectory(poses.trajectory)
    resolver = PoseResolver(
        source,
        fixed_frame=fixed_frame,
        base_frame=poses.base_frame,
        odom_topic=odom_topic,
        trajectory=trajectory,
        fixed_pose=poses.fixed_pose,
        sensor_offset=poses.sensor_offset,
        max_gap_ns=round(poses.max_gap_s * 1e9),
        log_edges=log_edges,
    )
    resolver.note = note
    return replace(options, pose_source=source, odom_topic=odom_topic), resolver


def _first_scan_frame(reader: LogReader) -> str:
    """The frame of the log's first scan ('' when it has none).

    The peek is not part of the read: the warnings it adds are dropped (the real pass
    adds them again) and its generator is closed.
    """
    from gridmap_cli.core.records import Scan

    warnings = list(reader.read_stats.warnings)
    events = reader.events()
    try:
        for event in events:
            if isinstance(event, Scan):
                return event.frame_id
        return ""
    finally:
        events.close()
        reader.read_stats.warnings[:] = warnings


def _tree_root(edges: Sequence[tuple[str, str, bool]], frame: str) -> str:
    """The top of ``frame``'s branch of a TF tree given as ``(parent, child, static)`` edges."""
    parent_of = {child.lstrip("/"): parent.lstrip("/") for parent, child, _static in edges}
    seen = {frame.lstrip("/")}
    current = frame.lstrip("/")
    while current in parent_of and parent_of[current] not in seen:
        current = parent_of[current]
        seen.add(current)
    return current
