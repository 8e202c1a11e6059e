"""The build: logs -> readers -> pose resolver -> grid, streaming, with its statistics.

This is the library function behind ``gridmap build``: it knows no click and prints
nothing (progress goes to a callback). Its parts: :mod:`~gridmap_cli.mapping.settings`
(what to do), :mod:`~gridmap_cli.mapping.planning` (how to read each log: a
:class:`~gridmap_cli.mapping.planning.LogPlan`), :func:`posed_scans` (one pass over a log,
where pose correction plugs in), :mod:`~gridmap_cli.mapping.insertion` (ray casting on a
worker thread or in a helper process). Memory stays bounded by the grid plus the
resolver's small buffer: scans are inserted as they stream out of the readers, and the
trajectory (one pose per scan, 32 bytes each, see :class:`Trajectory`) is the only thing
kept per scan.
"""

from __future__ import annotations

import functools
import os
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from gridmap_cli.core.evidence import Evidence
from gridmap_cli.core.records import GridMap, LogEvent, PosedScan
from gridmap_cli.core.sensor_model import SensorModel
from gridmap_cli.errors import InputError, ParameterError, PoseError
from gridmap_cli.json_numbers import along
from gridmap_cli.mapping.correction import (
    JointCorrection,
    LogCorrection,
    check_correction,
    correct_log,
    correct_logs,
    described,
    loop_lines,
    per_log_trajectories,
    plan_correction,
)
from gridmap_cli.mapping.insertion import BatchInserter, Trajectory, short_switch_interval
from gridmap_cli.mapping.kernel_process import KernelProcess, choose_kernel
from gridmap_cli.mapping.memory import check_map_memory, growth_budget
from gridmap_cli.mapping.planning import (
    LogPlan,
    check_trajectories,
    plan_log,
    reporting,
    scan_filter,
)
from gridmap_cli.mapping.settings import (
    BuildStats,
    Extents,
    ModelSettings,
    PoseSettings,
    ProgressCallback,
    TimeWindow,
    check_resolution,
)
from gridmap_cli.maps.raster import DEFAULT_FREE_THRESH, DEFAULT_OCCUPIED_THRESH
from gridmap_cli.readers.base import LogReader, ReadOptions, ReadProgress
from gridmap_cli.readers.registry import open_log

if TYPE_CHECKING:
    from gridmap_cli.slam import CorrectionSettings

__all__ = [
    "BuildResult",
    "BuildStats",
    "Extents",
    "ModelSettings",
    "PoseSettings",
    "TimeWindow",
    "Trajectory",
    "build_map",
    "plan_log",
    "posed_scans",
]

LogPaths = str | os.PathLike[str] | Sequence[str | os.PathLike[str]]
"""One log or several: ``"run.bag"``, ``Path("run.bag")`` or a list of them."""


