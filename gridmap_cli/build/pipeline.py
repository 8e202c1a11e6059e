"""The build: logs -> readers -> pose resolver -> grid, streaming, with its statistics.

This is the library function behind ``gridmap build``: it knows no click and prints
nothing (progress goes to a callback). Its parts: :mod:`~gridmap_cli.build.settings` (what to
do), :mod:`~gridmap_cli.build.planning` (how to read each log), :mod:`~gridmap_cli.build.insertion`
(ray casting on a worker thread). Memory stays bounded by the grid plus the
resolver's small buffer: scans are inserted as they stream out of the readers, and the
trajectory (one pose per scan, 32 bytes each, see :class:`Trajectory`) is the only thing
kept per scan.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from gridmap_cli.build.insertion import BatchInserter, Trajectory, short_switch_interval
from gridmap_cli.build.inspection import inspect_log
from gridmap_cli.build.kernel_process import choose_kernel
from gridmap_cli.build.planning import describe_source, plan_log, scan_filter
from gridmap_cli.build.settings import (
    BuildStats,
    Extents,
    ModelSettings,
    PoseSettings,
    ProgressCallback,
    TimeWindow,
)
from gridmap_cli.core.records import GridMap
from gridmap_cli.errors import InputError, ParameterError
from gridmap_cli.readers.base import ReadOptions
from gridmap_cli.readers.registry import open_log

__all__ = [
    "BuildResult",
    "BuildStats",
    "Extents",
    "ModelSettings",
    "PoseSettings",
    "TimeWindow",
    "Trajectory",
    "build_map",
    "inspect_log",
    "plan_log",
]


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
    kernel: str = "auto",
) -> BuildResult:
    """Build one map from ``logs``, streaming each through its reader and the pose resolver.

    ``kernel`` says where ray casting runs: ``"thread"`` (a worker thread of this
    process), ``"process"`` (a helper process, see :mod:`~gridmap_cli.build.kernel_process`) or
    ``"auto"``: the value of the environment variable ``GRIDMAP_KERNEL`` when set, else
    the helper when this process has not loaded the kernel yet and the logs are large
    enough (:data:`~gridmap_cli.build.kernel_process.HELPER_MIN_BYTES`) for its start-up to pay
    off. The map is the same.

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
        empty = OccupancyGrid.from_corner(
            extents.size[0], extents.size[1], resolution, extents.origin, model=models[""]
        )
    else:
        empty = OccupancyGrid.growing(resolution, model=models[""])
    # No reference to the empty grid stays here: a helper process gets its own copy.
    inserter = BatchInserter(empty, models, model, on_progress, choose_kernel(kernel, logs))
    del empty
    stats = inserter.stats
    try:
        with short_switch_interval():
            for path in logs:
                with open_log(Path(path), read_options, format_name) as reader:
                    reader.options, resolver = plan_log(reader, poses, read_options)
                    stats.pose_sources.append(f"{Path(path).name}: {describe_source(resolver)}")
                    events = scan_filter(reader.events(), stats, window or TimeWindow())
                    for posed in resolver.resolve(events):
                        inserter.add(posed)
                    inserter.finish()
                    for reason, count in resolver.stats.items():
                        stats.skip(reason, count)
                    stats.bad_records += reader.stats.skipped_bad
                    stats.warnings.extend(reader.stats.warnings)
                    stats.logs += 1
        grid = inserter.result()
    finally:
        inserter.close()
    check_observed(logs, stats, grid.observed_cells, inserter.hit_beams, extents)
    result_map = grid.to_map(margin_cells=extents.margin_cells, crop=extents.size is None)
    stats.seconds = time.perf_counter() - started
    return BuildResult(result_map, inserter.trajectory, stats)


def check_observed(logs: Sequence[Path], stats: BuildStats, observed_cells: int,
                   hit_beams: int, extents: Extents) -> None:
    """Refuse a build that read no scan, or whose scans observed no cell (what to try)."""
    names = ", ".join(str(p) for p in logs)
    if stats.scans_read == 0:
        raise InputError(f"{names}: no scans found (expected laser scans with ranges)")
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
