"""The build: logs -> readers -> pose resolver -> grid, streaming, with its statistics.

This is the library function behind ``gridmap build``: it knows no click and prints
nothing (progress goes to a callback). Memory stays bounded by the grid plus the
resolver's small buffer: scans are inserted as they stream out of the readers, and the
trajectory (one pose per scan, 32 bytes each, see :class:`Trajectory`) is the only thing
kept per scan.
"""

from __future__ import annotations

import math
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gridmap_cli.core.records import GridMap, Pose2D, PosedScan
from gridmap_cli.errors import InputError, ParameterError, PoseError
from gridmap_cli.readers.base import LogReader, ReadOptions
from gridmap_cli.readers.registry import open_log


@dataclass(frozen=True)
class PoseSettings:
    """Where the poses of the scans come from (see :mod:`gridmap_cli.core.pose_resolver`)."""

    source: str = "auto"
    fixed_frame: str | None = None
    base_frame: str | None = None
    trajectory: Path | None = None
    fixed_pose: Pose2D | None = None
    sensor_offset: Pose2D | None = None
    max_gap_s: float = 0.5


@dataclass(frozen=True)
class ModelSettings:
    """The sensor model and the range limits that override the log's own.

    ``accuracy`` (the seed's symmetric Bayes rule, hit = -miss = logit(a)) wins over the
    ``hit``/``miss`` probabilities when given. The default is OctoMap's 0.7/0.4: a hit
    counts about twice a miss, so the thin walls of a building survive the rays that graze
    them (with a symmetric 0.9 one grazing miss erases a wall cell's hit).
    """

    accuracy: float | None = None
    hit: float = 0.7
    miss: float = 0.4
    topic_accuracy: dict[str, float] = field(default_factory=dict)
    clamp: tuple[float, float] = (0.12, 0.97)
    min_range: float | None = None
    max_range: float | None = None
    clear_no_return: float | None = None


@dataclass(frozen=True)
class Extents:
    """Map extents: fitted to the data (``size`` None) or fixed (size in cells + origin)."""

    size: tuple[int, int] | None = None
    origin: tuple[float, float] | None = None
    margin_cells: int = 5


@dataclass(frozen=True)
class TimeWindow:
    """Scans to use by stamp: ``start_ns <= stamp < end_ns`` (None: no bound).

    Bounds are either absolute (ns since the epoch) or, with ``relative``, counted from the
    first scan of each log.
    """

    start_ns: int | None = None
    end_ns: int | None = None
    relative: bool = False


@dataclass
class BuildStats:
    """What a build did, for the one-line summary and ``--json``."""

    logs: int = 0
    scans_read: int = 0
    scans_used: int = 0
    skipped: dict[str, int] = field(default_factory=dict)
    beams: int = 0
    beams_dropped: int = 0
    bad_records: int = 0
    warnings: list[str] = field(default_factory=list)
    pose_sources: list[str] = field(default_factory=list)
    seconds: float = 0.0

    def skip(self, reason: str, count: int = 1) -> None:
        """Count ``count`` scans skipped for ``reason``."""
        if count:
            self.skipped[reason] = self.skipped.get(reason, 0) + count

    @property
    def scans_skipped(self) -> int:
        """All scans skipped, whatever the reason."""
        return sum(self.skipped.values())


class Trajectory:
    """The base pose of every scan used, kept compactly: 32 bytes a scan in numpy chunks.

    This is the one thing a build keeps per scan (an hour of 40 Hz scans is 4.6 MB).
    Iterating yields ``(stamp_ns, Pose2D)`` pairs, as the trajectory writer takes them.
    """

    CHUNK = 4096

    def __init__(self) -> None:
        self._chunks: list[NDArray[np.float64]] = []
        self._stamps: list[NDArray[np.int64]] = []
        self._fill = self.CHUNK

    def append(self, stamp_ns: int, pose: Pose2D) -> None:
        """Add one pose."""
        if self._fill == self.CHUNK:
            self._chunks.append(np.empty((self.CHUNK, 3), dtype=np.float64))
            self._stamps.append(np.empty(self.CHUNK, dtype=np.int64))
            self._fill = 0
        self._chunks[-1][self._fill] = (pose.x, pose.y, pose.yaw)
        self._stamps[-1][self._fill] = stamp_ns
        self._fill += 1

    def __len__(self) -> int:
        return max(0, len(self._chunks) - 1) * self.CHUNK + (self._fill if self._chunks else 0)

    def arrays(self) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
        """``(stamps_ns, poses)``: an ``(N,)`` int64 and an ``(N, 3)`` x, y, yaw array."""
        n = len(self)
        if not n:
            return np.empty(0, dtype=np.int64), np.empty((0, 3))
        return np.concatenate(self._stamps)[:n], np.concatenate(self._chunks)[:n]

    def __iter__(self) -> Iterator[tuple[int, Pose2D]]:
        for k, (stamps, poses) in enumerate(zip(self._stamps, self._chunks, strict=True)):
            count = self._fill if k == len(self._chunks) - 1 else self.CHUNK
            for i in range(count):
                x, y, yaw = poses[i]
                yield int(stamps[i]), Pose2D(float(x), float(y), float(yaw))

    def __getitem__(self, index: int) -> tuple[int, Pose2D]:
        n = len(self)
        if not -n <= index < n:
            raise IndexError(index)
        index %= n
        chunk, i = divmod(index, self.CHUNK)
        x, y, yaw = self._chunks[chunk][i]
        return int(self._stamps[chunk][i]), Pose2D(float(x), float(y), float(yaw))


