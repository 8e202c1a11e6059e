"""The parts of a parallel build: which scans each reads, and running one into evidence.

A part is one log, or one time window of a log (bags and indexed MCAP only: they can
seek). :func:`plan_parts` cuts the logs into parts; :func:`run_part` decodes a part's
scans, resolves their poses and ray-casts them into an
:class:`~gridmap_cli.core.evidence.EvidenceGrid` over the part's own extent, and returns
a :class:`PartResult` (the partial grid, the trajectory, the counts): only that travels,
never the messages. :func:`combine` composes two consecutive results; it is associative,
so the parts can be reduced as a tree, in the order of the logs on the command line,
then time.

A window's scans are those whose header stamp lies in ``[start, end)`` (the windows of a
log tile its time span, so every scan is in exactly one part). To place them, the part
also reads the log's transforms and poses from :data:`HISTORY_NS` before the window to
:data:`LOOKAHEAD_NS` after it, plus every static transform of the log (see
docs/parallel.md). Nothing here imports Dask.
"""

from __future__ import annotations

import contextlib
import math
import sys
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from gridmap_cli.core.evidence import PlacedEvidence
from gridmap_cli.errors import GridmapError, InputError
from gridmap_cli.mapping.insertion import BatchInserter, short_switch_interval
from gridmap_cli.mapping.planning import plan_log, scan_filter
from gridmap_cli.mapping.settings import (
    BuildStats,
    Extents,
    ModelSettings,
    PoseSettings,
    TimeWindow,
)
from gridmap_cli.readers.base import ReadOptions
from gridmap_cli.readers.container import ContainerReader
from gridmap_cli.readers.registry import open_log

HISTORY_NS = 10 * 10**9
"""Transforms and poses read before a window: the scans at its start interpolate from
them (odometry at 20 Hz or a map -> odom correction at 1 Hz both need far less)."""
LOOKAHEAD_NS = 2 * 10**9
"""Transforms and poses read after a window, for its last scans' interpolation."""
PART_MAX_NS = 600 * 10**9
"""Logs longer than this are cut into windows even on few workers (bounded partial grids)."""
PART_MIN_NS = 60 * 10**9
"""Windows are never cut shorter than this (their history would cost more than they save)."""
PARTS_PER_WORKER = 2
"""Logs are cut until there are this many parts per worker (while windows stay long enough)."""
WINDOWED_FORMATS = frozenset({"rosbag1", "rosbag2", "mcap"})
_END_OF_TIME = 2**63 - 1


@dataclass(frozen=True)
class BuildJob:
    """What every part of one build shares: the settings of ``build_map``, and ``kernel``.

    ``kernel`` is where a part ray-casts (see
    :class:`~gridmap_cli.mapping.insertion.BatchInserter`): ``"thread"`` overlaps it with
    decoding on a spare core; ``"inline"``, in the part's own thread, is for a cluster with
    a worker on every core, where a kernel thread only takes turns with the other workers
    and its hand-offs cost CPU (a fleet part: 1.2-1.4 s of CPU inline, 1.8-1.9 s with the
    thread).
    """

    format_name: str | None = None
    read_options: ReadOptions = field(default_factory=ReadOptions)
    resolution: float = 0.05
    model: ModelSettings = field(default_factory=ModelSettings)
    poses: PoseSettings = field(default_factory=PoseSettings)
    extents: Extents = field(default_factory=Extents)
    window: TimeWindow = field(default_factory=TimeWindow)
    kernel: str = "thread"


@dataclass(frozen=True)
class Part:
    """One unit of work: a log, or the scans of one time window of it.

    Attributes:
        index: position in the composition order (logs as given, then time).
        log: the log's path (the same on every worker).
        first_of_log: whether this is the log's first part (it reports the pose source).
        scans_ns: header stamps ``[start, end)`` of the scans used; None is unbounded.
        read_ns: log-time window to read (:attr:`ReadOptions.log_window_ns`); None: all.
        window_text: ``window K of N, A-B s`` (seconds from the log's start), for messages.
        log_number: the log's position among the build's logs, from 0 (its own
            trajectory when there is one per log: :meth:`PoseSettings.for_log`).
    """

    index: int
    log: Path
    first_of_log: bool = True
    scans_ns: tuple[int | None, int | None] = (None, None)
    read_ns: tuple[int, int] | None = None
    window_text: str = ""
    log_number: int = 0

    def label(self) -> str:
        """``run.bag`` or ``run.bag (window 2 of 5, 600-1200 s)``, for messages."""
        return str(self.log) if self.read_ns is None else f"{self.log} ({self.window_text})"


