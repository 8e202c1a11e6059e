"""Keyframes and submaps: what local SLAM keeps of the log, and the grids it matches against.

A keyframe keeps only what matching needs: its points (float32, base frame), its
local-SLAM pose, its odometry pose and its stamp (about 1.4 kB for a 180-beam scan). A
submap is a run of consecutive keyframes; its likelihood grid lives only while the submap
is active (local SLAM inserts into it) and is rebuilt from the keyframes, one submap at a
time, when the loop search needs it, so the correction holds every point once.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Generic, TypeVar

import numba
import numpy as np
from numpy.typing import NDArray

from gridmap_cli.slam.likelihood import LikelihoodGrid
from gridmap_cli.slam.points import PointArray
from gridmap_cli.slam.poses import Pose


def to_world(points: NDArray[np.floating], pose: Pose) -> NDArray[np.float64]:
    """``(n, 2)`` points in a frame at ``pose``, in world coordinates (float64)."""
    c, s = np.cos(pose[2]), np.sin(pose[2])
    p = np.asarray(points, dtype=np.float64)
    return np.stack([pose[0] + c * p[:, 0] - s * p[:, 1],
                     pose[1] + s * p[:, 0] + c * p[:, 1]], axis=1)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def fill_walls(points: NDArray[np.float32], max_gap: float, step: float,
               slant: float) -> NDArray[np.float64]:
    """The points (base frame) plus points every ``step`` between neighbours on one surface.

    A wall seen from far is a row of dots a beam step apart; a grid of dots scores a scan
    from another pose (whose beams hit the wall elsewhere) as if nothing were there. Two
    consecutive points are taken as one surface when their gap is under ``max_gap`` and
    under ``slant`` times the arc ``r Δθ`` between them (at most ``acos(1/slant)`` of
    incidence): a depth jump (a doorway, a person before a wall) is never filled.
    """
    n = points.shape[0]
    fill = np.zeros(n, dtype=np.int64)
    extra = 0
    for k in range(1, n):
        ax, ay = points[k - 1, 0], points[k - 1, 1]
        bx, by = points[k, 0], points[k, 1]
        d = math.hypot(bx - ax, by - ay)
        if step < d <= max_gap:
            r = 0.5 * (math.hypot(ax, ay) + math.hypot(bx, by))
            arc = r * abs(math.atan2(ax * by - ay * bx, ax * bx + ay * by))
            if d <= slant * arc:
                fill[k] = int(d / step)
                extra += fill[k]
    out = np.empty((n + extra, 2))
    m = 0
    for k in range(n):
        for q in range(1, fill[k] + 1):
            t = q / (fill[k] + 1)
            out[m, 0] = points[k - 1, 0] + t * (points[k, 0] - points[k - 1, 0])
            out[m, 1] = points[k - 1, 1] + t * (points[k, 1] - points[k - 1, 1])
            m += 1
        out[m, 0], out[m, 1] = points[k, 0], points[k, 1]
        m += 1
    return out


def map_points(points: PointArray, pose: Pose, max_gap: float, step: float,
               slant: float = 2.5) -> NDArray[np.float64]:
    """A keyframe's points as a submap takes them: walls filled, in the world."""
    if max_gap > 0 and len(points):
        return to_world(fill_walls(points, max_gap, step, slant), pose)
    return to_world(points, pose)


@dataclass
class Keyframes:
    """The keyframes of one chain, as parallel lists (index = keyframe number)."""

    points: list[PointArray] = field(default_factory=list)
    local: list[Pose] = field(default_factory=list)
    odometry: list[Pose] = field(default_factory=list)
    stamp_ns: list[int] = field(default_factory=list)
    scan_index: list[int] = field(default_factory=list)
    matched: list[bool] = field(default_factory=list)

    def add(self, points: PointArray, local: Pose, odometry: Pose, stamp_ns: int,
            scan_index: int, matched: bool) -> int:
        """Append a keyframe; return its number."""
        self.points.append(points)
        self.local.append(local)
        self.odometry.append(odometry)
        self.stamp_ns.append(stamp_ns)
        self.scan_index.append(scan_index)
        self.matched.append(matched)
        return len(self.local) - 1

    def __len__(self) -> int:
        return len(self.local)


@dataclass
class Submap:
    """Keyframes ``first .. last`` (inclusive); ``grid`` while active, else ``None``."""

    first: int
    last: int
    grid: LikelihoodGrid | None = None

    @property
    def size(self) -> int:
        """Keyframes inserted so far."""
        return self.last - self.first + 1


def build_grid(keyframes: Keyframes, first: int, last: int, resolution: float,
               sigma: float, max_gap: float) -> LikelihoodGrid:
    """The likelihood grid of keyframes ``first..last`` at their local-SLAM poses."""
    grid = LikelihoodGrid(resolution, sigma)
    world = [map_points(keyframes.points[k], keyframes.local[k], max_gap, min(resolution, sigma))
             for k in range(first, last + 1)]
    world = [w for w in world if len(w)]
    if world:
        grid.insert(np.concatenate(world))
    return grid


Prepared = TypeVar("Prepared")


class FinishedSubmapGrids(Generic[Prepared]):
    """Finished submaps' likelihood grids, prepared for a search, the most recent ``keep`` kept.

    A finished submap's grid is rebuilt from its keyframes when a search needs it (kept for
    all, they would hold megabytes per submap for the whole log); ``prepare`` turns it into
    what the search reads (a pyramid, a padded copy) once, not per search.
    """

    def __init__(self, keyframes: Keyframes, submaps: Sequence[Submap], resolution: float,
                 sigma: float, max_gap: float, prepare: Callable[[LikelihoodGrid], Prepared],
                 keep: int) -> None:
        self.keyframes = keyframes
        self.submaps = submaps
        self.grid_settings = (resolution, sigma, max_gap)
        self.prepare = prepare
        self.keep = keep
        self._kept: OrderedDict[int, Prepared] = OrderedDict()

    def __getitem__(self, number: int) -> Prepared:
        """Submap ``number``'s prepared grid (built now unless it is among the kept)."""
        if number in self._kept:
            self._kept.move_to_end(number)
            return self._kept[number]
        submap = self.submaps[number]
        prepared = self.prepare(build_grid(self.keyframes, submap.first, submap.last,
                                           *self.grid_settings))
        self._kept[number] = prepared
        if len(self._kept) > self.keep:
            self._kept.popitem(last=False)
        return prepared
