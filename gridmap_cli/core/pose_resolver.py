"""Give every scan a pose: a reader's :data:`LogEvent` stream in, :class:`PosedScan` out.

The pose sources (inline, TF, odometry, a trajectory, one fixed pose), where the laser's
mount comes from, interpolation and the reasons a scan is skipped are described in
``docs/poses.md``. :func:`choose_pose_source` picks a log's default source;
:class:`PoseResolver` streams, holding scans only as long as their poses may still come.
One state machine over one stream, so one module, longer than most.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterable, Iterator, Sequence
from typing import NamedTuple

import numpy as np

from gridmap_cli.core.records import (
    IDENTITY_POSE,
    LogEvent,
    Pose2D,
    PosedScan,
    PoseStamped,
    Scan,
    Transform3D,
    TransformStamped,
    wrap_angle,
)
from gridmap_cli.core.tf_buffer import (
    AFTER,
    BEFORE,
    DEFAULT_GAP_MOTION,
    DEFAULT_MAX_GAP_NS,
    DEFAULT_WINDOW_NS,
    GAP,
    NO_POSE,
    NO_TRANSFORM,
    READY,
    STALE,
    WAIT,
    ChainPlan,
    TfBuffer,
    TfLookupError,
    TimeSeries,
    frame_name,
    small_motion,
)
from gridmap_cli.core.transform3d import (
    from_planar,
    interpolate,
    normalize,
    to_planar,
)
from gridmap_cli.errors import ParameterError, PoseError

__all__ = [
    "AFTER",
    "BEFORE",
    "DEFAULT_GAP_MOTION",
    "DEFAULT_MAX_GAP_NS",
    "DEFAULT_MAX_PENDING",
    "DEFAULT_WAIT_NS",
    "GAP",
    "NO_POSE",
    "NO_TRANSFORM",
    "SOURCES",
    "STALE",
    "PoseResolver",
    "choose_fixed_frame",
    "choose_pose_source",
    "interpolate_pose2d",
]

SOURCES = ("inline", "tf", "odom", "trajectory", "fixed")
#: How far the stream may run past a waiting scan's stamp before it is decided anyway.
DEFAULT_WAIT_NS = 2_000_000_000
#: Most scans held while waiting for poses.
DEFAULT_MAX_PENDING = 1000

TrajectorySample = tuple[int, Pose2D | Transform3D]

_REASON_TEXT = {
    BEFORE: "before the first pose sample",
    AFTER: "after the last pose sample",
    GAP: "in a gap between pose samples",
    STALE: "older than the pose samples kept",
    NO_TRANSFORM: "no TF chain to the scan frame",
    NO_POSE: "no pose at all",
}


def interpolate_pose2d(a: Pose2D, b: Pose2D, fraction: float) -> Pose2D:
    """Linear position, shortest-arc heading between two planar poses (ends returned as is)."""
    if fraction <= 0.0:
        return a
    if fraction >= 1.0:
        return b
    dyaw = wrap_angle(b.yaw - a.yaw)
    return Pose2D(
        a.x + fraction * (b.x - a.x),
        a.y + fraction * (b.y - a.y),
        wrap_angle(a.yaw + fraction * dyaw),
    )


def choose_fixed_frame(frames: Iterable[str]) -> str | None:
    """Return the default fixed frame of a TF tree: ``map`` if present, else ``odom``."""
    names = {frame_name(f) for f in frames}
    for candidate in ("map", "odom"):
        if candidate in names:
            return candidate
    return None


def _edge_tree(tf_edges: Iterable[tuple[str, str] | tuple[str, str, bool]]) -> TfBuffer:
    """A TF tree of identity transforms with the given edges (static unless told otherwise)."""
    tree = TfBuffer()
    identity = from_planar(IDENTITY_POSE)
    for parent, child, *static in tf_edges:
        tree.add(TransformStamped(0, parent, child, identity, static=static[0] if static else True))
    return tree


def static_tree_root(tree: TfBuffer, frame: str) -> str | None:
    """The root of ``frame``'s tree when only static edges lead up to it, else None.

    That root is the fixed frame of a scanner standing still: every transform above the
    scan frame is a mount.
    """
    if not frame or not tree.has_frame(frame):
        return None
    root = tree.static_root(frame)
    return root if tree.parent(root) is None else None


def _no_fixed_frame(tree: TfBuffer, frame: str) -> str:
    """Why no fixed frame was found, naming the frame that would work."""
    known = f"frames known: {', '.join(tree.frames()) or 'none'}"
    if frame and tree.has_frame(frame):
        top = frame_name(frame)
        seen = {top}
        while (parent := tree.parent(top)) is not None and parent not in seen:
            top = parent
            seen.add(top)
        return (f"the TF tree has neither a 'map' nor an 'odom' frame ({known}); pass "
                f"--fixed-frame, e.g. --fixed-frame {top} (the root above the scan frame "
                f"{frame_name(frame)!r})")
    return f"the TF tree has neither a 'map' nor an 'odom' frame ({known}); pass --fixed-frame"


def choose_pose_source(
    *,
    scans_have_pose: bool,
    scan_frame: str = "",
    tf_edges: Iterable[tuple[str, str] | tuple[str, str, bool]] = (),
    odom_topics: Sequence[str] = (),
    fixed_frame: str | None = None,
) -> tuple[str, str | None]:
    """Pick the default pose source from what a log offers.

    Args:
        scans_have_pose: the scans carry inline poses.
        scan_frame: the scans' ``frame_id``.
        tf_edges: ``(parent, child)`` or ``(parent, child, static)`` of every TF edge the
            log has (static when not told).
        odom_topics: odometry / pose topics of the log.
        fixed_frame: the user's fixed frame (None: ``map``, else ``odom``, as present, else
            the root of the scan frame's tree when every edge up to it is static).

    Returns:
        ``(source, fixed_frame)``: ``("inline", None)``, ``("tf", frame)`` or
        ``("odom", None)``.

    Raises:
        PoseError: nothing gives poses; the message says how to provide them.
    """
    if scans_have_pose:
        return "inline", None
    tree = _edge_tree(tf_edges)
    fixed = frame_name(fixed_frame) if fixed_frame else choose_fixed_frame(tree.frames())
    if fixed is None and not odom_topics:
        fixed = static_tree_root(tree, scan_frame)
    tf_reason = ""
    if fixed and scan_frame:
        try:
            tree.chain(fixed, scan_frame)
        except TfLookupError as err:
            tf_reason = str(err)
        else:
            return "tf", fixed
    elif not scan_frame:
        tf_reason = "the scans name no frame"
    elif tree.frames():
        tf_reason = _no_fixed_frame(tree, scan_frame)
    else:
        tf_reason = "the log has no TF data"
    if fixed_frame:
        # The user asked for this frame: building in another one silently would be wrong.
        raise PoseError(f"no poses in the fixed frame {fixed!r}: {tf_reason}")
    if odom_topics:
        return "odom", None
    raise PoseError(
        f"no poses for the scans: they carry none inline, {tf_reason}, and the log has no "
        "odometry topic. Give poses with --trajectory FILE (TUM or gridmap CSV), "
        "--odom-topic TOPIC, or --pose x,y,yaw for a scanner standing still on a tripod"
    )


def _as_transform(value: Pose2D | Transform3D) -> Transform3D:
    return from_planar(value) if isinstance(value, Pose2D) else value


def _series_pose(series: TimeSeries[Pose2D | Transform3D], stamp_ns: int) -> Pose2D:
    a, b, fraction = series.bracket(stamp_ns)
    if fraction == 0.0:
        return a if isinstance(a, Pose2D) else to_planar(a)[0]
    if isinstance(a, Pose2D) and isinstance(b, Pose2D):
        return interpolate_pose2d(a, b, fraction)
    return to_planar(interpolate(_as_transform(a), _as_transform(b), fraction))[0]


class _TfRoute(NamedTuple):
    """How a scan frame is posed from TF: the two paths, and the mount when static."""

    to_base: ChainPlan  # fixed frame -> robot base
    to_frame: ChainPlan  # robot base -> scan frame
    mount: tuple[Pose2D, bool] | None  # planar (mount, mirrored) of a static to_frame


class PoseResolver:
    """Streaming pose resolution (sources and skip reasons: ``docs/poses.md``).

    :meth:`resolve` turns an event stream into posed scans (or call :meth:`feed` per event
    and :meth:`finish` at the end); :attr:`stats` counts the scans skipped, by reason.

    Static transforms hold at all times, whatever the source: a scan whose frame hangs
    below static edges that the log's index lists (``log_edges``) but that have not arrived
    yet waits for them (``/tf_static`` may come after the first scans), at most
    ``max_pending`` scans.

    Args:
        source: one of :data:`SOURCES`.
        fixed_frame: ``tf``: the map frame (None: ``map``, else ``odom``).
        base_frame: ``tf``/``odom``/``trajectory``: the robot base frame (None: auto).
        odom_topic: ``odom``: the topic of the pose samples (None: the first one seen).
        trajectory: ``trajectory``: time-sorted ``(stamp_ns, Pose2D | Transform3D)``.
        fixed_pose: ``fixed``: the base pose of every scan.
        sensor_offset: the laser's mount on the robot, for the sources whose poses do not
            include it (not allowed with ``tf``).
        max_gap_ns: longest interval between two samples to interpolate across.
        gap_motion: ``(metres, radians)``: a longer gap is still bridged when the pose
            moved less than this across it (None: never).
        wait_ns: how far the stream may pass a waiting scan before it is decided.
        max_pending: most scans held while waiting.
        window_ns: how long pose and TF samples are kept behind the newest.
        log_edges: ``(parent, child, static)`` of the TF edges the log's index lists.

    Raises:
        ParameterError: an unknown source, or a source without what it needs.
    """

    def __init__(
        self,
        source: str,
        *,
        fixed_frame: str | None = None,
        base_frame: str | None = None,
        odom_topic: str | None = None,
        trajectory: Iterable[TrajectorySample] | None = None,
        fixed_pose: Pose2D | None = None,
        sensor_offset: Pose2D | None = None,
        max_gap_ns: int = DEFAULT_MAX_GAP_NS,
        gap_motion: tuple[float, float] | None = DEFAULT_GAP_MOTION,
        wait_ns: int = DEFAULT_WAIT_NS,
        max_pending: int = DEFAULT_MAX_PENDING,
        window_ns: int = DEFAULT_WINDOW_NS,
        log_edges: Iterable[tuple[str, str, bool]] = (),
    ) -> None:
        if source not in SOURCES:
            raise ParameterError(
                f"unknown pose source {source!r}; known sources: {', '.join(SOURCES)}"
            )
        if source == "trajectory" and trajectory is None:
            raise ParameterError("pose source 'trajectory' needs a trajectory (--trajectory)")
        if source == "fixed" and fixed_pose is None:
            raise ParameterError("pose source 'fixed' needs a pose (--pose x,y,yaw)")
        if source == "tf" and sensor_offset is not None:
            raise ParameterError(
                "a sensor offset cannot be combined with TF poses: the mount comes from TF"
            )
        if max_gap_ns < 0 or wait_ns < 0 or max_pending < 1:
            raise ParameterError("max_gap_ns and wait_ns must be >= 0, max_pending >= 1")
        if window_ns <= wait_ns:
            raise ParameterError("window_ns must be longer than wait_ns")
        for name, pose in (("fixed pose", fixed_pose), ("sensor offset", sensor_offset)):
            if pose is not None and not all(math.isfinite(v) for v in (pose.x, pose.y, pose.yaw)):
                raise ParameterError(f"the {name} {pose} has non-finite values")
        self.source = source
        self.fixed_frame = frame_name(fixed_frame) if fixed_frame else None
        self.base_frame = frame_name(base_frame) if base_frame else None
        self.odom_topic = odom_topic
        self.fixed_pose = fixed_pose
        self.sensor_offset = sensor_offset
        self.max_gap_ns = max_gap_ns
        self.wait_ns = wait_ns
        self.max_pending = max_pending
        self.window_ns = window_ns
        self.gap_motion = gap_motion
        self.tf = TfBuffer(window_ns=window_ns, max_gap_ns=max_gap_ns, gap_motion=gap_motion)
        self.stats: dict[str, int] = {}
        self.examples: dict[str, str] = {}  # reason -> the first scan's explanation
        self._example_order: dict[str, int] = {}  # reason -> its example's place in _failed
        self._failed = 0  # scans given up on so far (in scan order, set-aside ones included)
        self.posed = 0
        self.scans = 0
        self.pose_frame = ""  # the odometry samples' frame (odom source)
        self._series: TimeSeries[Pose2D | Transform3D] = TimeSeries()
        self._child_frame = ""
        self._trajectory: Iterator[TrajectorySample] | None = (
            iter(trajectory) if trajectory is not None else None
        )
        self._pending: deque[Scan] = deque()
        self._now: int | None = None
        self._maybe_after = 0  # forced scans past the newest sample: gap, or after the end
        self._maybe_after_stamp = 0
        self._maybe_after_first: tuple[int, Scan] | None = None  # (place in _failed, scan)
        self._maybe_before = 0  # forced scans while no sample had come yet
        self._maybe_before_first: tuple[int, Scan] | None = None
        self._mount_cache: dict[tuple[str, str, int], tuple[Pose2D, bool]] = {}
        self._routes: dict[str, tuple[int, _TfRoute | None]] = {}
        self.max_pending_seen = 0
        self.note = ""  # how the source was chosen, for the summary (set by the planner)
        self.warnings: list[str] = []
        self._log_parent = {frame_name(c): (frame_name(p), bool(st)) for p, c, st in log_edges}
        self._held: deque[Scan] = deque()  # scans waiting for their static mounts
        self._awaiting: dict[str, tuple[int, str | None]] = {}
        self._unmounted = 0  # scans let go before their static mounts came

    # -- public streaming API -------------------------------------------------------------

    @property
    def pending(self) -> int:
        """Scans waiting for poses right now."""
        return len(self._pending)

    def feed(self, event: LogEvent) -> list[PosedScan]:
        """Take one event; return the scans that got their pose because of it (in order)."""
        stamp = event.stamp_ns
        if self._now is None or stamp > self._now:
            self._now = stamp
        if isinstance(event, Scan):
            self.scans += 1
            if self._held or (self.source != "inline" and self._missing_mount(event.frame_id)):
                self._held.append(event)
                return self._let_go(final=False)
            return self._scan(event)
        if self._held and isinstance(event, TransformStamped) and event.static:
            self.tf.add(event)
            out = self._let_go(final=False)
            return out + self._release(final=False) if self._pending else out
        if isinstance(event, TransformStamped):
            if self.source == "inline":
                return []  # inline poses use no TF
            version = self.tf.version
            self.tf.add(event)
            if not event.static and self.source == "tf":
                self._sample_arrived(event.stamp_ns)
                pending = self._pending
                if pending and stamp < pending[0].stamp_ns and self.tf.version == version:
                    # The first waiting scan waits for a sample at or after its stamp (or
                    # for the stream to move past it): an older one on a known edge
                    # changes nothing for it, and later scans wait behind it.
                    return []
        elif isinstance(event, PoseStamped):
            if self.source == "odom" and self._take_topic(event):
                transform = normalize(event.transform, event.where)
                self._series.add(event.stamp_ns, transform)
                self._child_frame = frame_name(event.child_frame)
                self.pose_frame = frame_name(event.frame_id)
                self._sample_arrived(event.stamp_ns)
        else:  # pragma: no cover - the LogEvent union is closed
            raise TypeError(f"not a log event: {event!r}")
        return self._release(final=False) if self._pending else []

    def finish(self) -> list[PosedScan]:
        """End of stream: decide every waiting scan; return those that got a pose.

        Raises:
            PoseError: scans came but not one of them could be given a pose (the message
                gives the reasons, with the first explanation of the commonest).
        """
        out = self._let_go(final=True)
        out += self._release(final=True)
        if self._unmounted:
            self.warnings.append(
                f"{self._unmounted} scans were placed before the static transforms above "
                "their frame arrived, without their mount (the log records /tf_static late)"
            )
            self._unmounted = 0
        if self._maybe_after:
            self._count_set_aside(AFTER, self._maybe_after, self._maybe_after_first)
            self._maybe_after, self._maybe_after_first = 0, None
        if self._maybe_before:
            self._count_set_aside(NO_POSE, self._maybe_before, self._maybe_before_first)
            self._maybe_before, self._maybe_before_first = 0, None
        if self.scans and not self.posed:
            raise PoseError(self._nothing_posed())
        return out

    def resolve(self, events: Iterable[LogEvent]) -> Iterator[PosedScan]:
        """Feed all events and finish, yielding the posed scans in scan order."""
        for event in events:
            yield from self.feed(event)
        yield from self.finish()

    def summary(self) -> str:
        """One line for the build summary: posed scans and the skip counts by reason."""
        parts = [f"{self.posed} of {self.scans} scans posed ({self.source})"]
        for reason, count in sorted(self.stats.items()):
            parts.append(f"{count} skipped: {_REASON_TEXT.get(reason, reason)}")
        return "; ".join(parts)

    # -- internals ----------------------------------------------------------------------

    def _missing_mount(self, frame_id: str) -> str | None:
        """The first static edge above ``frame_id`` that the index lists but TF lacks yet.

        Cached per frame and tree version: this runs for every scan.
        """
        cached = self._awaiting.get(frame_id)
        if cached is not None and cached[0] == self.tf.version:
            return cached[1]
        missing = None
        frame, seen = frame_name(frame_id), set()
        while frame in self._log_parent and frame not in seen:
            seen.add(frame)
            parent, static = self._log_parent[frame]
            if not static:
                break
            if not self.tf.is_static(frame) or self.tf.parent(frame) != parent:
                missing = f"{parent} -> {frame}"
                break
            frame = parent
        self._awaiting[frame_id] = (self.tf.version, missing)
        return missing

    def _let_go(self, final: bool) -> list[PosedScan]:
        """Pass on the held scans whose mounts are known (all of them when ``final``)."""
        out: list[PosedScan] = []
        held = self._held
        while held:
            scan = held[0]
            if self._missing_mount(scan.frame_id):
                if not final and len(held) <= self.max_pending:
                    break
                self._unmounted += 1
            held.popleft()
            out += self._scan(scan)
        return out

    def _small(self, a: Pose2D | Transform3D, b: Pose2D | Transform3D) -> bool:
        return self.gap_motion is not None and small_motion(a, b, self.gap_motion)

    def _take_topic(self, event: PoseStamped) -> bool:
        # ``--odom-topic odom`` names ``/odom``: the log's spelling is adopted, as for frames.
        if self.odom_topic is None or event.topic.lstrip("/") == self.odom_topic.lstrip("/"):
            self.odom_topic = event.topic
        return event.topic == self.odom_topic

    def _count(self, reason: str, n: int, message: str, order: int | None = None) -> None:
        """Count ``n`` scans skipped for ``reason``; ``message`` explains the first of them.

        ``order`` is that scan's place among the scans given up on, when it was set aside
        earlier (:meth:`_set_aside`); by default they fail now. Each reason keeps the
        explanation of its first scan in scan order, whenever its count comes.
        """
        if order is None:
            order = self._failed
            self._failed += n
        self.stats[reason] = self.stats.get(reason, 0) + n
        if message and (reason not in self.examples or order < self._example_order[reason]):
            self.examples[reason] = message
            self._example_order[reason] = order

    def _set_aside(self, scan: Scan, first: tuple[int, Scan] | None) -> tuple[int, Scan]:
        """Give up on a scan whose reason depends on what comes later; return the group's first."""
        self._failed += 1
        return first if first is not None else (self._failed - 1, scan)

    def _count_set_aside(self, reason: str, n: int, first: tuple[int, Scan] | None) -> None:
        """Count a group of set-aside scans now that their reason is known."""
        assert first is not None
        order, scan = first
        self._count(reason, n, self._explain(scan, reason), order)

    def _nothing_posed(self) -> str:
        reason = max(self.stats, key=lambda r: self.stats[r]) if self.stats else NO_POSE
        counts = ", ".join(f"{r} {c}" for r, c in sorted(self.stats.items()))
        detail = self.examples.get(reason, "")
        hint = {
            "odom": " (is --odom-topic right?)",
            "tf": " (is --fixed-frame right?)",
            "trajectory": " (do the trajectory's stamps cover the log's?)",
        }.get(self.source, "")
        first = "first" if len(self.stats) <= 1 else f"first {reason}"
        return (
            f"none of the {self.scans} scans could be given a pose from source "
            f"{self.source!r}{hint}: {counts}" + (f"; {first}: {detail}" if detail else "")
        )

    def _sample_arrived(self, stamp_ns: int) -> None:
        if self._maybe_before and self.source == "odom":
            self._count_set_aside(BEFORE, self._maybe_before, self._maybe_before_first)
            self._maybe_before, self._maybe_before_first = 0, None
        if self._maybe_after and stamp_ns > self._maybe_after_stamp:
            self._count_set_aside(GAP, self._maybe_after, self._maybe_after_first)
            self._maybe_after, self._maybe_after_first = 0, None

    def _scan(self, scan: Scan) -> list[PosedScan]:
        source = self.source
        if source == "inline":
            if scan.pose is None:
                self._count(NO_POSE, 1, f"{scan.where or 'scan'}: the scan carries no pose")
                return []
            return [self._posed(scan, scan.pose, self.sensor_offset or IDENTITY_POSE, False)]
        if source == "fixed":
            assert self.fixed_pose is not None
            mount, mirrored = self._mount(scan.frame_id)
            return [self._posed(scan, self.fixed_pose, mount, mirrored)]
        if source == "trajectory":
            return self._from_trajectory(scan)
        self._pending.append(scan)
        self.max_pending_seen = max(self.max_pending_seen, len(self._pending))
        return self._release(final=False)

    def _from_trajectory(self, scan: Scan) -> list[PosedScan]:
        series, stamp = self._series, scan.stamp_ns
        while self._trajectory is not None and (series.newest is None or series.newest < stamp):
            try:
                sample_stamp, value = next(self._trajectory)
            except StopIteration:
                self._trajectory = None
                break
            if isinstance(value, Transform3D):
                value = normalize(value, f"trajectory sample at {sample_stamp} ns")
            elif not isinstance(value, Pose2D):
                raise TypeError(f"trajectory sample is neither Pose2D nor Transform3D: {value!r}")
            series.add(int(sample_stamp), value)
        state = series.status(stamp, self.max_gap_ns, self._trajectory is None, self._small)
        series.prune(stamp - self.window_ns)
        if state != READY:
            self._count(state, 1, self._explain(scan, state))
            return []
        base = _series_pose(series, stamp)
        mount, mirrored = self._mount(scan.frame_id)
        return [self._posed(scan, base, mount, mirrored)]

    def _release(self, final: bool) -> list[PosedScan]:
        out: list[PosedScan] = []
        pending = self._pending
        while pending:
            scan = pending[0]
            state = self._state(scan, final=final)
            if state == WAIT:
                assert self._now is not None
                forced = len(pending) > self.max_pending or self._now > scan.stamp_ns + self.wait_ns
                if not forced:
                    break
                state = self._state(scan, final=True)
                if state in (AFTER, NO_POSE):
                    pending.popleft()
                    if state == AFTER:
                        self._maybe_after += 1
                        self._maybe_after_stamp = max(self._maybe_after_stamp, scan.stamp_ns)
                        self._maybe_after_first = self._set_aside(scan, self._maybe_after_first)
                    else:
                        self._maybe_before += 1
                        self._maybe_before_first = self._set_aside(
                            scan, self._maybe_before_first
                        )
                    continue
            pending.popleft()
            if state == READY:
                try:
                    out.append(self._resolve(scan))
                except TfLookupError as err:  # a race the status check did not foresee
                    self._count(err.reason, 1, str(err))
            else:
                self._count(state, 1, self._explain(scan, state))
        if self.source == "odom" and self._now is not None:
            horizon = pending[0].stamp_ns if pending else self._now
            self._series.prune(min(horizon, self._now) - self.window_ns)
        return out

    def _fixed(self) -> str | None:
        if self.fixed_frame is None:
            self.fixed_frame = choose_fixed_frame(self.tf.frames())
        return self.fixed_frame

    def _tf_base(self, frame: str) -> str:
        """The robot base of a scan frame: the user's, or the top of its static mounts.

        When the fixed frame itself sits above the scan frame on static edges (a scanner
        standing still), the base is the fixed frame: the whole chain is the mount.
        """
        if self.base_frame is not None:
            self._check_base(frame)
            return self.base_frame
        fixed = self._fixed()
        if fixed is not None and self.tf.static_chain(fixed, frame) is not None:
            return fixed
        return self.tf.static_root(frame, stop=fixed)

    def _check_base(self, frame: str) -> None:
        """Refuse a ``base_frame`` that static transforms do not join to the scan frame."""
        assert self.base_frame is not None
        base = self.base_frame
        if self.tf.static_chain(base, frame) is not None:
            return
        mounts, top = [], frame_name(frame)
        while self.tf.is_static(top):
            top = self.tf.parent(top) or ""
            if not top or top in mounts:
                break
            mounts.append(top)
        above = (f"the scan frame is mounted statically on {', '.join(mounts)}" if mounts
                 else "the scan frame has no static mount")
        parent, static = self._log_parent.get(base, (self.tf.parent(base), self.tf.is_static(base)))
        if parent is None and not self.tf.has_frame(base):
            why = f"the log has no TF frame {base!r}"
        elif parent is not None and not static:
            why = (f"{base!r} is joined to {parent!r} by /tf, which changes over time, not to "
                   f"the scan frame {frame_name(frame)!r} by static transforms")
        else:
            why = (f"{base!r} is not joined to the scan frame {frame_name(frame)!r} by static "
                   "transforms")
        raise PoseError(f"--base-frame {base} cannot be the robot base: {why}; {above}")

    def _state(self, scan: Scan, final: bool) -> str:
        if self.source == "odom":
            return self._series.status(scan.stamp_ns, self.max_gap_ns, final, self._small)
        route = self._tf_route(scan.frame_id)
        if route is None:
            return NO_TRANSFORM if final else WAIT
        gap = self.max_gap_ns
        first = route.to_base.status(scan.stamp_ns, gap, final)
        if first not in (READY, WAIT):
            return first
        second = route.to_frame.status(scan.stamp_ns, gap, final)
        if second != READY:
            return second
        return first

    def _tf_route(self, frame_id: str) -> _TfRoute | None:
        """The TF paths fixed frame -> base -> scan frame (None: not connected yet).

        Cached per frame name and tree version: this runs for every scan and TF sample.
        """
        cached = self._routes.get(frame_id)
        if cached is not None and cached[0] == self.tf.version:
            return cached[1]
        fixed = self._fixed()
        frame = frame_name(frame_id)
        route = None
        if fixed is not None and frame and self.tf.connected(fixed, frame):
            base = self._tf_base(frame)
            to_frame = self.tf.plan(base, frame)
            # A static mount is the same at every stamp: posed once per tree version.
            mount = None if to_frame.dynamic else to_planar(to_frame.lookup(0, self.max_gap_ns))
            route = _TfRoute(self.tf.plan(fixed, base), to_frame, mount)
        self._routes[frame_id] = (self.tf.version, route)
        return route

    def _explain(self, scan: Scan, state: str) -> str:
        where = scan.where or f"scan at {scan.stamp_ns / 1e9:.6f} s"
        if self.source == "tf":
            fixed = self._fixed()
            frame = frame_name(scan.frame_id)
            if fixed is None:
                return f"{where}: {_no_fixed_frame(self.tf, frame)}"
            if not frame:
                return f"{where}: the scan names no frame to look up in TF"
            try:
                self.tf.chain(fixed, frame)
                base = self._tf_base(frame)
                self.tf.lookup(fixed, base, scan.stamp_ns)
                self.tf.lookup(base, frame, scan.stamp_ns)
            except TfLookupError as err:
                return f"{where}: {err}"
        series = self._series
        stamp = f"{where}: stamp {scan.stamp_ns / 1e9:.6f} s"
        if series.oldest is None or series.newest is None:
            if state == NO_POSE:
                return f"{stamp}: no pose sample came"
            return f"{stamp} is {_REASON_TEXT[state]}"
        span = f" (samples kept: {series.oldest / 1e9:.6f} .. {series.newest / 1e9:.6f} s)"
        return f"{stamp} is {_REASON_TEXT[state]}{span}"

    def _mount(self, scan_frame: str) -> tuple[Pose2D, bool]:
        if self.sensor_offset is not None:
            return self.sensor_offset, False
        frame = frame_name(scan_frame)
        if self.base_frame is not None and frame and self.tf.has_frame(frame):
            self._check_base(frame)
        hint = self.base_frame or self._child_frame
        key = (frame, hint, self.tf.version)
        cached = self._mount_cache.get(key)
        if cached is not None:
            return cached
        result: tuple[Pose2D, bool] = (IDENTITY_POSE, False)
        if frame and self.tf.has_frame(frame):
            mount = self.tf.static_chain(hint, frame) if hint else None
            if mount is None:
                root = self.tf.static_root(frame)
                if root != frame:
                    mount = self.tf.static_chain(root, frame)
            if mount is not None:
                result = to_planar(mount)
        self._mount_cache = {key: result}
        return result

    def _resolve(self, scan: Scan) -> PosedScan:
        if self.source == "odom":
            base = _series_pose(self._series, scan.stamp_ns)
            mount, mirrored = self._mount(scan.frame_id)
            return self._posed(scan, base, mount, mirrored)
        route = self._tf_route(scan.frame_id)
        assert route is not None
        base = to_planar(route.to_base.lookup(scan.stamp_ns, self.max_gap_ns))[0]
        mount, mirrored = route.mount or to_planar(
            route.to_frame.lookup(scan.stamp_ns, self.max_gap_ns)
        )
        return self._posed(scan, base, mount, mirrored)

    def _posed(self, scan: Scan, base: Pose2D, mount: Pose2D, mirrored: bool) -> PosedScan:
        sensor = base if mount == IDENTITY_POSE else base.compose(mount)
        angles = np.negative(scan.angles) if mirrored else scan.angles
        self.posed += 1
        return PosedScan(
            stamp_ns=scan.stamp_ns,
            sensor_pose=sensor,
            base_pose=base,
            angles=angles,
            ranges=scan.ranges,
            range_min=scan.range_min,
            range_max=scan.range_max,
            topic=scan.topic,
            where=scan.where,
        )