@dataclass
class BuildResult:
    """The map, the trajectory actually used (one base pose per scan) and the statistics.

    :meth:`write` writes the map files; :meth:`summary` and :meth:`summary_line` describe
    the build. ``evidence`` holds the composed update of every cell of ``map`` when the
    build kept it (parallel builds, ``--keep-evidence``): the sidecar keeps it, so later
    merges are exact. ``corrections`` say what pose correction did to each log (a build
    with ``correct``; empty otherwise).
    """

    map: GridMap
    trajectory: Trajectory
    stats: BuildStats
    evidence: Evidence | None = None
    corrections: list[LogCorrection] = field(default_factory=list)
    joint: JointCorrection | None = None

    def write(
        self,
        prefix: str | os.PathLike[str],
        *,
        mode: str = "trinary",
        occupied_thresh: float = DEFAULT_OCCUPIED_THRESH,
        free_thresh: float = DEFAULT_FREE_THRESH,
    ) -> list[Path]:
        """Write PREFIX.pgm, .png, .yaml, .npy, .logodds.npz and .trajectory.csv, all or none.

        A corrected build also writes PREFIX.trajectory.tum (the corrected trajectory in
        TUM, for evo) and PREFIX.loops.csv (its accepted loop closures); a build
        correcting several logs writes each log's trajectory as
        PREFIX.<log stem>.trajectory.csv and .tum (PREFIX.trajectory.csv has them all, in
        log order; no combined TUM: evo takes one robot per file) and names the logs in
        PREFIX.loops.csv.

        A trailing ``.yaml``/``.pgm``/``.png``/``.npy`` on ``prefix`` is dropped, and a missing
        folder is made (as ``mkdir -p``; removed again if the writing fails). The image
        ``mode`` and saver thresholds are those of Nav2's map_saver
        (:func:`~gridmap_cli.maps.outputs.write_map`).

        Returns:
            The paths written.

        Raises:
            ParameterError: a bad mode or thresholds (nothing is written).
            OutputError: a file or folder could not be written (existing files are kept).
        """
        from gridmap_cli.atomic import output_dir
        from gridmap_cli.maps.outputs import output_prefix, write_map

        with output_dir(output_prefix(prefix).parent):
            return write_map(self.map, Path(prefix), mode=mode, occupied_thresh=occupied_thresh,
                             free_thresh=free_thresh, trajectory=self.trajectory,
                             evidence=self.evidence,
                             tum=bool(self.corrections) and self.joint is None,
                             loops=loop_lines(self.corrections, self.joint)
                             if self.corrections else None,
                             per_log=per_log_trajectories(self.joint) if self.joint else ())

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
                "size_m": [along(0.0, m.width, m.resolution), along(0.0, m.height, m.resolution)],
            },
            "seconds": round(s.seconds, 3),
            "files": [str(p) for p in written],
            "warnings": list(s.warnings),
            **({"correction": [c.summary() for c in self.corrections]}
               if self.corrections else {}),
            **({"joined": self.joint.summary()} if self.joint is not None else {}),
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
        corrected = "".join(f"; correction ({c.log.name}): {c.result.stats.summary()}, "
                            f"map pass {c.map_seconds:.1f} s" for c in self.corrections)
        if self.joint is not None:
            corrected += f"; {self.joint.summary_line()}"
        return (
            f"gridmap: {prefix}.*: {s.scans_used} scans used, {skipped}{bad}; poses: "
            f"{sources}{corrected}; map "
            f"{m.width} x {m.height} cells = {m.width * m.resolution:.2f} x "
            f"{m.height * m.resolution:.2f} m at {m.resolution:g} m; {s.seconds:.2f} s"
        )



