"""Several chains (logs) corrected together: each its own local SLAM, joined by loop closures.

:class:`ChainCorrection` takes one chain at a time (:meth:`~ChainCorrection.add`: the
chain's local SLAM, its own submaps and odometry edges, while its log is open) and then
:meth:`~ChainCorrection.finish` does the rest:

1. each chain closes its own loops (:func:`~gridmap_cli.slam.correction.correct_trajectory`'s
   search and intermediate solves), so its estimate is as good as alone;
2. every pair of chains ``i < j``: ``j``'s keyframes are searched in ``i``'s submaps
   (:class:`~gridmap_cli.slam.global_search.SubmapSearch`). With a prior placement of
   ``j`` in ``i`` (both logs in one shared frame, or both already joined through a
   third), around that prior with the usual window (7 m, 30°), narrowed once matches
   agree; with none (each odometry starts at its own origin), by whole-submap searches
   with no prior until several agree on one placement, then windowed around it; odometry
   that may or may not continue the other's frame is tried around its poses as they
   are, then with no prior;
3. the consistency check (:func:`~gridmap_cli.slam.global_search.agreeing_placement`):
   only matches agreeing on one placement, unambiguously, join two chains;
4. one GTSAM graph for all chains (every chain's odometry and local-SLAM edges, its own
   closures and the closures between chains), optimised once with the robust kernel and
   the consistency check of a single log; held by a prior on the first keyframe of each
   group of joined chains: a chain never joined keeps its own poses, as its log gives them.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np

from gridmap_cli.core.records import PosedScan
from gridmap_cli.slam.correction import (
    ProgressCallback,
    _close_loops,
    _home_submaps,
    _sequential_edges,
    _solve,
    no_poses,
    track,
)
from gridmap_cli.slam.global_search import (
    GlobalSearchSettings,
    Placement,
    SubmapMatch,
    SubmapSearch,
    agree,
    agreeing_placement,
    placement_of,
)
from gridmap_cli.slam.graph import Edge, require_gtsam
from gridmap_cli.slam.local_slam import LocalSlam
from gridmap_cli.slam.loops import Candidate
from gridmap_cli.slam.poses import Pose, between, compose, compose_many, inverse
from gridmap_cli.slam.settings import (
    CorrectedPoses,
    CorrectionResult,
    CorrectionSettings,
    CorrectionStats,
    LoopClosure,
)

_NO_MOTION: Pose = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class ChainClosure:
    """An accepted loop closure between two chains.

    Scan ``scan_b`` of chain ``chain_b`` matched into a submap of chain ``chain_a`` whose
    first scan is ``scan_a``.
    """

    chain_a: int
    scan_a: int
    stamp_a_ns: int
    chain_b: int
    scan_b: int
    stamp_b_ns: int
    relative: Pose
    score: float


@dataclass(frozen=True)
class ChainJoin:
    """Chain ``chain`` was joined to chain ``to`` by ``closures`` closures.

    ``search``: how they were found (``"prior"``: around a shared frame's placement;
    ``"global"``: with no prior).
    """

    chain: int
    to: int
    closures: int
    search: str


@dataclass
class ChainsResult:
    """Every chain's corrected poses and statistics, and how the chains were joined.

    ``chains[c]`` is chain ``c``'s result (its poses in the frame of the first chain of its
    group; its own loop closures); ``groups`` the chains joined into one map, each a list
    of chain numbers (the first holds the group's frame); ``closures`` the closures kept
    between chains; ``searches`` the matches tried between chains.
    """

    chains: list[CorrectionResult]
    joins: list[ChainJoin]
    closures: list[ChainClosure]
    groups: list[list[int]]
    searches: int = 0
    final_error: float = 0.0
    seconds: dict[str, float] = field(default_factory=dict)

    def unjoined(self) -> list[int]:
        """Chains outside the first chain's group (placed by their own poses)."""
        first = next((g for g in self.groups if 0 in g), [])
        return [c for g in self.groups if g is not first for c in g]


@dataclass
class _Chain:
    slam: LocalSlam
    settings: CorrectionSettings
    stats: CorrectionStats
    shared: bool | None
    estimate: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    accepted: list[Candidate] = field(default_factory=list)
    sequential: list[Edge] = field(default_factory=list)
    offset: int = 0


@dataclass
class _Match:
    submap: int
    anchor: int  # chain a's keyframe (the submap's first)
    keyframe: int  # chain b's keyframe
    relative: Pose
    score: float
    placement: Pose


class ChainCorrection:
    """Several chains corrected into one graph (see the module docstring).

    ``settings`` are the correction's (the search between chains uses them as a single
    log's loop search does), ``search`` the joining's.
    """

    def __init__(self, settings: CorrectionSettings | None = None,
                 search: GlobalSearchSettings | None = None,
                 on_progress: ProgressCallback | None = None) -> None:
        require_gtsam()
        self.settings = settings or CorrectionSettings()
        self.search = search or GlobalSearchSettings()
        self.report = on_progress or (lambda stage, done, total: None)
        self._chains: list[_Chain] = []

    def add(self, posed_scans: Iterable[PosedScan], *, settings: CorrectionSettings | None = None,
            shared_frame: bool | None = None) -> int:
        """Track one chain's scans (time order; consumed once); return its number.

        ``settings``: this chain's (e.g. ``odometry=False`` for a scan-only log).
        ``shared_frame``: ``True``, its poses are in a frame shared with the other chains
        that say so (a common ``map`` frame): that places it, and matches are searched
        around it only; ``False``, they are not (a scan-only log): searched with no prior;
        ``None`` (odometry: it may continue another log's frame, or start at its own
        origin): around the poses as they are first, with no prior if nothing agrees.
        """
        s = settings or self.settings
        stats = CorrectionStats()
        slam = track(posed_scans, s, stats, self.report)
        self._chains.append(_Chain(slam, s, stats, shared_frame))
        return len(self._chains) - 1

    def finish(self) -> ChainsResult:
        """Close loops in and between the chains, optimise, and give every scan its pose."""
        chains = self._chains
        for chain in chains:
            if chain.stats.scans == 0:
                continue
            t0 = time.perf_counter()
            chain.sequential = _sequential_edges(chain.slam, chain.settings, chain.stats)
            chain.estimate, chain.accepted = _close_loops(chain.slam, chain.sequential,
                                                          chain.settings, chain.stats,
                                                          self.report)
            chain.stats.add_time("loop search", time.perf_counter() - t0
                                 - chain.stats.seconds.get("optimisation", 0))
        seconds: dict[str, float] = {}
        t0 = time.perf_counter()
        cross, joins, searches = self._join()
        seconds["chain search"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        result = self._optimise(cross, joins)
        seconds["optimisation"] = time.perf_counter() - t0
        result.searches = searches
        result.seconds = seconds
        return result

    # -- joining -------------------------------------------------------------------------

    def _join(self) -> tuple[dict[tuple[int, int], list[_Match]], list[ChainJoin], int]:
        """Search every pair of chains; the agreeing matches per pair, and the joins made."""
        chains = self._chains
        n = len(chains)
        root = list(range(n))
        place: list[Pose] = [(0.0, 0.0, 0.0)] * n  # chain frame in its group's frame
        cross: dict[tuple[int, int], list[_Match]] = {}
        joins: list[ChainJoin] = []
        searches = 0
        pairs = [(i, j) for j in range(n) for i in range(j) if chains[i].stats.scans
                 and chains[j].stats.scans and len(chains[i].slam.submaps)]
        for done, (i, j) in enumerate(pairs):
            self.report("joining chains", done, len(pairs))
            flags = (chains[i].shared, chains[j].shared)
            if root[i] == root[j]:
                prior: Pose | None = compose(inverse(place[i]), place[j])
                matches, tried = self._pair(i, j, prior, confirmed=True)
                how = "joined"
            elif False in flags:
                matches, tried = self._pair(i, j, None)
                how = "global"
            else:
                # a shared frame (both say so) is trusted; odometry that may continue
                # another log's frame is tried, and searched with no prior if that fails
                # (a run split in two continues as one log would: trusted as much)
                start = self._continuing(i, j) if flags != (True, True) else None
                trusted = start is None or start != _NO_MOTION
                start = start or _NO_MOTION
                matches, tried = self._pair(i, j, start, trusted=trusted)
                how = "prior"
                if matches and not trusted and not self._near_prior(matches, start):
                    matches = []
                if not matches and not trusted:
                    matches, more = self._pair(i, j, None)
                    tried += more
                    how = "global"
            searches += tried
            if not matches:
                continue
            cross[(i, j)] = matches
            if root[i] != root[j]:
                placement = _mean_placement(matches)
                factor = compose(compose(place[i], placement), inverse(place[j]))
                old = root[j]
                for m in range(n):
                    if root[m] == old:
                        place[m] = compose(factor, place[m])
                        root[m] = root[i]
                joins.append(ChainJoin(j, i, len(matches), how))
        self.report("joining chains", len(pairs), len(pairs))
        return cross, joins, searches

    def _pair(self, i: int, j: int, prior: Pose | None, confirmed: bool = False,
              trusted: bool = True) -> tuple[list[_Match], int]:
        """Chain ``j``'s keyframes in chain ``i``'s submaps: matches and searches made.

        The matches returned are those agreeing on one placement of ``j`` in ``i`` (none
        if they do not agree).

        Once matches agree, the search follows the latest agreeing match's placement
        with the loop search's drift gate (the window grows with ``j``'s path since it).
        Until then, matches around a prior that is not ``trusted`` must score as high as
        the search with no prior's, and the searches stop at ``max_searches``.
        """
        a, b = self._chains[i], self._chains[j]
        s, g = self.settings, self.search
        finder = SubmapSearch(a.slam.keyframes, a.slam.submaps, s, g.depth)
        points = b.slam.keyframes.points
        local_a = a.slam.keyframes.local
        path = _path(b.estimate)
        path_a = _path(a.estimate)
        matches: list[_Match] = []
        seen: set[tuple[int, int]] = set()

        def record(k: int, found: SubmapMatch) -> _Match:
            anchor = a.slam.submaps[found.submap].first
            relative = between(local_a[anchor], found.pose)
            placement = placement_of(compose(tuple(a.estimate[anchor]), relative),
                                     tuple(b.estimate[k]))
            match = _Match(found.submap, anchor, k, relative, found.score, placement)
            matches.append(match)
            seen.add((k, found.submap))
            return match

        latest: _Match | None = None  # the agreeing match the search follows
        placement = prior
        if placement is None:
            # no prior: whole-submap searches until enough matches agree on a placement
            # and enough keyframes matched for a rival placement to show (a repeating
            # building: the first agreeing few may be the wrong corridor); decided on
            # these matches alone (the windowed search after it only looks near it)
            matched: set[int] = set()
            for k in range(0, len(b.estimate), g.every):
                for number in range(len(a.slam.submaps)):
                    if finder.searches >= g.max_searches:
                        break
                    found = finder.search(number, points[k], g.min_score, g.points)
                    if found is not None:
                        record(k, found)
                        matched.add(k)
                if len(matched) >= g.decide_after or finder.searches >= g.max_searches:
                    break
            latest = self._agreed(matches, b, path, path_a, g.no_prior_agreeing)
            if latest is None:
                return [], finder.searches
            placement, confirmed = latest.placement, True
        assert placement is not None
        anchor_path = path[latest.keyframe] if latest is not None else 0.0
        home = _home_submaps(a.slam.submaps, len(a.estimate))
        for k in range(0, len(b.estimate), s.loop_every):
            if confirmed:
                travelled = abs(path[k] - anchor_path)
                window = min(s.loop_window, s.loop_base_window + s.loop_drift * travelled)
                angle = min(s.loop_angle, s.loop_base_angle + s.loop_angle_drift * travelled)
            else:
                window, angle = s.loop_window, s.loop_angle
            where = compose(placement, tuple(b.estimate[k]))
            for number in _submaps_near(a.estimate, home, where, s.loop_max_distance + window,
                                        s.loop_submaps):
                if (k, number) in seen:
                    continue
                anchor = a.slam.submaps[number].first
                predicted = compose(local_a[anchor], between(tuple(a.estimate[anchor]), where))
                least = s.loop_min_score if confirmed or trusted else g.min_score
                found = finder.search_near(number, points[k], predicted, window, angle, least)
                if found is None:
                    continue
                match = record(k, found)
                if confirmed and agree(placement, tuple(b.estimate[k]), match.placement,
                                       tuple(b.estimate[k]), 0.0, g):
                    placement, anchor_path = match.placement, path[k]
            if not confirmed:
                if finder.searches >= g.max_searches:
                    break
                latest = self._agreed(matches, b, path, path_a)
                if latest is not None:
                    placement, confirmed = latest.placement, True
                    anchor_path = path[latest.keyframe]
        if prior is None:
            # decided already: keep the matches agreeing with the latest agreed placement
            # (the windowed ones are near it by construction: no rival among them)
            assert latest is not None
            kept = [m for m in matches
                    if agree(latest.placement, tuple(b.estimate[latest.keyframe]),
                             m.placement, tuple(b.estimate[m.keyframe]),
                             abs(path[m.keyframe] - path[latest.keyframe])
                             + abs(path_a[m.anchor] - path_a[latest.anchor]), g)]
            return kept, finder.searches
        final = _agreement(matches, b, path, path_a, g)
        if final is None:
            return [], finder.searches
        return [matches[m] for m in final.members], finder.searches

    def _continuing(self, i: int, j: int) -> Pose:
        """Where chain ``j`` lies in chain ``i`` if its odometry continues ``i``'s.

        When ``j`` starts after ``i`` ends (one robot's run split in two), its odometry
        frame is ``i``'s: ``j`` lies where ``i``'s correction at its last keyframe moves
        the odometry (``estimate ∘ odometry⁻¹`` there), however far the odometry has
        drifted by then. Otherwise (two robots at the same time) the poses as they are.
        """
        a, b = self._chains[i], self._chains[j]
        ka, kb = a.slam.keyframes, b.slam.keyframes
        if not len(ka) or not len(kb) or kb.stamp_ns[0] < ka.stamp_ns[-1]:
            return _NO_MOTION
        return compose(tuple(a.estimate[-1]), inverse(ka.odometry[-1]))

    def _near_prior(self, matches: list[_Match], prior: Pose) -> bool:
        """Whether the matches' placement is within the untrusted prior's tolerance."""
        x, y, yaw = between(prior, _mean_placement(matches))
        return (math.hypot(x, y) <= self.search.prior_distance
                and abs(yaw) <= self.search.prior_angle)

    def _agreed(self, matches: list[_Match], b: _Chain, path: np.ndarray,
                path_a: np.ndarray, least: int | None = None) -> _Match | None:
        """The latest match of those agreeing on a placement, if enough keyframes agree.

        Enough: ``least``, by default ``min_agreeing``.
        """
        g = self.search
        if least is not None:
            g = dataclasses.replace(g, min_agreeing=least)
        if len(matches) < g.min_agreeing:
            return None
        found = _agreement(matches, b, path, path_a, g)
        if found is None:
            return None
        return matches[max(found.members, key=lambda m: matches[m].keyframe)]

    # -- the one graph -------------------------------------------------------------------

    def _optimise(self, cross: dict[tuple[int, int], list[_Match]],
                  joins: list[ChainJoin]) -> ChainsResult:
        chains = self._chains
        n = len(chains)
        offset = 0
        for chain in chains:
            chain.offset = offset
            offset += len(chain.estimate)
        groups = _groups(n, [(i, j) for (i, j) in cross])
        if offset == 0:
            return ChainsResult([CorrectionResult(no_poses(), c.stats, []) for c in chains],
                                [], [], groups)
        place = _placements(chains, cross, groups)
        initial = np.zeros((offset, 3))
        for c, chain in enumerate(chains):
            if len(chain.estimate):
                initial[chain.offset : chain.offset + len(chain.estimate)] = compose_many(
                    np.asarray(place[c]), chain.estimate)
        edges: list[Edge] = []
        candidates: list[Candidate] = []
        owner: dict[tuple[int, int], tuple[int, int, _Match | None]] = {}
        for c, chain in enumerate(chains):
            o = chain.offset
            edges += [Edge(e.a + o, e.b + o, e.measured, e.sigma, e.angle_sigma, e.robust)
                      for e in chain.sequential]
            for cand in chain.accepted:
                moved = Candidate(cand.submap, cand.anchor + o, cand.keyframe + o,
                                  cand.relative, cand.score)
                candidates.append(moved)
                owner[(moved.anchor, moved.keyframe)] = (c, c, None)
        for (i, j), matches in cross.items():
            for m in matches:
                moved = Candidate(m.submap, m.anchor + chains[i].offset,
                                  m.keyframe + chains[j].offset, m.relative, m.score)
                candidates.append(moved)
                owner[(moved.anchor, moved.keyframe)] = (i, j, m)
        self.report("optimisation", 0, 1)
        while True:
            anchors = [chains[g[0]].offset for g in groups if len(chains[g[0]].estimate)]
            poses, kept, _, error = _solve(initial, edges, candidates, self.settings,
                                                 anchors=anchors)
            kept_pairs = {(owner[(k.anchor, k.keyframe)][0], owner[(k.anchor, k.keyframe)][1])
                          for k in kept}
            still = _groups(n, [p for p in kept_pairs if p[0] != p[1]])
            if still == groups:
                break
            groups = still  # a join lost all its closures: its chains need their own prior
        self.report("optimisation", 1, 1)
        return self._results(poses, kept, owner, joins, groups, error)

    def _results(self, poses: np.ndarray, kept: list[Candidate],
                 owner: dict[tuple[int, int], tuple[int, int, _Match | None]],
                 joins: list[ChainJoin], groups: list[list[int]],
                 error: float) -> ChainsResult:
        chains = self._chains
        results: list[CorrectionResult] = []
        own: list[list[Candidate]] = [[] for _ in chains]
        between_chains: list[ChainClosure] = []
        count: dict[tuple[int, int], int] = {}
        for k in kept:
            i, j, match = owner[(k.anchor, k.keyframe)]
            if match is None:
                own[i].append(k)
                continue
            a, b = chains[i].slam.keyframes, chains[j].slam.keyframes
            between_chains.append(ChainClosure(
                i, a.scan_index[match.anchor], a.stamp_ns[match.anchor], j,
                b.scan_index[match.keyframe], b.stamp_ns[match.keyframe], match.relative,
                match.score))
            count[(i, j)] = count.get((i, j), 0) + 1
        for c, chain in enumerate(chains):
            stats = chain.stats
            if stats.scans == 0:
                results.append(CorrectionResult(no_poses(), stats, []))
                continue
            o = chain.offset
            links = chain.slam.links
            kf = np.asarray(links.keyframe, dtype=np.int64) + o
            scan_poses = compose_many(poses[kf], np.asarray(links.relative, dtype=np.float64))
            keyframes = chain.slam.keyframes
            closures = [LoopClosure(keyframes.scan_index[k.anchor - o],
                                    keyframes.scan_index[k.keyframe - o],
                                    keyframes.stamp_ns[k.anchor - o],
                                    keyframes.stamp_ns[k.keyframe - o], k.relative, k.score)
                        for k in own[c]]
            stats.loops_rejected += len(chain.accepted) - len(own[c])
            stats.loops_accepted = len(own[c])
            stats.final_error = error
            if not own[c] and len(keyframes) > chain.settings.submap_keyframes:
                stats.warnings.append("no loop closure found in the log itself")
            results.append(CorrectionResult(
                CorrectedPoses(np.asarray(links.stamp_ns, dtype=np.int64), scan_poses[:, 0],
                               scan_poses[:, 1], scan_poses[:, 2]), stats, closures))
        kept_joins = [ChainJoin(j.chain, j.to, count.get((j.to, j.chain), 0), j.search)
                      for j in joins if count.get((j.to, j.chain), 0)]
        return ChainsResult(results, kept_joins, between_chains, groups, final_error=error)


def correct_chains(chains: Sequence[Iterable[PosedScan]],
                   shared_frame: bool | Sequence[bool | None] | None = None,
                   settings: CorrectionSettings | None = None,
                   search: GlobalSearchSettings | None = None,
                   on_progress: ProgressCallback | None = None) -> ChainsResult:
    """Correct several chains (logs) together (see the module docstring).

    ``shared_frame``: for all chains or per chain, whether its poses are in a frame shared
    with the others (see :meth:`ChainCorrection.add`).
    """
    joint = ChainCorrection(settings, search, on_progress)
    shared = (list(shared_frame) if isinstance(shared_frame, Sequence)
              else [shared_frame] * len(chains))
    for scans, flag in zip(chains, shared, strict=True):
        joint.add(scans, shared_frame=flag)
    return joint.finish()


def _submaps_near(estimate: np.ndarray, home: np.ndarray, where: Pose, radius: float,
                  most: int) -> list[int]:
    """The submaps (by their keyframes' home) with keyframes within ``radius`` of ``where``."""
    d = np.hypot(estimate[:, 0] - where[0], estimate[:, 1] - where[1])
    close = np.flatnonzero(d <= radius)
    chosen: list[int] = []
    for k in close[np.argsort(d[close], kind="stable")]:
        number = int(home[k])
        if number not in chosen:
            chosen.append(number)
            if len(chosen) >= most:
                break
    return chosen


def _path(estimate: np.ndarray) -> np.ndarray:
    """The path length along a chain at each keyframe (metres)."""
    if len(estimate) == 0:
        return np.zeros(0)
    return np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(estimate[:, :2], axis=0).T))])


