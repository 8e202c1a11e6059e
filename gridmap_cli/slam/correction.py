"""The correction pipeline: local SLAM, loop search, pose-graph optimisation, every scan's pose.

:func:`correct_trajectory` consumes posed scans once, in time order (it keeps only
keyframe points and 32 bytes per scan), and returns the corrected base pose of every
scan. Stages, each reported to ``on_progress(stage, done, total)``:

1. ``matching``: local SLAM (:class:`~gridmap_cli.slam.local_slam.LocalSlam`);
2. ``loop search``: every sampled keyframe against the submaps near it, in a wide window
   (drift after local SLAM can be metres), then, after a first optimisation, a second,
   narrow search for more keyframes around the corrected estimate;
3. ``optimisation``: GTSAM (:mod:`~gridmap_cli.slam.graph`) after each search, followed by
   the consistency check: closures the optimised graph disagrees with by more than the
   allowed residual (a wrong match, e.g. two identical rooms) are dropped and the graph
   is solved again without them, until every remaining closure agrees.

Scans between keyframes keep their matched pose relative to their keyframe.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable, Sequence

import numpy as np

from gridmap_cli.core.records import PosedScan
from gridmap_cli.slam.graph import Edge, optimise, require_gtsam
from gridmap_cli.slam.local_slam import LocalSlam
from gridmap_cli.slam.loops import Candidate, LoopMatcher
from gridmap_cli.slam.poses import between, compose, compose_many, wrap
from gridmap_cli.slam.settings import (
    CorrectedPoses,
    CorrectionResult,
    CorrectionSettings,
    CorrectionStats,
    LoopClosure,
)
from gridmap_cli.slam.submaps import Keyframes, Submap

ProgressCallback = Callable[[str, int, "int | None"], None]

_REPORT_EVERY = 200  # scans between two progress reports while matching
_MIN_STRETCH = 3  # consecutive failed scans worth a warning
_CAREFUL_ROUNDS = 3  # rounds of the final solve that drop only the worst half


def correct_trajectory(posed_scans: Iterable[PosedScan],
                       settings: CorrectionSettings | None = None,
                       on_progress: ProgressCallback | None = None) -> CorrectionResult:
    """Correct the base poses of one log's scans (see the module docstring).

    Raises:
        ParameterError: GTSAM is not installed (exit 2; the message says how to install it).
    """
    require_gtsam()
    settings = settings or CorrectionSettings()
    stats = CorrectionStats()
    report = on_progress or (lambda stage, done, total: None)

    slam = track(posed_scans, settings, stats, report)
    if stats.scans == 0:
        return CorrectionResult(no_poses(), stats, [])
    keyframes = slam.keyframes
    t0 = time.perf_counter()
    sequential = _sequential_edges(slam, settings, stats)
    estimate, accepted = _close_loops(slam, sequential, settings, stats, report)
    stats.loops_accepted = len(accepted)
    # the loop search is what the closing took beyond its solves
    stats.add_time("loop search", time.perf_counter() - t0 - stats.seconds.get("optimisation", 0))

    links = slam.links
    kf = np.asarray(links.keyframe, dtype=np.int64)
    poses = compose_many(estimate[kf], np.asarray(links.relative, dtype=np.float64))
    stamps = np.asarray(links.stamp_ns, dtype=np.int64)
    closures = [LoopClosure(keyframes.scan_index[c.anchor], keyframes.scan_index[c.keyframe],
                            keyframes.stamp_ns[c.anchor], keyframes.stamp_ns[c.keyframe],
                            c.relative, c.score) for c in accepted]
    if not accepted and len(keyframes) > settings.submap_keyframes:
        stats.warnings.append("no loop closure found: the trajectory is local SLAM's alone")
    return CorrectionResult(CorrectedPoses(stamps, poses[:, 0], poses[:, 1], poses[:, 2]),
                            stats, closures)


def track(posed_scans: Iterable[PosedScan], settings: CorrectionSettings,
          stats: CorrectionStats, report: ProgressCallback) -> LocalSlam:
    """Local SLAM over one chain's scans (stage ``matching``), counted into ``stats``."""
    started = time.perf_counter()
    slam = LocalSlam(settings)
    for count, scan in enumerate(posed_scans, start=1):
        slam.add(scan)
        if count % _REPORT_EVERY == 0:
            report("matching", count, None)
    slam.finish()
    stats.scans = len(slam.links.stamp_ns)
    report("matching", stats.scans, stats.scans)
    stats.add_time("matching", time.perf_counter() - started)
    if stats.scans:
        stats.keyframes, stats.submaps = len(slam.keyframes), len(slam.submaps)
        _failed_stretches(slam, stats)
    return slam


