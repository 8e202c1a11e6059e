"""A streaming TF buffer: a log's frame tree, its static and dynamic edges, and lookups.

:class:`TfBuffer` is fed :class:`~gridmap_cli.core.records.TransformStamped` events and
chains transforms between two frames at a stamp, interpolating the dynamic edges and
refusing stamps it cannot answer (``docs/poses.md``, "The TF tree"); :class:`TimeSeries`
is the sorted sample store behind each dynamic edge, reused for odometry and trajectories.
One data structure, so one module, a little over 500 lines.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Callable
from typing import Generic, TypeVar

from gridmap_cli.core.records import Pose2D, Transform3D, TransformStamped, wrap_angle
from gridmap_cli.core.transform3d import (
    IDENTITY,
    compose,
    from_planar,
    interpolate,
    inverse,
    normalize,
)
from gridmap_cli.errors import PoseError

V = TypeVar("V")

#: Default sliding window of dynamic samples kept per edge (ROS tf2 keeps 10 s too).
DEFAULT_WINDOW_NS = 10_000_000_000
#: Default longest interval between two samples that a stamp may be interpolated across.
DEFAULT_MAX_GAP_NS = 500_000_000
#: A longer gap is still bridged when the pose moved less than this across it
#: (metres, radians): robots standing still or creeping publish odometry irregularly.
DEFAULT_GAP_MOTION = (0.1, 0.1)

# Outcomes of a lookup at a stamp. READY and WAIT are states; the others are skip reasons.
READY = "ready"
WAIT = "wait"
BEFORE = "before_first_pose"
AFTER = "after_last_pose"
GAP = "pose_gap"
STALE = "stale"
NO_TRANSFORM = "no_transform"
NO_POSE = "no_pose"


def frame_name(name: str) -> str:
    """Return the canonical form of a frame name: no surrounding spaces, no leading ``/``."""
    return name.strip().lstrip("/")


class TfLookupError(PoseError):
    """A lookup that cannot be answered; ``reason`` is one of the skip reasons above."""

    def __init__(self, message: str, reason: str) -> None:
        super().__init__(message)
        self.reason = reason


class TimeSeries(Generic[V]):
    """Time-sorted samples ``(stamp_ns, value)`` with bracketing and pruning.

    Adding a sample at an existing stamp replaces it. Out-of-order samples are inserted in
    place (logs are mostly, not strictly, time-ordered).
    """

    def __init__(self) -> None:
        self._stamps: list[int] = []
        self._values: list[V] = []
        self.first_stamp: int | None = None  # oldest stamp ever added (survives pruning)

    def __len__(self) -> int:
        return len(self._stamps)

    @property
    def newest(self) -> int | None:
        """Stamp of the newest sample kept (None when empty)."""
        return self._stamps[-1] if self._stamps else None

    @property
    def oldest(self) -> int | None:
        """Stamp of the oldest sample kept (None when empty)."""
        return self._stamps[0] if self._stamps else None

    def add(self, stamp_ns: int, value: V) -> None:
        """Insert a sample, keeping the stamps sorted."""
        stamps = self._stamps
        if self.first_stamp is None or stamp_ns < self.first_stamp:
            self.first_stamp = stamp_ns
        if not stamps or stamp_ns > stamps[-1]:
            stamps.append(stamp_ns)
            self._values.append(value)
            return
        i = bisect.bisect_left(stamps, stamp_ns)
        if stamps[i] == stamp_ns:
            self._values[i] = value
        else:
            stamps.insert(i, stamp_ns)
            self._values.insert(i, value)

    def status(
        self,
        stamp_ns: int,
        max_gap_ns: int,
        final: bool = False,
        small: Callable[[V, V], bool] | None = None,
    ) -> str:
        """Return READY, WAIT or the reason a value at ``stamp_ns`` cannot be given.

        Args:
            stamp_ns: the time asked for.
            max_gap_ns: the longest interval between the two bracketing samples.
            final: no more samples will come (end of stream): WAIT becomes AFTER / NO_POSE.
            small: optional test of two bracketing samples: when it says True, a gap longer
                than ``max_gap_ns`` is bridged anyway (the pose barely changed across it).
        """
        stamps = self._stamps
        if not stamps:
            return NO_POSE if final else WAIT
        if stamp_ns > stamps[-1]:
            return AFTER if final else WAIT
        if stamp_ns < stamps[0]:
            assert self.first_stamp is not None
            return BEFORE if stamp_ns < self.first_stamp else STALE
        i = bisect.bisect_left(stamps, stamp_ns)
        if stamps[i] == stamp_ns:
            return READY
        if stamps[i] - stamps[i - 1] <= max_gap_ns:
            return READY
        if small is not None and small(self._values[i - 1], self._values[i]):
            return READY
        return GAP

    def bracket(self, stamp_ns: int) -> tuple[V, V, float]:
        """Return ``(before, after, fraction)`` around a stamp that :meth:`status` says is READY.

        At an exact sample stamp, ``before`` is that sample and ``fraction`` is 0.
        """
        stamps = self._stamps
        i = bisect.bisect_left(stamps, stamp_ns)
        if stamps[i] == stamp_ns:
            return self._values[i], self._values[i], 0.0
        t0, t1 = stamps[i - 1], stamps[i]
        return self._values[i - 1], self._values[i], (stamp_ns - t0) / (t1 - t0)

    def prune(self, before_ns: int) -> None:
        """Drop samples older than ``before_ns``, keeping the newest one at or before it."""
        k = bisect.bisect_right(self._stamps, before_ns) - 1
        if k > 0:
            del self._stamps[:k]
            del self._values[:k]


def small_motion(
    a: Transform3D | Pose2D, b: Transform3D | Pose2D, limits: tuple[float, float]
) -> bool:
    """Whether the motion from ``a`` to ``b`` is within ``(metres, radians)`` limits."""
    if isinstance(a, Pose2D) and isinstance(b, Pose2D):
        return (
            math.hypot(b.x - a.x, b.y - a.y) <= limits[0]
            and abs(wrap_angle(b.yaw - a.yaw)) <= limits[1]
        )
    ta = a if isinstance(a, Transform3D) else from_planar(a)
    tb = b if isinstance(b, Transform3D) else from_planar(b)
    distance = math.dist(ta.translation, tb.translation)
    dot = abs(sum(x * y for x, y in zip(ta.rotation, tb.rotation, strict=True)))
    angle = 2.0 * math.acos(min(1.0, dot))
    return distance <= limits[0] and angle <= limits[1]


class TfBuffer:
    """The frame tree of a log, fed one :class:`TransformStamped` at a time.

    Args:
        window_ns: how far behind its newest sample a dynamic edge keeps samples.
        max_gap_ns: default longest interval between two samples of a dynamic edge that a
            lookup may interpolate across.
        gap_motion: ``(metres, radians)``: a longer gap is bridged when the edge moved
            less than this across it; None: never.
    """

    def __init__(
        self,
        window_ns: int = DEFAULT_WINDOW_NS,
        max_gap_ns: int = DEFAULT_MAX_GAP_NS,
        gap_motion: tuple[float, float] | None = DEFAULT_GAP_MOTION,
    ) -> None:
        if window_ns <= 0:
            raise ValueError("window_ns must be positive")
        self.window_ns = window_ns
        self.max_gap_ns = max_gap_ns
        self.gap_motion = gap_motion
        self._parent: dict[str, str] = {}
        self._static: dict[str, Transform3D] = {}
        self._dynamic: dict[str, TimeSeries[Transform3D]] = {}
        self._frames: set[str] = set()
        self._names: dict[str, str] = {}  # a frame name as recorded -> frame_name() of it
        self.version = 0  # bumped whenever the tree's structure or a static edge changes
        self._chains: dict[tuple[str, str], tuple[list[str], list[str]]] = {}
        self._plans: dict[tuple[str, str], ChainPlan] = {}
        self._chains_version = 0
        self.dynamic_samples_added = 0
        # (parent, child) as recorded -> (tree version, that dynamic edge's series)
        self._edge_series: dict[tuple[str, str], tuple[int, TimeSeries[Transform3D]]] = {}

    def _small(self, a: Transform3D, b: Transform3D) -> bool:
        return self.gap_motion is not None and small_motion(a, b, self.gap_motion)

    # -- feeding ---------------------------------------------------------------------------

    def add(self, msg: TransformStamped) -> None:
        """Add one transform (static or dynamic, as ``msg.static`` says).

        Raises:
            PoseError: empty frame names, a frame its own parent, or a bad quaternion.
        """
        if not msg.static:
            known = self._edge_series.get((msg.parent, msg.child))
            if known is not None and known[0] == self.version:
                self._add_sample(msg, known[1])
                return
        names = self._names  # frame_name of each spelling met: this runs for every sample
        parent, child = names.get(msg.parent), names.get(msg.child)
        if parent is None:
            parent = names[msg.parent] = frame_name(msg.parent)
        if child is None:
            child = names[msg.child] = frame_name(msg.child)
        if not parent or not child or parent == child:
            where = msg.where or f"transform {msg.parent!r} -> {msg.child!r}"
            if parent == child and parent:
                raise PoseError(f"{where}: frame {child!r} cannot be its own parent")
            raise PoseError(f"{where}: transform with an empty frame name")
        transform = _checked_transform(msg)
        if self._parent.get(child) != parent:
            self._parent[child] = parent
            self._static.pop(child, None)
            self._dynamic.pop(child, None)
            self.version += 1
            self._frames.update((parent, child))
        if msg.static:
            if child in self._dynamic:
                del self._dynamic[child]
                self.version += 1
            if self._static.get(child) != transform:
                self._static[child] = transform
                self.version += 1  # chain plans hold static transforms
            return
        if child in self._static:
            del self._static[child]
            self.version += 1
        series = self._dynamic.get(child)
        if series is None:
            series = self._dynamic[child] = TimeSeries()
            self.version += 1
        # This spelling of a dynamic edge, at this tree version: the next sample of it
        # skips the checks above (any change of the edge bumps the version).
        self._edge_series[(msg.parent, msg.child)] = (self.version, series)
        self._append(series, msg.stamp_ns, transform)

    def _add_sample(self, msg: TransformStamped, series: TimeSeries[Transform3D]) -> None:
        """:meth:`add` of a sample on a dynamic edge met before at this tree version.

        :meth:`_append` written out, and the prune of the one sample that usually falls
        out of the window: this runs for every TF sample.
        """
        transform = _checked_transform(msg)
        stamp, stamps = msg.stamp_ns, series._stamps
        if stamps and stamp > stamps[-1] and series.first_stamp is not None:
            stamps.append(stamp)
            series._values.append(transform)
        else:
            series.add(stamp, transform)
        self.dynamic_samples_added += 1
        if len(stamps) > 1:
            before = stamps[-1] - self.window_ns
            if stamps[1] <= before:
                # stamps[1] < the newest, so there are three or more: when the third is
                # inside the window, prune() drops just the first
                if stamps[2] > before:
                    del stamps[0]
                    del series._values[0]
                else:
                    series.prune(before)

    def _append(self, series: TimeSeries[Transform3D], stamp: int, transform: Transform3D) -> None:
        """Add a dynamic sample to its edge's series; drop what fell out of the window."""
        stamps = series._stamps
        if stamps and stamp > stamps[-1] and series.first_stamp is not None:
            stamps.append(stamp)  # TimeSeries.add's usual case, inline
            series._values.append(transform)
        else:
            series.add(stamp, transform)
        self.dynamic_samples_added += 1
        if len(stamps) > 1 and stamps[1] <= stamps[-1] - self.window_ns:
            series.prune(stamps[-1] - self.window_ns)

    # -- inspection ------------------------------------------------------------------------

    def frames(self) -> list[str]:
        """All frame names seen, sorted (canonical form)."""
        return sorted(self._frames)

    def has_frame(self, name: str) -> bool:
        """Whether a frame (with or without leading ``/``) is in the tree."""
        return frame_name(name) in self._frames

    def parent(self, name: str) -> str | None:
        """The parent of a frame, or None for a root or unknown frame."""
        return self._parent.get(frame_name(name))

    def is_static(self, name: str) -> bool:
        """Whether the edge from ``name`` to its parent is static."""
        return frame_name(name) in self._static

    def edges(self) -> list[tuple[str, str, bool]]:
        """``(parent, child, static)`` for every edge."""
        return sorted((p, c, c in self._static) for c, p in self._parent.items())

    def sample_count(self) -> int:
        """Number of dynamic samples held in memory (bounded by the window)."""
        return sum(len(s) for s in self._dynamic.values())

    def static_root(self, name: str, stop: str | None = None) -> str:
        """Walk up from ``name`` along static edges only; return the highest frame reached.

        Stops below ``stop`` (a fixed frame) when it is reached. This is how the robot base
        of a sensor is found: ``laser -static-> base_link -dynamic-> odom`` gives
        ``base_link``.
        """
        frame = frame_name(name)
        stop_name = frame_name(stop) if stop else None
        seen = {frame}
        while frame in self._static:
            parent = self._parent[frame]
            if parent == stop_name or parent in seen:
                break
            seen.add(parent)
            frame = parent
        return frame

    def static_chain(self, base: str, frame: str) -> Transform3D | None:
        """Return the pose of ``frame`` in ``base`` when static edges alone join them.

        Walks up from ``frame``; None when ``base`` is not a static ancestor of it. The
        identity when the two are the same frame.
        """
        target, top = frame_name(frame), frame_name(base)
        result = IDENTITY
        seen = {target}
        current = target
        while current != top:
            edge = self._static.get(current)
            if edge is None:
                return None
            result = compose(edge, result)
            current = self._parent[current]
            if current in seen:
                return None
            seen.add(current)
        return result

    # -- lookups ---------------------------------------------------------------------------

    def _ancestors(self, frame: str) -> list[str]:
        chain = [frame]
        seen = {frame}
        while frame in self._parent:
            frame = self._parent[frame]
            if frame in seen:
                raise TfLookupError(
                    f"the TF tree has a loop through {frame!r}: {' -> '.join([*chain, frame])}",
                    NO_TRANSFORM,
                )
            seen.add(frame)
            chain.append(frame)
        return chain

    def _known(self) -> str:
        return ", ".join(self.frames()) if self._frames else "none (the log has no TF data)"

    def chain(self, fixed_frame: str, frame: str) -> tuple[list[str], list[str]]:
        """Return the two halves of the path between the frames.

        Returns:
            ``(up, down)``: ``up`` lists the frames from ``frame`` up to (excluding) the
            common ancestor, ``down`` the frames from ``fixed_frame`` up to it; each edge
            is ``child -> parent`` of consecutive items.

        Raises:
            TfLookupError: the frames are not connected; the message names the break.
        """
        self._check_caches()
        key = (fixed_frame, frame)
        cached = self._chains.get(key)
        if cached is not None:
            return cached
        found = self._chain(fixed_frame, frame)
        self._chains[key] = found
        return found

    def plan(self, fixed_frame: str, frame: str) -> ChainPlan:
        """The edges between the two frames, resolved once per tree version (cached).

        Raises:
            TfLookupError: the frames are not connected (as :meth:`chain`).
        """
        self._check_caches()
        key = (fixed_frame, frame)
        plan = self._plans.get(key)
        if plan is None:
            up, down = self.chain(fixed_frame, frame)
            plan = self._plans[key] = ChainPlan(self, up, down)
        return plan

    def _check_caches(self) -> None:
        if self._chains_version != self.version:
            self._chains.clear()
            self._plans.clear()
            self._chains_version = self.version

    def _chain(self, fixed_frame: str, frame: str) -> tuple[list[str], list[str]]:
        fixed, target = frame_name(fixed_frame), frame_name(frame)
        head = f"no transform between {fixed!r} and {target!r}"
        for name in (fixed, target):
            if name not in self._frames:
                raise TfLookupError(
                    f"{head}: frame {name!r} is not in the TF tree; frames known: "
                    f"{self._known()}",
                    NO_TRANSFORM,
                )
        up = self._ancestors(target)
        down = self._ancestors(fixed)
        down_set = set(down)
        for i, name in enumerate(up):
            if name in down_set:
                return up[:i], down[: down.index(name)]
        raise TfLookupError(
            f"{head}: {target!r} connects up to {up[-1]!r} and {fixed!r} up to {down[-1]!r}, "
            f"and no transform links {up[-1]!r} and {down[-1]!r}; frames known: "
            f"{self._known()}",
            NO_TRANSFORM,
        )

    def connected(self, fixed_frame: str, frame: str) -> bool:
        """Whether a chain of edges (static or dynamic) joins the two frames."""
        try:
            self.chain(fixed_frame, frame)
        except TfLookupError:
            return False
        return True

    def ready(self, fixed_frame: str, frame: str, stamp_ns: int) -> bool:
        """Whether a lookup at ``stamp_ns`` can be answered now (value or final refusal).

        False while the frames are not connected or some dynamic edge on the chain has no
        sample at or after the stamp yet: a streaming caller waits for more events.
        """
        try:
            plan = self.plan(fixed_frame, frame)
        except TfLookupError:
            return False
        for series in plan.dynamic:
            newest = series.newest
            if newest is None or newest < stamp_ns:
                return False
        return True

    def status(
        self, fixed_frame: str, frame: str, stamp_ns: int, *, max_gap_ns: int | None = None,
        final: bool = False,
    ) -> str:
        """Return READY, WAIT or the skip reason of a lookup at ``stamp_ns``.

        With ``final`` (end of stream) WAIT becomes AFTER (or NO_TRANSFORM when the frames
        never connected). Not-yet-connected frames are WAIT until then.
        """
        try:
            plan = self.plan(fixed_frame, frame)
        except TfLookupError:
            return NO_TRANSFORM if final else WAIT
        return plan.status(stamp_ns, self.max_gap_ns if max_gap_ns is None else max_gap_ns, final)

    def lookup(
        self, fixed_frame: str, frame: str, stamp_ns: int, *, max_gap_ns: int | None = None
    ) -> Transform3D:
        """Return the pose of ``frame`` in ``fixed_frame`` at ``stamp_ns``.

        Raises:
            TfLookupError: no chain joins the frames, or a dynamic edge on it cannot be
                interpolated at the stamp (``reason`` tells which: before the first
                sample, after the last, across a gap longer than ``max_gap_ns``, or older
                than the samples kept).
        """
        gap = self.max_gap_ns if max_gap_ns is None else max_gap_ns
        return self.plan(fixed_frame, frame).lookup(stamp_ns, gap)

    def _edge_error(
        self, child: str, series: TimeSeries[Transform3D], stamp_ns: int, gap: int, state: str
    ) -> TfLookupError:
        """The error for a dynamic edge that cannot be interpolated at ``stamp_ns``."""
        parent = self._parent[child]
        edge = f"transform {parent!r} -> {child!r}"
        sec = stamp_ns / 1e9
        messages = {
            BEFORE: f"{edge}: stamp {sec:.6f} s is before its first sample "
            f"({(series.oldest or 0) / 1e9:.6f} s)",
            AFTER: f"{edge}: stamp {sec:.6f} s is after its last sample "
            f"({(series.newest or 0) / 1e9:.6f} s)",
            GAP: f"{edge}: stamp {sec:.6f} s falls in a gap between samples longer than "
            f"{gap / 1e9:g} s",
            STALE: f"{edge}: stamp {sec:.6f} s is older than the {self.window_ns / 1e9:g} s "
            "of samples kept",
            NO_POSE: f"{edge}: no samples",
        }
        return TfLookupError(messages[state], state)


