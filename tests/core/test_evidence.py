"""Composed updates: a chain of clamped additions, split anywhere, composes back exactly."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gridmap_cli.core.evidence import Evidence
from gridmap_cli.errors import ParameterError

CMIN, CMAX = math.log(0.12 / 0.88), math.log(0.97 / 0.03)
HIT, MISS = math.log(0.7 / 0.3), math.log(0.4 / 0.6)


def replay(x: float, chain: list[float]) -> float:
    """The serial build's rule, one update at a time."""
    for d in chain:
        x = min(CMAX, max(CMIN, x + d))
    return x


def part_evidence(chain: list[float]) -> Evidence:
    """A one-cell part from first principles: the chain applied to -inf, +inf and summed."""
    one = lambda v: np.array([[v]], dtype=np.float32)  # noqa: E731
    if not chain:
        return Evidence.identity((1, 1))
    return Evidence(one(sum(chain)), one(replay(-math.inf, chain)), one(replay(math.inf, chain)))


chains = st.lists(st.sampled_from([HIT, MISS, 2 * HIT, 0.3 * MISS]), max_size=60)


@settings(max_examples=300, deadline=None)
@given(chains, st.lists(st.integers(0, 60), max_size=5), st.floats(-6, 6))
def test_parts_composed_in_order_give_the_serial_value(chain, cuts, x):
    bounds = [0, *sorted(min(c, len(chain)) for c in cuts), len(chain)]
    parts = [part_evidence(chain[a:b]) for a, b in itertools.pairwise(bounds)]
    total = parts[0]
    for part in parts[1:]:
        total = total.then(part)
    if chain:
        assert total.log_odds()[0, 0] == pytest.approx(replay(0.0, chain), abs=1e-4)
        composed = min(total.high[0, 0], max(total.low[0, 0], x + total.shift[0, 0]))
        assert composed == pytest.approx(replay(x, chain), abs=1e-4)
    else:
        assert np.isnan(total.log_odds()[0, 0]) and not total.observed()[0, 0]


@settings(max_examples=100, deadline=None)
@given(chains, chains, chains)
def test_composition_is_associative(a, b, c):
    ea, eb, ec = part_evidence(a), part_evidence(b), part_evidence(c)
    left, right = ea.then(eb).then(ec), ea.then(eb.then(ec))
    for name in ("shift", "low", "high"):
        np.testing.assert_allclose(getattr(left, name), getattr(right, name), atol=1e-4)


def test_saturation_is_kept_where_summing_clamped_values_is_not():
    wall = [HIT] * 10  # saturates at CMAX
    cleared = [MISS] * 10 + [HIT] * 3  # alone it saturates low before the hits
    serial = replay(0.0, wall + cleared)
    exact = part_evidence(wall).then(part_evidence(cleared)).log_odds()[0, 0]
    naive = min(CMAX, max(CMIN, replay(0.0, wall) + replay(0.0, cleared)))
    assert exact == pytest.approx(serial, abs=1e-5)
    assert abs(naive - serial) > 0.5  # the naive rule loses the saturation


def test_value_only_maps_compose_as_one_clamped_addition():
    values = np.array([[np.nan, 1.0, -1.5]], dtype=np.float32)
    ev = Evidence.from_log_odds(values, CMIN, CMAX)
    assert ev.observed().tolist() == [[False, True, True]]
    np.testing.assert_array_equal(ev.log_odds(), values)
    later = Evidence.from_log_odds(np.array([[2.0, 3.0, np.nan]], dtype=np.float32), CMIN, CMAX)
    merged = ev.then(later).log_odds()
    np.testing.assert_allclose(merged, [[2.0, min(CMAX, 4.0), -1.5]], atol=1e-6)


def test_shapes_must_agree():
    with pytest.raises(ParameterError):
        Evidence.identity((2, 2)).then(Evidence.identity((2, 3)))
    with pytest.raises(ParameterError):
        Evidence(np.zeros((2, 2), np.float32), np.zeros((2, 2), np.float32),
                 np.zeros((1, 2), np.float32))