def no_poses() -> CorrectedPoses:
    """The corrected poses of a chain without scans."""
    return CorrectedPoses(np.zeros(0, np.int64), np.zeros(0), np.zeros(0), np.zeros(0))


def _sequential_edges(slam: LocalSlam, settings: CorrectionSettings,
                      stats: CorrectionStats | None = None) -> list[Edge]:
    """The chain's edges: local SLAM's increments, and the odometry's, weighted by agreement.

    Local SLAM's increments join consecutive keyframes (looser where matching failed).

    The odometry's noise is not a parameter: it is measured on the log, as the robust
    spread (1.4826 MAD) of the difference between its increments and local SLAM's over
    spans of ``odometry_span`` keyframes (long enough for a scale error or a heading bias
    to show, which per-step differences hide in the noise). Good odometry (a small spread)
    then holds local SLAM where scans match poorly; bad odometry (a large spread) weighs
    nothing next to the scans.
    """
    k = slam.keyframes
    use_odometry = (settings.odometry and settings.odometry_edges
                    and len(k) >= 3 * settings.odometry_span)
    slipped = _slipped(k, settings) if use_odometry else set()
    edges = []
    for i in range(1, len(k)):
        loose = 1.0 if k.matched[i] and i not in slipped else 10.0
        edges.append(Edge(i - 1, i, between(k.local[i - 1], k.local[i]),
                          settings.sequential_sigma * loose,
                          settings.sequential_angle_sigma * loose))
    if not use_odometry:
        return edges
    span = settings.odometry_span
    pairs = list(range(0, len(k) - span, span))
    odo = [between(k.odometry[i], k.odometry[i + span]) for i in pairs]
    sigma, angle_sigma = _disagreement(k, span)
    long_span = 10 * span
    if len(k) > 3 * long_span:
        # a bias (scale, heading) grows linearly with the span, noise with its root: take
        # the noise that explains the disagreement over ten spans as well
        long_sigma, long_angle = _disagreement(k, long_span)
        sigma = max(sigma, long_sigma / math.sqrt(10.0))
        angle_sigma = max(angle_sigma, long_angle / math.sqrt(10.0))
    sigma = max(settings.odometry_doubt * sigma, 1e-3)
    angle_sigma = max(settings.odometry_doubt * settings.odometry_angle_doubt * angle_sigma,
                      1e-4)
    if stats is not None:
        stats.odometry_sigma = (sigma, angle_sigma)
    edges += [Edge(i, i + span, o, sigma, angle_sigma) for i, o in zip(pairs, odo, strict=True)]
    return edges


def _slipped(k: Keyframes, settings: CorrectionSettings) -> set[int]:
    """Keyframes whose local-SLAM step lies where it slipped against the odometry.

    Every run of ``odometry_span`` keyframes, and of ten times that (a slip spread over
    many steps), starting at each keyframe so a slip is seen whole wherever it falls,
    whose heading change by local SLAM differs from the odometry's by more than
    ``slip_sigmas`` times the log's robust spread (1.4826 MAD) of that difference at that
    length: one of the two slipped, and it is taken to be matching (a sparse scan snapped
    onto another wall; the odometry's own slips measured on the benchmark logs stay
    below, see docs/correction.md). Returns the keyframes where it slipped (the steps
    that every over-limit run of a cluster shares, or all of its steps when the cluster
    outlasts one run), whose local edges are then as loose as a failed match's, so the
    odometry carries them.
    """
    out: set[int] = set()
    if settings.slip_sigmas <= 0:
        return out
    for span in (settings.odometry_span, 10 * settings.odometry_span):
        if len(k) <= 3 * span:
            break
        off = np.abs(np.asarray([between(between(k.odometry[i], k.odometry[i + span]),
                                         between(k.local[i], k.local[i + span]))[2]
                                 for i in range(len(k) - span)]))
        limit = settings.slip_sigmas * max(1.4826 * float(np.median(off)), 1e-4)
        over = np.flatnonzero(off > limit)
        if not len(over):
            continue
        for run in np.split(over, np.flatnonzero(np.diff(over) > 1) + 1):
            a, b = int(run[0]), int(run[-1])
            out.update(range(b + 1, a + span + 1) if b - a < span
                       else range(a + 1, b + span + 1))
    return out