@dataclass
class PartResult:
    """What a part (or a run of consecutive parts, once combined) hands back.

    ``failure`` is ``(error class name, message)`` when the part stopped on bad input:
    such errors are returned, not raised, so that Dask does not retry what cannot succeed.
    """

    evidence: PlacedEvidence | None = None
    stamps: NDArray[np.int64] = field(default_factory=lambda: np.empty(0, dtype=np.int64))
    poses: NDArray[np.float64] = field(default_factory=lambda: np.empty((0, 3)))
    stats: BuildStats = field(default_factory=BuildStats)
    hit_beams: int = 0
    parts: int = 1
    workers: tuple[str, ...] = ()
    failure: tuple[str, str] | None = None


def plan_parts(logs: list[Path], job: BuildJob, workers: int) -> list[Part]:
    """Cut ``logs`` into parts for ``workers`` workers, in composition order.

    A log is windowed only when it can seek (bags, indexed MCAP), the time window is
    not relative to each log's first scan (``--start``/``--end``), and it is longer than
    :data:`PART_MIN_NS`: into windows of at most :data:`PART_MAX_NS`, and more while
    there are fewer than :data:`PARTS_PER_WORKER` parts per worker or the parts do not
    share out evenly among the workers (the longest windows are cut first).
    """
    spans = [_span(Path(log), job) for log in logs]
    counts = [0 if span is None else max(1, math.ceil((span[1] - span[0]) / PART_MAX_NS))
              for span in spans]

    def total() -> int:
        return sum(max(c, 1) for c in counts)

    # More parts while there are few per worker, then until every worker has as many
    # (5 windows on 2 workers keep one idle for a fifth of the build).
    while total() < PARTS_PER_WORKER * workers or total() % workers:
        best = max(range(len(logs)), key=lambda i: _window_length(spans[i], counts[i] + 1))
        if _window_length(spans[best], counts[best] + 1) < PART_MIN_NS:
            break
        counts[best] += 1
    parts: list[Part] = []
    for number, (log, span, count) in enumerate(zip(logs, spans, counts, strict=True)):
        parts.extend(replace(part, log_number=number)
                     for part in _windows(Path(log), span, count, len(parts)))
    return parts


def _window_length(span: tuple[int, int] | None, count: int) -> float:
    return -1.0 if span is None else (span[1] - span[0]) / count


def _span(log: Path, job: BuildJob) -> tuple[int, int] | None:
    """The log-time span of a log that can be windowed, else None (one part)."""
    if job.window.relative and (job.window.start_ns, job.window.end_ns) != (None, None):
        return None
    try:
        with open_log(log, job.read_options, job.format_name) as reader:
            if reader.format_name not in WINDOWED_FORMATS or not isinstance(reader,
                                                                             ContainerReader):
                return None
            span = reader.span()  # the index's: no message decoded here
    except GridmapError:
        return None  # the part itself reports it, from the worker
    if span is None or span[1] - span[0] < PART_MIN_NS:
        return None
    return int(span[0]), int(span[1])


