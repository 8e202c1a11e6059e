"""A deterministic 2-D simulator of a small building, for gridmap's sample logs and tests.

The building spans x in [-7, 9] m and y in [-4, 6] m (deliberately off-centre, with
negative coordinates, so that a map which assumes the world origin at the grid centre
breaks). It has an outer wall with one OPEN exterior door (east wall, at the end of the
corridor), an east-west corridor (y in [0, 2]), two rooms south of it (A west, B east,
joined by an inner door) and three rooms north of it (C, D, E), each with a door onto the
corridor, plus two box-shaped obstacles (one in room B, one in room C)::

    y=6 +-----------------+-------------------+---------------+
        |  C   [box]      |        D          |      E        |
        |                 |                   |               |
    y=2 +-----+  D3 +-----+------+ D4 +-------+----+ D5 +-----+
        |                corridor                       exterior door ->
    y=0 +---------+ D1 +------------------------+ D2 +--------+
        |     A           |        B     [box]                |
        |                D6                                   |
   y=-4 +-----------------+-----------------------------------+
      x=-7               x=1                                 x=9

Everything is exact and deterministic: walls are line segments, :func:`cast` intersects
each beam with every segment analytically, :func:`trajectory` samples a fixed smooth
(Catmull-Rom) path at equal arc-length steps. No randomness unless you call
:func:`add_noise` yourself (fixed seed).

No-return beams (``inf``): every beam that leaves through the open exterior door at the
east end of the corridor (y in [0.4, 1.6] on x = 9), and every beam whose wall is farther
than ``max_range`` (the samples use 8 m: shorter than the 16 m corridor, the 8 m-wide
rooms' diagonals and the views through the inner doors).

Public API (imported by the sample generators of every format; keep it stable):
:data:`WALLS`, :data:`BOUNDS`, :func:`trajectory`, :func:`cast`, :func:`scan_angles`,
:func:`truth_grid`; helpers :func:`stamp_ns`, :func:`add_noise`, constants :data:`T0`,
:data:`DT`. For pose correction's tests: :data:`LOOP_WAYPOINTS` (a route driving a loop
twice) and :func:`drifting_odometry` (odometry with a scale error, a heading bias and
noise per metre).
"""

from __future__ import annotations

import itertools
import math
from fractions import Fraction

import numpy as np
from numpy.typing import NDArray

Segment = tuple[float, float, float, float]

#: (xmin, ymin, xmax, ymax) of the building's outer wall, metres.
BOUNDS: tuple[float, float, float, float] = (-7.0, -4.0, 9.0, 6.0)

XMIN, YMIN, XMAX, YMAX = BOUNDS


def _box(x0: float, y0: float, x1: float, y1: float) -> list[Segment]:
    return [(x0, y0, x1, y0), (x1, y0, x1, y1), (x1, y1, x0, y1), (x0, y1, x0, y0)]


#: Wall segments (x1, y1, x2, y2), metres; all axis-aligned.
WALLS: list[Segment] = [
    # outer wall
    (XMIN, YMIN, XMAX, YMIN),  # south
    (XMIN, YMAX, XMAX, YMAX),  # north
    (XMIN, YMIN, XMIN, YMAX),  # west
    (XMAX, YMIN, XMAX, 0.4),  # east, below the exterior door (y in [0.4, 1.6], open)
    (XMAX, 1.6, XMAX, YMAX),  # east, above the exterior door
    # south side of the corridor (y = 0): doors D1 x in [-3.5, -2.5], D2 x in [4.5, 5.5]
    (XMIN, 0.0, -3.5, 0.0),
    (-2.5, 0.0, 4.5, 0.0),
    (5.5, 0.0, XMAX, 0.0),
    # north side of the corridor (y = 2): doors D3 [-5, -4], D4 [0.5, 1.5], D5 [6, 7]
    (XMIN, 2.0, -5.0, 2.0),
    (-4.0, 2.0, 0.5, 2.0),
    (1.5, 2.0, 6.0, 2.0),
    (7.0, 2.0, XMAX, 2.0),
    # partition A | B (x = 1) with inner door D6 y in [-3, -2]
    (1.0, YMIN, 1.0, -3.0),
    (1.0, -2.0, 1.0, 0.0),
    # partitions C | D (x = -2) and D | E (x = 4)
    (-2.0, 2.0, -2.0, YMAX),
    (4.0, 2.0, 4.0, YMAX),
    # obstacles: a box in room B, a box in room C
    *_box(6.6, -2.8, 7.4, -2.0),
    *_box(-6.5, 5.0, -5.9, 5.6),
]