@dataclass
class BuildResult:
    """The map, the trajectory actually used (one base pose per scan) and the statistics."""

    map: GridMap
    trajectory: Trajectory
    stats: BuildStats

    def summary(self, written: Sequence[Path] = ()) -> dict[str, object]:
        """The build as a JSON-ready dict (``gridmap build --json``)."""
        m = self.map
        s = self.stats
        return {
            "logs": s.logs,
            "scans_read": s.scans_read,
            "scans_used": s.scans_used,
            "scans_skipped": s.scans_skipped,
            "skipped_by_reason": dict(sorted(s.skipped.items())),
            "bad_records_skipped": s.bad_records,
            "pose_sources": list(s.pose_sources),
            "beams": s.beams,
            "beams_dropped": s.beams_dropped,
            "map": {
                "width": m.width,
                "height": m.height,
                "resolution": m.resolution,
                "origin": [m.origin[0], m.origin[1], 0.0],
                "size_m": [m.width * m.resolution, m.height * m.resolution],
            },
            "seconds": round(s.seconds, 3),
            "files": [str(p) for p in written],
            "warnings": list(s.warnings),
        }

    def summary_line(self, prefix: Path) -> str:
        """One line for stderr: scans used and skipped, map size in cells and metres, time."""
        m, s = self.map, self.stats
        skipped = f"{s.scans_skipped} skipped"
        if s.skipped:
            reasons = ", ".join(f"{n} {r.replace('_', ' ')}" for r, n in sorted(s.skipped.items()))
            skipped += f" ({reasons})"
        bad = f", {s.bad_records} bad records skipped" if s.bad_records else ""
        sources = "; ".join(s.pose_sources)
        return (
            f"gridmap: {prefix}.*: {s.scans_used} scans used, {skipped}{bad}; poses: "
            f"{sources}; map "
            f"{m.width} x {m.height} cells = {m.width * m.resolution:.2f} x "
            f"{m.height * m.resolution:.2f} m at {m.resolution:g} m; {s.seconds:.2f} s"
        )


ProgressCallback = Callable[[BuildStats], None]
INLINE_FORMATS = frozenset({"csv", "json", "carmen"})
BATCH_SCANS = 128


