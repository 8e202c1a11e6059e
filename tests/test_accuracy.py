"""Maps of the bundled samples against the simulator's ground truth (no real data needed).

Every sample is a tour of the same simulated building (``sample_logs/simulator.py``), so
the map of each must agree with ``truth_grid``: walls occupied, rooms free, the outside
unknown, and nothing occupied where there is no wall.

Layout of the comparison. All walls of the building lie on multiples of 0.1 m. With the
map's automatic origin (a multiple of the resolution) every wall lies exactly on a cell
border, where ``truth_grid`` marks the cells on BOTH sides while a beam's end point can
only fall into one of them (which one is decided by float rounding): half the "truth" would
be unobservable. The accuracy tests therefore build on a fixed grid whose origin is offset
by half a cell: every wall runs through the centres of one row (or column) of cells, the
truth walls are one cell thick, and every exact hit has exactly one cell to land in. The
automatic extents are tested separately (:func:`test_default_extents_contain_the_building`).

Resolution 0.1 m: free requires evidence from >= 3 rays (see ``FREE_MISSES``), and the
sparsest samples (30 scans of 180 beams, 2 degrees apart: 0.14 m between neighbouring
beams 4 m away) cross most 0.1 m cells three times, but leave many 0.05 m cells with one
or two crossings (unknown-grey, not free).
"""

from __future__ import annotations

from functools import cache
from pathlib import Path

import numpy as np
import pytest

from gridmap_cli.core.records import GridMap, Pose2D
from gridmap_cli.mapping.pipeline import (
    BuildResult,
    Extents,
    ModelSettings,
    PoseSettings,
    build_map,
)
from sample_logs.simulator import BOUNDS, truth_grid

from .helpers_maps import dilate, free, known, occupied

ROOT = Path(__file__).resolve().parents[1]


SAMPLES = ROOT / "sample_logs"
ALL_SAMPLES = [
    "building.csv",
    "building.json",
    "building.jsonl",
    "seed_robot.json",
    "building.mcap",
    "building.bag",
    "building_ros2",
    "building.clf",
]
CONTAINERS = ["building.mcap", "building.bag", "building_ros2"]

RES = 0.1
XMIN, YMIN, XMAX, YMAX = BOUNDS
# Half a cell off the 0.1 m lattice of the walls, with 1 m of room around the building.
ORIGIN = (XMIN - 1.0 - RES / 2, YMIN - 1.0 - RES / 2)
SIZE = (round((XMAX - XMIN + 2.0) / RES) + 1, round((YMAX - YMIN + 2.0) / RES) + 1)
FIXED = Extents(size=SIZE, origin=ORIGIN)

# Sensor model (defaults hit 0.7 / miss 0.4, log-odds +0.847 / -0.405): ONE hit makes a
# never-missed cell 70 % (>= 65, occupied); a cell needs three misses and no hit to reach
# 23 % (<= 25, free): 1 miss is 40 %, 2 misses 31 %.
FREE_MISSES = 3

# Thresholds per sample:
# * wall: fraction of the observed truth-wall cells (some ray reached them) that are
#   occupied. A truth wall cell that stays below 65 % was crossed by rays that cut only
#   the corner of the cell in front of the wall line (a grazing ray along a wall) more
#   often than it was hit. Dense 360-beam scans (MCAP/bag, 60 scans) and the 181-beam
#   CARMEN tour (120 scans) hit nearly every observed wall cell (measured 0.98-0.99); the
#   30 x 180-beam JSON tour 0.95, the seed robot (24 scans, no no-return beams) 0.90.
#   Required: 0.95 for the dense ones, 0.90 / 0.85 for the sparse ones: a few percent of
#   slack for grazing-ray corner cells, and far above what a wrong pose gives (0.44 with
#   the laser mount ignored, see test_laser_mount_is_applied).
# * free: fraction of the observed cells inside the building, and not next to a wall,
#   that are free. Only cells crossed by fewer than FREE_MISSES rays fail: far corners of
#   rooms seen from one pose. Measured 0.995 (CSV, bags, CARMEN), 0.976 (JSON), 0.917
#   (seed robot: 24 scans, its no-return beams are omitted so they clear nothing).
# * observed: README: about 99 % of the inside is observed by CSV/JSON, 97 % by the seed
#   robot; the two closed boxes (1 m^2 of 160 m^2) can never be.
THRESHOLDS: dict[str, tuple[float, float, float]] = {
    #                  wall  free  observed
    "building.csv": (0.95, 0.97, 0.98),
    "building.json": (0.90, 0.95, 0.97),
    "building.jsonl": (0.90, 0.95, 0.97),
    "seed_robot.json": (0.85, 0.88, 0.96),
    "building.mcap": (0.95, 0.97, 0.98),
    "building.bag": (0.95, 0.97, 0.98),
    "building_ros2": (0.95, 0.97, 0.98),
    "building.clf": (0.95, 0.97, 0.98),
}


@cache
def _build(name: str, fixed: bool = True, mode: str = "default") -> BuildResult:
    poses = {
        "default": PoseSettings(),
        # odometry poses, mount from /tf_static (should equal the TF build)
        "odom": PoseSettings(source="odom"),
        # odometry poses, the 0.2 m laser mount replaced by an explicit zero offset
        "no_mount": PoseSettings(source="odom", sensor_offset=Pose2D(0.0, 0.0, 0.0)),
    }[mode]
    return build_map(
        [SAMPLES / name], resolution=RES, poses=poses, extents=FIXED if fixed else None
    )


def _truth(m: GridMap) -> tuple[np.ndarray, np.ndarray]:
    return truth_grid(m.resolution, m.origin, m.occupancy.shape)


