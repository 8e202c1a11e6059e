"""What pose correction does (its parameters) and what it reports (its result).

The defaults are one set for every log (chosen by measurement on the five Freiburg
benchmark bags, see ``docs/correction.md``); a user never has to tune them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray


@dataclass(frozen=True)
class CorrectionSettings:
    """The parameters of pose correction (lengths in metres, angles in radians).

    Attributes:
        odometry: whether the logs' base poses are odometry to predict from and constrain
            with; ``False`` for scan-only logs (every base pose the identity): the next
            pose is predicted at constant velocity and searched in a wider window.
        resolution: cell size of the matching grids.
        sigma: fall-off of the likelihood around each point (Gaussian sigma).
        min_range, max_range: returns outside this band are not matched.
        voxel: points are thinned to keep consecutive ones at least this far apart.
        fill_gap: submaps fill the wall between consecutive points on one surface closer
            than this, at a step of ``min(resolution, sigma)`` (0: points only; a narrow
            likelihood around lone dots sags between them and matching snaps onto the
            dots), ``loop_fill_gap`` in the grids of the loop search.
        keyframe_distance, keyframe_angle, keyframe_seconds: a scan becomes a keyframe
            (a graph node, inserted into the submaps) when it moved this far, turned this
            much, or this long passed since the last keyframe (Cartographer's motion filter).
        submap_keyframes: keyframes per submap; a new submap starts every half of it, so
            each keyframe is in two submaps and matching always sees a well-filled one.
        local_window, local_angle: the correlative search window around the prediction
            (half-widths); ``scan_only_window``, ``scan_only_angle`` without odometry.
        search_below: the correlative search runs only when refining the prediction alone
            scores below this (0: always search).
        local_depth: levels of the active submaps' max pyramid for the local search
            (coarse to fine, exact; 0: an exhaustive search on the fine grid).
        w_occupied, w_translation, w_rotation: the refinement's weights (Cartographer's
            occupied-space, translation and rotation weights).
        min_local_score: a match scoring less (mean likelihood) is a failure: the pose
            falls back to the prediction (odometry) and the stretch is reported.
        fallback_min_score: a match that fails at the odometry's prediction is tried again
            at the last matched motion, in the wide window; that second match is taken only
            when it scores at least this (a wide window finds something almost anywhere).
        min_points: fewer valid points than this: no match attempted.
        min_constraint: a match whose weakest direction (smallest eigenvalue of the
            points' normal matrix, per point and cell²) is below this is degenerate (a
            featureless corridor): odometry is kept for that scan.
        loop_window, loop_angle: the largest branch-and-bound window of loop closures
            (half-widths). The window grows with the path travelled between the submap and
            the keyframe, from ``loop_base_window``/``loop_base_angle`` by ``loop_drift``
            metres and ``loop_angle_drift`` radians per metre: local SLAM cannot have
            drifted more than that, so a match outside it (perceptual aliasing: another,
            identical room) is never even searched for.
        loop_depth: levels of the max pyramid (the coarsest step is ``2^depth`` cells).
        loop_min_score: loop candidates must score at least this (mean likelihood).
        loop_min_constraint: loop matches whose weakest translation direction (smallest
            eigenvalue of the points' normal matrix, per point, in cells) is below this
            are degenerate (a corridor) and dropped.
        loop_quick_score: a keyframe whose predicted pose, refined, scores at least this
            in the submap is taken as matched there without the window search.
        loop_every: search loop closures for every ``loop_every``-th keyframe.
        loop_max_distance: a submap is searched for a keyframe estimated within this of
            one of the submap's keyframes, plus ``loop_drift`` per metre travelled since
            the last closure (at most ``loop_window``).
        loop_submaps: at most this many submaps (the nearest) are searched per keyframe.
        optimise_every, optimise_gap: the graph is solved after this many new closures, or
            this many keyframes after the last solve when a closure came since;
        urgent_gap: and this many keyframes after the last solve when a closure disagreed
            with the estimate by more than the allowed residual.
        odometry_edges: whether the graph also holds the odometry's increments over
            ``odometry_span`` keyframes (with a
            noise measured on the log, see :mod:`~gridmap_cli.slam.correction`),
            ``odometry_doubt`` times that noise (``odometry_angle_doubt`` more in heading:
            a heading error grows into position error with every metre).
        slip_sigmas: a run of ``odometry_span`` keyframes whose heading change by local
            SLAM differs from the odometry's by more than this many times the log's robust
            spread of that difference is a slip of matching (a scan snapped onto another
            wall): its local-SLAM edges are as loose as a failed match's, so the odometry
            carries the span (0: off).
        sequential_sigma, sequential_angle_sigma: noise of the local-SLAM increments between
            consecutive keyframes, per keyframe step.
        loop_sigma, loop_angle_sigma: noise of a loop closure.
        huber: the robust kernel's threshold (in sigmas) on loop closures.
        max_loop_residual, max_loop_angle_residual: after optimisation, loop closures the
            graph disagrees with by more than this are dropped (the consistency check).
    """

    odometry: bool = True
    resolution: float = 0.05
    sigma: float = 0.025
    min_range: float = 0.1
    max_range: float = 30.0
    voxel: float = 0.05
    fill_gap: float = 0.15
    loop_fill_gap: float = 0.15
    keyframe_distance: float = 0.2
    keyframe_angle: float = math.radians(2.0)
    keyframe_seconds: float = 5.0
    submap_keyframes: int = 90
    local_window: float = 0.1
    local_angle: float = math.radians(5.0)
    scan_only_window: float = 0.3
    scan_only_angle: float = math.radians(15.0)
    search_below: float = 0.6
    local_depth: int = 0
    w_occupied: float = 1.0
    w_translation: float = 1.0
    w_rotation: float = 1.0
    min_local_score: float = 0.4
    fallback_min_score: float = 0.6
    min_points: int = 20
    min_constraint: float = 0.0
    loop_window: float = 7.0
    loop_angle: float = math.radians(30.0)
    loop_base_window: float = 0.5
    loop_base_angle: float = math.radians(5.0)
    loop_drift: float = 0.05
    loop_angle_drift: float = math.radians(0.5)
    loop_depth: int = 7
    loop_min_score: float = 0.55
    loop_min_constraint: float = 0.0
    loop_quick_score: float = 0.6
    loop_every: int = 3
    loop_max_distance: float = 2.0
    loop_submaps: int = 2
    optimise_every: int = 100
    optimise_gap: int = 300
    urgent_gap: int = 30
    odometry_edges: bool = True
    odometry_span: int = 10
    odometry_doubt: float = 1.0
    odometry_angle_doubt: float = 1.0
    slip_sigmas: float = 12.0
    sequential_sigma: float = 0.02
    sequential_angle_sigma: float = math.radians(0.5)
    loop_sigma: float = 0.05
    loop_angle_sigma: float = math.radians(1.0)
    huber: float = 3.0
    max_loop_residual: float = 0.3
    max_loop_angle_residual: float = math.radians(3.0)


@dataclass
class CorrectedPoses:
    """The corrected base pose of every input scan, in input order."""

    stamp_ns: NDArray[np.int64]
    x: NDArray[np.float64]
    y: NDArray[np.float64]
    yaw: NDArray[np.float64]

    def __len__(self) -> int:
        return len(self.stamp_ns)


@dataclass(frozen=True)
class LoopClosure:
    """An accepted loop closure: keyframe ``scan_b`` matched into the submap of ``scan_a``.

    ``scan_a``/``scan_b`` are input scan indices (``scan_a`` the submap's anchor, its
    first keyframe), with their stamps; ``relative`` the matched base pose of ``scan_b``
    seen from ``scan_a``'s (``(x, y, yaw)``); ``score`` the match's mean likelihood.
    """

    scan_a: int
    scan_b: int
    stamp_a_ns: int
    stamp_b_ns: int
    relative: tuple[float, float, float]
    score: float


@dataclass
class CorrectionStats:
    """What the correction did, for the build's summary line and ``--json``."""

    scans: int = 0
    keyframes: int = 0
    submaps: int = 0
    loops_tried: int = 0
    loops_accepted: int = 0
    loops_rejected: int = 0
    final_error: float = math.nan
    odometry_sigma: tuple[float, float] | None = None
    seconds: dict[str, float] = field(default_factory=dict)
    failed_stretches: list[tuple[int, int]] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)

    def add_time(self, stage: str, seconds: float) -> None:
        """Count ``seconds`` spent in ``stage``."""
        self.seconds[stage] = self.seconds.get(stage, 0.0) + seconds

    def summary(self) -> str:
        """One line: ``6705 keyframes, 75 submaps, loops 900 tried / 600 accepted ...``."""
        times = ", ".join(f"{k} {v:.1f} s" for k, v in self.seconds.items())
        failed = f", odometry kept in {len(self.failed_stretches)} stretches" if (
            self.failed_stretches) else ""
        return (f"{self.scans} scans, {self.keyframes} keyframes, {self.submaps} submaps, "
                f"loop closures {self.loops_tried} tried / {self.loops_accepted} accepted / "
                f"{self.loops_rejected} rejected, final error {self.final_error:.4g}"
                f"{failed}; {times}")

    def as_dict(self) -> dict[str, object]:
        """The statistics as plain JSON-able values."""
        return {
            "scans": self.scans, "keyframes": self.keyframes, "submaps": self.submaps,
            "loop_closures": {"tried": self.loops_tried, "accepted": self.loops_accepted,
                              "rejected": self.loops_rejected},
            "final_error": self.final_error, "seconds": dict(self.seconds),
            "failed_stretches_ns": [list(s) for s in self.failed_stretches],
            "warnings": list(self.warnings),
        }


@dataclass
class CorrectionResult:
    """What :func:`~gridmap_cli.slam.correct_trajectory` returns."""

    poses: CorrectedPoses
    stats: CorrectionStats
    loop_closures: list[LoopClosure]