def build_map(
    logs: Sequence[Path],
    *,
    format_name: str | None = None,
    read_options: ReadOptions | None = None,
    resolution: float = 0.05,
    model: ModelSettings | None = None,
    poses: PoseSettings | None = None,
    extents: Extents | None = None,
    window: TimeWindow | None = None,
    on_progress: ProgressCallback | None = None,
) -> BuildResult:
    """Build one map from ``logs``, streaming each through its reader and the pose resolver.

    Raises:
        GridmapError: bad input (the message names the file and record), impossible
            parameters, or no scan that could be placed.
    """
    from gridmap_cli.core.grid import OccupancyGrid
    from gridmap_cli.core.sensor_model import SensorModel

    read_options = read_options or ReadOptions()
    model = model or ModelSettings()
    poses = poses or PoseSettings()
    extents = extents or Extents()
    if not logs:
        raise ParameterError("no log given")
    started = time.perf_counter()
    models = _sensor_models(SensorModel, model)
    if extents.size is not None:
        if extents.origin is None:
            raise ParameterError("a fixed map size needs an origin (--origin X,Y)")
        grid = OccupancyGrid.from_corner(
            extents.size[0], extents.size[1], resolution, extents.origin, model=models[""]
        )
    else:
        grid = OccupancyGrid.growing(resolution, model=models[""])
    inserter = _Inserter(grid, models, model, on_progress)
    stats = inserter.stats
    try:
        with _short_switch_interval():
            for path in logs:
                with open_log(Path(path), read_options, format_name) as reader:
                    reader.options, resolver = plan_log(reader, poses, read_options)
                    stats.pose_sources.append(f"{Path(path).name}: {describe_source(resolver)}")
                    events = _count_scans(reader.events(), stats, window or TimeWindow())
                    for posed in resolver.resolve(events):
                        inserter.add(posed)
                    inserter.finish()
                    for reason, count in resolver.stats.items():
                        stats.skip(reason, count)
                    stats.bad_records += reader.stats.skipped_bad
                    stats.warnings.extend(reader.stats.warnings)
                    stats.logs += 1
    finally:
        inserter.close()
    names = ", ".join(str(p) for p in logs)
    if stats.scans_read == 0:
        raise InputError(f"{names}: no scans found (expected laser scans with ranges)")
    if grid.observed_cells == 0:
        if extents.size is not None and inserter.hit_beams:
            raise InputError(
                f"{names}: {inserter.hit_beams} readings, but none inside the fixed map "
                f"(--size {extents.size[0]}x{extents.size[1]} at --origin "
                f"{extents.origin[0]:g},{extents.origin[1]:g}); move or enlarge it"
            )
        raise InputError(
            f"{names}: {stats.scans_used} scans placed, but not one "
            "reading was valid (all NaN, below the minimum range, or no-returns); try "
            "--clear-no-return or check --range-unit/--max-range"
        )
    result_map = grid.to_map(margin_cells=extents.margin_cells, crop=extents.size is None)
    stats.seconds = time.perf_counter() - started
    return BuildResult(result_map, inserter.trajectory, stats)


_SWITCH_LOCK = threading.Lock()
_SWITCH_USERS = [0, 0.005]  # builds running, the interval to restore when none is


@contextmanager
def _short_switch_interval() -> Iterator[None]:
    """Lower the GIL switch interval while builds run (reference-counted, thread-safe).

    The kernel thread must get the GIL back quickly after each compiled call, or it
    idles for the default 5 ms while the reader thread runs Python.
    """
    with _SWITCH_LOCK:
        if _SWITCH_USERS[0] == 0:
            _SWITCH_USERS[1] = sys.getswitchinterval()
            sys.setswitchinterval(min(_SWITCH_USERS[1], 5e-5))
        _SWITCH_USERS[0] += 1
    try:
        yield
    finally:
        with _SWITCH_LOCK:
            _SWITCH_USERS[0] -= 1
            if _SWITCH_USERS[0] == 0:
                sys.setswitchinterval(_SWITCH_USERS[1])


def describe_source(resolver: Any) -> str:
    """How a log's scans got their poses, for the summary: ``tf (fixed frame odom)``."""
    if resolver.source == "tf" and resolver.fixed_frame:
        return f"tf (fixed frame {resolver.fixed_frame})"
    if resolver.source == "odom" and resolver.odom_topic:
        return f"odom ({resolver.odom_topic})"
    return str(resolver.source)


def _sensor_models(sensor_model_cls: type, model: ModelSettings) -> dict[str, object]:
    """The default sensor model (key '') and one per topic with its own accuracy."""
    clamp = {"clamp_min": model.clamp[0], "clamp_max": model.clamp[1]}

    def make(accuracy: float) -> object:
        return sensor_model_cls.from_accuracy(
            accuracy, clear_no_return=model.clear_no_return, **clamp
        )

    if model.accuracy is not None:
        default = make(model.accuracy)
    else:
        default = sensor_model_cls.from_probabilities(
            model.hit, model.miss, clear_no_return=model.clear_no_return, **clamp
        )
    models = {"": default}
    for topic, accuracy in model.topic_accuracy.items():
        models[topic] = make(accuracy)
    return models


def _count_scans(
    events: Iterator, stats: BuildStats, window: TimeWindow | None = None
) -> Iterator:
    """Pass events through, counting the scans read and dropping those outside ``window``.

    Poses and transforms always pass: a scan just inside the window may need a pose
    sample from just outside it.
    """
    from gridmap_cli.core.records import Scan

    window = window or TimeWindow()
    offset: int | None = None if window.relative else 0
    for event in events:
        if isinstance(event, Scan):
            stats.scans_read += 1
            if offset is None:
                offset = event.stamp_ns
            stamp = event.stamp_ns - offset
            if (window.start_ns is not None and stamp < window.start_ns) or (
                window.end_ns is not None and stamp >= window.end_ns
            ):
                stats.skip("outside_time_window")
                continue
        yield event


