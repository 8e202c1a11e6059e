"""Acceptance on the shared real recordings (skipped when ../shared/real_logs is absent).

Every log there either builds a sensible map or is refused with a specific
:class:`~gridmap_cli.errors.GridmapError`; the same run in different containers gives the
same map; the SLAM-corrected logs and the TurtleBot 4 bag give crisp maps, by a measure
that is shown to tell a deliberately degraded build apart.

Crispness (``helpers_maps.contested_fraction``): of the observed cells bordering an
occupied cell (its 8 neighbours), the fraction that is neither free nor occupied. With
consistent poses the hits of all scans fall onto the same thin wall trace and the rays of
the other scans stop right in front of it, so the cells beside a wall are clearly free
(measured 0.18-0.49 on the corrected logs). When the poses disagree by even half a cell,
the hits of one scan land where other scans' rays pass: those cells collect both hits and
misses and end up grey. The degraded builds jitter every pose by sigma = 5 cm and 1 degree
(half a cell at 0.1 m), which raises the measure by 0.10-0.22 on every corrected log; the
tests require real <= 0.50 and jittered >= real + 0.08.
"""

from __future__ import annotations

import math
from functools import cache
from pathlib import Path

import numpy as np
import pytest

from gridmap_cli.core.records import GridMap, Pose2D, Scan, TransformStamped
from gridmap_cli.core.transform3d import to_planar
from gridmap_cli.errors import FormatError, GridmapError, PoseError
from gridmap_cli.mapping.pipeline import BuildResult, PoseSettings, build_map
from gridmap_cli.readers.base import ReadOptions
from gridmap_cli.readers.registry import open_log

from .helpers_maps import (
    contested_fraction,
    dilate,
    free,
    jitter_carmen_log,
    line_fraction,
    occupied,
)

REAL = Path(__file__).resolve().parents[2] / "shared" / "real_logs"
RES = 0.1
TRIPOD = PoseSettings(source="fixed", fixed_pose=Pose2D(0.0, 0.0, 0.0))

TB4_SQLITE = "ros2_bags/turtlebot4-sqlite3"
TB4_MCAP_DIR = "ros2_bags/turtlebot4-mcap"
TB4_MCAP = "ros2_bags/turtlebot4-mcap/macfirst_floor_take_2_mcap.mcap"

CORRECTED = [
    "carmen_corrected/aces-corrected.log.gz",
    "carmen_corrected/csail-corrected.log.gz",
    "carmen_corrected/edmonton-corrected.log.gz",
    "carmen_corrected/fhw-corrected.log.gz",
    "carmen_corrected/freiburg-079-corrected.log.gz",
    "carmen_corrected/freiburg-101-corrected.log.gz",
    "carmen_corrected/freiburg-campus-corrected.log.gz",
    "carmen_corrected/infinite-corridor-corrected.log.gz",
    "carmen_corrected/intel-corrected.log.gz",
    "carmen_corrected/orebro-corrected.log.gz",
]

