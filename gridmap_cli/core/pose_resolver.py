"""Give every scan a pose: a reader's :data:`LogEvent` stream in, :class:`PosedScan` out.

The pose sources (inline, TF, odometry, a trajectory, one fixed pose), where the laser's
mount comes from, interpolation and the reasons a scan is skipped are described in
``docs/poses.md``. :func:`choose_pose_source` picks a log's default source;
:class:`PoseResolver` is the interface of every source and what they share (the stream,
the counts and their explanations, the laser's mount from static TF, the wait for late
static transforms). Each source is one small class in :mod:`gridmap_cli.core.pose_sources`,
made by :func:`~gridmap_cli.core.pose_sources.pose_resolver`.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterable, Iterator, Sequence
from typing import ClassVar, TypedDict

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
    STALE,
    TfBuffer,
    TfLookupError,
    TimeSeries,
    frame_name,
    small_motion,
)
from gridmap_cli.core.transform3d import (
    from_planar,
    interpolate,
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
    "ResolverLimits",
    "ResolverOptions",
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


def no_fixed_frame_reason(tree: TfBuffer, frame: str) -> str:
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
        tf_reason = no_fixed_frame_reason(tree, scan_frame)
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


def series_pose(series: TimeSeries[Pose2D | Transform3D], stamp_ns: int) -> Pose2D:
    a, b, fraction = series.bracket(stamp_ns)
    if fraction == 0.0:
        return a if isinstance(a, Pose2D) else to_planar(a)[0]
    if isinstance(a, Pose2D) and isinstance(b, Pose2D):
        return interpolate_pose2d(a, b, fraction)
    return to_planar(interpolate(_as_transform(a), _as_transform(b), fraction))[0]


def check_finite_pose(name: str, pose: Pose2D | None) -> None:
    """Refuse a pose (a fixed pose, a sensor offset) with non-finite values."""
    if pose is not None and not all(math.isfinite(v) for v in (pose.x, pose.y, pose.yaw)):
        raise ParameterError(f"the {name} {pose} has non-finite values")


def where_of(scan: Scan) -> str:
    """Where a scan is, for messages: its record, else its stamp."""
    return scan.where or f"scan at {scan.stamp_ns / 1e9:.6f} s"


class ResolverLimits(TypedDict, total=False):
    """The limits every pose source shares (keyword options of :class:`PoseResolver`)."""

    gap_motion: tuple[float, float] | None
    wait_ns: int
    max_pending: int
    window_ns: int
    log_edges: Iterable[tuple[str, str, bool]]


class ResolverOptions(ResolverLimits, total=False):
    """Every keyword option of :class:`PoseResolver`, as the pose sources pass them on."""

    base_frame: str | None
    sensor_offset: Pose2D | None
    max_gap_ns: int


class PoseResolver:
    """Streaming pose resolution: the one interface of the five pose sources.

    :meth:`resolve` turns an event stream into posed scans (or call :meth:`feed` per event
    and :meth:`finish` at the end); :attr:`skipped` counts the scans skipped, by reason,
    :attr:`warnings` says what the caller should know. Sources and skip reasons:
    ``docs/poses.md``; :func:`~gridmap_cli.core.pose_sources.pose_resolver` makes the
    resolver of a source (:mod:`gridmap_cli.core.pose_sources`: one small class each).

    What every source shares lives here: the stream and its clock, the counts and their
    first explanations, the TF tree of the log (its static transforms give the laser's
    mount), and the wait for static mounts: a scan whose frame hangs below static edges
    that the log's index lists (``log_edges``) but that have not arrived yet waits for them
    (``/tf_static`` may come after the first scans), at most ``max_pending`` scans. A source
    says how a scan gets its pose (:meth:`_scan`) and what it takes from transforms and
    pose samples (:meth:`_transform`, :meth:`_pose_sample`).

    Args:
        base_frame: the robot base frame (None: auto), for the sources that use TF mounts.
        sensor_offset: the laser's mount on the robot, for the sources whose poses do not
            include it (None: from TF).
        max_gap_ns: longest interval between two samples to interpolate across.
        gap_motion: ``(metres, radians)``: a longer gap is still bridged when the pose
            moved less than this across it (None: never).
        wait_ns: how far the stream may pass a waiting scan before it is decided.
        max_pending: most scans held while waiting.
        window_ns: how long pose and TF samples are kept behind the newest.
        log_edges: ``(parent, child, static)`` of the TF edges the log's index lists.

    Raises:
        ParameterError: impossible limits or a non-finite sensor offset.
    """

    #: The source's name (one of :data:`SOURCES`).
    source: ClassVar[str] = ""
    #: Whether scans wait for the static mounts the index lists (not for inline poses).
    waits_for_mounts: ClassVar[bool] = True
    #: What to check when no scan got a pose, for the error message.
    hint: ClassVar[str] = ""

    def __init__(
        self,
        *,
        base_frame: str | None = None,
        sensor_offset: Pose2D | None = None,
        max_gap_ns: int = DEFAULT_MAX_GAP_NS,
        gap_motion: tuple[float, float] | None = DEFAULT_GAP_MOTION,
        wait_ns: int = DEFAULT_WAIT_NS,
        max_pending: int = DEFAULT_MAX_PENDING,
        window_ns: int = DEFAULT_WINDOW_NS,
        log_edges: Iterable[tuple[str, str, bool]] = (),
    ) -> None:
        if max_gap_ns < 0 or wait_ns < 0 or max_pending < 1:
            raise ParameterError("max_gap_ns and wait_ns must be >= 0, max_pending >= 1")
        if window_ns <= wait_ns:
            raise ParameterError("window_ns must be longer than wait_ns")
        check_finite_pose("sensor offset", sensor_offset)
        self.base_frame = frame_name(base_frame) if base_frame else None
        self.sensor_offset = sensor_offset
        self.max_gap_ns = max_gap_ns
        self.wait_ns = wait_ns
        self.max_pending = max_pending
        self.window_ns = window_ns
        self.gap_motion = gap_motion
        self.tf = TfBuffer(window_ns=window_ns, max_gap_ns=max_gap_ns, gap_motion=gap_motion)
        self.skipped: dict[str, int] = {}
        self.examples: dict[str, str] = {}  # reason -> the first scan's explanation
        self._example_order: dict[str, int] = {}  # reason -> its example's place in _failed
        self._failed = 0  # scans given up on so far (in scan order, set-aside ones included)
        self.posed = 0
        self.scans = 0
        self.warnings: list[str] = []
        # pose samples (odometry, a trajectory), kept for interpolation; TF keeps its own
        self._series: TimeSeries[Pose2D | Transform3D] = TimeSeries()
        self._child_frame = ""  # the robot base the pose samples name, a mount hint
        self._now: int | None = None
        self._mount_cache: dict[tuple[str, str, int], tuple[Pose2D, bool]] = {}
        self._log_parent = {frame_name(c): (frame_name(p), bool(st)) for p, c, st in log_edges}
        self._held: deque[Scan] = deque()  # scans waiting for their static mounts
        self._awaiting: dict[str, tuple[int, str | None]] = {}
        self._unmounted = 0  # scans let go before their static mounts came

    # -- public streaming API -------------------------------------------------------------

    @property
    def pending(self) -> int:
        """Scans waiting for poses right now (only the sources that wait hold any)."""
        return 0

    def feed(self, event: LogEvent) -> list[PosedScan]:
        """Take one event; return the scans that got their pose because of it (in order)."""
        stamp = event.stamp_ns
        if self._now is None or stamp > self._now:
            self._now = stamp
        if isinstance(event, Scan):
            self.scans += 1
            if self._held or (self.waits_for_mounts and self._missing_mount(event.frame_id)):
                self._held.append(event)
                return self._let_go(final=False)
            return self._scan(event)
        if self._held and isinstance(event, TransformStamped) and event.static:
            self.tf.add(event)
            out = self._let_go(final=False)
            return out + self._release(final=False) if self.pending else out
        if isinstance(event, TransformStamped):
            if not self._transform(event):
                return []
        elif isinstance(event, PoseStamped):
            self._pose_sample(event)
        else:  # pragma: no cover - the LogEvent union is closed
            raise TypeError(f"not a log event: {event!r}")
        return self._release(final=False) if self.pending else []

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
        self._count_undecided()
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
        for reason, count in sorted(self.skipped.items()):
            parts.append(f"{count} skipped: {_REASON_TEXT.get(reason, reason)}")
        return "; ".join(parts)

    # -- what a source defines ---------------------------------------------------------

    def _scan(self, scan: Scan) -> list[PosedScan]:
        """Pose one scan whose mounts are known; return the scans posed now."""
        raise NotImplementedError

    def _transform(self, event: TransformStamped) -> bool:
        """Take a TF message; False when it cannot decide any waiting scan."""
        self.tf.add(event)
        return True

    def _pose_sample(self, event: PoseStamped) -> None:
        """Take an odometry or pose sample (only the odometry source uses them)."""

    def _release(self, final: bool) -> list[PosedScan]:
        """Decide the scans waiting for pose samples (all of them when ``final``)."""
        return []

    def _count_undecided(self) -> None:
        """At the end of the stream: count the scans set aside until it was known why."""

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

    def _count(self, reason: str, n: int, message: str, order: int | None = None) -> None:
        """Count ``n`` scans skipped for ``reason``; ``message`` explains the first of them.

        ``order`` is that scan's place among the scans given up on, when it was set aside
        earlier (:meth:`_set_aside`); by default they fail now. Each reason keeps the
        explanation of its first scan in scan order, whenever its count comes.
        """
        if order is None:
            order = self._failed
            self._failed += n
        self.skipped[reason] = self.skipped.get(reason, 0) + n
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
        reason = max(self.skipped, key=lambda r: self.skipped[r]) if self.skipped else NO_POSE
        counts = ", ".join(f"{r} {c}" for r, c in sorted(self.skipped.items()))
        detail = self.examples.get(reason, "")
        hint = f" ({self.hint})" if self.hint else ""
        first = "first" if len(self.skipped) <= 1 else f"first {reason}"
        return (
            f"none of the {self.scans} scans could be given a pose from source "
            f"{self.source!r}{hint}: {counts}" + (f"; {first}: {detail}" if detail else "")
        )

    def _explain(self, scan: Scan, state: str) -> str:
        """Why ``scan`` got no pose, for messages: its stamp against the samples kept."""
        stamp = f"{where_of(scan)}: stamp {scan.stamp_ns / 1e9:.6f} s"
        series = self._series
        if series.oldest is None or series.newest is None:
            if state == NO_POSE:
                return f"{stamp}: no pose sample came"
            return f"{stamp} is {_REASON_TEXT[state]}"
        span = f" (samples kept: {series.oldest / 1e9:.6f} .. {series.newest / 1e9:.6f} s)"
        return f"{stamp} is {_REASON_TEXT[state]}{span}"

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

    def _posed(self, scan: Scan, base: Pose2D, mount: Pose2D, mirrored: bool) -> PosedScan:
        sensor = base if mount == IDENTITY_POSE else base.compose(mount)
        self.posed += 1
        return PosedScan(scan, sensor, base, mirrored)