def _mean_placement(matches: Sequence[_Match]) -> Pose:
    """The mean of agreeing placements (angles averaged on the circle)."""
    p = np.asarray([m.placement for m in matches])
    angle = float(np.arctan2(np.sin(p[:, 2]).mean(), np.cos(p[:, 2]).mean()))
    return (float(p[:, 0].mean()), float(p[:, 1].mean()), angle)


def _groups(n: int, pairs: Iterable[tuple[int, int]]) -> list[list[int]]:
    """The connected groups of chains ``0..n-1`` joined by ``pairs``, each sorted, in order."""
    root = list(range(n))

    def find(c: int) -> int:
        while root[c] != c:
            root[c] = root[root[c]]
            c = root[c]
        return c

    for i, j in pairs:
        a, b = find(i), find(j)
        if a != b:
            root[max(a, b)] = min(a, b)
    groups: dict[int, list[int]] = {}
    for c in range(n):
        groups.setdefault(find(c), []).append(c)
    return sorted(groups.values())


def _placements(chains: Sequence[_Chain], cross: dict[tuple[int, int], list[_Match]],
                groups: list[list[int]]) -> list[Pose]:
    """Each chain's frame in its group's (the group's first chain's), from the matches."""
    place: list[Pose | None] = [None] * len(chains)
    for group in groups:
        place[group[0]] = (0.0, 0.0, 0.0)
        changed = True
        while changed:
            changed = False
            for (i, j), matches in cross.items():
                t = _mean_placement(matches)  # j's frame in i's
                if place[i] is not None and place[j] is None and j in group:
                    place[j] = compose(place[i], t)  # type: ignore[arg-type]
                    changed = True
                elif place[j] is not None and place[i] is None and i in group:
                    place[i] = compose(place[j], inverse(t))  # type: ignore[arg-type]
                    changed = True
    return [p if p is not None else (0.0, 0.0, 0.0) for p in place]


def _agreement(matches: list[_Match], b: _Chain, path: np.ndarray, path_a: np.ndarray,
               g: GlobalSearchSettings) -> Placement | None:
    """:func:`agreeing_placement` of ``matches`` of chain ``b``'s keyframes into chain a.

    ``path`` and ``path_a`` are the distances travelled along each chain, at each keyframe.
    """
    return agreeing_placement([m.placement for m in matches],
                              [tuple(b.estimate[m.keyframe]) for m in matches],
                              [m.keyframe for m in matches], g,
                              [path[m.keyframe] for m in matches],
                              [path_a[m.anchor] for m in matches])