def _disagreement(k: Keyframes, span: int) -> tuple[float, float]:
    """Robust spread (1.4826 MAD) of odometry against local SLAM over ``span`` keyframes."""
    off = np.asarray([between(between(k.odometry[i], k.odometry[i + span]),
                              between(k.local[i], k.local[i + span]))
                      for i in range(0, len(k) - span, span)])
    return (1.4826 * float(np.median(np.hypot(off[:, 0], off[:, 1]))),
            1.4826 * float(np.median(np.abs(off[:, 2]))))


def _close_loops(slam: LocalSlam, sequential: list[Edge], settings: CorrectionSettings,
                 stats: CorrectionStats, report: ProgressCallback
                 ) -> tuple[np.ndarray, list[Candidate]]:
    """Search closures keyframe by keyframe in time order, optimising as they come.

    The estimate of keyframe ``k`` is the estimate of the keyframe before it plus local
    SLAM's increment. The graph is solved soon (``urgent_gap`` keyframes) after a closure
    that disagrees with the estimate, so the drift a search must cover is only what
    accumulated since; else after ``optimise_every`` closures or ``optimise_gap``
    keyframes, and at the end. Returns the optimised keyframe poses and the kept closures.
    """
    s = settings
    keyframes, submaps = slam.keyframes, slam.submaps
    n = len(keyframes)
    local = np.asarray(keyframes.local, dtype=np.float64)
    estimate = local.copy()
    home = _home_submaps(submaps, n)
    matcher = LoopMatcher(keyframes, submaps, s)
    accepted: list[Candidate] = []
    pending, solved_at, urgent, last_closed = 0, 0, False, 0
    # path length along the chain: the relative pose of two keyframes is uncertain by
    # what local SLAM can drift over the path between them (an upper bound once loops
    # are closed in between), so the search window grows with it
    path = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(local[:, :2], axis=0).T))])
    for k in range(1, n):
        estimate[k] = compose(tuple(estimate[k - 1]), between(tuple(local[k - 1]),
                                                              tuple(local[k])))
        if k % _REPORT_EVERY == 0:
            report("loop search", k, n)
        if k % s.loop_every:
            continue
        best: Candidate | None = None
        # the longer since the last closure, the farther the estimate may have drifted
        # from the places it revisits: search farther (with the window's allowance)
        radius = s.loop_max_distance + min(s.loop_window,
                                           s.loop_drift * (path[k] - path[last_closed]))
        for number in _nearby_submaps(estimate, k, home, submaps, radius, s):
            anchor = submaps[number].first
            travelled = path[k] - path[submaps[number].last]
            window = min(s.loop_window, s.loop_base_window + s.loop_drift * travelled)
            angle = min(s.loop_angle, s.loop_base_angle + s.loop_angle_drift * travelled)
            predicted = compose(tuple(local[anchor]), between(tuple(estimate[anchor]),
                                                              tuple(estimate[k])))
            found = matcher.match(number, k, predicted, window, angle)
            if found is None:
                continue
            accepted.append(found)
            pending += 1
            last_closed = k
            if best is None or found.score > best.score:
                best = found
        if best is not None:
            anchor = best.anchor
            predicted = compose(tuple(local[anchor]), between(tuple(estimate[anchor]),
                                                              tuple(estimate[k])))
            off = between(predicted, compose(tuple(local[anchor]), best.relative))
            urgent = urgent or (math.hypot(off[0], off[1]) > s.max_loop_residual
                                or abs(off[2]) > s.max_loop_angle_residual)
        if pending and (pending >= s.optimise_every or k - solved_at >= s.optimise_gap
                        or (urgent and k - solved_at >= s.urgent_gap)):
            t0 = time.perf_counter()
            edges = [e for e in sequential if e.b <= k]
            part, accepted, rejected, error = _solve(estimate[: k + 1], edges, accepted, s,
                                                     final=False)
            estimate[: k + 1] = part
            stats.loops_rejected += rejected
            stats.add_time("optimisation", time.perf_counter() - t0)
            pending, solved_at, urgent = 0, k, False
    stats.loops_tried = matcher.searches
    report("loop search", n, n)
    report("optimisation", 0, 1)
    t0 = time.perf_counter()
    estimate, accepted, rejected, error = _solve(estimate, sequential, accepted, s)
    stats.loops_rejected += rejected
    stats.final_error = error
    stats.add_time("optimisation", time.perf_counter() - t0)
    report("optimisation", 1, 1)
    return estimate, accepted


