"""A build's pose correction (``gridmap build --correct``, issue 13): the first pass of a log.

:func:`correct_log` streams one log's posed scans (poses from the log's own source:
inline, TF or odometry; none for a scan-only log) into
:func:`gridmap_cli.slam.correct_trajectory` and returns the plan of the second pass: the
same log posed from the corrected base poses (:meth:`LogPlan.with_trajectory`, as
``--trajectory`` does, the laser's mount still from the log), so the map is built by the
exact kernel as any other build.

Several logs (:func:`correct_logs`): every log's first pass feeds one chain of
:class:`gridmap_cli.slam.chains.ChainCorrection` (its own local SLAM), then the chains are
joined by loop closures between them and optimised as one graph, and each log's map
pass is posed from its chain's corrected poses (:class:`JointCorrection` says which logs
were joined, for the summary and ``--json``; each log's trajectory also gets files of its
own, :func:`per_log_trajectories`).

The reader counts its bad records and warnings across passes; the first pass counts them
into the build's statistics, and the map's pass must not count them again
(``posed_scans(..., count_reader=False)``).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Sequence
from contextlib import AbstractContextManager
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from gridmap_cli.core.records import Pose2D
from gridmap_cli.errors import ParameterError, PoseError
from gridmap_cli.loop_closures import LoopLine
from gridmap_cli.mapping.planning import LogPlan, plan_log
from gridmap_cli.mapping.settings import BuildStats, PoseSettings, TimeWindow
from gridmap_cli.readers.base import LogReader, ReadOptions, ReadProgress

if TYPE_CHECKING:
    from gridmap_cli.slam import CorrectionResult, CorrectionSettings
    from gridmap_cli.slam.chains import ChainsResult

SCAN_ONLY = "none (scan matching alone)"
"""The pose source a scan-only log's correction starts from, as the summary names it."""

#: what each stage of the correction counts, for the progress line
_UNITS = {"matching": "scans", "loop search": "keyframes", "optimisation": "solves",
          "joining chains": "pairs of logs"}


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
    pose_source: str = ""  # the first pass's, for the summary (a joint correction's)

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
    stats.phase = "map"
    finished = time.perf_counter()
    return LogCorrection(log, plan.with_trajectory(_samples(result)), result,
                         finished - started, finished)


@dataclass
class JointCorrection:
    """Several logs corrected together (:mod:`gridmap_cli.slam.chains`): one chain each.

    ``logs[c]`` is chain ``c``'s correction (its map's plan, its poses in the joined
    frame); ``result`` says how the chains were joined.
    """

    logs: list[LogCorrection]
    result: ChainsResult

    def summary(self) -> dict[str, object]:
        """Which logs were joined, to which and by how many closures, for ``--json``."""
        names = [str(c.log) for c in self.logs]
        r = self.result
        return {
            "groups": [[names[c] for c in group] for group in r.groups],
            "joins": [{"log": names[j.chain], "to": names[j.to], "closures": j.closures,
                       "prior": j.search != "global"} for j in r.joins],
            "unjoined": [names[c] for c in r.unjoined()],
            "closures_between_logs": len(r.closures),
            "searches_between_logs": r.searches,
            "final_error": round(r.final_error, 6),
            "seconds": {k: round(v, 3) for k, v in r.seconds.items()},
        }

    def summary_line(self) -> str:
        """How the logs were joined, for the build's summary line."""
        names = [c.log.name for c in self.logs]
        r = self.result
        parts = [f"{names[j.chain]} joined to {names[j.to]} by {j.closures} closures"
                 f"{'' if j.search != 'global' else ' (no prior)'}" for j in r.joins]
        parts += [f"{names[c]} not joined" for c in r.unjoined()]
        return "logs: " + (", ".join(parts) if parts else "one chain")


def shares_frame(plan: LogPlan) -> bool | None:
    """Whether a log's poses are in a frame other logs share (see ``ChainCorrection.add``).

    ``True``: inline poses and TF in a ``map`` frame (a common frame: the fleet
    simulator's robots, logs localised in one map). ``False``: a scan-only log (no frame
    at all). ``None``: odometry, or TF rooted in an ``odom`` frame, which may continue
    another log's frame (one robot's run split in two) or start at its own origin.
    """
    from gridmap_cli.core.tf_buffer import frame_name

    if plan.note == SCAN_ONLY:
        return False
    if plan.source == "inline":
        return True
    if plan.source == "tf" and frame_name(plan.fixed_frame or "map") == "map":
        return True
    return None


