"""Local SLAM: every scan matched against the active submap, keyframes inserted into it.

For each scan, the pose is predicted (from the previous pose and the odometry increment,
or at constant velocity without odometry), searched exhaustively in a small window on
the active submap's likelihood grid (correlative matching), then refined
(:func:`~gridmap_cli.slam.matching.refine`). A match that scores too low, has too few
points, or does not pin the pose down (a featureless corridor, open space) is a failure:
the scan keeps the prediction, and the failed stretch is recorded. Scans that moved far
enough from the last keyframe (the motion filter) become keyframes and are inserted into
the two active submaps (Cartographer's scheme: a new submap starts every half submap, so
each keyframe lands in two, and the older, fuller one is the matching target).

Every scan, keyframe or not, is kept as (its keyframe, its pose relative to it): 32
bytes, so the final trajectory has every scan at its corrected pose.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from gridmap_cli.core.records import PosedScan
from gridmap_cli.slam.likelihood import LikelihoodGrid
from gridmap_cli.slam.matching import bnb_search, exhaustive_search, point_cells, refine
from gridmap_cli.slam.points import angular_step, scan_points
from gridmap_cli.slam.poses import Pose, between, compose, wrap
from gridmap_cli.slam.settings import CorrectionSettings
from gridmap_cli.slam.submaps import Keyframes, Submap, map_points


@dataclass
class ScanLinks:
    """Per input scan: its stamp, its keyframe and its pose relative to that keyframe."""

    stamp_ns: list[int] = field(default_factory=list)
    keyframe: list[int] = field(default_factory=list)
    relative: list[Pose] = field(default_factory=list)
    failed: list[bool] = field(default_factory=list)


@dataclass
class MatchOutcome:
    """One scan's match: the pose, whether it succeeded, and why not."""

    pose: Pose
    ok: bool
    score: float
    reason: str = ""