def _home_submaps(submaps: list[Submap], n: int) -> np.ndarray:
    """For each keyframe, the submap it is most central in."""
    home = np.zeros(n, dtype=np.int64)
    best = np.full(n, np.inf)
    for number, submap in enumerate(submaps):
        idx = np.arange(submap.first, submap.last + 1)
        off = np.abs(idx - 0.5 * (submap.first + submap.last))
        better = off < best[idx]
        home[idx[better]] = number
        best[idx[better]] = off[better]
    return home


def _nearby_submaps(estimate: np.ndarray, k: int, home: np.ndarray, submaps: list[Submap],
                    radius: float, settings: CorrectionSettings) -> list[int]:
    """The finished submaps nearest keyframe ``k``'s estimate (those local SLAM did not use)."""
    s = settings
    limit = k - 2 * s.submap_keyframes  # submaps ending before: long finished
    if limit <= 0:
        return []
    d = np.hypot(*(estimate[:limit, :2] - estimate[k, :2]).T)
    close = np.flatnonzero(d <= radius)
    chosen: list[int] = []
    for j in close[np.argsort(d[close], kind="stable")]:
        number = int(home[j])
        if number not in chosen and submaps[number].last < k - s.submap_keyframes:
            chosen.append(number)
            if len(chosen) >= s.loop_submaps:
                break
    return chosen


def _solve(estimate: np.ndarray, sequential: list[Edge], candidates: list[Candidate],
           settings: CorrectionSettings, final: bool = True, anchors: Sequence[int] = (0,)
           ) -> tuple[np.ndarray, list[Candidate], int, float]:
    """Optimise with the candidates, dropping those the result disagrees with, until none.

    The final solve drops the worst half of the disagreeing closures per round (a wrong
    closure can drag right ones off while it is in), for a few rounds, then all that
    still disagree; the intermediate ones, only for keeping the estimate good for the
    search, drop all of them at once.
    ``anchors``: the nodes held by a prior (:func:`~gridmap_cli.slam.graph.optimise`).
    Returns ``(poses, kept candidates, number dropped, final error)``.
    """
    kept = list(candidates)
    dropped = 0
    rounds = -1
    while True:
        rounds += 1
        edges = sequential + [Edge(c.anchor, c.keyframe, c.relative, settings.loop_sigma,
                                   settings.loop_angle_sigma, settings.huber) for c in kept]
        poses, error = optimise(estimate, edges, anchors=anchors)
        bad = []
        for i, c in enumerate(kept):
            got = between(tuple(poses[c.anchor]), tuple(poses[c.keyframe]))
            off = between(c.relative, got)
            t_ratio = math.hypot(off[0], off[1]) / settings.max_loop_residual
            a_ratio = abs(wrap(off[2])) / settings.max_loop_angle_residual
            if max(t_ratio, a_ratio) > 1.0:
                bad.append((max(t_ratio, a_ratio), i))
        if not bad:
            return poses, kept, dropped, error
        # drop the worst half of the disagreeing closures, then solve again
        bad.sort(reverse=True)
        careful = final and rounds < _CAREFUL_ROUNDS
        worst = {i for _, i in bad[: max(1, len(bad) // 2) if careful else len(bad)]}
        dropped += len(worst)
        kept = [c for i, c in enumerate(kept) if i not in worst]


def _failed_stretches(slam: LocalSlam, stats: CorrectionStats) -> None:
    """Record runs of scans whose matching failed (odometry kept there) and warn of them."""
    failed = slam.links.failed
    stamps = slam.links.stamp_ns
    start = None
    t0 = stamps[0]
    for i in range(1, len(failed) + 1):
        bad = i < len(failed) and failed[i]
        if bad and start is None:
            start = i
        elif not bad and start is not None:
            if i - start >= _MIN_STRETCH:
                stats.failed_stretches.append((stamps[start], stamps[i - 1]))
                stats.warnings.append(
                    f"scan matching failed for scans {start}-{i - 1} "
                    f"({(stamps[start] - t0) / 1e9:.1f}-{(stamps[i - 1] - t0) / 1e9:.1f} s "
                    f"after the first): odometry kept there")
            start = None
