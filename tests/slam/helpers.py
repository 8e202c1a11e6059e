"""Simulated posed scans for the pose-correction tests (sample_logs/simulator.py's building)."""

from __future__ import annotations

import math

import numpy as np

from gridmap_cli.core.records import Pose2D, PosedScan, Scan
from sample_logs import simulator

MAX_RANGE = 8.0


def simulated_run(n_scans: int = 600, *, odometry: bool = True, seed: int = 0,
                  walls: np.ndarray | None = None, waypoints=None, blind: range = range(0),
                  start: tuple[float, float, float] | None = None,
                  **drift) -> tuple[list[PosedScan], np.ndarray]:
    """Scans along the loop route with drifting odometry, and the true ``(n, 3)`` poses.

    ``odometry=False``: every base pose is the identity (a scan-only log). Scans whose
    index is in ``blind`` see nothing (every beam ``inf``: open space). ``start``: the
    odometry begins there instead of at the first true pose (``simulator.rebase``).
    """
    truth = simulator.trajectory(n_scans, waypoints or simulator.LOOP_WAYPOINTS)
    odo = simulator.drifting_odometry(truth, seed=seed, **drift)
    if start is not None:
        odo = simulator.rebase(odo, start)
    angles = simulator.scan_angles(360)
    scans = []
    for i, ((t, x, y, yaw), (ox, oy, oa)) in enumerate(zip(truth, odo, strict=True)):
        ranges = simulator.cast(x, y, yaw, angles, MAX_RANGE, walls)
        ranges = simulator.add_noise(ranges, 0.01, seed=seed * 100_000 + i)
        if i in blind:
            ranges = np.full_like(ranges, math.inf)
        base = Pose2D(ox, oy, oa) if odometry else Pose2D(0.0, 0.0, 0.0)
        scans.append(PosedScan(Scan(simulator.stamp_ns(t), angles, ranges, range_min=0.05,
                                    range_max=MAX_RANGE), base, base))
    return scans, np.asarray([p[1:] for p in truth])


def position_errors(poses, truth: np.ndarray) -> np.ndarray:
    """Distance of each corrected position from the truth (m)."""
    return np.hypot(poses.x - truth[:, 0], poses.y - truth[:, 1])


def aligned_to_first(poses, truth: np.ndarray) -> np.ndarray:
    """The corrected poses moved so the first one sits on the first true pose, ``(n, 3)``."""
    from gridmap_cli.slam.poses import between, compose_many

    p = np.stack([poses.x, poses.y, poses.yaw], axis=1)
    offset = np.asarray(between(tuple(p[0]), (0.0, 0.0, 0.0)))
    moved = compose_many(np.asarray(tuple(truth[0])), compose_many(offset, p))
    return moved


def _box(x0: float, y0: float, x1: float, y1: float) -> list[tuple[float, float, float, float]]:
    return [(x0, y0, x1, y0), (x1, y0, x1, y1), (x1, y1, x0, y1), (x0, y1, x0, y0)]


#: Two identical 4 x 4 m rooms (A at x 0..4, B at x 6..10, each with the same box in the
#: same place and a door in its south wall) over a 10 m corridor: from inside, B looks
#: exactly like A moved 6 m east (perceptual aliasing).
TWIN_ROOMS = np.asarray([
    (0.0, -2.0, 10.0, -2.0), (0.0, -2.0, 0.0, 4.0), (10.0, -2.0, 10.0, 4.0),
    (0.0, 4.0, 4.0, 4.0), (4.0, 0.0, 4.0, 4.0), (6.0, 4.0, 10.0, 4.0), (6.0, 0.0, 6.0, 4.0),
    (0.0, 0.0, 1.5, 0.0), (2.5, 0.0, 7.5, 0.0), (8.5, 0.0, 10.0, 0.0),
    *_box(1.0, 2.5, 1.6, 3.1), *_box(7.0, 2.5, 7.6, 3.1),
], dtype=np.float64)

_ROOM_TOUR = [(2.0, 0.6), (2.9, 1.4), (3.0, 2.8), (2.2, 3.4), (0.8, 2.0), (1.4, 1.0),
              (2.0, 0.6)]
TWIN_ROUTE = [(2.0, 1.6), *_ROOM_TOUR, (2.0, 0.0), (2.0, -0.6), (3.0, -1.0), (7.0, -1.0),
              (8.0, -0.6), (8.0, 0.0), *[(x + 6.0, y) for x, y in _ROOM_TOUR], (8.0, 0.0),
              (8.0, -0.6), (7.0, -1.0), (3.0, -1.0), (2.0, -0.6), (2.0, 0.0), *_ROOM_TOUR,
              (2.0, 1.6)]
