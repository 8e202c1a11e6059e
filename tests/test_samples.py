"""The bundled text samples and the building simulator that produces them."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from gridmap_cli.core.geometry import GridGeometry
from gridmap_cli.core.records import Scan
from gridmap_cli.readers.base import ReadOptions
from gridmap_cli.readers.registry import detect_format, open_log
from sample_logs import generate, simulator
from sample_logs.simulator import (
    BOUNDS,
    WALLS,
    cast,
    scan_angles,
    stamp_ns,
    trajectory,
    truth_grid,
)

from .numeric_text import assert_same_text

ROOT = Path(__file__).resolve().parents[1]


TEXT_SAMPLES = ["building.csv", "building.json", "building.jsonl", "seed_robot.json"]


def read_all(path: Path) -> list[Scan]:
    with open_log(path, ReadOptions()) as reader:
        scans = list(reader.events())
        assert reader.read_stats.skipped_bad == 0 and reader.read_stats.warnings == []
    assert all(isinstance(s, Scan) for s in scans)
    return scans  # type: ignore[return-value]


def distance_to_walls(px: np.ndarray, py: np.ndarray) -> np.ndarray:
    walls = np.asarray(WALLS)
    a, b = walls[:, :2], walls[:, 2:]
    ab = b - a
    p = np.stack([px, py], axis=1)[:, None, :]
    t = np.clip(((p - a) * ab).sum(-1) / (ab * ab).sum(-1), 0.0, 1.0)
    closest = a + t[..., None] * ab
    return np.linalg.norm(p - closest, axis=-1).min(axis=1)


# -- the committed samples -----------------------------------------------------------------


def test_samples_regenerate_identically(tmp_path: Path, sample_logs: Path) -> None:
    written = generate.generate(tmp_path)
    assert sorted(p.name for p in written) == sorted(TEXT_SAMPLES)
    for name in TEXT_SAMPLES:  # content, not bytes: numpy's sin/cos vary in their last bits
        assert_same_text((tmp_path / name).read_text(), (sample_logs / name).read_text(), name)
    # and byte for byte twice in a row on one machine
    again = tmp_path / "again"
    generate.generate(again)
    for name in TEXT_SAMPLES:
        assert (again / name).read_bytes() == (tmp_path / name).read_bytes(), name


def test_samples_are_small(sample_logs: Path) -> None:
    total = sum((sample_logs / name).stat().st_size for name in TEXT_SAMPLES)
    assert total < 2_000_000


@pytest.mark.parametrize(
    ("name", "n_scans", "n_beams"),
    [
        ("building.csv", 60, 180),
        ("building.json", 30, 180),
        ("building.jsonl", 30, 180),
        ("seed_robot.json", 24, None),
    ],
)
def test_sample_contents(sample_logs: Path, name: str, n_scans: int, n_beams: int | None) -> None:
    path = sample_logs / name
    assert detect_format(path) == {"csv": "csv"}.get(path.suffix[1:], "json")
    scans = read_all(path)
    assert len(scans) == n_scans
    stamps = [s.stamp_ns for s in scans]
    assert stamps == [1_700_000_000_000_000_000 + i * 250_000_000 for i in range(n_scans)]
    for scan in scans:
        assert scan.pose is not None
        if n_beams:
            assert len(scan.ranges) == n_beams
        else:
            assert 0 < len(scan.ranges) <= 180
        finite = np.isfinite(scan.ranges)
        assert not np.isnan(scan.ranges).any()
        # every finite beam ends on a wall, to the written precision
        a = scan.angles[finite] + scan.pose.yaw
        ex = scan.pose.x + scan.ranges[finite] * np.cos(a)
        ey = scan.pose.y + scan.ranges[finite] * np.sin(a)
        assert distance_to_walls(ex, ey).max() < 2e-3, scan.where
        assert (scan.ranges[finite] <= 8.0).all()


def test_samples_have_no_return_beams(sample_logs: Path) -> None:
    scans = read_all(sample_logs / "building.csv")
    n_inf = sum(int(np.isinf(s.ranges).sum()) for s in scans)
    assert n_inf > 100
    # some leave through the exterior door: their ray crosses x = 9 at y in [0.4, 1.6]
    through_door = 0
    for scan in scans:
        assert scan.pose is not None
        a = scan.angles[np.isinf(scan.ranges)] + scan.pose.yaw
        c = np.cos(a)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (9.0 - scan.pose.x) / c
        y = scan.pose.y + t * np.sin(a)
        through_door += int(((c > 0) & (t < 8.0) & (y > 0.4) & (y < 1.6)).sum())
    assert through_door > 10
    robot = read_all(sample_logs / "seed_robot.json")
    assert all(np.isfinite(s.ranges).all() for s in robot)  # no-returns are simply absent


def test_json_and_jsonl_samples_agree(sample_logs: Path) -> None:
    a = read_all(sample_logs / "building.json")
    b = read_all(sample_logs / "building.jsonl")
    for x, y in zip(a, b, strict=True):
        assert x.stamp_ns == y.stamp_ns and x.pose == y.pose
        np.testing.assert_array_equal(x.angles, y.angles)
        np.testing.assert_array_equal(x.ranges, y.ranges)


def test_seed_robot_sample_units(sample_logs: Path) -> None:
    scans = read_all(sample_logs / "seed_robot.json")
    for scan in scans[:5]:
        assert scan.pose is not None
        again = cast(scan.pose.x, scan.pose.y, scan.pose.yaw, scan.angles, 8.0)
        np.testing.assert_allclose(scan.ranges, again, atol=0.6e-3)  # whole millimetres
        degrees = np.rad2deg(scan.angles)
        np.testing.assert_allclose(degrees, np.round(degrees), atol=1e-9)


# -- simulator -----------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("x", "y", "yaw", "angle", "max_range", "expected"),
    [
        (0.0, 1.0, 0.0, math.pi / 2, 20.0, 1.0),  # corridor ceiling y = 2
        (0.0, 1.0, 0.0, -math.pi / 2, 20.0, 1.0),  # corridor floor y = 0
        (0.0, 1.0, 0.0, math.pi, 20.0, 7.0),  # west outer wall x = -7
        (0.0, 1.0, math.pi, 0.0, 20.0, 7.0),  # same beam, turned robot
        (0.0, 1.0, 0.0, math.pi, 5.0, math.inf),  # beyond max range
        (0.0, 1.0, 0.0, 0.0, 100.0, math.inf),  # out through the exterior door
        (-3.0, -2.0, 0.0, math.pi / 4, 20.0, 2.0 * math.sqrt(2.0)),  # y = 0 wall at x = -1
        (-3.0, -2.0, math.pi / 2, 0.0, 20.0, 4.0),  # up through door D1 to y = 2
        (-3.0, -2.0, 0.0, -math.pi / 2, 20.0, 2.0),  # south outer wall
        (-3.0, -2.0, 0.0, 0.0, 20.0, 4.0),  # partition A|B at x = 1
        (-3.0, -2.5, 0.0, 0.0, 20.0, 9.6),  # through inner door D6 to the box at x = 6.6
        (5.0, -2.4, 0.0, 0.0, 20.0, 1.6),  # the box in room B
        (7.0, 1.0, 0.0, math.atan2(-1.0, -1.5), 20.0, math.hypot(1.0, 1.5)),  # a jamb end
    ],
)
def test_cast_hand_computed(
    x: float, y: float, yaw: float, angle: float, max_range: float, expected: float
) -> None:
    (got,) = cast(x, y, yaw, np.array([angle]), max_range)
    if math.isinf(expected):
        assert got == math.inf
    else:
        assert got == pytest.approx(expected, abs=1e-12)


def test_cast_vectorised_and_shape() -> None:
    angles = scan_angles(360)
    ranges = cast(1.0, 1.0, 0.3, angles, 8.0)
    assert ranges.shape == (360,) and ranges.dtype == np.float64
    one_by_one = [cast(1.0, 1.0, 0.3, np.array([a]), 8.0)[0] for a in angles]
    np.testing.assert_array_equal(ranges, one_by_one)
    assert (ranges[np.isfinite(ranges)] > 0).all()


def test_scan_angles() -> None:
    angles = scan_angles(180)
    assert angles.shape == (180,) and angles[0] == -math.pi
    np.testing.assert_allclose(np.diff(angles), 2 * math.pi / 180)
    assert angles[-1] < math.pi
    with pytest.raises(ValueError):
        scan_angles(0)


def test_trajectory() -> None:
    poses = trajectory(60)
    assert len(poses) == 60
    assert poses == trajectory(60)  # deterministic
    assert poses[0][1:3] == (-6.2, 1.0)
    assert [p[0] for p in poses] == [1_700_000_000 + 0.25 * i for i in range(60)]
    xs = np.array([p[1] for p in poses])
    ys = np.array([p[2] for p in poses])
    xmin, ymin, xmax, ymax = BOUNDS
    assert ((xs > xmin) & (xs < xmax) & (ys > ymin) & (ys < ymax)).all()
    assert all(-math.pi <= p[3] < math.pi for p in poses)
    # the whole path (densely sampled) keeps clear of every wall
    dense = trajectory(2000)
    clearance = distance_to_walls(np.array([p[1] for p in dense]), np.array([p[2] for p in dense]))
    assert clearance.min() > 0.4
    steps = np.hypot(np.diff([p[1] for p in dense]), np.diff([p[2] for p in dense]))
    assert steps.max() < 1.05 * steps.mean()  # equal arc-length steps
    assert len(trajectory(1)) == 1
    with pytest.raises(ValueError):
        trajectory(0)


def test_stamp_ns_exact() -> None:
    assert stamp_ns(1_700_000_000.25) == 1_700_000_000_250_000_000
    assert stamp_ns(trajectory(3)[2][0]) == 1_700_000_000_500_000_000
    assert round(1_700_000_000.25 * 1e9) != 1_700_000_000_250_000_000  # why it exists


def test_add_noise_is_seeded() -> None:
    ranges = np.array([1.0, math.inf, 2.0])
    a = simulator.add_noise(ranges, 0.01, seed=3)
    b = simulator.add_noise(ranges, 0.01, seed=3)
    np.testing.assert_array_equal(a, b)
    assert a[1] == math.inf and a[0] != 1.0


def test_bounds_are_off_centre() -> None:
    xmin, ymin, xmax, ymax = BOUNDS
    assert xmin < 0 and ymin < 0 and (xmin + xmax) / 2 != 0 and (ymin + ymax) / 2 != 0
    assert all(len(w) == 4 for w in WALLS)


def test_truth_grid_hand_checked_cells() -> None:
    # 0.3 m cells from (-7.1, -4.1): no wall lies on a cell border
    occ, inside = truth_grid(0.3, (-7.1, -4.1), (36, 56))
    assert occ.shape == inside.shape == (36, 56) and occ.dtype == bool
    assert occ[10, 0]  # west wall x = -7 lies in column 0 (x in [-7.1, -6.8])
    assert not occ[10, 1]  # x in [-6.8, -6.5], y in [-1.1, -0.8]: room A, empty
    assert occ[13, 20]  # y = 0 wall (row 13: y in [-0.2, 0.1]) at x = -1 (col 20)
    assert not occ[13, 13]  # ... but at x = -3 (col 13: [-3.2, -2.9]) is door D1
    assert occ[0, 30]  # south wall y = -4 in row 0
    assert inside[10, 0]  # centre x = -6.95 is inside
    assert not inside[35, 10]  # row 35: y in [6.4, 6.7], outside
    assert not occ[35, 10]
    # every wall cell count along the west wall: rows 0 .. 33 (y = -4 .. 6)
    assert occ[:, 0].sum() == 34 and occ[:34, 0].all()


def test_truth_grid_wall_on_a_border_marks_both_sides() -> None:
    occ, inside = truth_grid(0.5, (-8.0, -5.0), (24, 36))
    # x = -7 is the border between columns 1 and 2; row 11 is y in [0.5, 1] (corridor)
    assert occ[11, 1] and occ[11, 2] and not occ[11, 0] and not occ[11, 3]
    assert not inside[11, 1] and inside[11, 2]  # centres -7.25 and -6.75
    assert occ[9, 5] and occ[10, 5] and not occ[11, 5]  # the y = 0 wall: rows 9 and 10
    assert inside.sum() == 32 * 20  # 16 m x 10 m in 0.5 m cells


def test_truth_grid_matches_cast_endpoints() -> None:
    res, origin, shape = 0.05, (-7.5, -4.5), (220, 340)
    occ, _ = truth_grid(res, origin, shape)
    for _, x, y, yaw in trajectory(10):
        ranges = cast(x, y, yaw, scan_angles(90), 30.0)
        a = scan_angles(90) + yaw
        ok = np.isfinite(ranges)
        ex, ey = x + ranges[ok] * np.cos(a[ok]), y + ranges[ok] * np.sin(a[ok])
        cols, rows = GridGeometry.from_origin(res, origin, shape[1], shape[0]).cells(ex, ey)
        assert occ[rows, cols].all()


def test_text_comparison_tolerates_only_the_last_printed_digit() -> None:
    assert_same_text("t 1.2345 9\n", "t 1.2346 9\n")
    assert_same_text("0.30000000000000004", "0.3")
    for a, b in (("t 1.2345", "t 1.2347"), ("t 1.2345", "u 1.2345"), ("1 2", "1 2 3"),
                 ("a\nb", "a")):
        with pytest.raises(AssertionError):
            assert_same_text(a, b)