#: Time of the first trajectory sample (s, Unix time) and the sample period (s). Both are
#: exact binary fractions, so ``T0 + i * DT`` is exact and :func:`stamp_ns` is exact.
T0: float = 1_700_000_000.0
DT: float = 0.25

# The path: corridor west end -> room C -> room A -> (inner door) room B -> corridor east
# (past the open exterior door) -> room E -> room D -> corridor. Door crossings are
# straight vertical (or horizontal) triples so the spline goes through door centres.
_WAYPOINTS: list[tuple[float, float]] = [
    (-6.2, 1.0),
    (-5.3, 1.0),
    (-4.5, 1.4),
    (-4.5, 2.0),  # D3
    (-4.5, 2.6),
    (-3.4, 3.6),
    (-3.6, 5.2),
    (-4.8, 5.2),
    (-5.6, 4.3),
    (-6.3, 3.5),
    (-5.1, 3.0),
    (-4.5, 2.6),
    (-4.5, 2.0),  # D3
    (-4.5, 1.4),
    (-3.6, 1.0),
    (-3.0, 0.6),
    (-3.0, 0.0),  # D1
    (-3.0, -0.6),
    (-4.6, -1.3),
    (-5.8, -2.6),
    (-4.0, -3.2),
    (-1.5, -2.6),
    (0.4, -2.5),
    (1.0, -2.5),  # D6
    (1.6, -2.5),
    (3.2, -3.1),
    (5.4, -3.3),
    (7.0, -3.45),
    (8.2, -3.3),
    (8.3, -2.3),
    (7.0, -1.2),
    (5.0, -1.0),
    (5.0, -0.6),
    (5.0, 0.0),  # D2
    (5.0, 0.6),
    (6.3, 1.0),
    (7.8, 1.0),
    (7.2, 1.3),
    (6.5, 1.4),
    (6.5, 2.0),  # D5
    (6.5, 2.6),
    (8.2, 3.8),
    (7.2, 5.3),
    (5.2, 4.9),
    (4.8, 3.4),
    (6.5, 2.6),
    (6.5, 2.0),  # D5
    (6.5, 1.4),
    (5.0, 1.0),
    (2.5, 1.0),
    (1.0, 1.4),
    (1.0, 2.0),  # D4
    (1.0, 2.6),
    (2.8, 3.5),
    (2.6, 5.2),
    (0.0, 5.3),
    (-1.2, 4.0),
    (0.2, 3.0),
    (1.0, 2.6),
    (1.0, 2.0),  # D4
    (1.0, 1.4),
    (0.0, 1.0),
    (-2.0, 1.0),
]


