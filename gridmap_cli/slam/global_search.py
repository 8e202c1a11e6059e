"""Where a keyframe lies in a submap with no prior at all, and which placements agree.

Hess et al. 2016's global localisation, used to join chains (logs) whose odometry each
starts at its own origin (:mod:`~gridmap_cli.slam.chains`), and usable for any keyframe
whose estimate cannot be trusted (a long unclosed loop):

* :meth:`SubmapSearch.search` is a branch and bound over the submap's whole translation
  range and every rotation (:func:`~gridmap_cli.slam.matching.bnb_search` on the submap's
  max pyramid, :func:`~gridmap_cli.slam.likelihood.max_pyramid`, depth first), at a high
  minimum score, then the refinement (:func:`~gridmap_cli.slam.matching.refine`);
  :meth:`SubmapSearch.search_near` is the usual windowed search around a prediction
  (as :class:`~gridmap_cli.slam.loops.LoopMatcher`, for points of another chain).
* The pyramid is padded with ``2^depth - 1`` empty cells below and left of the grid, so a
  coarse candidate whose block starts outside the grid still bounds the fine candidates
  inside it (without the padding, such blocks score 0 and the search could miss a match
  near the grid's low edges: a window as large as the grid puts many candidates there).
* :func:`agreeing_placement` is the consistency check before two chains are joined: every
  match implies a placement of one chain's frame in the other's; the placement that the
  most keyframes agree with wins if enough agree and no other placement has nearly as
  many (two identical rooms give two placements with equal support: no join).

A submap's grid and pyramid are rebuilt from its keyframes when first searched and kept
in a small cache, as the loop search does, so memory stays bounded.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from gridmap_cli.slam.likelihood import LikelihoodGrid, max_pyramid
from gridmap_cli.slam.matching import bnb_search, point_cells, refine
from gridmap_cli.slam.points import PointArray, angular_step
from gridmap_cli.slam.poses import Pose, between, compose, inverse, wrap
from gridmap_cli.slam.settings import CorrectionSettings
from gridmap_cli.slam.submaps import FinishedSubmapGrids, Keyframes, Submap

_CACHED = 8  # submaps whose padded pyramids are kept (about 6 MB each for a 15 m submap)


@dataclass(frozen=True)
class GlobalSearchSettings:
    """How chains are joined (one set for every log; the reasons in docs/correction.md).

    Attributes:
        min_score: a whole-submap match must score at least this (mean likelihood): higher
            than the windowed search's 0.55, since it has thousands of times the chances
            to find a wrong match.
        every: keyframes of a chain searched with no prior (every ``every``-th).
        max_searches: whole-submap searches per pair of chains at most (bounds the time
            a pair that does not overlap costs).
        decide_after: the search with no prior goes on until this many keyframes found a
            match (or the searches run out) before it decides, so that a rival placement
            (the same corridor elsewhere) has its chance to show.
        agree_distance, agree_angle: two matches agree on a placement when they put a
            keyframe within this of each other, plus ``agree_drift`` metres and
            ``agree_angle_drift`` radians per metre of the searched chain's path between
            their keyframes (what its local SLAM can drift there, as the loop search's
            drift gate), at most ``agree_max_distance`` and ``agree_max_angle``.
        min_agreeing: keyframes that must agree on a placement before chains are joined
            (around a prior); ``no_prior_agreeing`` with no prior (a repeating building
            gave a wrong placement 4 keyframes against the truth's 2, on aces).
        ambiguity: the winning placement needs this many times the keyframes of any
            placement disagreeing with it.
        prior_distance, prior_angle: a placement found around a prior that is not trusted
            (odometry that may continue another log's frame) is kept only this close to
            it: a frame that really continues needs no more, and a wrong match within the
            window (the truth may lie outside it) is no evidence; beyond, the search with
            no prior decides.
        depth: levels of the max pyramid of the whole-submap search.
        points: a keyframe's points thinned (evenly along the scan) to at most this many
            for the whole-submap search (its cost grows with them; the refinement of the
            match found uses them all).
    """

    min_score: float = 0.8
    every: int = 4
    max_searches: int = 400
    decide_after: int = 12
    agree_distance: float = 0.3
    agree_angle: float = math.radians(3.0)
    agree_drift: float = 0.05
    agree_angle_drift: float = math.radians(0.5)
    agree_max_distance: float = 3.0
    agree_max_angle: float = math.radians(15.0)
    min_agreeing: int = 3
    no_prior_agreeing: int = 6
    ambiguity: float = 2.0
    prior_distance: float = 1.0
    prior_angle: float = math.radians(10.0)
    depth: int = 7
    points: int = 100


@dataclass(frozen=True)
class SubmapMatch:
    """A keyframe's pose in a submap's chain frame (local SLAM's), and its score."""

    submap: int
    pose: Pose
    score: float


@dataclass
class _Searchable:
    """A submap's likelihood field, its padded pyramid and where they lie."""

    field: NDArray[np.float32]
    pyramid: NDArray[np.float32]
    offset: tuple[int, int]  # world cell of field[0, 0]
    pad: int  # empty cells before the field in the pyramid, on both axes


class SubmapSearch:
    """Searches points (of any chain) in the submaps of one chain (see the module docstring)."""

    def __init__(self, keyframes: Keyframes, submaps: Sequence[Submap],
                 settings: CorrectionSettings, depth: int = GlobalSearchSettings.depth
                 ) -> None:
        self.keyframes = keyframes
        self.submaps = submaps
        self.settings = settings
        self.depth = depth
        self.searches = 0
        self._grids = FinishedSubmapGrids(
            keyframes, submaps, settings.resolution, settings.sigma, settings.loop_fill_gap,
            self._prepare, _CACHED)

    def _prepare(self, grid: LikelihoodGrid) -> _Searchable | None:
        """The field, padded so the pyramid's bound holds at its low edges (None if empty)."""
        if grid.empty:
            return None
        pad = (1 << self.depth) - 1
        padded = np.zeros((grid.field.shape[0] + pad, grid.field.shape[1] + pad),
                          dtype=np.float32)
        padded[pad:, pad:] = grid.field
        return _Searchable(grid.field, max_pyramid(padded, self.depth), grid.offset, pad)

    def _searchable(self, number: int) -> _Searchable | None:
        return self._grids[number]

    def search(self, number: int, points: PointArray, min_score: float,
               most: int = GlobalSearchSettings.points) -> SubmapMatch | None:
        """The best pose of ``points`` anywhere in submap ``number``, every rotation.

        The search scores at most ``most`` of the points (evenly thinned), the refinement
        all of them.
        """
        if len(points) < self.settings.min_points:
            return None
        grid = self._searchable(number)
        if grid is None:
            return None
        res = self.settings.resolution
        height, width = grid.field.shape
        ox, oy = grid.offset
        # the candidates are offsets from the field's centre, up to its half extent
        centre = ((ox + width / 2.0) * res, (oy + height / 2.0) * res)
        window = math.ceil(max(width, height) / 2.0)
        step = angular_step(points, res)
        angles = np.arange(-math.pi, math.pi, step)
        coarse = points[:: max(1, math.ceil(len(points) / most))]
        return self._branch_and_bound(number, grid, points, (*centre, 0.0), angles, window,
                                      min_score, coarse)

    def search_near(self, number: int, points: PointArray, predicted: Pose, window: float,
                    angle: float, min_score: float) -> SubmapMatch | None:
        """The best pose of ``points`` in submap ``number`` within a window of ``predicted``.

        The prediction itself is refined first: when it is already right that is the match.
        """
        s = self.settings
        if len(points) < s.min_points:
            return None
        grid = self._searchable(number)
        if grid is None:
            return None
        quick = self._refine(grid, points, predicted)
        if quick.score >= max(s.loop_quick_score, min_score):
            self.searches += 1
            return SubmapMatch(number, quick.pose, quick.score)
        step = angular_step(points, s.resolution)
        n_angles = max(1, math.ceil(angle / step))
        angles = np.linspace(-n_angles * step, n_angles * step, 2 * n_angles + 1)
        return self._branch_and_bound(number, grid, points, predicted, angles,
                                      math.ceil(window / s.resolution), min_score)

    def _branch_and_bound(self, number: int, grid: _Searchable, points: PointArray,
                          centre: Pose, angles: NDArray[np.float64], window: int,
                          min_score: float, coarse: PointArray | None = None
                          ) -> SubmapMatch | None:
        """Branch and bound with ``coarse`` (default: all points), refined with ``points``."""
        s = self.settings
        self.searches += 1
        inv_res = 1.0 / s.resolution
        ox, oy = grid.offset
        scored = points if coarse is None else coarse
        cells = point_cells(scored, centre[0], centre[1], centre[2], angles, inv_res,
                            ox - grid.pad, oy - grid.pad)
        a, dx, dy, found = bnb_search(grid.pyramid, cells, window, min_score)
        if found < 0:
            return None
        start = (centre[0] + dx * s.resolution, centre[1] + dy * s.resolution,
                 wrap(centre[2] + float(angles[a])))
        match = self._refine(grid, points, start)
        if match.score < min_score:
            return None
        return SubmapMatch(number, match.pose, match.score)

    def _refine(self, grid: _Searchable, points: PointArray, start: Pose) -> SubmapMatch:
        s = self.settings
        ox, oy = grid.offset
        pose, score, _ = refine(grid.field, 1.0 / s.resolution, ox, oy, points,
                                np.asarray(start, dtype=np.float64), s.w_occupied,
                                s.w_translation, s.w_rotation, 20)
        return SubmapMatch(-1, (float(pose[0]), float(pose[1]), float(pose[2])), float(score))


@dataclass(frozen=True)
class Placement:
    """The placement most matches agree on.

    ``transform`` maps the searched chain's frame into the other's; ``members`` are the
    agreeing matches' indices, ``support`` the distinct keyframes among them, ``rival``
    the support of the best disagreeing placement among the matches disagreeing too.
    """

    transform: Pose
    members: tuple[int, ...]
    support: int
    rival: int


def placement_of(matched: Pose, keyframe_estimate: Pose) -> Pose:
    """The placement a match implies: ``matched ∘ estimate⁻¹`` (the searched frame in the other)."""
    return compose(matched, inverse(keyframe_estimate))


def agreeing_placement(placements: Sequence[Pose], estimates: Sequence[Pose],
                       keyframes: Sequence[int], settings: GlobalSearchSettings,
                       path: Sequence[float] | None = None,
                       other_path: Sequence[float] | None = None) -> Placement | None:
    """The placement enough matches agree on, unambiguously (see the module docstring).

    ``placements[m]`` is what match ``m`` implies (:func:`placement_of`), ``estimates[m]``
    the pose of its keyframe in the searched chain's frame, ``keyframes[m]`` its number,
    ``path[m]`` the searched chain's path length there (metres; none: no drift allowed),
    ``other_path[m]`` the other chain's at the submap matched into (its estimate drifts
    along its own path as well, until its loops are closed).
    Two matches agree when each one's placement puts the other's keyframe within the
    agreement bounds of where the other's placement puts it (:func:`agree`). Returns None
    when fewer than ``min_agreeing`` distinct keyframes agree, or when a disagreeing
    placement has more than ``1 / ambiguity`` of the winner's support.
    """
    n = len(placements)
    if n == 0:
        return None
    along = list(path) if path is not None else [0.0] * n
    other = list(other_path) if other_path is not None else [0.0] * n
    ok = np.zeros((n, n), dtype=bool)
    for a in range(n):
        for b in range(a, n):
            travelled = abs(along[a] - along[b]) + abs(other[a] - other[b])
            ok[a, b] = ok[b, a] = agree(placements[a], estimates[a], placements[b],
                                        estimates[b], travelled, settings)
    support = [len({keyframes[int(m)] for m in np.flatnonzero(ok[a])}) for a in range(n)]
    best = max(range(n), key=lambda a: (support[a], -a))
    # a rival is a placement the winner disagrees with, counting only the matches that
    # disagree with the winner too: the far end of one drifting chain's placements agrees
    # with most of the winner's matches (no rival), a second room with none of them
    rival = max((len({keyframes[int(m)] for m in np.flatnonzero(ok[a] & ~ok[best])})
                 for a in range(n) if not ok[best, a]), default=0)
    if support[best] < settings.min_agreeing or support[best] < settings.ambiguity * rival:
        return None
    members = tuple(int(m) for m in np.flatnonzero(ok[best]))
    return Placement(placements[best], members, support[best], rival)


def agree(pa: Pose, at_a: Pose, pb: Pose, at_b: Pose, travelled: float,
          settings: GlobalSearchSettings) -> bool:
    """Whether placements ``pa`` and ``pb`` put both keyframes within the bounds.

    The keyframes are at ``at_a`` and ``at_b`` in the searched chain; the bounds widen by
    the drift allowance for the ``travelled`` metres of path between them.
    """
    distance = min(settings.agree_distance + settings.agree_drift * travelled,
                   settings.agree_max_distance)
    angle = min(settings.agree_angle + settings.agree_angle_drift * travelled,
                settings.agree_max_angle)
    for at in (at_a, at_b):
        off = between(compose(pa, at), compose(pb, at))
        if math.hypot(off[0], off[1]) > distance or abs(wrap(off[2])) > angle:
            return False
    return True
