"""The chain's own edges: local SLAM's increments and the odometry's, and where matching slipped.

Synthetic keyframe chains with a known truth (no scans: ``_sequential_edges`` sees only the
keyframes' local-SLAM and odometry poses), optimised by the real graph (GTSAM).
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from gridmap_cli.slam.correction import _sequential_edges, _slipped
from gridmap_cli.slam.graph import optimise
from gridmap_cli.slam.poses import Pose, compose
from gridmap_cli.slam.settings import CorrectionSettings
from gridmap_cli.slam.submaps import Keyframes

pytest.importorskip("gtsam")

STEP = 0.2  # metres between keyframes
N = 400


def _chain(local_turns: np.ndarray, odometry_turns: np.ndarray, n: int = N) -> Keyframes:
    """Keyframes driving straight ahead ``STEP`` a step; each estimator turns its own way."""
    k = Keyframes()
    local: Pose = (0.0, 0.0, 0.0)
    odometry: Pose = (0.0, 0.0, 0.0)
    for i in range(n):
        if i:
            local = compose(local, (STEP, 0.0, float(local_turns[i])))
            odometry = compose(odometry, (STEP, 0.0, float(odometry_turns[i])))
        k.add(np.zeros((0, 2), np.float32), local, odometry, i * 10**8, i, True)
    return k


def _noise(seed: int, degrees: float) -> np.ndarray:
    return np.radians(np.random.default_rng(seed).normal(0.0, degrees, N))


def _turn_across(k: Keyframes, settings: CorrectionSettings, first: int, last: int) -> float:
    """Degrees the optimised chain turns from keyframe ``first`` to ``last`` (truth: 0)."""
    edges = _sequential_edges(SimpleNamespace(keyframes=k), settings)
    poses, _ = optimise(np.asarray(k.local, dtype=np.float64), edges)
    return math.degrees(poses[last, 2] - poses[first, 2])


def test_a_heading_slip_of_matching_is_carried_by_the_odometry() -> None:
    # local SLAM turns 0.05 deg per step at random and once slips 15 deg (a scan snapped
    # onto another wall, as fr-clinic's sparse scans do); the odometry turns 0.3 deg per
    # step at random. The slip is far beyond the spread of their disagreement over 10
    # keyframes: the span's local edges give way and the turn there is the odometry's.
    local_turns = _noise(1, 0.05)
    local_turns[205] += math.radians(15.0)
    k = _chain(local_turns, _noise(2, 0.3))
    odometry_turn = math.degrees(k.odometry[215][2] - k.odometry[195][2])
    assert abs(odometry_turn) < 1.0  # the truth goes straight; so, near enough, does it
    # every 10-keyframe span holding step 205 stands out; the step they share is the slip
    assert _slipped(k, CorrectionSettings()) == {205}
    assert abs(_turn_across(k, CorrectionSettings(), 195, 215)) < 1.0
    # without the rule the graph keeps a fifth of the slip (one local step's noise
    # against the odometry's over ten)
    assert abs(_turn_across(k, CorrectionSettings(slip_sigmas=0.0), 195, 215)) > 2.0


def test_a_smooth_disagreement_is_no_slip() -> None:
    # the odometry has a heading bias (0.02 deg per step) and noise, nothing sudden: no
    # span stands out, the edges are those without the rule
    k = _chain(_noise(3, 0.1), _noise(4, 0.1) + math.radians(0.02))
    with_rule = _sequential_edges(SimpleNamespace(keyframes=k), CorrectionSettings())
    without = _sequential_edges(SimpleNamespace(keyframes=k),
                                CorrectionSettings(slip_sigmas=0.0))
    assert with_rule == without


def test_a_slip_spread_over_many_steps_is_found_at_the_longer_run() -> None:
    # matching turns 10 deg too much over 100 keyframes (0.1 deg a step: within the
    # spread over 10 keyframes, far beyond it over 100); both estimators 0.05 deg a step
    n = 1000
    local_turns = np.radians(np.random.default_rng(1).normal(0.0, 0.05, n))
    local_turns[400:500] += math.radians(10.0 / 100)
    k = _chain(local_turns, np.radians(np.random.default_rng(2).normal(0.0, 0.05, n)), n)
    marked = _slipped(k, CorrectionSettings())
    assert len(marked) >= 20
    assert all(400 <= i <= 500 for i in marked)