def build_map(
    logs: LogPaths,
    *,
    format_name: str | None = None,
    read_options: ReadOptions | None = None,
    resolution: float = 0.05,
    model: ModelSettings | None = None,
    poses: PoseSettings | None = None,
    extents: Extents | None = None,
    window: TimeWindow | None = None,
    on_progress: ProgressCallback | None = None,
    kernel: str | KernelProcess = "auto",
    correct: CorrectionSettings | None = None,
) -> BuildResult:
    """Build one map from ``logs``, streaming each through its reader and the pose resolver.

    ``logs`` is one path (``str`` or ``Path``) or a sequence of them. ``on_progress`` is
    called with the statistics now and then (which log, how far its reader has got); the
    result's :meth:`~BuildResult.write` writes the map files.

    ``kernel`` says where ray casting runs: ``"thread"`` (a worker thread of this
    process), ``"process"`` (a helper process, see :mod:`~gridmap_cli.mapping.kernel_process`) or
    ``"auto"``: the value of the environment variable ``GRIDMAP_KERNEL`` when set, else
    the helper when this process has not loaded the kernel yet and the logs are large
    enough (:data:`~gridmap_cli.mapping.kernel_process.HELPER_MIN_BYTES`) for its start-up to pay
    off; or a helper the caller started already (``gridmap build`` starts it before its
    imports, see :func:`~gridmap_cli.mapping.kernel_process.start_helper`), which the build
    closes when it ends. The map is the same.

    ``correct``: correct each log's poses first (:mod:`~gridmap_cli.mapping.correction`:
    scan matching, loop closure, pose-graph optimisation), then build the map with every
    scan at its corrected pose. Several logs are chains corrected together
    (:func:`~gridmap_cli.mapping.correction.correct_logs`): joined into one frame by loop
    closures between them where they overlap, else each at its own poses. The result's
    ``corrections`` say what was done (and ``joint`` how logs were joined); its
    trajectory is the corrected one.

    Raises:
        GridmapError: bad input (the message names the file and record), impossible
            parameters, or no scan that could be placed.
    """
    from gridmap_cli.core.grid import DEFAULT_MAX_CELLS, OccupancyGrid, check_size
    read_options = read_options or ReadOptions()
    model = model or ModelSettings()
    poses = poses or PoseSettings()
    extents = extents or Extents()
    window = window or TimeWindow()
    check_resolution(resolution)
    logs = [Path(logs)] if isinstance(logs, (str, os.PathLike)) else [Path(p) for p in logs]
    if not logs:
        raise ParameterError("no log given")
    if correct is not None:
        check_correction(logs, poses)
    trajectory_warning = check_trajectories(poses, len(logs))
    started = time.perf_counter()
    models = _sensor_models(model)
    if extents.size is not None:
        assert extents.origin is not None  # Extents refuses one without the other
        # checked here: the grid itself may be made in the helper process, after decoding began
        check_size(extents.size[0], extents.size[1], resolution, DEFAULT_MAX_CELLS)
        check_map_memory(extents.size[0], extents.size[1], resolution)
        new_grid = functools.partial(
            OccupancyGrid.from_origin, extents.size[0], extents.size[1], resolution,
            extents.origin, model=models[""],
        )
    else:
        new_grid = functools.partial(OccupancyGrid.growing, resolution, model=models[""],
                                     max_cells=growth_budget())
    # The grid is made where ray casting runs: a helper process makes its own, so a fixed
    # map's storage is never allocated here as well.
    where = kernel if isinstance(kernel, KernelProcess) else choose_kernel(kernel, logs)
    inserter = BatchInserter(new_grid, models, model, on_progress, where)
    stats = inserter.stats
    stats.log_count = len(logs)
    if trajectory_warning:
        stats.warnings.append(trajectory_warning)
    corrections: list[LogCorrection] = []

    def report(progress: ReadProgress | None) -> None:
        stats.read = progress
        if on_progress is not None:
            on_progress(stats)

    joint: JointCorrection | None = None
    try:
        with short_switch_interval():
            if correct is not None and len(logs) > 1:
                joint = correct_logs(
                    logs, lambda p: open_log(p, read_options, format_name), poses,
                    read_options, correct, stats, window, report)
            for number, path in enumerate(logs, start=1):
                stats.log_name, stats.log_number, stats.read = path.name, number, None
                with open_log(path, read_options, format_name) as reader:
                    if correct is None:
                        plan = plan_log(reader, poses.for_log(number - 1), read_options)
                        stats.pose_sources.append(f"{path.name}: {plan.describe()}")
                    elif joint is not None:
                        corrected = joint.logs[number - 1]
                        corrections.append(corrected)
                        plan = corrected.plan
                        corrected.finished = time.perf_counter()
                        stats.pose_sources.append(f"{path.name}: {corrected.pose_source}")
                    else:
                        # pose correction (issue 13): a first pass's posed scans in, the
                        # corrected base poses out, the map's pass posed from them
                        first, settings = plan_correction(reader, poses, read_options, correct)
                        corrected = correct_log(reader, first, settings, stats, window,
                                                report, path)
                        corrections.append(corrected)
                        plan = corrected.plan
                        stats.pose_sources.append(f"{path.name}: {described(first)}")
                    for posed in posed_scans(reader, plan, stats, window, report, path,
                                             count_reader=correct is None):
                        inserter.add(posed)
                    stats.stage = "ray casting the last scans"
                    report(stats.read)
                    inserter.finish()
                    if correct is not None:
                        corrected.map_seconds = time.perf_counter() - corrected.finished
                    stats.stage = "reading"
                    stats.logs += 1
        grid = inserter.result()
    finally:
        inserter.close()
    check_observed(logs, stats, grid.observed_cells, inserter.hit_beams, extents, window)
    stats.stage = "cropping the map"
    report(stats.read)
    grid.release_scratch()
    # the grid goes with this call: the map may share its storage instead of copying it
    result_map = grid.to_map(margin_cells=extents.margin_cells, crop=extents.size is None,
                             share=True)
    stats.seconds = time.perf_counter() - started
    return BuildResult(result_map, inserter.trajectory, stats, corrections=corrections,
                       joint=joint)


