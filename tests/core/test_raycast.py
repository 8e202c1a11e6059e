"""The traversal kernel against first principles and the exact brute-force reference."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gridmap_cli.core import raycast as rc
from gridmap_cli.core.geometry import GridGeometry
from gridmap_cli.core.raycast import (
    KIND_CLEAR,
    KIND_DROPPED,
    KIND_HIT,
    KIND_NO_RETURN,
    InsertStats,
    trace_cells,
)

from .raycast_reference import reference_cells, reference_insert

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


def _geo(lattice, log_odds) -> GridGeometry:
    """The kernel's lattice argument for ``(ax, ay, res, kx, ky)`` and a ``(H, W)`` array."""
    ax, ay, res, kx, ky = lattice
    h, w = log_odds.shape
    return GridGeometry(res, w, h, (ax, ay), (kx, ky))


def _insert(lo, mark, sensor, beams, kx=0, ky=0, scan_id=0):
    """Insert one scan given in lattice units (anchor 0, resolution 1)."""
    ex = np.array([b[0] for b in beams], dtype=np.float64)
    ey = np.array([b[1] for b in beams], dtype=np.float64)
    kind = np.array([b[2] for b in beams], dtype=np.uint8)
    return rc.insert_beams(
        lo, mark, scan_id, np.array([sensor], dtype=np.float64),
        np.array([0, len(beams)], dtype=np.int64), ex, ey, kind, _geo((0.0, 0.0, 1.0, kx, ky), lo),
        MODEL,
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


# --------------------------------------------------------------------------- frozen kernel
#
# A pure-Python transcription, operation for operation, of the kernel as it was before the
# walk was specialised for speed (commit 376add8: ``_clip``, ``_prepare``, ``_axes``,
# ``_trace`` and ``_insert``). Python floats are IEEE doubles and numpy's float32 stores
# round to nearest as numba's do, so any rewrite of the kernel must give the same cells and
# the same log-odds bit for bit as this. It is the oracle, never the code under test.


def _frozen_clip(x0, y0, x1, y1, xlo, ylo, xhi, yhi):
    in0 = xlo <= x0 <= xhi and ylo <= y0 <= yhi
    in1 = xlo <= x1 <= xhi and ylo <= y1 <= yhi
    if in0 and in1:
        return True, math.floor(x0), math.floor(y0), math.floor(x1), math.floor(y1), True
    dx = x1 - x0
    dy = y1 - y0
    t0, t1 = 0.0, 1.0
    for p, q in ((-dx, x0 - xlo), (dx, xhi - x0), (-dy, y0 - ylo), (dy, yhi - y0)):
        if p == 0.0:
            if q < 0.0:
                return False, 0, 0, 0, 0, False
        else:
            r = q / p
            if p < 0.0:
                t0 = max(t0, r)
            else:
                t1 = min(t1, r)
    if not t0 <= t1:
        return False, 0, 0, 0, 0, False
    if in0:
        ix, iy = math.floor(x0), math.floor(y0)
    else:
        ix = math.floor(min(max(x0 + t0 * dx, xlo), xhi))
        iy = math.floor(min(max(y0 + t0 * dy, ylo), yhi))
    if in1:
        ex, ey = math.floor(x1), math.floor(y1)
    else:
        ex = math.floor(min(max(x0 + t1 * dx, xlo), xhi))
        ey = math.floor(min(max(y0 + t1 * dy, ylo), yhi))
    return True, ix, iy, ex, ey, in1


def _frozen_update(flo, fm, i, sid, inc, cmin, cmax):
    if fm[i] == sid:
        return 0
    fm[i] = sid
    v = float(flo[i])
    if v != v:
        v = 0.0
    v += inc
    if v < cmin:
        v = cmin
    elif v > cmax:
        v = cmax
    flo[i] = v  # numpy rounds to the nearest float32, as numba's store does
    return 1


def _frozen_trace(flo, fm, h, w, sid, x0, y0, x1, y1, include_end, kx, ky, inc, cmin, cmax, bnd):
    ok, ix, iy, ex, ey, end_inside = _frozen_clip(x0, y0, x1, y1, *bnd)
    if not ok:
        return 0
    adx, ady = abs(x1 - x0), abs(y1 - y0)
    if max(adx, ady) > 1e100:
        adx *= 2.0**-400
        ady *= 2.0**-400
    sx = 1 if ex >= ix else -1
    sy = 1 if ey >= iy else -1
    if not end_inside:
        include_end = True
    if not (include_end or ix != ex or iy != ey):
        return 0
    c, r = ix + kx, iy + ky
    nbx = ix + 1.0 if sx > 0 else ix + 0.0
    nby = iy + 1.0 if sy > 0 else iy + 0.0
    fsx = 1.0 if sx > 0 else -1.0
    fsy = 1.0 if sy > 0 else -1.0
    n = 0
    while True:
        if 0 <= c < w and 0 <= r < h:
            n += _frozen_update(flo, fm, r * w + c, sid, inc, cmin, cmax)
        step_x, step_y = ix != ex, iy != ey
        if step_x and step_y:
            cx = fsx * (nbx - x0) * ady
            cy = fsy * (nby - y0) * adx
            if cx < cy:
                step_y = False
            elif cy < cx:
                step_x = False
            elif sx != sy:
                if sx > 0:
                    step_y = False
                else:
                    step_x = False
        if not (step_x or step_y):
            break
        if step_x:
            ix += sx
            c += sx
            nbx += fsx
        if step_y:
            iy += sy
            r += sy
            nby += fsy
        if not include_end and ix == ex and iy == ey:
            break
    return n


def _frozen_insert(lo, mark, sid, sensors, offsets, ex, ey, kind, lattice, model):
    """The frozen kernel's ``insert_beams``: ``(scan_id, hit_updates, miss_updates)``."""
    ax, ay, res, kx, ky = lattice
    hit, miss, cmin, cmax = model
    h, w = lo.shape
    flo, fm = lo.reshape(-1), mark.reshape(-1)
    bnd = (-kx - 2.0, -ky - 2.0, w - kx + 2.0, h - ky + 2.0)
    hits = misses = 0
    for s in range(sensors.shape[0]):
        sid += 1
        if sid > 65535:
            mark[:, :] = 0
            sid = 1
        x0 = (float(sensors[s, 0]) - ax) / res
        y0 = (float(sensors[s, 1]) - ay) / res
        beams = range(int(offsets[s]), int(offsets[s + 1]))
        for b in beams:
            if kind[b] == KIND_HIT:
                fx = math.floor((float(ex[b]) - ax) / res) + kx
                fy = math.floor((float(ey[b]) - ay) / res) + ky
                if 0 <= fx < w and 0 <= fy < h:
                    hits += _frozen_update(flo, fm, fy * w + fx, sid, hit, cmin, cmax)
        for b in beams:
            k = kind[b]
            if k in (KIND_HIT, KIND_CLEAR):
                x1 = (float(ex[b]) - ax) / res
                y1 = (float(ey[b]) - ay) / res
                misses += _frozen_trace(
                    flo, fm, h, w, sid, x0, y0, x1, y1, k == KIND_CLEAR, kx, ky, miss, cmin,
                    cmax, bnd,
                )  # fmt: skip
    return sid, hits, misses


def _random_scans(rng, n_scans, n_beams, h, w, spread):
    """Lattice-unit scans on an ``h`` x ``w`` grid: general floats, sensors in and out of it."""
    sensors = np.column_stack(
        [rng.uniform(-spread, w + spread, n_scans), rng.uniform(-spread, h + spread, n_scans)]
    )
    a = rng.uniform(-math.pi, math.pi, (n_scans, n_beams))
    r = rng.uniform(0.0, max(h, w), (n_scans, n_beams))
    ex = (sensors[:, :1] + r * np.cos(a)).reshape(-1)
    ey = (sensors[:, 1:] + r * np.sin(a)).reshape(-1)
    kind = rng.choice(
        np.array([KIND_HIT, KIND_HIT, KIND_HIT, KIND_CLEAR, KIND_NO_RETURN], dtype=np.uint8),
        ex.size,
    )
    offsets = np.arange(n_scans + 1, dtype=np.int64) * n_beams
    return sensors, offsets, ex, ey, kind


def _same_bits(a, b):
    np.testing.assert_array_equal(a.view(np.uint32), b.view(np.uint32))


@pytest.mark.parametrize("seed", range(4))
def test_kernel_bit_identical_to_frozen_kernel_on_random_scans(seed):
    rng = np.random.default_rng(seed)
    h, w = 37, 53
    lattice = (0.25, -0.75, 0.5, 3, 5)  # anchor, resolution, storage offset
    model = (0.85, -0.41, -2.0, 3.5)
    lo = np.where(rng.random((h, w)) < 0.3, np.float32(np.nan), rng.uniform(-2, 3.5, (h, w)))
    lo = lo.astype(np.float32)
    mark = np.zeros((h, w), dtype=rc.MARK_DTYPE)
    lo_ref, mark_ref = lo.copy(), mark.copy()
    sid = sid_ref = 65530 if seed == 3 else 0  # seed 3 wraps the scan ids
    for _ in range(3):  # several batches on the same grid: misses meet earlier updates
        sensors, offsets, ex, ey, kind = _random_scans(rng, 6, 40, h, w, spread=8.0)
        sensors = sensors * lattice[2] + lattice[:2]  # to world units
        ex, ey = ex * lattice[2] + lattice[0], ey * lattice[2] + lattice[1]
        got = rc.insert_beams(lo, mark, sid, sensors, offsets, ex, ey, kind, _geo(lattice, lo),
                              model)
        want = _frozen_insert(
            lo_ref, mark_ref, sid_ref, sensors, offsets, ex, ey, kind, lattice, model
        )
        assert got == want and got[1] > 0 and got[2] > 0
        sid, sid_ref = got[0], want[0]
        _same_bits(lo, lo_ref)


def test_kernel_bit_identical_to_frozen_kernel_on_lattice_corners():
    # integer and half-integer geometry: exact ties, beams along boundaries, zero lengths
    rng = np.random.default_rng(7)
    h, w = 24, 24
    lattice = (0.0, 0.0, 1.0, 2, 2)
    model = (1.0, -0.5, -2.0, 3.5)
    lo, mark = _grid(h, w)
    lo_ref, mark_ref = lo.copy(), mark.copy()
    n_scans, n_beams = 20, 30
    sensors = rng.integers(-6, 26, (n_scans, 2)) + rng.choice([0.0, 0.5], (n_scans, 2))
    ex = (np.repeat(sensors[:, 0], n_beams) + rng.integers(-12, 13, n_scans * n_beams)).astype(
        np.float64
    )
    ey = (np.repeat(sensors[:, 1], n_beams) + rng.integers(-12, 13, n_scans * n_beams)).astype(
        np.float64
    )
    kind = rng.choice(np.array([KIND_HIT, KIND_CLEAR], dtype=np.uint8), ex.size)
    offsets = np.arange(n_scans + 1, dtype=np.int64) * n_beams
    got = rc.insert_beams(lo, mark, 0, sensors, offsets, ex, ey, kind, _geo(lattice, lo), model)
    want = _frozen_insert(lo_ref, mark_ref, 0, sensors, offsets, ex, ey, kind, lattice, model)
    assert got == want
    _same_bits(lo, lo_ref)


def test_kernel_bit_identical_to_frozen_kernel_on_a_room_sweep():
    # long beams from inside a larger grid, most walks wholly inside it (the fast path)
    rng = np.random.default_rng(11)
    h, w = 160, 220
    lattice = (-3.0, -2.0, 0.05, 0, 0)
    model = (math.log(0.7 / 0.3), math.log(0.4 / 0.6), -2.0, 3.5)
    lo, mark = _grid(h, w)
    lo_ref, mark_ref = lo.copy(), mark.copy()
    n_scans, n_beams = 12, 90
    sensors = np.column_stack([rng.uniform(-2.5, 7.5, n_scans), rng.uniform(-1.5, 5.5, n_scans)])
    a = np.tile(np.linspace(-math.pi, math.pi, n_beams, endpoint=False), n_scans)
    r = rng.uniform(0.1, 9.0, a.size)
    ex = np.repeat(sensors[:, 0], n_beams) + r * np.cos(a)
    ey = np.repeat(sensors[:, 1], n_beams) + r * np.sin(a)
    kind = np.full(a.size, KIND_HIT, dtype=np.uint8)
    kind[::17] = KIND_CLEAR
    offsets = np.arange(n_scans + 1, dtype=np.int64) * n_beams
    got = rc.insert_beams(lo, mark, 0, sensors, offsets, ex, ey, kind, _geo(lattice, lo), model)
    want = _frozen_insert(lo_ref, mark_ref, 0, sensors, offsets, ex, ey, kind, lattice, model)
    assert got == want
    _same_bits(lo, lo_ref)


@pytest.mark.parametrize("seed", range(3))
def test_kernel_bit_identical_to_frozen_kernel_on_small_grids(seed):
    # tiny grids, storage offsets, sensors in and around them, coordinates on a 1/q lattice:
    # walks that leave the grid at a corner or along an edge, start on its boundary, etc.
    rng = np.random.default_rng(100 + seed)
    model = (0.9, -0.4, -2.0, 3.5)
    for _ in range(60):
        h, w = (int(v) for v in rng.integers(1, 14, 2))
        kx, ky = (int(v) for v in rng.integers(-3, 4, 2))
        q = int(rng.choice([1, 2, 4, 8, 0]))  # 0: general floats

        def pts(n, lo, hi, q=q):
            v = rng.uniform(lo, hi, n)
            return np.round(v * q) / q if q else v

        n_scans, n_beams = 3, 12
        sensors = np.column_stack(
            [pts(n_scans, -kx - 4, w - kx + 4), pts(n_scans, -ky - 4, h - ky + 4)]
        )
        ex = pts(n_scans * n_beams, -kx - 6, w - kx + 6)
        ey = pts(n_scans * n_beams, -ky - 6, h - ky + 6)
        kinds = np.array([KIND_HIT, KIND_HIT, KIND_CLEAR, KIND_NO_RETURN], dtype=np.uint8)
        kind = rng.choice(kinds, ex.size)
        offsets = np.arange(n_scans + 1, dtype=np.int64) * n_beams
        lo = np.where(rng.random((h, w)) < 0.5, np.nan, rng.uniform(-2, 3.5, (h, w)))
        lo = lo.astype(np.float32)
        mark = np.zeros((h, w), dtype=rc.MARK_DTYPE)
        lo_ref, mark_ref = lo.copy(), mark.copy()
        lattice = (0.0, 0.0, 1.0, kx, ky)
        got = rc.insert_beams(lo, mark, 0, sensors, offsets, ex, ey, kind, _geo(lattice, lo), model)
        want = _frozen_insert(
            lo_ref, mark_ref, 0, sensors, offsets, ex, ey, kind, lattice, model
        )
        assert got == want
        _same_bits(lo, lo_ref)


@pytest.mark.parametrize("seed", range(3))
def test_stacked_planes_get_each_the_updates_of_their_own_pass(seed):
    """One walk into three planes = three walks into one plane each, bit for bit.

    The planes start differently (values with NaN, -inf, +inf) and clamp differently (none,
    the model's, a tighter one), as an evidence grid's shift, low and high do.
    """
    rng = np.random.default_rng(seed)
    h, w = 29, 41
    lattice = (0.25, -0.75, 0.5, 3, 5)
    clamps = ((-math.inf, math.inf), (-2.0, 3.5), (-1.0, 1.5))
    start = np.where(rng.random((h, w)) < 0.4, np.float32(np.nan), rng.uniform(-2, 3.5, (h, w)))
    stack = np.stack([start, np.full((h, w), -np.inf), np.full((h, w), np.inf)]).astype(np.float32)
    singles = [plane.copy() for plane in stack]
    mark = np.zeros((h, w), dtype=rc.MARK_DTYPE)
    marks = [mark.copy() for _ in singles]
    sid = 65533 if seed == 2 else 0  # seed 2 wraps the scan ids
    sids = [sid] * 3
    for _ in range(3):
        sensors, offsets, ex, ey, kind = _random_scans(rng, 5, 30, h, w, spread=6.0)
        sensors = sensors * lattice[2] + lattice[:2]
        ex, ey = ex * lattice[2] + lattice[0], ey * lattice[2] + lattice[1]
        got = rc.insert_beams_stacked(stack, mark, sid, sensors, offsets, ex, ey, kind,
                                      _geo(lattice, stack[0]),
                                      (0.85, -0.41), clamps)
        for k, (plane, clamp) in enumerate(zip(singles, clamps, strict=True)):
            want = rc.insert_beams(plane, marks[k], sids[k], sensors, offsets, ex, ey, kind,
                                   _geo(lattice, plane), (0.85, -0.41, *clamp))
            assert got == want and got[1] > 0 and got[2] > 0
            sids[k] = want[0]
        sid = got[0]
    for plane, single in zip(stack, singles, strict=True):
        _same_bits(plane, single)
    assert np.isfinite(stack[1:]).any() and np.isinf(stack[1:]).any()  # seen and unseen


@pytest.mark.parametrize("seed", range(3))
def test_the_evidence_kernel_stores_what_the_stacked_kernel_does(seed):
    """``insert_beams_evidence`` = ``insert_beams_stacked`` with clamps (none, c, c), bit for bit.

    Low everywhere; high where it is not NaN, else it equals low (a constant update: low
    and high became equal, the shift no longer matters); the shift where not constant.
    The planes start as an evidence grid's do (shift NaN or a value beyond the clamp, low
    -inf or a value, high +inf or a value), walks start inside and outside the grid, and
    seed 2 wraps the scan ids.
    """
    from gridmap_cli.core.evidence_kernel import insert_beams_evidence

    rng = np.random.default_rng(50 + seed)
    h, w = 23, 37
    lattice = (0.25, -0.75, 0.5, 3, 5)
    clamp = (-1.9924301646902063, 3.4760986898352724)  # the default model's, as float64
    seen = rng.random((h, w)) < 0.5
    low = rng.uniform(clamp[0], clamp[1], (h, w))
    high = np.minimum(low + rng.uniform(0, 2, (h, w)), clamp[1])
    stack = np.stack([np.where(seen, rng.uniform(-6, 6, (h, w)), np.nan),
                      np.where(seen, low, -np.inf), np.where(seen, high, np.inf)])
    stack = stack.astype(np.float32)
    want, mark = stack.copy(), np.zeros((h, w), dtype=rc.MARK_DTYPE)
    want_mark = mark.copy()
    sid = want_sid = 65531 if seed == 2 else 0
    for _ in range(12):
        sensors, offsets, ex, ey, kind = _random_scans(rng, 5, 30, h, w, spread=6.0)
        sensors = sensors * lattice[2] + lattice[:2]
        ex, ey = ex * lattice[2] + lattice[0], ey * lattice[2] + lattice[1]
        got = insert_beams_evidence(stack, mark, sid, sensors, offsets, ex, ey, kind,
                                    _geo(lattice, stack[0]), (0.85, -0.41), clamp)
        counts = rc.insert_beams_stacked(want, want_mark, want_sid, sensors, offsets, ex, ey,
                                         kind, _geo(lattice, want[0]), (0.85, -0.41),
                                         ((-math.inf, math.inf), clamp, clamp))
        assert got == counts and got[1] > 0 and got[2] > 0
        sid, want_sid = got[0], counts[0]
    constant = np.isnan(stack[2])
    assert 0 < constant.sum() < seen.sum()  # some cells became constant, not all
    _same_bits(stack[1], want[1])
    _same_bits(np.where(constant, stack[1], stack[2]), want[2])
    _same_bits(stack[0][~constant], want[0][~constant])
    np.testing.assert_array_equal(want[1][constant], want[2][constant])
    with pytest.raises(ValueError, match="evidence planes must be"):
        insert_beams_evidence(stack[:2].copy(), mark, 0, sensors, offsets, ex, ey, kind,
                              _geo(lattice, stack[0]), (0.85, -0.41), clamp)


def test_stacked_planes_must_match_their_clamps():
    stack = np.zeros((2, 4, 4), dtype=np.float32)
    args = (np.zeros((4, 4), dtype=rc.MARK_DTYPE), 0, np.zeros((1, 2)),
            np.array([0, 0], dtype=np.int64), np.zeros(0), np.zeros(0), np.zeros(0, np.uint8),
            GridGeometry(1.0, 4, 4), (0.85, -0.4))
    with pytest.raises(ValueError, match="3 clamps for planes of shape"):
        rc.insert_beams_stacked(stack, *args, ((-1.0, 1.0),) * 3)
    with pytest.raises(ValueError, match="a lattice of shape"):
        rc.insert_beams_stacked(stack, *args[:7], GridGeometry(1.0, 4, 5), args[8],
                                ((-1.0, 1.0),) * 2)
