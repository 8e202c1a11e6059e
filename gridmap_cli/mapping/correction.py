"""A build's pose correction (``gridmap build --correct``, issue 13): the first pass of a log.

:func:`correct_log` streams one log's posed scans (poses from the log's own source:
inline, TF or odometry; none for a scan-only log) into
:func:`gridmap_cli.slam.correct_trajectory` and returns the plan of the second pass: the
same log posed from the corrected base poses (:meth:`LogPlan.with_trajectory`, as
``--trajectory`` does, the laser's mount still from the log), so the map is built by the
exact kernel as any other build.

The reader counts its bad records and warnings across passes; the first pass counts them
into the build's statistics, and the map's pass must not count them again
(``posed_scans(..., count_reader=False)``).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from gridmap_cli.core.records import Pose2D
from gridmap_cli.errors import ParameterError, PoseError
from gridmap_cli.loop_closures import LoopLine
from gridmap_cli.mapping.planning import LogPlan, plan_log
from gridmap_cli.mapping.settings import BuildStats, PoseSettings, TimeWindow
from gridmap_cli.readers.base import LogReader, ReadOptions, ReadProgress

if TYPE_CHECKING:
    from gridmap_cli.slam import CorrectionResult, CorrectionSettings

SCAN_ONLY = "none (scan matching alone)"
"""The pose source a scan-only log's correction starts from, as the summary names it."""

#: what each stage of the correction counts, for the progress line
_UNITS = {"matching": "scans", "loop search": "keyframes", "optimisation": "solves"}


@dataclass
class LogCorrection:
    """One log's correction: the plan its map is built from and what the correction did.

    ``seconds`` is the correction's time (its first pass included), ``finished`` when it
    ended (``time.perf_counter``), ``map_seconds`` the map's pass over the log after it.
    """

    log: Path
    plan: LogPlan
    result: CorrectionResult
    seconds: float
    finished: float = 0.0
    map_seconds: float = 0.0

    def summary(self) -> dict[str, object]:
        """What the correction did, for ``--json``: the slam statistics plus the log."""
        stats = self.result.stats
        start = int(self.result.poses.stamp_ns[0]) if len(self.result.poses) else 0
        return {
            "log": str(self.log),
            **stats.as_dict(),
            "odometry_kept_s": [[round((a - start) / 1e9, 3), round((b - start) / 1e9, 3)]
                                for a, b in stats.failed_stretches],
            "total_seconds": round(self.seconds, 3),
            "map_seconds": round(self.map_seconds, 3),
        }


def plan_correction(reader: LogReader, poses: PoseSettings, options: ReadOptions,
                    settings: CorrectionSettings) -> tuple[LogPlan, CorrectionSettings]:
    """The first pass's plan, and the settings it is corrected with.

    A log that gives no poses at all (no inline poses, no TF, no odometry) is a scan-only
    log: its scans are posed at the identity and matched without odometry
    (``CorrectionSettings.odometry = False``). A source asked for explicitly still fails
    as without ``--correct``.
    """
    try:
        return plan_log(reader, poses, options), settings
    except PoseError:
        if poses.source != "auto":
            raise
    still = dataclasses.replace(poses, fixed_pose=Pose2D(0.0, 0.0, 0.0))
    plan = dataclasses.replace(plan_log(reader, still, options), note=SCAN_ONLY)
    return plan, dataclasses.replace(settings, odometry=False)


def correct_log(reader: LogReader, plan: LogPlan, settings: CorrectionSettings,
                stats: BuildStats, window: TimeWindow | None,
                report: Callable[[ReadProgress | None], None], log: Path) -> LogCorrection:
    """Correct one log's poses: the first pass, the correction, the map's plan.

    ``stats`` gets the reader's bad records and warnings (counted once, here), the first
    pass's pose warnings and the correction's warnings (failed stretches); ``report`` is
    the build's progress callback (``stats.phase`` names the stage).

    Raises:
        ParameterError: GTSAM is not installed.
        PoseError: no scan of the log could be posed.
    """
    from gridmap_cli.mapping.pipeline import posed_scans
    from gridmap_cli.slam import correct_trajectory

    started = time.perf_counter()
    first = BuildStats()
    stats.phase = "correcting: matching"

    def progress(stage: str, done: int, total: int | None) -> None:
        stats.phase = f"correcting: {stage}"
        if stage != "matching":  # while matching, the reader's progress is the stage's
            report(ReadProgress(done, total, _UNITS.get(stage, "steps")))

    scans = posed_scans(reader, plan, first, window, report, log)
    result = correct_trajectory(scans, settings=settings, on_progress=progress)
    stats.bad_records += first.bad_records
    stats.warnings.extend(first.warnings)
    stats.warnings.extend(f"{log.name}: {w}" for w in result.stats.warnings)
    poses = result.poses
    trajectory = [(int(t), Pose2D(float(x), float(y), float(a)))
                  for t, x, y, a in zip(poses.stamp_ns.tolist(), poses.x.tolist(),
                                        poses.y.tolist(), poses.yaw.tolist(), strict=True)]
    stats.phase = "map"
    finished = time.perf_counter()
    return LogCorrection(log, plan.with_trajectory(trajectory), result, finished - started,
                         finished)


def check_correction(logs: Sequence[Path], poses: PoseSettings) -> None:
    """Refuse what a correction cannot do, before any log is read.

    Raises:
        ParameterError: several logs (each would be a chain of its own, and joining
            chains is not done yet), or poses that are not the log's own (a trajectory
            file or a fixed pose: there is nothing to correct, or nothing to correct from).
    """
    if len(logs) > 1:
        raise ParameterError(
            f"--correct corrects one log at a time ({len(logs)} given): correct each with "
            "its own build, or build them together from their corrected trajectories")
    if poses.trajectory is not None or poses.source == "trajectory":
        raise ParameterError("--correct corrects the log's own poses; it does not go with "
                             "--trajectory (a corrected trajectory is rebuilt without it)")
    if poses.fixed_pose is not None or poses.source == "fixed":
        raise ParameterError("--correct does not go with --pose (a scan-only log is "
                             "corrected from scan matching alone without it)")


def described(plan: LogPlan) -> str:
    """The first pass's pose source, for the summary: ``odom (/odom), corrected``."""
    if plan.note == SCAN_ONLY:
        return f"{SCAN_ONLY}, corrected"
    return f"{plan.describe()}, corrected"


def loop_lines(corrections: Sequence[LogCorrection]) -> list[LoopLine]:
    """The accepted loop closures of every corrected log, at their corrected positions."""
    lines = []
    for corrected in corrections:
        poses = corrected.result.poses
        for c in corrected.result.loop_closures:
            lines.append(LoopLine(c.stamp_a_ns, c.stamp_b_ns, float(c.score),
                                  (float(poses.x[c.scan_a]), float(poses.y[c.scan_a])),
                                  (float(poses.x[c.scan_b]), float(poses.y[c.scan_b]))))
    return lines
