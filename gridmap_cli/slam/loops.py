"""Loop-closure search: a keyframe against a finished submap, by branch and bound.

:class:`LoopMatcher` matches one keyframe into one submap around a predicted pose. The
submap's likelihood grid is rebuilt from its keyframes when first needed and kept in a
small cache (a few submaps: memory stays bounded however long the log), with its max
pyramid (:func:`~gridmap_cli.slam.likelihood.max_pyramid`). A match first tries the
prediction itself (refined): when the estimate is already good, as it is once earlier
closures corrected the graph, that is the match and costs a fraction of a millisecond.
Otherwise a depth-first branch and bound (:func:`~gridmap_cli.slam.matching.bnb_search`,
Hess et al. 2016) searches the whole window for the best pose scoring at least the
minimum score, and that pose is refined. Whether the graph believes a match is
:mod:`~gridmap_cli.slam.correction`'s consistency check.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gridmap_cli.slam.likelihood import LikelihoodGrid, max_pyramid
from gridmap_cli.slam.matching import bnb_search, point_cells, refine
from gridmap_cli.slam.points import angular_step
from gridmap_cli.slam.poses import Pose, between, wrap
from gridmap_cli.slam.settings import CorrectionSettings
from gridmap_cli.slam.submaps import FinishedSubmapGrids, Keyframes, Submap

_CACHED_SUBMAPS = 12


@dataclass(frozen=True)
class Candidate:
    """Keyframe ``keyframe`` matched into ``submap``: ``relative`` = anchor^-1 ∘ its pose."""

    submap: int
    anchor: int
    keyframe: int
    relative: Pose
    score: float


class LoopMatcher:
    """Matches keyframes into submaps (see the module docstring)."""

    def __init__(self, keyframes: Keyframes, submaps: list[Submap],
                 settings: CorrectionSettings) -> None:
        self.keyframes = keyframes
        self.submaps = submaps
        self.settings = settings
        self.searches = 0
        self.degenerate = 0
        self.constraints: list[float] = []
        self._grids = FinishedSubmapGrids(
            keyframes, submaps, settings.resolution, settings.sigma, settings.loop_fill_gap,
            lambda grid: (grid, max_pyramid(grid.field, settings.loop_depth)), _CACHED_SUBMAPS)

    def _grid(self, number: int) -> tuple[LikelihoodGrid, np.ndarray]:
        return self._grids[number]

    def match(self, number: int, k: int, predicted: Pose, window: float,
              angle: float) -> Candidate | None:
        """Match keyframe ``k`` into submap ``number`` near ``predicted`` (submap frame)."""
        s = self.settings
        points = self.keyframes.points[k]
        if len(points) < s.min_points:
            return None
        grid, pyramid = self._grid(number)
        if grid.empty:
            return None
        inv_res = 1.0 / s.resolution
        ox, oy = grid.offset
        self.searches += 1
        pose, score, normal = refine(grid.field, inv_res, ox, oy, points,
                                     np.asarray(predicted), s.w_occupied, s.w_translation,
                                     s.w_rotation, 20)
        if score < s.loop_quick_score:
            step = angular_step(points, s.resolution)
            n_angles = max(1, math.ceil(angle / step))
            angles = np.linspace(-n_angles * step, n_angles * step, 2 * n_angles + 1)
            cells = point_cells(points, predicted[0], predicted[1], predicted[2], angles,
                                inv_res, ox, oy)
            a, dx, dy, found = bnb_search(pyramid, cells, math.ceil(window * inv_res),
                                          s.loop_min_score)
            if found < 0:
                return None
            start = np.array([predicted[0] + dx * s.resolution,
                              predicted[1] + dy * s.resolution,
                              wrap(predicted[2] + angles[a])])
            pose, score, normal = refine(grid.field, inv_res, ox, oy, points, start,
                                         s.w_occupied, s.w_translation, s.w_rotation, 20)
            if score < s.loop_min_score:
                return None
        # a match that does not pin the pose down (a corridor: any shift along it scores
        # the same) is no evidence of where the keyframe is
        weakest = float(np.linalg.eigvalsh(normal[:2, :2])[0]) * s.resolution**2
        self.constraints.append(weakest)
        if weakest < s.loop_min_constraint:
            self.degenerate += 1
            return None
        matched = (float(pose[0]), float(pose[1]), float(pose[2]))
        anchor = self.submaps[number].first
        return Candidate(number, anchor, k, between(self.keyframes.local[anchor], matched),
                         float(score))