# log -> how it builds: (pose settings, least fraction of the scans placed, least number of
# free cells per occupied cell). Scans lost: aces 3 and intel.orig 278 in odometry
# dropouts (pose_gap), one before the first / after the last pose sample (fr079,
# intel.orig, TurtleBot). Free per occupied: a driving robot's map is mostly free
# (measured occupied/free 0.01-0.21, so >= 3 free per occupied); a tripod scanner sees
# the same few walls 360 times from one spot (1.2 free per occupied); two scans cross no
# cell the three times it takes to be free (FREE_MISSES in test_accuracy).
BUILDS: dict[str, tuple[PoseSettings, float, float]] = {
    **{name: (PoseSettings(), 1.0, 3.0) for name in CORRECTED},
    "carmen_corrected/csail-robotlaser1.log": (PoseSettings(), 1.0, 3.0),
    "carmen_raw/mit-csail.clf": (PoseSettings(), 1.0, 3.0),
    "carmen_raw/zaragoza-laserazosSM3.log": (PoseSettings(), 1.0, 3.0),
    "ros1_bags/aces.orig.bag": (PoseSettings(), 0.99, 3.0),
    "ros1_bags/fr-clinic_robotlaser.orig.bag": (PoseSettings(), 1.0, 3.0),
    "ros1_bags/fr079.orig.bag": (PoseSettings(), 0.99, 3.0),
    "ros1_bags/intel.clf2bag.bag": (PoseSettings(), 1.0, 3.0),
    "ros1_bags/intel.orig.bag": (PoseSettings(), 0.97, 3.0),
    "ros1_bags/mit-csail.orig.bag": (PoseSettings(), 1.0, 3.0),
    # no poses at all: a scanner standing still, as the refusal suggests (--pose)
    "ros1_bags/hokuyo-scan-only-bad-index.bag": (TRIPOD, 1.0, 1.0),
    # a stationary safety scanner, all-static TF: built in its static tree's root, as with
    # --pose 0,0,0; its mount comes from /tf_static (upside down)
    "ros1_bags/pilz-upside-down-fragments.bag": (PoseSettings(), 1.0, 3.0),
    # the CSM scan matcher's laser_data JSON: two scans with their odometry
    "carmen_raw/stallo2-csm-laserdata.json": (PoseSettings(), 1.0, 0.0),
    TB4_SQLITE: (PoseSettings(), 0.99, 3.0),
    TB4_MCAP_DIR: (PoseSettings(), 0.99, 3.0),
    TB4_MCAP: (PoseSettings(), 0.99, 3.0),
}

# log -> (error class, words the message must contain), with the default options
REFUSED: dict[str, tuple[type[GridmapError], tuple[str, ...]]] = {
    "ros1_bags/hokuyo-format-1.2.bag": (FormatError, ("format 1.2", "not supported", "rosbag")),
    "ros1_bags/hokuyo-scan-only-bad-index.bag": (PoseError, ("no poses", "--pose")),
}


@pytest.fixture
def real(real_logs: Path) -> Path:
    """The real recordings folder (the shared fixture skips without it)."""
    return real_logs


@cache
def _build(name: str, resolution: float = RES, poses: PoseSettings | None = None) -> BuildResult:
    settings = poses if poses is not None else BUILDS[name][0]
    return build_map([REAL / name], resolution=resolution, poses=settings)


def _trajectory(result: BuildResult) -> tuple[np.ndarray, np.ndarray]:
    items = list(result.trajectory)
    stamps = np.array([s for s, _ in items], dtype=np.int64)
    poses = np.array([(p.x, p.y, p.yaw) for _, p in items], dtype=np.float64)
    return stamps, poses


def _cells_xy(m: GridMap, mask: np.ndarray) -> np.ndarray:
    rows, cols = np.nonzero(mask)
    return np.stack(
        [m.origin[0] + (cols + 0.5) * m.resolution, m.origin[1] + (rows + 0.5) * m.resolution],
        axis=1,
    )


def _fraction_near(points: np.ndarray, m: GridMap, mask: np.ndarray, cells: int = 1) -> float:
    """Fraction of world ``points`` that fall within ``cells`` cells of ``mask`` in ``m``."""
    near = dilate(mask, cells)
    col, row = m.geometry.cells(points[:, 0], points[:, 1])
    ok = (col >= 0) & (col < m.width) & (row >= 0) & (row < m.height)
    hit = np.zeros(len(points), dtype=bool)
    hit[ok] = near[row[ok], col[ok]]
    return float(hit.mean()) if len(points) else 0.0


# -- every log is accounted for ------------------------------------------------------------


def test_every_real_log_is_classified(real: Path) -> None:
    logs = {
        str(p.relative_to(real))
        for folder in ("carmen_corrected", "carmen_raw", "ros1_bags")
        for p in (real / folder).iterdir()
    }
    logs |= {TB4_SQLITE, TB4_MCAP_DIR, TB4_MCAP}
    assert logs == set(BUILDS) | set(REFUSED)


@pytest.mark.parametrize("name", sorted(BUILDS))
def test_real_log_builds(real: Path, name: str) -> None:
    result = _build(name)
    m, stats = result.map, result.stats
    assert stats.scans_read > 0
    assert stats.scans_used >= BUILDS[name][1] * stats.scans_read, stats.skipped
    occ, fre = int(occupied(m).sum()), int(free(m).sum())
    # a map, not an empty frame: walls, and (when enough rays cross) mostly free space
    assert occ >= 50, (occ, fre)
    assert fre >= BUILDS[name][2] * occ, (occ, fre)
    assert len(result.trajectory) == stats.scans_used