class _Inserter:
    """Batches posed scans into kernel calls on a worker thread, and keeps the trajectory.

    The kernel releases the GIL, so ray casting of one batch overlaps the decoding and pose
    resolution of the next: on two cores a build costs little more than reading the log.
    At most ``MAX_IN_FLIGHT`` batches wait, so memory stays bounded. One sensor model per
    batch (per scan topic when topics have their own accuracy).
    """

    MAX_IN_FLIGHT = 2

    def __init__(self, grid: Any, models: dict[str, Any], settings: ModelSettings,
                 on_progress: ProgressCallback | None) -> None:
        self.grid = grid
        self.models = models
        self.settings = settings
        self.on_progress = on_progress
        self.stats = BuildStats()
        self.trajectory = Trajectory()
        self.batches: dict[int, list[PosedScan]] = {}  # one per sensor model (id)
        self.hit_beams = 0
        self.worker = ThreadPoolExecutor(max_workers=1, thread_name_prefix="gridmap-raycast")
        self.in_flight: deque[tuple[Future[Any], str]] = deque()
        from gridmap_cli.core import raycast

        self.worker.submit(raycast.warm_up)  # overlaps opening the first log

    def add(self, scan: PosedScan) -> None:
        """Queue one scan in its sensor model's batch; a full batch goes to the kernel."""
        model = self.models.get(scan.topic, self.models[""])
        batch = self.batches.setdefault(id(model), [])
        batch.append(scan)
        self.trajectory.append(scan.stamp_ns, scan.base_pose)
        if len(batch) >= BATCH_SCANS:
            self._submit(model, self.batches.pop(id(model)))

    def flush(self) -> None:
        """Hand every partial batch to the worker."""
        models = {id(m): m for m in self.models.values()}
        for key in list(self.batches):
            self._submit(models[key], self.batches.pop(key))

    def _submit(self, model: Any, batch: list[PosedScan]) -> None:
        """Send one batch to the worker (waiting while too many are in flight)."""
        n = len(batch)
        poses = np.empty((n, 3), dtype=np.float64)
        range_min = np.empty(n, dtype=np.float64)
        range_max = np.empty(n, dtype=np.float64)
        for i, scan in enumerate(batch):
            pose = scan.sensor_pose
            poses[i] = (pose.x, pose.y, pose.yaw)
            range_min[i] = _override(self.settings.min_range, scan.range_min, 0.0)
            range_max[i] = _override(self.settings.max_range, scan.range_max, math.inf)
        while len(self.in_flight) >= self.MAX_IN_FLIGHT:
            self._collect(*self.in_flight.popleft())
        where = batch[0].where if n == 1 else f"{batch[0].where} .. {batch[-1].where}"
        self.in_flight.append((self.worker.submit(
            self.grid.insert_scans, poses, [s.angles for s in batch],
            [s.ranges for s in batch], range_min=range_min, range_max=range_max,
            model=model,
        ), where))

    def finish(self) -> None:
        """Insert what is left and wait for the worker."""
        self.flush()
        while self.in_flight:
            self._collect(*self.in_flight.popleft())

    def close(self) -> None:
        """Stop the worker (after an error: drop what has not started)."""
        for future, _where in self.in_flight:
            future.cancel()
        self.worker.shutdown(wait=True)

    def _collect(self, future: Future[Any], where: str) -> None:
        try:
            inserted = future.result()
        except ParameterError as err:
            # Only growth can fail here: a reading far beyond the rest of the data.
            raise InputError(
                f"{where}: a reading lies so far away that {err}. Limit the ranges with "
                "--max-range (or check --range-unit), or fix the extents with --size/--origin"
            ) from err
        self.hit_beams += inserted.hit_beams
        self.stats.scans_used += inserted.scans
        self.stats.beams += inserted.beams
        self.stats.beams_dropped += inserted.dropped_beams
        if self.on_progress is not None:
            self.on_progress(self.stats)


