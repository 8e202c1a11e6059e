"""Several logs corrected together (slam/chains.py, slam/global_search.py), simulated.

Two robots in sample_logs/simulator.py's building with drifting odometry: robot A drives
the loop route twice (600 scans), robot B the same loop the other way round from the
corridor's east end (300 scans). The truth is one frame, the simulator's.
"""

from __future__ import annotations

import math
from functools import cache

import numpy as np

from gridmap_cli.slam.chains import ChainsResult, correct_chains
from gridmap_cli.slam.global_search import GlobalSearchSettings, agreeing_placement
from gridmap_cli.slam.poses import between
from sample_logs import simulator
from tests.slam.helpers import TWIN_ROOMS, TWIN_ROUTE, position_errors, simulated_run
from tests.slam.test_correction import _map, _wall_scores

B_START = simulator.trajectory(1, simulator.SECOND_ROBOT_WAYPOINTS)[0][1:]


@cache
def _robot_a():
    return simulated_run(600, seed=0)


def _robot_b(start):
    return simulated_run(300, seed=1, waypoints=simulator.SECOND_ROBOT_WAYPOINTS, start=start)


def _joined(shared: bool, start) -> tuple[ChainsResult, list, list]:
    (a, ta), (b, tb) = _robot_a(), _robot_b(start)
    result = correct_chains([iter(a), iter(b)], shared_frame=shared)
    return result, [a, b], [ta, tb]


def _check_joined(result: ChainsResult, scans: list, truth: list, search: str) -> None:
    assert result.groups == [[0, 1]] and result.unjoined() == []
    assert [(j.chain, j.to, j.search) for j in result.joins] == [(1, 0, search)]
    assert result.joins[0].closures >= 10 and len(result.closures) == result.joins[0].closures
    for chain, true in zip(result.chains, truth, strict=True):
        errors = position_errors(chain.poses, true)
        assert errors.mean() < 0.06 and errors.max() < 0.15
    # every closure between the chains says what the truth says (A's submap start to B's scan)
    for c in result.closures:
        true = between(tuple(truth[0][c.scan_a]), tuple(truth[1][c.scan_b]))
        assert math.hypot(c.relative[0] - true[0], c.relative[1] - true[1]) < 0.3
    # the map of both robots' scans at their corrected poses is the building's
    poses = np.concatenate([np.stack([r.poses.x, r.poses.y, r.poses.yaw], axis=1)
                            for r in result.chains])
    on_walls, stray = _wall_scores(_map([*scans[0], *scans[1]], poses))
    assert on_walls > 0.9 and stray < 0.01


def test_a_shared_frame_with_an_offset_error_is_joined() -> None:
    # robot B's odometry starts 0.5 m and 4 degrees off its true pose, in the same frame
    x, y, yaw = B_START
    result, scans, truth = _joined(True, (x + 0.4, y - 0.3, yaw + math.radians(4.0)))
    odo = np.asarray([(s.base_pose.x, s.base_pose.y) for s in scans[1]])
    assert np.hypot(*(odo - truth[1][:, :2]).T).mean() > 0.4  # as logged, B is well off
    _check_joined(result, scans, truth, "prior")


def test_odometry_at_its_own_origin_is_joined_by_a_search_with_no_prior() -> None:
    result, scans, truth = _joined(False, (0.0, 0.0, 0.0))
    _check_joined(result, scans, truth, "global")


def test_a_log_that_does_not_overlap_stays_at_its_own_poses() -> None:
    a, _ = simulated_run(300, seed=0)
    north, _ = simulated_run(100, seed=2, waypoints=simulator.NORTH_ROOMS_WAYPOINTS,
                             start=(0.0, 0.0, 0.0))
    result = correct_chains([iter(a), iter(north)])
    assert result.groups == [[0], [1]] and result.unjoined() == [1]
    assert result.joins == [] and result.closures == []
    assert result.searches > 0
    # placed by its own poses: it starts where its log starts
    first = result.chains[1].poses
    assert abs(first.x[0]) < 1e-6 and abs(first.y[0]) < 1e-6 and abs(first.yaw[0]) < 1e-6


def test_two_identical_rooms_do_not_join_wrongly() -> None:
    # robot A tours room A, room B, room A; robot B only room B, from its own origin: its
    # scans match A's room A as well as room B (6 m apart), so no placement is unique
    a, ta = simulated_run(700, walls=TWIN_ROOMS, waypoints=TWIN_ROUTE)
    tour = [(x + 6.0, y) for x, y in TWIN_ROUTE[1:8]]
    b, tb = simulated_run(150, seed=3, walls=TWIN_ROOMS, waypoints=tour, start=(0.0, 0.0, 0.0))
    # every 8th keyframe of B, not 4th: the same decision in half the searches (test time)
    result = correct_chains([iter(a), iter(b)], shared_frame=False,
                            search=GlobalSearchSettings(every=8))
    assert result.searches > 0
    if result.unjoined() != [1]:  # if joined at all, then in the right room
        assert position_errors(result.chains[1].poses, tb).max() < 0.15
    assert position_errors(result.chains[0].poses, ta).mean() < 0.05


def test_two_placements_with_equal_support_are_ambiguous() -> None:
    settings = GlobalSearchSettings()
    here, there = (0.0, 0.0, 0.0), (6.0, 0.0, 0.0)
    estimates = [(float(k), 0.0, 0.0) for k in range(6)]
    one = agreeing_placement([here] * 3, estimates[:3], [0, 1, 2], settings)
    assert one is not None and one.support == 3 and one.rival == 0
    both = agreeing_placement([here] * 3 + [there] * 3, estimates, list(range(6)), settings)
    assert both is None
    # two keyframes are not enough, even alone
    assert agreeing_placement([here] * 2, estimates[:2], [0, 1], settings) is None
    # drift along the path widens the agreement: 0.5 m apart after 20 m of path agree
    off = (0.5, 0.0, 0.0)
    assert agreeing_placement([here, here, off], estimates[:3], [0, 1, 2], settings) is None
    loose = agreeing_placement([here, here, off], estimates[:3], [0, 1, 2], settings,
                               [0.0, 0.0, 20.0])
    assert loose is not None and loose.support == 3