@pytest.mark.parametrize("name", sorted(REFUSED))
def test_real_log_refused_clearly(real: Path, name: str) -> None:
    error, words = REFUSED[name]
    with pytest.raises(GridmapError) as caught:
        build_map([real / name], resolution=RES)
    assert isinstance(caught.value, error), repr(caught.value)
    message = str(caught.value)
    for word in words:
        assert word in message, message
    assert "Traceback" not in message and len(message) < 600


def test_bad_index_bag_builds_on_a_tripod_with_warnings(real: Path) -> None:
    result = _build("ros1_bags/hokuyo-scan-only-bad-index.bag")
    assert result.stats.scans_used == 360
    assert any("index record" in w for w in result.stats.warnings)
    # readings of 0 or below range_min are dropped, not drawn at the scanner
    m = result.map
    col, row = m.world_to_cell(0.0, 0.0)
    assert m.occupancy[row, col] <= 25


# -- the upside-down safety scanner ---------------------------------------------------------


def test_pilz_scans_are_mirrored_by_the_roll(real: Path) -> None:
    """The 180-degree roll in /tf_static mirrors the scan: the map is the y-reflection.

    Built as logged (mount from TF: x +0.051, y -0.0015, roll pi), and with the same
    planar offset but the roll left out (an explicit sensor offset overrides the TF
    mount), the two maps must be mirror images across the sensor's x axis: a beam at
    bearing +a lands at -a. The scene is far from symmetric (all of it lies south of the
    scanner), so the unreflected comparison fails.
    """
    name = "ros1_bags/pilz-upside-down-fragments.bag"
    with open_log(real / name, ReadOptions()) as reader:
        statics = [e for e in reader.events() if isinstance(e, TransformStamped) and e.static]
    mount = {(t.parent, t.child): t.transform for t in statics}
    assert abs(abs(mount[("laser_1", "laser_1_scan")].rotation[0]) - 1.0) < 1e-9  # a roll
    y_offset = -0.0015
    mirrored = _build(name, 0.05).map
    plain = _build(
        name,
        0.05,
        PoseSettings(source="fixed", fixed_pose=Pose2D(0.0, 0.0, 0.0),
                     sensor_offset=Pose2D(0.051, y_offset, 0.0)),
    ).map
    occ_m, occ_p = occupied(mirrored), occupied(plain)
    pts = _cells_xy(plain, occ_p)
    reflected = pts * np.array([1.0, -1.0]) + np.array([0.0, 2 * y_offset])
    assert _fraction_near(reflected, mirrored, occ_m) > 0.95
    assert _fraction_near(pts, mirrored, occ_m) < 0.3
    # where the scene is: south of the scanner (as mounted, most hits have y < 0)
    hits = _cells_xy(mirrored, occ_m)
    assert (hits[:, 1] < 0).mean() > 0.8  # measured 0.87


# -- the same run in different containers ---------------------------------------------------


def test_turtlebot4_containers_give_identical_maps(real: Path) -> None:
    maps = [_build(name).map for name in (TB4_SQLITE, TB4_MCAP_DIR, TB4_MCAP)]
    for other in maps[1:]:
        assert other.origin == maps[0].origin
        assert np.array_equal(other.occupancy, maps[0].occupancy)
    trajectories = [_trajectory(_build(n)) for n in (TB4_SQLITE, TB4_MCAP_DIR, TB4_MCAP)]
    for stamps, poses in trajectories[1:]:
        assert np.array_equal(stamps, trajectories[0][0])
        assert np.array_equal(poses, trajectories[0][1])


def test_turtlebot4_trajectory_starts_where_its_odometry_does(real: Path) -> None:
    _, poses = _trajectory(_build(TB4_SQLITE))
    assert np.hypot(poses[0, 0] - 6.54, poses[0, 1] - (-8.86)) < 0.05