def posed_scans(reader: LogReader, plan: LogPlan, stats: BuildStats,
                window: TimeWindow | None = None,
                report: Callable[[ReadProgress | None], None] | None = None,
                log: Path | None = None, *, count_reader: bool = True,
                tap: Callable[[Iterator[LogEvent]], Iterator[LogEvent]] | None = None,
                ) -> Iterator[PosedScan]:
    """One pass over an open log as ``plan`` says: its scans with their poses, in order.

    ``log`` is the log as the caller named it, for messages (default: the reader's path).
    ``count_reader=False``: the reader's bad records and warnings are not added to
    ``stats`` (a second pass: the reader keeps counting across passes, and the first pass
    counted them). ``tap`` sees the events inside the time window on their way to the
    resolver (the replay notes each topic's sensor frame there) and yields them on.

    The events stream from the reader (``report`` is told how far it has got) through the
    time window into a new pose resolver. ``stats`` counts the scans read and, once the
    pass is over, those skipped, the bad records and the warnings of the reader and the
    resolver. A pass whose poses only feed a pose correction counts into a
    ``BuildStats()`` of its own.

    Raises:
        PoseError: no scan of the log could be posed (the message names the log).
    """
    log = log or reader.path
    resolver = plan.resolver()
    events = reader.events(plan.read)
    if report is not None:
        events = reporting(events, reader, report)
    events = scan_filter(events, stats, window, name=str(log))
    if tap is not None:
        events = tap(events)
    try:
        yield from resolver.resolve(events)
    except PoseError as err:
        raise PoseError(f"{log}: {err}") from None
    for reason, count in resolver.skipped.items():
        stats.skip(reason, count)
    if count_reader:
        stats.bad_records += reader.read_stats.skipped_bad
        stats.warnings.extend(reader.read_stats.warnings)
    stats.warnings.extend(f"{log.name}: {w}" for w in resolver.warnings)


def check_observed(logs: Sequence[Path], stats: BuildStats, observed_cells: int,
                   hit_beams: int, extents: Extents, window: TimeWindow | None = None) -> None:
    """Refuse a build that read no scan, or whose scans observed no cell (what to try)."""
    names = ", ".join(str(p) for p in logs)
    if stats.scans_read == 0:
        raise InputError(f"{names}: no scans found (expected laser scans with ranges)")
    if window is not None and stats.skipped.get("outside_time_window", 0) == stats.scans_read:
        raise InputError(_empty_window(window, stats))
    if observed_cells == 0:
        if extents.size is not None and extents.origin is not None and hit_beams:
            raise InputError(
                f"{names}: {hit_beams} readings, but none inside the fixed map "
                f"(--size {extents.size[0]}x{extents.size[1]} at --origin "
                f"{extents.origin[0]:g},{extents.origin[1]:g}); move or enlarge it"
            )
        raise InputError(
            f"{names}: {stats.scans_used} scans placed, but not one "
            "reading was valid (all NaN, below the minimum range, or no-returns); try "
            "--clear-no-return or check --range-unit/--max-range"
        )


def _empty_window(window: TimeWindow, stats: BuildStats) -> str:
    """No scan inside the window: say where the window is and where the scans are."""
    bounds = ", ".join(f"{name} {_seconds(ns)} s" for name, ns in
                       (("--start", window.start_ns), ("--end", window.end_ns)) if ns is not None)
    spans = [(Path(name).name, f"{_seconds(first)}-{_seconds(last)} s")
             for name, (first, last) in stats.scan_spans.items()]
    if len(spans) == 1:
        where = f"the log's scans span {spans[0][1]}"
    else:
        where = "the logs' scans span " + "; ".join(f"{name}: {span}" for name, span in spans)
    if window.relative:
        where += " (counted from each log's first scan)"
    return f"no scans in the window ({bounds}); {where}"


def _seconds(ns: int) -> str:
    """Nanoseconds as seconds to the millisecond, without trailing zeros."""
    return f"{ns / 1e9:.3f}".rstrip("0").rstrip(".")


def _sensor_models(model: ModelSettings) -> dict[str, SensorModel]:
    """The default sensor model (key '') and one per topic with its own accuracy."""
    clamp = {"clamp_min": model.clamp[0], "clamp_max": model.clamp[1]}

    def make(accuracy: float) -> SensorModel:
        return SensorModel.from_accuracy(
            accuracy, clear_no_return=model.clear_no_return, **clamp
        )

    if model.accuracy is not None:
        default = make(model.accuracy)
    else:
        default = SensorModel.from_probabilities(
            model.hit, model.miss, clear_no_return=model.clear_no_return, **clamp
        )
    models = {"": default}
    for topic, accuracy in model.topic_accuracy.items():
        models[topic] = make(accuracy)
    return models
