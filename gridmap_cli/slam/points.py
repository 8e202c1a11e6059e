"""Scan -> points: the beams a matcher can use, as float32 ``(x, y)`` in the robot's frame.

A matcher needs only the end points of valid returns: readings that are finite, at or
above ``range_min`` (and the setting's minimum), below ``range_max`` and the setting's
maximum. The points are moved through the sensor mount into the base frame (the pose
graph optimises base poses) and thinned (:func:`thin`: consecutive points at least
``voxel`` apart), which evens out the density of near and far walls and bounds the cost
of a match whatever the scanner's beam count.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import NDArray

from gridmap_cli.core.records import PosedScan

PointArray = NDArray[np.float32]


def scan_points(scan: PosedScan, min_range: float, max_range: float,
                voxel: float) -> PointArray:
    """The valid returns of ``scan`` as ``(n, 2)`` float32 points in its base frame."""
    ranges = np.asarray(scan.scan.ranges, dtype=np.float64)
    angles = np.asarray(scan.angles, dtype=np.float64)
    low = max(scan.scan.range_min, min_range, 1e-6)
    high = min(scan.scan.range_max, max_range)
    with np.errstate(invalid="ignore"):
        ok = np.isfinite(ranges) & np.isfinite(angles) & (ranges >= low) & (ranges < high)
    r, a = ranges[ok], angles[ok]
    mount = scan.base_pose.inverse().compose(scan.sensor_pose)
    heading = a + mount.yaw
    x = mount.x + r * np.cos(heading)
    y = mount.y + r * np.sin(heading)
    pts = np.stack([x, y], axis=1)
    if voxel > 0 and len(pts):
        pts = thin(pts, voxel)
    return pts.astype(np.float32)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def thin(points: NDArray[np.float64], spacing: float) -> NDArray[np.float64]:
    """Keep a point only when it is at least ``spacing`` from the last point kept.

    In beam order this evens out the density of near and far walls (a near wall gives
    many points a centimetre apart, a far one points decimetres apart) in one pass.
    """
    n = points.shape[0]
    keep = np.zeros(n, dtype=np.bool_)
    limit = spacing * spacing
    last = -1
    for k in range(n):
        if last < 0:
            keep[k] = True
            last = k
            continue
        dx = points[k, 0] - points[last, 0]
        dy = points[k, 1] - points[last, 1]
        if dx * dx + dy * dy >= limit:
            keep[k] = True
            last = k
    return points[keep]


def angular_step(points: PointArray, linear_step: float) -> float:
    """The rotation step that moves the farthest point by about ``linear_step``.

    Cartographer's rule ``dθ = arccos(1 - r² / (2 d²))`` with ``d`` the largest range
    (here the 95th percentile, so one stray far return does not make the search slow).
    """
    if len(points) == 0:
        return math.radians(1.0)
    far = float(np.percentile(np.hypot(points[:, 0], points[:, 1]), 95))
    far = max(far, linear_step)
    return math.acos(max(-1.0, 1.0 - linear_step**2 / (2.0 * far**2)))