class LocalSlam:
    """Tracks one chain's scans (feed them in time order with :meth:`add`)."""

    def __init__(self, settings: CorrectionSettings) -> None:
        self.settings = settings
        self.keyframes = Keyframes()
        self.submaps: list[Submap] = []
        self.active: list[Submap] = []
        self.links = ScanLinks()
        self._previous: Pose | None = None
        self._previous_odometry: Pose | None = None
        self._odometry_anchor: Pose | None = None
        self._velocity: Pose = (0.0, 0.0, 0.0)
        self._last_stamp = 0

    def add(self, scan: PosedScan) -> None:
        """Track one scan."""
        s = self.settings
        odometry = (scan.base_pose.x, scan.base_pose.y, scan.base_pose.yaw)
        points = scan_points(scan, s.min_range, s.max_range, s.voxel)
        index = len(self.links.stamp_ns)
        if self._previous is None:
            outcome = MatchOutcome(odometry if s.odometry else (0.0, 0.0, 0.0), True, 1.0)
        else:
            prediction = self._predict(odometry)
            outcome = self._match(points, prediction, s.odometry)
            if not outcome.ok and s.odometry and outcome.reason == "low score":
                # odometry can stall and then jump, or turn wrongly (seen in real logs): try
                # the motion of the last matched step in the scan-only window before giving
                # up, and take it only when it scores well (a wide window finds something)
                second = self._match(points, compose(self._previous, self._velocity), False)
                if second.ok and second.score >= s.fallback_min_score:
                    outcome = second
        pose = outcome.pose
        if self._previous is not None:
            self._velocity = between(self._previous, pose) if outcome.ok else (0.0, 0.0, 0.0)
        self._previous = pose
        last = self._previous_odometry
        if last is None or odometry != last:
            # odometry that stalls repeats its last pose and then jumps by all the motion
            # since (seen in mit-csail): predict from the pose it last moved at, so that
            # the motion matched during the stall is not counted twice
            self._odometry_anchor, self._previous_odometry = pose, odometry
        if self._is_keyframe(pose, scan.scan.stamp_ns):
            k = self.keyframes.add(points, pose, odometry, scan.scan.stamp_ns, index, outcome.ok)
            self._insert(k, points, pose)
        k = len(self.keyframes) - 1
        self.links.stamp_ns.append(scan.scan.stamp_ns)
        self.links.keyframe.append(k)
        self.links.relative.append(between(self.keyframes.local[k], pose))
        self.links.failed.append(not outcome.ok)
        self._last_stamp = scan.scan.stamp_ns

    def finish(self) -> None:
        """Close the active submaps (their grids are dropped)."""
        for submap in self.active:
            submap.grid = None
        self.active = []

    def _predict(self, odometry: Pose) -> Pose:
        assert self._previous is not None and self._previous_odometry is not None
        if self.settings.odometry:
            assert self._odometry_anchor is not None
            stalled = between(self._odometry_anchor, self._previous)
            if not self._is_motion(stalled):
                # a stop, not a stall: the matches' jitter while standing is not motion
                return compose(self._previous, between(self._previous_odometry, odometry))
            return compose(self._odometry_anchor, between(self._previous_odometry, odometry))
        return compose(self._previous, self._velocity)

    def _match(self, points: np.ndarray, prediction: Pose, narrow: bool) -> MatchOutcome:
        """Match around ``prediction``: the odometry window when ``narrow``, else the wide one."""
        s = self.settings
        if not self.active or self.active[0].grid is None or self.active[0].grid.empty:
            return MatchOutcome(prediction, False, 0.0, "no map yet")
        if len(points) < s.min_points:
            return MatchOutcome(prediction, False, 0.0, "too few points")
        grid: LikelihoodGrid = self.active[0].grid
        inv_res = 1.0 / s.resolution
        ox, oy = grid.offset
        if s.search_below > 0 and narrow:
            pose, score, normal = refine(grid.field, inv_res, ox, oy, points,
                                         np.asarray(prediction), s.w_occupied,
                                         s.w_translation, s.w_rotation, 20)
            if score >= s.search_below and _within(pose, prediction, s.local_window,
                                                   s.local_angle):
                return self._checked(pose, score, normal, prediction)
        window = s.local_window if narrow else s.scan_only_window
        angle = s.local_angle if narrow else s.scan_only_angle
        step = angular_step(points, s.resolution)
        n_angles = max(1, math.ceil(angle / step))
        angles = np.linspace(-n_angles * step, n_angles * step, 2 * n_angles + 1)
        cells = point_cells(points, prediction[0], prediction[1], prediction[2], angles,
                            inv_res, ox, oy)
        cells_window = math.ceil(window * inv_res)
        if s.local_depth > 0:
            # coarse to fine (Olson 2009): the max pyramid bounds every block of offsets,
            # so the result is the exhaustive search's best (off by default: at the local
            # window the pyramid's upkeep costs more than the lookups it saves)
            a, dx, dy, found = bnb_search(grid.levels, cells, cells_window, 0.0)
        else:
            a, dx, dy, found = exhaustive_search(grid.field, cells, cells_window)
        if found <= 0:
            a, dx, dy = n_angles, 0, 0
        start = np.array([prediction[0] + dx * s.resolution, prediction[1] + dy * s.resolution,
                          wrap(prediction[2] + angles[a])])
        pose, score, normal = refine(grid.field, inv_res, ox, oy, points, start, s.w_occupied,
                                     s.w_translation, s.w_rotation, 20)
        return self._checked(pose, score, normal, prediction)

    def _checked(self, pose: np.ndarray, score: float, normal: np.ndarray,
                 prediction: Pose) -> MatchOutcome:
        """The match, or the prediction when it scores too low or is degenerate."""
        s = self.settings
        result = (float(pose[0]), float(pose[1]), float(pose[2]))
        if score < s.min_local_score:
            return MatchOutcome(prediction, False, score, "low score")
        if s.min_constraint > 0:
            weakest = float(np.linalg.eigvalsh(normal[:2, :2])[0]) * s.resolution**2
            if weakest < s.min_constraint:
                return MatchOutcome(prediction, False, score, "degenerate")
        return MatchOutcome(result, True, score)

    def _is_motion(self, motion: Pose) -> bool:
        """Whether ``motion`` is as large as the motion filter's thresholds."""
        s = self.settings
        return (math.hypot(motion[0], motion[1]) >= s.keyframe_distance
                or abs(wrap(motion[2])) >= s.keyframe_angle)

    def _is_keyframe(self, pose: Pose, stamp_ns: int) -> bool:
        s = self.settings
        if not len(self.keyframes):
            return True
        last = self.keyframes.local[-1]
        return (math.hypot(pose[0] - last[0], pose[1] - last[1]) >= s.keyframe_distance
                or abs(wrap(pose[2] - last[2])) >= s.keyframe_angle
                or (stamp_ns - self.keyframes.stamp_ns[-1]) >= s.keyframe_seconds * 1e9)

    def _insert(self, k: int, points: np.ndarray, pose: Pose) -> None:
        s = self.settings
        half = max(1, s.submap_keyframes // 2)
        if not self.active or self.active[-1].size >= half:
            submap = Submap(k, k - 1, LikelihoodGrid(s.resolution, s.sigma, s.local_depth))
            self.submaps.append(submap)
            self.active.append(submap)
        world = map_points(points, pose, s.fill_gap, min(s.resolution, s.sigma))
        for submap in self.active:
            assert submap.grid is not None
            submap.grid.insert(world)
            submap.last = k
        if self.active[0].size >= s.submap_keyframes:
            self.active[0].grid = None
            self.active.pop(0)


def _within(pose: Pose | np.ndarray, centre: Pose, distance: float, angle: float) -> bool:
    """Whether ``pose`` is within ``distance`` and ``angle`` of ``centre``."""
    return (math.hypot(pose[0] - centre[0], pose[1] - centre[1]) <= distance
            and abs(wrap(pose[2] - centre[2])) <= angle)
