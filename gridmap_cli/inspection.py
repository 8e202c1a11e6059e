"""``gridmap info LOG``: what a log holds, described and (optionally) read through.

Not part of a build: it describes a log with its reader
(:meth:`~gridmap_cli.readers.base.LogReader.describe`) and, for the pose source and the pose
extent, plans and reads it as a build would (:func:`~gridmap_cli.mapping.planning.plan_log`),
without a grid. Called by :mod:`gridmap_cli.cli.info`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from datetime import datetime, timedelta, timezone
from pathlib import Path

from gridmap_cli.errors import ParameterError, PoseError
from gridmap_cli.mapping.planning import plan_log, reporting, scan_filter
from gridmap_cli.mapping.settings import BuildStats, PoseSettings
from gridmap_cli.readers.base import ReadOptions, ReadProgress
from gridmap_cli.readers.registry import open_log

_EPOCH = datetime(1970, 1, 1, tzinfo=timezone.utc)


def inspect_log(
    path: Path, options: ReadOptions, format_name: str | None = None, *, full: bool = True,
    on_progress: Callable[[ReadProgress | None], None] | None = None,
) -> dict[str, object]:
    """Return what ``gridmap info LOG`` prints.

    That is the reader's description, plus (unless ``full`` is false) one pass over the
    scans and poses for counts, time span and pose extent, during which ``on_progress``
    is told how far the reader has got.
    """
    with open_log(Path(path), options, format_name) as reader:
        described = reader.describe()
        facts: dict[str, object] = {
            "kind": "log",
            "path": str(path),
            "format": described.format,
            "topics": [
                {"name": t.name, "type": t.msgtype, "count": t.count}
                for t in described.topics
                if t.name
            ],
            "time_span": _span(described.start_ns, described.end_ns),
            "tf_frames": described.frames,
            "scan_topics": described.scan_topics,
            "pose_topics": described.pose_topics,
            "pose_sources_available": described.pose_sources_available,
            "notes": described.notes,
        }
        if not full:
            return facts
        try:
            plan = plan_log(reader, PoseSettings(), options)
        except (PoseError, ParameterError) as err:
            facts["pose_source"] = f"none: {err}"
            return facts
        facts["pose_source"] = plan.describe()
        resolver = plan.resolver()
        stats = BuildStats()
        beams = 0
        first = last = None
        bounds = [math.inf, math.inf, -math.inf, -math.inf]
        events = reader.events(plan.read)
        if on_progress is not None:
            events = reporting(events, reader, on_progress)
        for posed in resolver.resolve(scan_filter(events, stats)):
            stats.scans_used += 1
            stamp = posed.scan.stamp_ns
            beams += posed.scan.ranges.size
            first = stamp if first is None else min(first, stamp)
            last = stamp if last is None else max(last, stamp)
            pose = posed.base_pose
            bounds = [min(bounds[0], pose.x), min(bounds[1], pose.y),
                      max(bounds[2], pose.x), max(bounds[3], pose.y)]
        facts["scans"] = stats.scans_read
        facts["scans_with_pose"] = stats.scans_used
        facts["scans_skipped"] = dict(sorted(resolver.skipped.items()))
        facts["beams"] = beams
        facts["scan_time_span"] = _span(first, last)
        facts["pose_extent_m"] = (
            {"x": [bounds[0], bounds[2]], "y": [bounds[1], bounds[3]]}
            if stats.scans_used else None
        )
        if reader.read_stats.warnings:
            facts["warnings"] = list(reader.read_stats.warnings)
        return facts


def _span(start_ns: int | None, end_ns: int | None) -> dict[str, object] | None:
    """Start and end as ISO 8601 UTC, and the duration in seconds, as ``ros2 bag info``."""
    if start_ns is None or end_ns is None:
        return None
    return {
        "start": iso_utc(start_ns),
        "end": iso_utc(end_ns),
        "duration_s": (end_ns - start_ns) / 1e9,
    }


def iso_utc(stamp_ns: int) -> str:
    """``2023-11-14T22:13:20.25Z``: a time in nanoseconds since 1970 as ISO 8601 UTC.

    The fraction keeps every nanosecond digit that is not a trailing zero. A time beyond
    the years 1..9999 (a damaged stamp) is shown as its nanoseconds.
    """
    seconds, nanos = divmod(int(stamp_ns), 1_000_000_000)
    try:
        moment = _EPOCH + timedelta(seconds=seconds)
    except OverflowError:
        return f"{int(stamp_ns)} ns since 1970"
    fraction = f".{nanos:09d}".rstrip("0") if nanos else ""
    return f"{moment:%Y-%m-%dT%H:%M:%S}{fraction}Z"