def _windows(log: Path, span: tuple[int, int] | None, count: int, first: int) -> list[Part]:
    if span is None or count <= 1:
        return [Part(first, log)]
    start, end = span
    bounds = [start + (end + 1 - start) * k // count for k in range(count + 1)]
    parts = []
    for k in range(count):
        lo, hi = bounds[k], bounds[k + 1]
        parts.append(Part(
            first + k, log, first_of_log=k == 0,
            scans_ns=(None if k == 0 else lo, None if k == count - 1 else hi),
            read_ns=(0 if k == 0 else lo - HISTORY_NS,
                     _END_OF_TIME if k == count - 1 else hi + LOOKAHEAD_NS),
            window_text=f"window {k + 1} of {count}, {(lo - start) / 1e9:.0f}-"
                        f"{(hi - start) / 1e9:.0f} s",
        ))
    return parts


def run_part(part: Part, job: BuildJob) -> PartResult:
    """Build one part into partial evidence; bad input comes back as ``failure``."""
    worker = _worker_address()
    try:
        result = _run(part, job)
    except GridmapError as err:
        message = str(err)
        missing = [path for path in (part.log, job.poses.for_log(part.log_number).trajectory)
                   if path is not None and not path.exists()]
        if missing:
            message = (f"{missing[0]}: cannot be opened on worker {worker} (with --scheduler, "
                       f"the paths must be the same on every worker): {message}")
        elif part.log.name not in message:
            message = f"{part.label()}: {message}"
        return PartResult(workers=(worker,), failure=(type(err).__name__, message))
    result.workers = (worker,)
    if worker != "local":  # on a worker: its next part or its idle time starts lean
        from gridmap_cli.mapping.memory import release_free_heap

        release_free_heap()
    return result


def _run(part: Part, job: BuildJob) -> PartResult:
    from gridmap_cli.core.evidence import EvidenceGrid
    from gridmap_cli.mapping.pipeline import _sensor_models

    models = _sensor_models(job.model)
    if job.extents.size is not None and job.extents.origin is not None:
        width, height = job.extents.size
        grid = EvidenceGrid.from_origin(width, height, job.resolution, job.extents.origin,
                                        model=models[""])
    else:
        grid = EvidenceGrid.growing(job.resolution, model=models[""])
    inserter = BatchInserter(lambda: grid, models, job.model, None, job.kernel)
    stats = inserter.stats
    read_options = replace(job.read_options, log_window_ns=part.read_ns)
    # The short GIL switch interval serves a kernel thread; inline, it only makes the
    # part trade the GIL with the Dask worker's own threads every 50 us.
    switching = short_switch_interval() if job.kernel != "inline" else contextlib.nullcontext()
    try:
        with switching, open_log(part.log, read_options, job.format_name) as reader:
            plan = plan_log(reader, job.poses.for_log(part.log_number), read_options)
            if part.first_of_log:
                stats.pose_sources.append(f"{part.log.name}: {plan.describe()}")
                stats.logs = 1
            resolver = plan.resolver()
            events = scan_filter(_scans_in(reader.events(plan.read), part.scans_ns), stats,
                                 job.window)
            for posed in resolver.resolve(events):
                inserter.add(posed)
            inserter.finish()
            for reason, count in resolver.skipped.items():
                stats.skip(reason, count)
            stats.bad_records += reader.read_stats.skipped_bad
            stats.warnings.extend(reader.read_stats.warnings)
    finally:
        inserter.close()
    stamps, poses = inserter.trajectory.arrays()
    return PartResult(grid.placed(), stamps, poses, stats, inserter.hit_beams)


def _scans_in(events, scans_ns: tuple[int | None, int | None]):
    """Drop the scans stamped outside the part's window (another part uses them)."""
    from gridmap_cli.core.records import Scan

    lo, hi = scans_ns
    if lo is None and hi is None:
        yield from events
        return
    for event in events:
        if isinstance(event, Scan) and (
            (lo is not None and event.stamp_ns < lo) or (hi is not None and event.stamp_ns >= hi)
        ):
            continue
        yield event


def combine(earlier: PartResult, later: PartResult, *, in_place: bool = False) -> PartResult:
    """The result of ``earlier``'s scans followed by ``later``'s (associative).

    ``in_place``: ``earlier`` is a running total no one else holds, whose evidence may be
    composed into where it can be (see :meth:`PlacedEvidence.then`); ``earlier`` is then
    not to be used again.
    """
    if earlier.failure is not None:
        return earlier
    if later.failure is not None:
        return later
    if earlier.evidence is None or later.evidence is None:
        evidence = earlier.evidence or later.evidence
    else:
        evidence = earlier.evidence.then(later.evidence, in_place=in_place)
    a, b = earlier.stats, later.stats
    skipped = dict(a.skipped)
    for reason, count in b.skipped.items():
        skipped[reason] = skipped.get(reason, 0) + count
    stats = BuildStats(
        logs=a.logs + b.logs, scans_read=a.scans_read + b.scans_read,
        scans_used=a.scans_used + b.scans_used, skipped=skipped, beams=a.beams + b.beams,
        beams_dropped=a.beams_dropped + b.beams_dropped,
        bad_records=a.bad_records + b.bad_records,
        warnings=a.warnings + [w for w in b.warnings if w not in a.warnings],
        pose_sources=a.pose_sources + b.pose_sources,
    )
    return PartResult(
        evidence, np.concatenate([earlier.stamps, later.stamps]),
        np.concatenate([earlier.poses, later.poses]), stats,
        earlier.hit_beams + later.hit_beams, earlier.parts + later.parts,
        earlier.workers + tuple(w for w in later.workers if w not in earlier.workers),
    )


def raise_failure(result: PartResult) -> None:
    """Raise the error a failed part returned, as its own class when gridmap has it."""
    if result.failure is None:
        return
    import gridmap_cli.errors as errors

    name, message = result.failure
    cls = getattr(errors, name, InputError)
    if not (isinstance(cls, type) and issubclass(cls, GridmapError)):
        cls = InputError
    raise cls(message)


def _worker_address() -> str:
    """The Dask worker running this part, or ``local`` outside Dask (never importing it)."""
    if "distributed" not in sys.modules:
        return "local"
    try:
        from distributed import get_worker

        return str(get_worker().address)
    except (ImportError, ValueError):
        return "local"