def _scores(m: GridMap) -> dict[str, float]:
    wall, inside = _truth(m)
    occ, fre, seen = occupied(m), free(m), known(m)
    near_wall = dilate(wall, 1)
    room = inside & ~near_wall & seen
    return {
        "wall": float((occ & wall).sum() / max(1, (wall & seen).sum())),
        "free": float((fre & room).sum() / max(1, room.sum())),
        "observed": float((seen & inside).sum() / inside.sum()),
        # occupied cells not within one cell (8-neighbourhood) of a truth wall
        "stray": int((occ & ~near_wall).sum()),
        # observed cells outside the outer wall and not next to it
        "outside": int((seen & ~inside & ~near_wall).sum()),
    }


def test_fixed_grid_puts_every_wall_through_cell_centres() -> None:
    m = _build("building.csv").map
    wall, inside = _truth(m)
    # one cell thick: the 16 x 10 m outer wall alone is 2 * (160 + 100) cells, not twice that
    assert m.origin == ORIGIN and m.occupancy.shape == (SIZE[1], SIZE[0])
    assert inside.sum() == 159 * 99
    rows_with_wall = wall.sum(axis=1)
    # the south wall row: exactly the 161 cells from x = -7 to 9, its neighbours empty
    south = round((YMIN - ORIGIN[1]) / RES - 0.5)
    assert rows_with_wall[south] == 161 and rows_with_wall[south - 1] == 0


@pytest.mark.parametrize("name", ALL_SAMPLES)
def test_map_agrees_with_ground_truth(name: str) -> None:
    m = _build(name).map
    s = _scores(m)
    wall_min, free_min, observed_min = THRESHOLDS[name]
    assert s["wall"] >= wall_min, s
    assert s["free"] >= free_min, s
    assert s["observed"] >= observed_min, s
    # Exact poses, exact ranges (1 mm rounding): every hit lies on a wall, so its cell is
    # a truth-wall cell. No occupied cell may lie beyond the wall's neighbour cells.
    assert s["stray"] == 0, s
    # No-return beams are not cleared by default, and every finite beam ends on a wall:
    # no ray ever enters a cell beyond the outer wall.
    assert s["outside"] == 0, s


def test_only_the_exterior_door_leaks_when_no_returns_clear() -> None:
    m = build_map(
        [SAMPLES / "building.csv"],
        resolution=RES,
        extents=FIXED,
        model=ModelSettings(clear_no_return=8.0),
    ).map
    s = _scores(m)
    assert s["outside"] > 0  # the fan through the open east door
    wall, inside = _truth(m)
    _rows, cols = np.nonzero(known(m) & ~inside & ~dilate(wall, 1))
    xs = m.origin[0] + (cols + 0.5) * RES
    # every leak is in the doorway (cell centres on x = 9) or east of it
    assert xs.min() >= XMAX - 1e-9
    # still nothing occupied off the walls, the inside still free
    assert s["stray"] == 0 and s["free"] >= 0.97


@pytest.mark.parametrize("name", ALL_SAMPLES)
def test_default_extents_contain_the_building(name: str) -> None:
    m = _build(name, fixed=False).map
    x0, y0 = m.origin
    x1, y1 = x0 + m.width * m.resolution, y0 + m.height * m.resolution
    # the whole 16 x 10 m building is on the map (the seed module cut off negative coordinates)
    assert x0 <= XMIN and y0 <= YMIN and x1 >= XMAX and y1 >= YMAX, (m.origin, m.width)
    # and the map is cropped to it: the wall cells plus the 5-cell margin, nothing more
    # (nothing is observed outside without --clear-no-return)
    slack = 1.0
    assert x0 >= XMIN - slack and y0 >= YMIN - slack, m.origin
    assert x1 <= XMAX + slack and y1 <= YMAX + slack, (x1, y1)
    # row 0 is the lowest y: the south wall is in the bottom rows, not the top ones
    occ = occupied(m)
    south_row = m.geometry.cell(x0, YMIN)[1]
    assert occ[south_row - 1 : south_row + 2].sum() > occ[: south_row - 1].sum() + 50


def test_all_containers_give_identical_grids() -> None:
    maps = [_build(name, fixed=False).map for name in CONTAINERS]
    first = maps[0]
    for other in maps[1:]:
        assert other.origin == first.origin
        assert np.array_equal(other.occupancy, first.occupancy)
    trajectories = [list(_build(name, fixed=False).trajectory) for name in CONTAINERS]
    assert trajectories[0] == trajectories[1] == trajectories[2]


@pytest.mark.parametrize("name", CONTAINERS)
def test_laser_mount_is_applied(name: str) -> None:
    """The bag samples cast their beams from base_link composed with /tf_static (x +0.2 m).

    Built by odometry with the mount, the map equals the default (TF) build; with an
    explicit zero sensor offset instead, every hit lands 0.2 m (two cells) off along the
    robot's heading: walls smear and duplicate, and hundreds of cells are occupied away
    from any wall, some beyond the outer wall.
    """
    default = _build(name).map
    with_mount = _build(name, mode="odom").map
    without = _build(name, mode="no_mount").map
    assert np.array_equal(with_mount.occupancy, default.occupancy)
    good, bad = _scores(default), _scores(without)
    assert good["stray"] == 0 and good["outside"] == 0
    assert bad["stray"] > 200, bad  # measured 587
    assert bad["outside"] > 100, bad  # measured 445
    assert bad["wall"] < good["wall"] - 0.3, (good, bad)  # measured 0.44 against 0.99