ChainEdge = tuple[str, Transform3D | None, "TimeSeries[Transform3D] | None"]
"""One edge of a :class:`ChainPlan`: ``(child, static transform, dynamic series)``, one set."""


class ChainPlan:
    """The path between two frames of a :class:`TfBuffer` at one tree version.

    Made by :meth:`TfBuffer.plan`, which caches it until the tree changes, so a lookup per
    scan does not walk the tree again: the static transforms and the dynamic edges' sample
    series are held directly. ``up`` lists the edges from the frame up to the common
    ancestor, ``down`` those from the fixed frame up to it, as ``(child, static, series)``
    (one of the two set); ``dynamic`` the series of every dynamic edge on the path.
    """

    def __init__(self, buffer: TfBuffer, up: list[str], down: list[str]) -> None:
        self._buffer = buffer
        self.up = [(c, buffer._static.get(c), buffer._dynamic.get(c)) for c in up]
        self.down = [(c, buffer._static.get(c), buffer._dynamic.get(c)) for c in down]
        self.dynamic = [series for _c, _s, series in (*self.up, *self.down) if series is not None]
        # The common path of a robot's base: one dynamic edge (odom -> base_link), nothing
        # else; its lookup is that edge's sample, or two interpolated (no composing).
        self._single = self.up[0] if len(self.up) == 1 and not self.down else None

    def status(self, stamp_ns: int, gap: int, final: bool = False) -> str:
        """READY, WAIT or the skip reason of a lookup at ``stamp_ns`` (:meth:`TfBuffer.status`)."""
        dynamic = self.dynamic
        if len(dynamic) == 1:  # what the loop gives for one series
            return dynamic[0].status(stamp_ns, gap, final, self._buffer._small)
        worst = READY
        small = self._buffer._small
        for series in dynamic:
            state = series.status(stamp_ns, gap, final, small)
            if state in (BEFORE, STALE, GAP, NO_POSE):
                return state
            if state != READY:
                worst = state
        return worst

    def lookup(self, stamp_ns: int, gap: int) -> Transform3D:
        """The pose of the frame in the fixed frame at ``stamp_ns`` (:meth:`TfBuffer.lookup`)."""
        if self._single is not None:  # what _compose gives for one edge, without its loop
            child, static, series = self._single
            if series is not None:
                return self._edge(child, series, stamp_ns, gap)
            assert static is not None
            return static
        t_anc_frame = self._compose(self.up, stamp_ns, gap)
        if not self.down:
            return t_anc_frame
        return compose(inverse(self._compose(self.down, stamp_ns, gap)), t_anc_frame)

    def _compose(
        self,
        edges: list[ChainEdge],
        stamp_ns: int,
        gap: int,
    ) -> Transform3D:
        """``T_ancestor_first`` from child->parent edges (first = bottom)."""
        result: Transform3D | None = None
        for child, static, series in edges:  # bottom to top: result = T_parent_child ∘ result
            if static is not None:
                edge = static
            else:
                assert series is not None
                edge = self._edge(child, series, stamp_ns, gap)
            result = edge if result is None else compose(edge, result)
        return IDENTITY if result is None else result

    def _edge(
        self, child: str, series: TimeSeries[Transform3D], stamp_ns: int, gap: int
    ) -> Transform3D:
        """A dynamic edge at ``stamp_ns``, or the refusal a lookup gives.

        ``series.status(final=True)`` and the interpolation with one search: this runs for
        every dynamic edge of every scan.
        """
        stamps, values = series._stamps, series._values
        if not stamps or not stamps[0] <= stamp_ns <= stamps[-1]:
            state = series.status(stamp_ns, gap, True, self._buffer._small)  # never READY
            raise self._buffer._edge_error(child, series, stamp_ns, gap, state)
        i = bisect.bisect_left(stamps, stamp_ns)
        if stamps[i] == stamp_ns:
            return values[i]
        t0, t1 = stamps[i - 1], stamps[i]
        if t1 - t0 > gap and not self._buffer._small(values[i - 1], values[i]):
            raise self._buffer._edge_error(child, series, stamp_ns, gap, GAP)
        return interpolate(values[i - 1], values[i], (stamp_ns - t0) / (t1 - t0))


def _checked_transform(msg: TransformStamped) -> Transform3D:
    """``msg``'s transform, through :func:`normalize` (its checks) unless finite and unit.

    What ``normalize`` returns unchanged needs no call: the common, unit case.
    """
    transform = msg.transform
    (tx, ty, tz), (qx, qy, qz, qw) = transform.translation, transform.rotation
    if math.isfinite(tx + ty + tz + qx + qy + qz + qw) and math.sqrt(
            qx * qx + qy * qy + qz * qz + qw * qw) == 1.0:
        return transform
    return normalize(transform, msg.where or f"transform {msg.parent!r} -> {msg.child!r}")
