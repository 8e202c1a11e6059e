"""The traversal kernel against first principles and the exact brute-force reference."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gridmap_cli.core import raycast as rc
from gridmap_cli.core.raycast import (
    KIND_CLEAR,
    KIND_DROPPED,
    KIND_HIT,
    KIND_NO_RETURN,
    InsertStats,
    reference_cells,
    reference_insert,
    trace_cells,
)

# Exactly representable coordinates (multiples of 1/8): float differences, products and
# quotients behave exactly enough that the kernel must match the exact reference.
dyadic = st.integers(min_value=-160, max_value=160).map(lambda n: n / 8)


def _cells(path: np.ndarray) -> list[tuple[int, int]]:
    return [(int(a), int(b)) for a, b in path]


# --------------------------------------------------------------------------- hand cases


@pytest.mark.parametrize(
    ("seg", "expected"),
    [
        # axis aligned, inside cells
        ((0.5, 0.5, 4.5, 0.5), [(0, 0), (1, 0), (2, 0), (3, 0), (4, 0)]),
        ((0.5, 3.5, 0.5, 0.5), [(0, 3), (0, 2), (0, 1), (0, 0)]),
        # exactly along the boundary y = 2: the cells holding the boundary are row 2
        ((0.5, 2.0, 3.5, 2.0), [(0, 2), (1, 2), (2, 2), (3, 2)]),
        # along x = 1 going down: column 1 (floor(1.0) = 1), never column 0
        ((1.0, 2.5, 1.0, 0.5), [(1, 2), (1, 1), (1, 0)]),
        # exact diagonal through corners, up-right and down-left: diagonal steps only
        ((0.5, 0.5, 3.5, 3.5), [(0, 0), (1, 1), (2, 2), (3, 3)]),
        ((3.5, 3.5, 0.5, 0.5), [(3, 3), (2, 2), (1, 1), (0, 0)]),
        # from one lattice corner to another
        ((0.0, 0.0, 2.0, 2.0), [(0, 0), (1, 1), (2, 2)]),
        ((2.0, 2.0, 0.0, 0.0), [(2, 2), (1, 1), (0, 0)]),
        # down-right through corner (1, 3): the corner point lies in cell (1, 3)
        ((0.5, 3.5, 3.5, 0.5), [(0, 3), (1, 3), (1, 2), (2, 2), (2, 1), (3, 1), (3, 0)]),
        # up-left through corner (3, 1): the corner point lies in cell (3, 1)
        ((3.5, 0.5, 0.5, 3.5), [(3, 0), (3, 1), (2, 1), (2, 2), (1, 2), (1, 3), (0, 3)]),
        # steep line x = 1 + t, y = 1 + 4t: column 1 for t < 1, the end point is (2, 5)
        ((1.0, 1.0, 2.0, 5.0), [(1, 1), (1, 2), (1, 3), (1, 4), (2, 5)]),
        # generic slope: x = 0.5 + 3t, y = 0.25 + t crosses x=1 (t=1/6), x=2 (t=1/2),
        # y=1 (t=3/4), x=3 (t=5/6)
        ((0.5, 0.25, 3.5, 1.25), [(0, 0), (1, 0), (2, 0), (2, 1), (3, 1)]),
        # negative coordinates use floor
        ((-0.5, -0.5, -2.5, -0.5), [(-1, -1), (-2, -1), (-3, -1)]),
        # zero length
        ((1.5, 2.5, 1.5, 2.5), [(1, 2)]),
        # start on a boundary moving away below it: floor(3.0)=3 then column 2 right after
        ((3.0, 0.5, 1.5, 0.5), [(3, 0), (2, 0), (1, 0)]),
    ],
)
def test_hand_computed_paths(seg, expected):
    assert _cells(trace_cells(*seg)) == expected
    assert reference_cells(*seg) == set(expected)


# --------------------------------------------------------------------------- vs reference


def _check_path(x0, y0, x1, y1):
    path = _cells(trace_cells(x0, y0, x1, y1))
    assert set(path) == reference_cells(x0, y0, x1, y1)
    assert len(path) == len(set(path)), "a cell visited twice"
    assert path[0] == (math.floor(x0), math.floor(y0))
    assert path[-1] == (math.floor(x1), math.floor(y1))
    for (a, b), (c, d) in itertools.pairwise(path):
        assert max(abs(a - c), abs(b - d)) == 1  # 4- or 8-connected, always moving


@settings(max_examples=300, deadline=None)
@given(dyadic, dyadic, dyadic, dyadic)
def test_walk_matches_exact_reference_on_dyadic_points(x0, y0, x1, y1):
    _check_path(x0, y0, x1, y1)


@settings(max_examples=150, deadline=None)
@given(
    st.integers(-20, 20), st.integers(-20, 20), st.integers(-12, 12), st.integers(-12, 12),
    st.sampled_from([0.0, 0.5, 0.25]),
)  # fmt: skip
def test_walk_through_lattice_corners(ix, iy, dx, dy, frac):
    # integer directions from (near-)corners: many exact corner crossings
    _check_path(ix + frac, iy + frac, ix + frac + dx, iy + frac + dy)


def test_walk_matches_reference_on_general_floats():
    rng = np.random.default_rng(12345)
    for _ in range(300):
        x0, y0, x1, y1 = rng.uniform(-15, 15, size=4)
        _check_path(float(x0), float(y0), float(x1), float(y1))


def test_walk_clipped_to_bounds():
    # a 1e6-cell diagonal clipped to [-2, 12]^2: exact diagonal cells only
    path = _cells(trace_cells(0.5, 0.5, 1e6 + 0.5, 1e6 + 0.5, bounds=(-2, -2, 12, 12)))
    assert path == [(i, i) for i in range(13)]
    # a segment that misses the box entirely
    assert trace_cells(20.5, 0.5, 30.5, 40.5, bounds=(0, 0, 10, 10)).shape == (0, 2)


# --------------------------------------------------------------------------- per-scan kernel


def _grid(h=10, w=10):
    return np.full((h, w), np.nan, dtype=np.float32), np.zeros((h, w), dtype=rc.MARK_DTYPE)


HIT, MISS, CMIN, CMAX = 1.0, -0.5, -2.0, 3.5
MODEL = (HIT, MISS, CMIN, CMAX)


def _insert(lo, mark, sensor, beams, kx=0, ky=0, scan_id=0):
    """Insert one scan given in lattice units (anchor 0, resolution 1)."""
    ex = np.array([b[0] for b in beams], dtype=np.float64)
    ey = np.array([b[1] for b in beams], dtype=np.float64)
    kind = np.array([b[2] for b in beams], dtype=np.uint8)
    return rc.insert_beams(
        lo, mark, scan_id, np.array([sensor], dtype=np.float64),
        np.array([0, len(beams)], dtype=np.int64), ex, ey, kind, (0.0, 0.0, 1.0, kx, ky), MODEL,
    )  # fmt: skip


def test_hit_beam_misses_path_and_hits_endpoint_cell():
    lo, mark = _grid()
    sid, hits, misses = _insert(lo, mark, (0.5, 0.5), [(4.5, 0.5, KIND_HIT)])
    assert (sid, hits, misses) == (1, 1, 4)
    assert lo[0, 4] == HIT
    assert np.all(lo[0, :4] == MISS)
    assert np.isnan(lo[0, 5:]).all() and np.isnan(lo[1:]).all()


def test_two_beams_ending_in_the_same_cell_give_one_hit():
    lo, mark = _grid()
    _, hits, _ = _insert(lo, mark, (0.5, 0.5), [(4.25, 0.5, KIND_HIT), (4.75, 0.75, KIND_HIT)])
    assert hits == 1
    assert lo[0, 4] == HIT


def test_a_beam_through_another_beams_hit_cell_does_not_clear_it():
    lo, mark = _grid()
    # the longer beam comes first in the scan: hits are applied before any miss anyway
    _insert(lo, mark, (0.5, 0.5), [(8.5, 0.5, KIND_HIT), (4.5, 0.5, KIND_HIT)])
    assert lo[0, 4] == HIT
    assert lo[0, 8] == HIT
    assert lo[0, 5] == MISS
    # in the next scan the long beam alone does clear it
    _insert(lo, mark, (0.5, 0.5), [(8.5, 0.5, KIND_HIT)], scan_id=1)
    assert lo[0, 4] == pytest.approx(HIT + MISS)


def test_cells_shared_by_two_beams_get_one_miss_per_scan():
    lo, mark = _grid()
    _insert(lo, mark, (0.5, 0.5), [(5.5, 0.5, KIND_HIT), (5.5, 1.5, KIND_HIT)])
    assert lo[0, 0] == MISS  # the sensor cell, on both paths


def test_clear_beam_includes_its_end_cell_and_never_hits():
    lo, mark = _grid()
    _, hits, misses = _insert(lo, mark, (0.5, 0.5), [(3.5, 0.5, KIND_CLEAR)])
    assert (hits, misses) == (0, 4)
    assert np.all(lo[0, :4] == MISS)


def test_no_return_and_dropped_kinds_do_nothing():
    lo, mark = _grid()
    _, hits, misses = _insert(
        lo, mark, (0.5, 0.5), [(3.5, 0.5, KIND_NO_RETURN), (3.5, 3.5, KIND_DROPPED)]
    )
    assert (hits, misses) == (0, 0)
    assert np.isnan(lo).all()


def test_rays_leaving_and_entering_the_grid():
    lo, mark = _grid()
    # from inside to a million cells away: in-grid cells of row 2 get a miss, no hit
    _, hits, misses = _insert(lo, mark, (2.5, 2.5), [(1e6, 2.5, KIND_HIT)])
    assert (hits, misses) == (0, 8)
    assert np.all(lo[2, 2:] == MISS)
    # from far outside into the grid
    lo, mark = _grid()
    _, hits, misses = _insert(lo, mark, (-1000.5, 3.5), [(5.5, 3.5, KIND_HIT)])
    assert (hits, misses) == (1, 5)
    assert np.all(lo[3, :5] == MISS) and lo[3, 5] == HIT
    # a beam passing beside the grid touches nothing
    lo, mark = _grid()
    assert _insert(lo, mark, (-5.5, -5.5), [(-5.5, 50.5, KIND_HIT)])[1:] == (0, 0)


def test_storage_offset_maps_lattice_to_storage():
    lo, mark = _grid()
    # lattice cell 0 is storage column 3, row 2
    _insert(lo, mark, (0.5, 0.5), [(2.5, 0.5, KIND_HIT)], kx=3, ky=2)
    assert lo[2, 5] == HIT and lo[2, 3] == MISS and lo[2, 4] == MISS


def test_clamp_holds_and_never_locks():
    lo, mark = _grid()
    sid = 0
    for _ in range(50):
        sid, _, _ = _insert(lo, mark, (0.5, 0.5), [(2.5, 0.5, KIND_HIT)], scan_id=sid)
    assert lo[0, 2] == CMAX and lo[0, 0] == CMIN
    sid, _, _ = _insert(lo, mark, (0.5, 0.5), [(3.5, 0.5, KIND_HIT)], scan_id=sid)
    assert lo[0, 2] == CMAX + MISS


def test_scan_ids_wrap_and_reset_the_marks():
    lo, mark = _grid()
    mark.fill(1)  # stale marks of an old scan 1
    sid, hits, misses = _insert(lo, mark, (0.5, 0.5), [(2.5, 0.5, KIND_HIT)], scan_id=65535)
    assert sid == 1
    assert (hits, misses) == (1, 2)


beam_kind = st.sampled_from([KIND_HIT, KIND_HIT, KIND_CLEAR, KIND_NO_RETURN])
point = st.tuples(
    st.integers(-40, 130).map(lambda n: n / 8), st.integers(-40, 130).map(lambda n: n / 8)
)


@settings(max_examples=60, deadline=None)
@given(point, st.lists(st.tuples(point, beam_kind), min_size=1, max_size=6), st.booleans())
def test_scan_insert_matches_pure_python_reference(sensor, beams, offset):
    kx, ky = (2, 1) if offset else (0, 0)
    lo, mark = _grid(8, 9)
    lo[3, 3] = 1.25  # a previously observed cell
    expected = lo.copy()
    reference_insert(expected, sensor, [(p[0], p[1], k) for p, k in beams], (kx, ky), MODEL)
    _insert(lo, mark, sensor, [(p[0], p[1], k) for p, k in beams], kx=kx, ky=ky)
    np.testing.assert_array_equal(lo, expected)


# --------------------------------------------------------------------------- classification


def test_classify_beams_by_reading():
    nan, inf = math.nan, math.inf
    ranges = np.array([nan, -inf, 0.0, -1.0, 0.05, 0.1, 2.0, 3.0, 3.5, inf])
    angles = np.zeros_like(ranges)
    expected = [KIND_DROPPED] * 5 + [KIND_HIT, KIND_HIT] + [KIND_NO_RETURN] * 3

    def run(clear):
        return rc.classify_beams(
            np.array([[1.0, 2.0, 0.0]]), np.array([0, ranges.size]), angles, ranges,
            np.array([0.1]), np.array([3.0]), clear,
        )  # fmt: skip

    ex, _, kind, counts, bbox = run(None)
    assert kind.tolist() == expected
    assert counts.tolist() == [5, 2, 0, 3]
    assert ex[5] == pytest.approx(1.1) and ex[6] == pytest.approx(3.0)
    assert bbox == pytest.approx((1.0, 2.0, 3.0, 2.0))
    ex, _, kind, counts, bbox = run(10.0)  # clears min(10, range_max = 3) metres
    assert kind.tolist() == expected[:7] + [KIND_CLEAR] * 3
    assert counts.tolist() == [5, 2, 3, 0]
    assert ex[7:] == pytest.approx([4.0, 4.0, 4.0])
    assert bbox == pytest.approx((1.0, 2.0, 4.0, 2.0))


def test_classify_drops_bad_poses_and_bearings():
    ranges = np.array([1.0, 1.0])
    _, _, kind, _, bbox = rc.classify_beams(
        np.array([[math.nan, 0.0, 0.0], [0.0, 0.0, 0.0]]), np.array([0, 1, 2]),
        np.array([0.0, math.nan]), ranges, np.zeros(2), np.full(2, math.inf), None,
    )  # fmt: skip
    assert kind.tolist() == [KIND_DROPPED, KIND_DROPPED]
    assert bbox == (math.inf, math.inf, -math.inf, -math.inf)


def test_insert_stats_add():
    a = InsertStats(1, 2, 3, 4, 5, 6, 7, 8)
    assert a + a == InsertStats(2, 4, 6, 8, 10, 12, 14, 16)
    assert a.cell_updates == 15