def _override(user: float | None, logged: float, no_limit: float) -> float:
    """The user's range limit when given, else the log's (NaN in a log means no limit)."""
    if user is not None:
        return user
    return no_limit if math.isnan(logged) else logged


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
    odom_topic = options.odom_topic
    if options.scan_topics and reader.format_name in ("csv", "json"):
        reader.stats.warnings.append(
            f"{reader.path.name}: has one scan stream; --scan-topic "
            f"{', '.join(options.scan_topics)} ignored"
        )
    if source == "auto" and reader.format_name in INLINE_FORMATS:
        source = "inline"
    elif source in ("auto", "odom"):
        info = reader.describe()
        if source == "auto":
            scan_frame = _first_scan_frame(reader)
            edges = [(parent, child) for parent, child, _static in info.tf_edges]
            if SCAN_ORIGIN_TAG in scan_frame:
                # A Foxglove LaserScan carrying its own pose: the reader turns that pose into
                # a transform from the scan's frame_id, on the fly; plan with that edge too.
                edges.append((scan_frame.split(SCAN_ORIGIN_TAG)[0], scan_frame))
                fixed_frame = fixed_frame or _tree_root(edges, scan_frame)
            source, chosen_frame = choose_pose_source(
                scans_have_pose=False, scan_frame=scan_frame, tf_edges=edges,
                odom_topics=info.pose_topics, fixed_frame=fixed_frame,
            )
            fixed_frame = chosen_frame or fixed_frame
        if source == "odom" and odom_topic is None:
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
        from gridmap_cli.readers.trajectory import read_trajectory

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
    )
    return replace(options, pose_source=source, odom_topic=odom_topic), resolver


SCAN_ORIGIN_TAG = "/scan_origin:"


def _first_scan_frame(reader: LogReader) -> str:
    """The frame of the log's first scan ('' when it has none).

    The peek is not part of the read: the warnings it adds are dropped (the real pass
    adds them again) and its generator is closed.
    """
    from gridmap_cli.core.records import Scan

    warnings = list(reader.stats.warnings)
    events = reader.events()
    try:
        for event in events:
            if isinstance(event, Scan):
                return event.frame_id
        return ""
    finally:
        events.close()
        reader.stats.warnings[:] = warnings


def _tree_root(edges: Sequence[tuple[str, str]], frame: str) -> str:
    """The top of ``frame``'s branch of a TF tree given as ``(parent, child)`` edges."""
    parent_of = {child.lstrip("/"): parent.lstrip("/") for parent, child in edges}
    seen = {frame.lstrip("/")}
    current = frame.lstrip("/")
    while current in parent_of and parent_of[current] not in seen:
        current = parent_of[current]
        seen.add(current)
    return current


def inspect_log(
    path: Path, options: ReadOptions, format_name: str | None = None, *, full: bool = True
) -> dict[str, object]:
    """Return what ``gridmap info LOG`` prints.

    That is the reader's description, plus (unless ``full`` is false) one pass over the
    scans and poses for counts, time span and pose extent.
    """
    with open_log(Path(path), options, format_name) as reader:
        described = reader.describe()
        facts: dict[str, object] = {
            "kind": "log",
            "path": str(path),
            "format": described.format,
            "topics": [f"{t.name} ({t.msgtype}): {t.count}" for t in described.topics if t.name],
            "time_span_s": _span(described.start_ns, described.end_ns),
            "tf_frames": described.frames,
            "scan_topics": described.scan_topics,
            "pose_topics": described.pose_topics,
            "pose_sources_available": described.pose_source,
            "notes": described.notes,
        }
        if not full:
            return facts
        try:
            reader.options, resolver = plan_log(reader, PoseSettings(), options)
        except (PoseError, ParameterError) as err:
            facts["pose_source"] = f"none: {err}"
            return facts
        facts["pose_source"] = describe_source(resolver)
        stats = BuildStats()
        beams = 0
        first = last = None
        bounds = [math.inf, math.inf, -math.inf, -math.inf]
        for posed in resolver.resolve(_count_scans(reader.events(), stats)):
            stats.scans_used += 1
            beams += posed.ranges.size
            first = posed.stamp_ns if first is None else min(first, posed.stamp_ns)
            last = posed.stamp_ns if last is None else max(last, posed.stamp_ns)
            pose = posed.base_pose
            bounds = [min(bounds[0], pose.x), min(bounds[1], pose.y),
                      max(bounds[2], pose.x), max(bounds[3], pose.y)]
        facts["scans"] = stats.scans_read
        facts["scans_with_pose"] = stats.scans_used
        facts["scans_skipped"] = dict(sorted(resolver.stats.items()))
        facts["beams"] = beams
        facts["scan_time_span_s"] = _span(first, last)
        facts["pose_extent_m"] = (
            {"x": [bounds[0], bounds[2]], "y": [bounds[1], bounds[3]]}
            if stats.scans_used else None
        )
        if reader.stats.warnings:
            facts["warnings"] = list(reader.stats.warnings)
        return facts


def _span(start_ns: int | None, end_ns: int | None) -> dict[str, float] | None:
    if start_ns is None or end_ns is None:
        return None
    return {"start": start_ns / 1e9, "end": end_ns / 1e9, "duration": (end_ns - start_ns) / 1e9}
