"""Replay logs as a build reads them: every scan that gets a pose, with it, in time order.

``gridmap export --log`` shows the scans over the map they made; they must sit where the
build put them. So the logs go through the build's own steps: the reader registry
(:func:`~gridmap_cli.readers.registry.open_log`), the pose source and time window of
:mod:`~gridmap_cli.mapping.planning`, and the pose resolver. Several logs are read at once
and their scans merged by stamp (one scan held per log), so memory stays bounded whatever
the logs' length.
"""

from __future__ import annotations

import contextlib
import heapq
import itertools
import os
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import NamedTuple

from gridmap_cli.core.records import LogEvent, PosedScan, Scan
from gridmap_cli.errors import ParameterError
from gridmap_cli.mapping.pipeline import posed_scans
from gridmap_cli.mapping.planning import check_trajectories, plan_log
from gridmap_cli.mapping.settings import BuildStats, PoseSettings, ProgressCallback, TimeWindow
from gridmap_cli.readers.base import ReadOptions, ReadProgress
from gridmap_cli.readers.registry import open_log


class ReplayedScan(NamedTuple):
    """A posed scan and the sensor frame its log names (``''`` when the log has none)."""

    posed: PosedScan
    frame_id: str


def replay_scans(
    logs: Sequence[str | os.PathLike[str]],
    *,
    format_name: str | None = None,
    read_options: ReadOptions | None = None,
    poses: PoseSettings | None = None,
    window: TimeWindow | None = None,
    stats: BuildStats | None = None,
    on_progress: ProgressCallback | None = None,
) -> Iterator[ReplayedScan]:
    """Yield the posed scans of ``logs`` in stamp order, posed as ``build_map`` poses them.

    ``stats`` (optional) counts the scans read and skipped, the pose source of each log
    and the readers' warnings, as a build's statistics do; ``on_progress`` is called with
    them now and then (which log, how far its reader has got), as ``build_map`` calls it.

    Raises:
        GridmapError: as :func:`~gridmap_cli.mapping.pipeline.build_map` for bad logs and
            pose errors (the message names the log).
    """
    paths = [Path(p) for p in logs]
    if not paths:
        raise ParameterError("no log given")
    read_options = read_options or ReadOptions()
    poses = poses or PoseSettings()
    trajectory_warning = check_trajectories(poses, len(paths))
    stats = stats if stats is not None else BuildStats()
    if trajectory_warning:
        stats.warnings.append(trajectory_warning)
    stats.log_count = len(paths)
    with contextlib.ExitStack() as stack:
        streams = [
            _one_log(stack, number, path, format_name, read_options, poses, window, stats,
                     on_progress)
            for number, path in enumerate(paths)
        ]
        for _stamp, _number, _order, scan in heapq.merge(*streams):
            yield scan


def _one_log(
    stack: contextlib.ExitStack, number: int, path: Path, format_name: str | None,
    read_options: ReadOptions, poses: PoseSettings, window: TimeWindow | None,
    stats: BuildStats, on_progress: ProgressCallback | None,
) -> Iterator[tuple[int, int, int, ReplayedScan]]:
    """The posed scans of one log as ``(stamp, log number, order, scan)``, to merge."""
    reader = stack.enter_context(open_log(path, read_options, format_name))
    plan = plan_log(reader, poses.for_log(number), read_options)
    stats.pose_sources.append(f"{path.name}: {plan.describe()}")

    def report(progress: ReadProgress | None) -> None:
        stats.log_name, stats.log_number, stats.read = path.name, number + 1, progress
        if on_progress is not None:
            on_progress(stats)

    frames: dict[str, str] = {}

    def noting_frames(events: Iterator[LogEvent]) -> Iterator[LogEvent]:
        # a topic's scans keep one frame: the first scan's names it
        for event in events:
            if isinstance(event, Scan):
                frames.setdefault(event.topic, event.frame_id)
            yield event

    order = itertools.count()
    for posed in posed_scans(reader, plan, stats, window, report, path, tap=noting_frames):
        stats.scans_used += 1
        yield posed.scan.stamp_ns, number, next(order), ReplayedScan(
            posed, frames.get(posed.scan.topic, ""))
    stats.logs += 1