def test_a_growing_evidence_grid_keeps_its_planes_where_a_fixed_one_has_them():
    """Growth moves all three planes alike: the same evidence as a grid that never grew."""
    from gridmap_cli.core.evidence import EvidenceGrid
    from gridmap_cli.core.grid import OccupancyGrid

    rng = np.random.default_rng(7)
    angles = np.linspace(-math.pi, math.pi, 90, endpoint=False)
    grown = EvidenceGrid.growing(0.1, anchor=(-20.0, -20.0), chunk_cells=16)
    fixed = EvidenceGrid.from_origin(400, 400, 0.1, (-20.0, -20.0))
    plain = OccupancyGrid.growing(0.1, anchor=(-20.0, -20.0), chunk_cells=16)
    for step in range(12):  # a widening spiral: the growing grid grows on every side
        radius, turn = 0.6 * step, 1.9 * step
        poses = np.array([[radius * math.cos(turn), radius * math.sin(turn), 0.3 * step]])
        ranges = rng.uniform(0.5, 4.0, (1, angles.size))
        for grid in (grown, fixed, plain):
            grid.insert_scans(poses, angles, ranges, range_max=3.5)
    assert grown.width < 400 and grown.width > 16  # it grew, and stayed smaller
    a, b = grown.placed(), fixed.placed()
    assert (a.col, a.row) == (b.col, b.row)
    for mine, theirs in zip(a.evidence.channels(), b.evidence.channels(), strict=True):
        np.testing.assert_array_equal(mine.view(np.uint32), theirs.view(np.uint32))
    observed = a.evidence.observed()
    assert 0 < observed.sum() < observed.size
    assert np.isfinite(a.evidence.low[observed]).all()  # every seen cell was clamped
    # cells whose update became a constant (the kernel marks their high NaN) give high as low
    assert not np.isnan(a.evidence.high).any()
    assert 0 < (a.evidence.low == a.evidence.high).sum() < observed.sum()
    values = a.evidence.log_odds()
    c0, r0, c1, r1 = plain.observed_bounds()
    np.testing.assert_array_equal(values, plain._log_odds[r0 : r1 + 1, c0 : c1 + 1])


def _placed(shift, low, high, col: int, row: int):
    from gridmap_cli.core.evidence import PlacedEvidence

    arrays = [np.array(v, dtype=np.float32) for v in (shift, low, high)]
    return PlacedEvidence(Evidence(*arrays), col, row)


def test_composing_in_place_gives_the_clamped_chain_and_reuses_the_total():
    inf = math.inf
    # cell [0, 0] constant 3 (low = high); [0, 1] never seen; [0, 2] one part of +1 unclamped
    total = _placed([[0.0, 0.0, 1.0]], [[3.0, -inf, -inf]], [[3.0, inf, inf]], 10, 20)
    arrays = [channel.copy() for channel in total.evidence.channels()]
    # later covers cells [0, 1] and [0, 2]: +0.5 clamped to [-2, 2], then -4 unclamped
    later = _placed([[0.5, -4.0]], [[-2.0, -inf]], [[2.0, inf]], 11, 20)
    copied = total.then(later)
    assert all(np.array_equal(a, b) for a, b in zip(arrays, total.evidence.channels(),
                                                     strict=True))  # left as it was
    out = total.then(later, in_place=True)
    assert out is total
    for got in (copied, out):
        assert (got.col, got.row) == (10, 20)
        # [0, 1]: identity then (x + 0.5 in [-2, 2]); [0, 2]: x + 1 then x - 4: shift -3
        assert got.evidence.shift.tolist() == [[0.0, 0.5, -3.0]]
        assert got.evidence.low.tolist() == [[3.0, -2.0, -inf]]
        assert got.evidence.high.tolist() == [[3.0, 2.0, inf]]


def test_composing_in_place_allocates_when_the_total_cannot_hold_the_later_window():
    inf = math.inf
    total = _placed([[1.0]], [[-inf]], [[inf]], 0, 0)
    later = _placed([[2.0]], [[-inf]], [[inf]], 1, 0)  # beside it: the union is wider
    out = total.then(later, in_place=True)
    assert out is not total and out.evidence.shift.tolist() == [[1.0, 2.0]]
    assert total.evidence.shift.tolist() == [[1.0]]
    frozen = _placed([[1.0]], [[-inf]], [[inf]], 0, 0)
    for channel in frozen.evidence.channels():
        channel.flags.writeable = False  # as arrays unpickled from a read-only buffer
    out = frozen.then(_placed([[2.0]], [[-inf]], [[inf]], 0, 0), in_place=True)
    assert out is not frozen and out.evidence.shift.tolist() == [[3.0]]
    assert frozen.evidence.shift.tolist() == [[1.0]]