def _catmull_rom(
    u: NDArray[np.float64], waypoints: list[tuple[float, float]] | None = None
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Evaluate the uniform Catmull-Rom spline and its derivative at parameters ``u``.

    ``u`` runs from 0 (first waypoint) to ``len(waypoints) - 1`` (last one); the end
    points are duplicated so the curve passes through every waypoint. ``waypoints``
    defaults to the sample tour's.
    """
    pts = np.asarray(_WAYPOINTS if waypoints is None else waypoints, dtype=np.float64)
    padded = np.vstack([pts[:1], pts, pts[-1:]])
    seg = np.clip(np.floor(u).astype(np.int64), 0, len(pts) - 2)
    t = (u - seg)[:, None]
    p0, p1, p2, p3 = padded[seg], padded[seg + 1], padded[seg + 2], padded[seg + 3]
    pos = 0.5 * (
        2.0 * p1
        + (-p0 + p2) * t
        + (2.0 * p0 - 5.0 * p1 + 4.0 * p2 - p3) * t**2
        + (-p0 + 3.0 * p1 - 3.0 * p2 + p3) * t**3
    )
    vel = 0.5 * (
        (-p0 + p2)
        + 2.0 * (2.0 * p0 - 5.0 * p1 + 4.0 * p2 - p3) * t
        + 3.0 * (-p0 + 3.0 * p1 - 3.0 * p2 + p3) * t**2
    )
    return pos, vel


def trajectory(
    n_scans: int, waypoints: list[tuple[float, float]] | None = None
) -> list[tuple[float, float, float, float]]:
    """Return ``n_scans`` robot poses along the fixed tour, equally spaced in arc length.

    Args:
        n_scans: number of samples (>= 1); the first is the tour's start, the last its end.
        waypoints: another route through the building (e.g. :data:`LOOP_WAYPOINTS`);
            the samples' tour by default.

    Returns:
        ``(t, x, y, yaw)`` tuples: ``t = T0 + i * DT`` seconds (exact: 4 Hz from
        1_700_000_000), position in metres, yaw in radians in ``[-pi, pi)``, tangent to
        the path (the robot looks where it drives).
    """
    if n_scans < 1:
        raise ValueError("n_scans must be >= 1")
    n_seg = len(_WAYPOINTS if waypoints is None else waypoints) - 1
    dense_u = np.linspace(0.0, float(n_seg), n_seg * 400 + 1)
    dense_pos, _ = _catmull_rom(dense_u, waypoints)
    steps = np.hypot(*np.diff(dense_pos, axis=0).T)
    arc = np.concatenate([[0.0], np.cumsum(steps)])
    targets = np.array([0.0]) if n_scans == 1 else np.linspace(0.0, arc[-1], n_scans)
    u = np.interp(targets, arc, dense_u)
    pos, vel = _catmull_rom(u, waypoints)
    out: list[tuple[float, float, float, float]] = []
    for i in range(n_scans):
        yaw = math.atan2(float(vel[i, 1]), float(vel[i, 0]))
        yaw = (yaw + math.pi) % (2.0 * math.pi) - math.pi
        out.append((T0 + i * DT, float(pos[i, 0]), float(pos[i, 1]), yaw))
    return out


# A loop through the building, driven twice: corridor east -> D2 -> room B -> D6 -> room A
# -> D1 -> corridor, then the same again (two loop closures for pose correction's tests).
_LAP: list[tuple[float, float]] = [
    (-2.4, 1.0),
    (-1.0, 1.0),
    (1.0, 1.0),
    (3.0, 1.0),
    (4.5, 1.0),
    (5.0, 0.6),
    (5.0, 0.0),  # D2
    (5.0, -0.6),
    (4.6, -1.8),
    (3.0, -2.5),
    (1.6, -2.5),
    (1.0, -2.5),  # D6
    (0.4, -2.5),
    (-1.0, -2.3),
    (-2.4, -1.4),
    (-3.0, -0.6),
    (-3.0, 0.0),  # D1
    (-3.0, 0.6),
]
LOOP_WAYPOINTS: list[tuple[float, float]] = [*_LAP, *_LAP, (-2.4, 1.0), (-1.0, 1.0)]


def drifting_odometry(
    truth: list[tuple[float, float, float, float]],
    scale_error: float = 0.03,
    heading_bias: float = math.radians(2.0),
    noise_per_m: float = 0.01,
    seed: int = 0,
) -> list[tuple[float, float, float]]:
    """Wheel odometry along ``truth`` (``trajectory``'s samples) that drifts as real ones do.

    Each step's travel is read ``1 + scale_error`` times too long, its heading change
    gets ``heading_bias`` radians per metre travelled added (a wheel-radius mismatch) plus
    Gaussian noise of ``noise_per_m`` (metres and radians per sqrt-metre) on each
    component, from a fixed-seed generator. The odometry starts at the first true pose.
    Returns ``(x, y, yaw)`` per sample.
    """
    rng = np.random.default_rng(seed)
    _, x0, y0, a0 = truth[0]
    out = [(x0, y0, a0)]
    x, y, a = x0, y0, a0
    for (_, xa, ya, aa), (_, xb, yb, ab) in itertools.pairwise(truth):
        c, s = math.cos(aa), math.sin(aa)
        dx, dy = c * (xb - xa) + s * (yb - ya), -s * (xb - xa) + c * (yb - ya)
        da = (ab - aa + math.pi) % (2.0 * math.pi) - math.pi
        dist = math.hypot(dx, dy)
        sd = noise_per_m * math.sqrt(dist)
        dx = dx * (1.0 + scale_error) + rng.normal(0.0, sd)
        dy = dy * (1.0 + scale_error) + rng.normal(0.0, sd)
        da = da + heading_bias * dist + rng.normal(0.0, sd)
        c, s = math.cos(a), math.sin(a)
        x, y = x + c * dx - s * dy, y + s * dx + c * dy
        a = (a + da + math.pi) % (2.0 * math.pi) - math.pi
        out.append((x, y, a))
    return out


def stamp_ns(t: float) -> int:
    """Return the time ``t`` (seconds, as :func:`trajectory` gives it) in integer ns, exactly.

    ``round(t * 1e9)`` is NOT exact at Unix-epoch magnitudes (float64 spacing there is
    256 ns); this goes through :class:`fractions.Fraction`.
    """
    return round(Fraction(t) * 1_000_000_000)


def scan_angles(n_beams: int) -> NDArray[np.float64]:
    """Return the bearings of a full 360-degree scan: ``-pi + 2*pi*i/n_beams``, ``i < n_beams``.

    Radians, relative to the robot heading, counter-clockwise; ``angle_min = -pi``,
    ``angle_increment = 2*pi/n_beams``, ``angle_max = pi - angle_increment`` (no beam is
    repeated), as a ROS ``LaserScan`` would carry it.
    """
    if n_beams < 1:
        raise ValueError("n_beams must be >= 1")
    return -math.pi + (2.0 * math.pi / n_beams) * np.arange(n_beams, dtype=np.float64)


_WALL_ARRAY = np.asarray(WALLS, dtype=np.float64)


def cast(
    x: float, y: float, yaw: float, angles: NDArray[np.float64], max_range: float,
    walls: NDArray[np.float64] | None = None,
) -> NDArray[np.float64]:
    """Cast beams from ``(x, y)`` and return the distance to the nearest wall of each.

    Args:
        x: sensor position, metres.
        y: sensor position, metres.
        yaw: sensor heading, radians.
        angles: beam bearings relative to ``yaw``, radians.
        max_range: the sensor's range; a hit farther than this is reported as no return.
        walls: ``(K, 4)`` segments ``x1, y1, x2, y2`` to cast against instead of
            :data:`WALLS` (another building, e.g. ``make_fleet.py``'s warehouse).

    Returns:
        float64 ranges, one per angle: the exact distance along the beam to the first wall
        segment it meets (segment end points included), or ``+inf`` when the beam meets
        nothing within ``max_range`` (it leaves through the open door, or is too long).
    """
    segments = _WALL_ARRAY if walls is None else np.asarray(walls, dtype=np.float64)
    ang = np.asarray(angles, dtype=np.float64) + yaw
    dx, dy = np.cos(ang)[:, None], np.sin(ang)[:, None]
    px, py = segments[:, 0] - x, segments[:, 1] - y
    ex = segments[:, 2] - segments[:, 0]
    ey = segments[:, 3] - segments[:, 1]
    denom = dx * ey - dy * ex
    with np.errstate(divide="ignore", invalid="ignore"):
        r = (px * ey - py * ex) / denom
        s = (px * dy - py * dx) / denom
    ok = (np.abs(denom) > 1e-12) & (r > 1e-9) & (s >= -1e-9) & (s <= 1.0 + 1e-9)
    r = np.where(ok, r, np.inf)
    ranges = r.min(axis=1) if r.shape[1] else np.full(len(ang), np.inf)
    ranges[ranges > max_range] = np.inf
    return ranges


def add_noise(
    ranges: NDArray[np.float64], sigma: float = 0.01, seed: int = 0
) -> NDArray[np.float64]:
    """Return ``ranges`` plus Gaussian noise (sigma metres) from a fixed-seed generator.

    ``inf`` stays ``inf``. Not used by the bundled samples (they are noise-free).
    """
    rng = np.random.default_rng(seed)
    noisy = np.asarray(ranges, dtype=np.float64) + rng.normal(0.0, sigma, np.shape(ranges))
    return np.where(np.isfinite(ranges), noisy, ranges)


def truth_grid(
    resolution: float, origin_xy: tuple[float, float], shape: tuple[int, int]
) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
    """Return the ground truth on a grid laid out like :class:`~gridmap_cli.core.records.GridMap`.

    Args:
        resolution: metres per cell.
        origin_xy: world ``(x, y)`` of the lower-left corner of cell ``(row 0, col 0)``.
        shape: ``(height, width)``: rows along y (row 0 = lowest y), columns along x.

    Returns:
        ``(occupied, inside)`` boolean arrays of ``shape``, indexed ``[row, col]``.
        ``occupied``: cells a wall segment passes through or touches (cell
        ``[row, col]`` is the closed square ``[x0 + col*res, x0 + (col+1)*res] x [...]``,
        so a wall lying exactly on a cell border marks the cells on both sides).
        ``inside``: cells whose centre lies strictly inside the outer wall (:data:`BOUNDS`).
    """
    if resolution <= 0:
        raise ValueError("resolution must be > 0")
    height, width = shape
    x0, y0 = origin_xy
    occupied = np.zeros((height, width), dtype=bool)
    eps = 1e-9 * max(1.0, resolution)
    for wx1, wy1, wx2, wy2 in WALLS:
        if wx1 != wx2 and wy1 != wy2:
            raise ValueError("truth_grid handles axis-aligned walls only")
        lo_x, hi_x = sorted((wx1, wx2))
        lo_y, hi_y = sorted((wy1, wy2))
        # closed cell [c*res, (c+1)*res] touches [lo, hi]
        # <=>  c in [ceil(lo/res) - 1, floor(hi/res)]
        c_lo = max(math.ceil((lo_x - x0 - eps) / resolution) - 1, 0)
        c_hi = min(math.floor((hi_x - x0 + eps) / resolution), width - 1)
        r_lo = max(math.ceil((lo_y - y0 - eps) / resolution) - 1, 0)
        r_hi = min(math.floor((hi_y - y0 + eps) / resolution), height - 1)
        if c_lo <= c_hi and r_lo <= r_hi:
            occupied[r_lo : r_hi + 1, c_lo : c_hi + 1] = True
    cx = x0 + (np.arange(width) + 0.5) * resolution
    cy = y0 + (np.arange(height) + 0.5) * resolution
    inside_x = (cx > XMIN) & (cx < XMAX)
    inside_y = (cy > YMIN) & (cy < YMAX)
    inside = inside_y[:, None] & inside_x[None, :]
    return occupied, inside


# A second robot's route for the joined-logs tests: the loop above driven the other way
# round, from the corridor's east end (it overlaps LOOP_WAYPOINTS everywhere but there).
SECOND_ROBOT_WAYPOINTS: list[tuple[float, float]] = [
    (7.8, 1.0),
    (6.3, 1.0),
    (4.5, 1.0),
    (3.0, 1.0),
    (1.0, 1.0),
    (-1.0, 1.0),
    (-2.4, 1.0),
    (-3.0, 0.6),
    (-3.0, 0.0),  # D1
    (-3.0, -0.6),
    (-2.4, -1.4),
    (-1.0, -2.3),
    (0.4, -2.5),
    (1.0, -2.5),  # D6
    (1.6, -2.5),
    (3.0, -2.5),
    (4.6, -1.8),
    (5.0, -0.6),
    (5.0, 0.0),  # D2
    (5.0, 0.6),
    (6.3, 1.0),
    (7.8, 1.0),
]

# A route that never meets the two above: rooms C and D, north of the corridor, whose
# doors it does not pass (for the tests of a log that cannot be joined).
NORTH_ROOMS_WAYPOINTS: list[tuple[float, float]] = [
    (-4.0, 3.4),
    (-3.0, 4.6),
    (-4.6, 5.2),
    (-5.6, 4.0),
    (-4.0, 3.4),
]


def rebase(
    poses: list[tuple[float, float, float]], start: tuple[float, float, float]
) -> list[tuple[float, float, float]]:
    """The same motion (``drifting_odometry``'s poses) started at ``start`` instead.

    ``start = (0, 0, 0)`` is odometry that begins at its own origin, as a second robot's
    does; the first true pose plus an error is a shared frame with an offset error.
    """
    x0, y0, a0 = poses[0]
    c0, s0 = math.cos(a0), math.sin(a0)
    sx, sy, sa = start
    cs, ss = math.cos(sa), math.sin(sa)
    out = []
    for x, y, a in poses:
        # the pose relative to the first one, then composed onto ``start``
        dx, dy = c0 * (x - x0) + s0 * (y - y0), -s0 * (x - x0) + c0 * (y - y0)
        da = a - a0
        out.append((sx + cs * dx - ss * dy, sy + ss * dx + cs * dy,
                    (sa + da + math.pi) % (2.0 * math.pi) - math.pi))
    return out


def outward_drive(
    extent_m: tuple[float, float] = (650.0, 600.0), step_m: float = 0.25,
    corridor_m: float = 4.0, pillar_every_m: float = 12.0,
) -> tuple[NDArray[np.float64], list[tuple[float, float, float, float]]]:
    """A long drive outward: a straight corridor from world ``(0, 0)`` to ``extent_m``.

    For the memory of a growing map (issue 16): the robot only moves away from where it
    started, so the bounding box of what it has seen grows in x and y at every step and
    ends ``extent_m`` (plus the sensor's range) large: 650 m x 600 m at 0.05 m is 156 M
    cells, while the corridor itself covers a small part of them.

    The corridor is ``corridor_m`` wide, its two walls cut into 10 m segments; a
    0.4 m square pillar stands against alternate walls every ``pillar_every_m`` metres
    (structure along the way). Poses are ``step_m`` apart on the corridor's centre
    line, heading along it, one every :data:`DT` seconds from :data:`T0`.

    Returns:
        ``(walls, poses)``: the ``(K, 4)`` wall segments (cast against them with
        :func:`cast`'s ``walls``, best only those near the pose: :func:`walls_near`) and
        ``(t, x, y, yaw)`` tuples.
    """
    ex, ey = (float(v) for v in extent_m)
    length = math.hypot(ex, ey)
    ux, uy = ex / length, ey / length  # along the corridor
    nx, ny = -uy, ux  # to its left
    half = corridor_m / 2.0
    walls: list[Segment] = []
    cut = np.arange(-10.0, length + 10.0 + 1e-9, 10.0)
    for a, b in itertools.pairwise(cut):
        for side in (-half, half):
            walls.append((a * ux + side * nx, a * uy + side * ny,
                          b * ux + side * nx, b * uy + side * ny))
    for k, s in enumerate(np.arange(pillar_every_m, length, pillar_every_m)):
        side = half - 0.2 if k % 2 else -half + 0.2
        cx, cy = s * ux + side * nx, s * uy + side * ny
        corners = [(cx + du * ux + dn * nx, cy + du * uy + dn * ny)
                   for du, dn in ((-0.2, -0.2), (0.2, -0.2), (0.2, 0.2), (-0.2, 0.2))]
        walls += [(*p, *q) for p, q in zip(corners, corners[1:] + corners[:1], strict=True)]
    yaw = math.atan2(uy, ux)
    n = int(length // step_m) + 1
    poses = [(T0 + i * DT, i * step_m * ux, i * step_m * uy, yaw) for i in range(n)]
    return np.asarray(walls, dtype=np.float64), poses


def walls_near(walls: NDArray[np.float64], x: float, y: float,
               radius: float) -> NDArray[np.float64]:
    """The segments of ``walls`` with an end point within ``radius`` + 10 m of ``(x, y)``.

    A beam of range ``radius`` can only meet those when no segment is longer than 10 m
    (as :func:`outward_drive`'s): casting against them gives :func:`cast`'s answer faster.
    """
    reach = radius + 10.0
    d1 = np.hypot(walls[:, 0] - x, walls[:, 1] - y)
    d2 = np.hypot(walls[:, 2] - x, walls[:, 3] - y)
    return walls[(d1 <= reach) | (d2 <= reach)]