def test_mit_csail_clf_and_bag_give_the_same_map(real: Path) -> None:
    """The raw CARMEN log and its ROS 1 conversion: same scans, same poses, same map.

    361 beams: CARMEN's -90..+90 degrees in 0.5 degree steps and the converter's
    angle_min -pi/2, increment pi/360 are the same bearings. The clf's poses are its
    inline laser poses; the bag's come from odometry/TF (base_link -> laser static, zero
    offset). Both are the same numbers, written with enough digits in both files, so the
    trajectories agree to float precision and stamps to the microsecond (the clf's
    seconds are parsed as decimal text, the bag's are integer ns): the maps come out
    identical, cell for cell.
    """
    clf = _build("carmen_raw/mit-csail.clf")
    bag = _build("ros1_bags/mit-csail.orig.bag")
    for name in ("carmen_raw/mit-csail.clf", "ros1_bags/mit-csail.orig.bag"):
        with open_log(real / name, ReadOptions()) as reader:
            scan = next(e for e in reader.events() if isinstance(e, Scan))
        assert scan.ranges.size == 361
        np.testing.assert_allclose(scan.angles[[0, 180, 360]], [-math.pi / 2, 0, math.pi / 2],
                                   atol=1e-6)
    s_clf, p_clf = _trajectory(clf)
    s_bag, p_bag = _trajectory(bag)
    assert len(s_clf) == len(s_bag) == 1988
    assert np.abs(s_clf - s_bag).max() < 1_000  # ns
    assert np.abs(p_clf[:, :2] - p_bag[:, :2]).max() < 1e-6
    dyaw = (p_clf[:, 2] - p_bag[:, 2] + math.pi) % (2 * math.pi) - math.pi
    assert np.abs(dyaw).max() < 1e-6
    assert clf.map.origin == bag.map.origin
    assert np.array_equal(clf.map.occupancy, bag.map.occupancy)


# -- crispness ------------------------------------------------------------------------------


@pytest.mark.parametrize("name", CORRECTED)
def test_corrected_carmen_maps_are_crisp(real: Path, name: str, tmp_path: Path) -> None:
    crisp = contested_fraction(_build(name).map)
    jittered_log = tmp_path / Path(name).name.removesuffix(".gz")
    jitter_carmen_log(real / name, jittered_log, sigma_xy=0.05, sigma_yaw=math.radians(1.0))
    blurred = contested_fraction(build_map([jittered_log], resolution=RES).map)
    assert crisp <= 0.50, crisp
    assert blurred >= crisp + 0.08, (crisp, blurred)


def test_robotlaser1_csail_is_crisp(real: Path) -> None:
    # the same CSAIL run as csail-corrected, as ROBOTLASER1 lines (686 scans)
    assert contested_fraction(_build("carmen_corrected/csail-robotlaser1.log").map) <= 0.40


def _tb4_mount(real: Path) -> Pose2D:
    with open_log(real / TB4_SQLITE, ReadOptions()) as reader:
        for event in reader.events():
            if isinstance(event, TransformStamped) and event.child == "rplidar_link":
                pose, mirrored = to_planar(event.transform)
                assert not mirrored
                return pose
    raise AssertionError("no base_link -> rplidar_link transform")


def test_turtlebot4_map_is_crisp_and_needs_the_lidar_yaw(real: Path) -> None:
    """The TurtleBot 4's lidar is yawed +90 degrees on its base; without that the map blurs.

    Default build (TF) against odometry with the mount's translation but yaw 0: each
    scan is then turned by 90 degrees about the lidar, so as the robot turns, its scans
    disagree. The odometry build with the full mount equals the TF build.
    """
    mount = _tb4_mount(real)
    assert abs(mount.yaw - math.pi / 2) < 0.01
    good = _build(TB4_SQLITE, 0.05).map
    no_yaw = _build(
        TB4_SQLITE, 0.05, PoseSettings(source="odom", sensor_offset=Pose2D(mount.x, mount.y, 0))
    ).map
    with_yaw = _build(TB4_SQLITE, 0.05, PoseSettings(source="odom", sensor_offset=mount)).map
    crisp, blurred = contested_fraction(good), contested_fraction(no_yaw)
    assert crisp <= 0.45, crisp  # measured 0.40
    assert blurred >= crisp + 0.08, (crisp, blurred)  # measured 0.53
    assert line_fraction(good) >= line_fraction(no_yaw) + 0.1  # measured 0.49 / 0.34
    assert abs(contested_fraction(with_yaw) - crisp) < 0.01