def correct_logs(logs: Sequence[Path],
                 open_reader: Callable[[Path], AbstractContextManager[LogReader]],
                 poses: PoseSettings, options: ReadOptions, settings: CorrectionSettings,
                 stats: BuildStats, window: TimeWindow | None,
                 report: Callable[[ReadProgress | None], None]) -> JointCorrection:
    """Correct several logs together: one first pass each (local SLAM), then the joining.

    ``open_reader(path)`` opens a log (a context manager). Each log is a chain; where
    logs overlap, closures between them join them into one frame (the first log's);
    a log that cannot be joined keeps its own poses, with a warning naming it.
    """
    from gridmap_cli.mapping.pipeline import posed_scans
    from gridmap_cli.slam.chains import ChainCorrection

    def progress(stage: str, done: int, total: int | None) -> None:
        stats.phase = f"correcting: {stage}"
        if stage != "matching":
            report(ReadProgress(done, total, _UNITS.get(stage, "steps")))

    started = time.perf_counter()
    joint = ChainCorrection(settings, on_progress=progress)
    plans: list[LogPlan] = []
    for number, log in enumerate(logs, start=1):
        stats.log_name, stats.log_number, stats.read = log.name, number, None
        stats.phase = "correcting: matching"
        with open_reader(log) as reader:
            first, chain_settings = plan_correction(reader, poses, options, settings)
            counted = BuildStats()
            joint.add(posed_scans(reader, first, counted, window, report, log),
                      settings=chain_settings, shared_frame=shares_frame(first))
            stats.bad_records += counted.bad_records
            stats.warnings.extend(counted.warnings)
            plans.append(first)
    result = joint.finish()
    corrections = []
    finished = time.perf_counter()
    for log, first, chain in zip(logs, plans, result.chains, strict=True):
        if len(chain.poses) == 0:
            raise PoseError(f"{log}: no scan could be posed for the correction")
        stats.warnings.extend(f"{log.name}: {w}" for w in chain.stats.warnings)
        corrections.append(LogCorrection(log, first.with_trajectory(_samples(chain)), chain,
                                         finished - started, finished,
                                         pose_source=described(first)))
    for c in result.unjoined():
        stats.warnings.append(
            f"{logs[c]}: not joined to the other logs (no loop closures between them "
            "agreed on where it lies): placed by its own poses")
    stats.phase = "map"
    return JointCorrection(corrections, result)


def _samples(result: CorrectionResult) -> list[tuple[int, Pose2D]]:
    """A correction's poses as the trajectory samples a plan takes."""
    poses = result.poses
    return [(int(t), Pose2D(float(x), float(y), float(a)))
            for t, x, y, a in zip(poses.stamp_ns.tolist(), poses.x.tolist(),
                                  poses.y.tolist(), poses.yaw.tolist(), strict=True)]


def check_correction(logs: Sequence[Path], poses: PoseSettings) -> None:
    """Refuse what a correction cannot do, before any log is read.

    Raises:
        ParameterError: poses that are not the log's own (a trajectory file or a fixed
            pose: there is nothing to correct, or nothing to correct from).
    """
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


def loop_lines(corrections: Sequence[LogCorrection],
               joint: JointCorrection | None = None) -> list[LoopLine]:
    """The accepted loop closures of every corrected log, at their corrected positions.

    A joint correction's lines name their logs (the stems), and include the closures
    between logs.
    """
    lines = []
    named = joint is not None
    stems = log_stems([c.log for c in corrections])
    for corrected in corrections:
        poses = corrected.result.poses
        stem = stems[corrected.log] if named else ""
        for c in corrected.result.loop_closures:
            lines.append(LoopLine(c.stamp_a_ns, c.stamp_b_ns, float(c.score),
                                  (float(poses.x[c.scan_a]), float(poses.y[c.scan_a])),
                                  (float(poses.x[c.scan_b]), float(poses.y[c.scan_b])),
                                  stem, stem))
    if joint is not None:
        for x in joint.result.closures:
            a = joint.logs[x.chain_a].result.poses
            b = joint.logs[x.chain_b].result.poses
            lines.append(LoopLine(x.stamp_a_ns, x.stamp_b_ns, float(x.score),
                                  (float(a.x[x.scan_a]), float(a.y[x.scan_a])),
                                  (float(b.x[x.scan_b]), float(b.y[x.scan_b])),
                                  stems[joint.logs[x.chain_a].log],
                                  stems[joint.logs[x.chain_b].log]))
    return lines


def per_log_trajectories(joint: JointCorrection
                         ) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """Each log's corrected trajectory, ``(stem, stamps, poses)``, for its own files."""
    out = []
    stems = log_stems([c.log for c in joint.logs])
    for corrected in joint.logs:
        p = corrected.result.poses
        out.append((stems[corrected.log], p.stamp_ns, np.stack([p.x, p.y, p.yaw], axis=1)))
    return out


def log_stems(logs: Sequence[Path]) -> dict[Path, str]:
    """Each log's name in its own files: its stem (``run`` for ``run.bag``).

    Logs whose stems are the same (``run.bag``, ``run.mcap``) go by their file names, and
    names still the same (``a/run.bag``, ``b/run.bag``) are numbered ``-2``, ``-3``...
    """
    counts: dict[str, int] = {}
    for log in logs:
        counts[log.stem] = counts.get(log.stem, 0) + 1
    stems: dict[Path, str] = {}
    used: set[str] = set()
    for log in logs:
        base = log.stem if counts[log.stem] == 1 else log.name
        stem, n = base, 1
        while stem in used:
            n += 1
            stem = f"{base}-{n}"
        used.add(stem)
        stems[log] = stem
    return stems
