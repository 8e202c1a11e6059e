"""The five pose sources, one small class each behind :class:`PoseResolver`'s interface.

:func:`pose_resolver` makes the resolver of a source by name. Inline poses
(:class:`InlinePoses`) and one fixed pose (:class:`FixedPose`) pose each scan at once; a
trajectory (:class:`TrajectoryPoses`) is read alongside the scans; odometry
(:class:`OdomPoses`) and TF (:class:`TfPoses`) hold scans until the samples around their
stamps have come (:class:`WaitingPoses`). What they share (the stream, the counts, the
mounts from static TF): :class:`~gridmap_cli.core.pose_resolver.PoseResolver`.
"""

from __future__ import annotations

from bisect import bisect_left
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from typing import TYPE_CHECKING, NamedTuple

from gridmap_cli.core.pose_resolver import (
    DEFAULT_MAX_GAP_NS,
    SOURCES,
    PoseResolver,
    ResolverLimits,
    ResolverOptions,
    TrajectorySample,
    check_finite_pose,
    choose_fixed_frame,
    no_fixed_frame_reason,
    series_pose,
    where_of,
)
from gridmap_cli.core.records import (
    IDENTITY_POSE,
    LogEvent,
    Pose2D,
    PosedScan,
    PoseStamped,
    Scan,
    Transform3D,
    TransformStamped,
)
from gridmap_cli.core.tf_buffer import (
    AFTER,
    BEFORE,
    GAP,
    NO_POSE,
    NO_TRANSFORM,
    READY,
    WAIT,
    ChainEdge,
    ChainPlan,
    TfLookupError,
    TimeSeries,
    frame_name,
)
from gridmap_cli.core.transform3d import compose, interpolate, normalize, to_planar
from gridmap_cli.errors import ParameterError

if TYPE_CHECKING:
    from typing_extensions import Unpack

__all__ = [
    "FixedPose",
    "InlinePoses",
    "OdomPoses",
    "TfPoses",
    "TrajectoryPoses",
    "WaitingPoses",
    "pose_resolver",
]


def pose_resolver(
    source: str,
    *,
    fixed_frame: str | None = None,
    base_frame: str | None = None,
    odom_topic: str | None = None,
    trajectory: Iterable[TrajectorySample] | None = None,
    fixed_pose: Pose2D | None = None,
    sensor_offset: Pose2D | None = None,
    max_gap_ns: int = DEFAULT_MAX_GAP_NS,
    **common: Unpack[ResolverLimits],
) -> PoseResolver:
    """The resolver of ``source``, given what that source needs (the rest is ignored).

    Args:
        source: one of :data:`~gridmap_cli.core.pose_resolver.SOURCES`.
        fixed_frame: ``tf``: the map frame (None: ``map``, else ``odom``).
        base_frame: ``tf``/``odom``/``trajectory``/``fixed``: the robot base frame (None:
            auto).
        odom_topic: ``odom``: the topic of the pose samples (None: the first one seen).
        trajectory: ``trajectory``: time-sorted ``(stamp_ns, Pose2D | Transform3D)``.
        fixed_pose: ``fixed``: the base pose of every scan.
        sensor_offset: the laser's mount on the robot, for the sources whose poses do not
            include it (not allowed with ``tf``).
        max_gap_ns: longest interval between two samples to interpolate across.
        **common: the other limits every source shares (``gap_motion``, ``wait_ns``,
            ``max_pending``, ``window_ns``, ``log_edges``: see
            :class:`~gridmap_cli.core.pose_resolver.PoseResolver`).

    Raises:
        ParameterError: an unknown source, or a source without what it needs.
    """
    if source not in SOURCES:
        raise ParameterError(f"unknown pose source {source!r}; known sources: {', '.join(SOURCES)}")
    options: ResolverOptions = {
        "base_frame": base_frame, "sensor_offset": sensor_offset, "max_gap_ns": max_gap_ns,
        **common,
    }
    if source == "inline":
        return InlinePoses(**options)
    if source == "fixed":
        return FixedPose(fixed_pose, **options)
    if source == "trajectory":
        return TrajectoryPoses(trajectory, **options)
    if source == "odom":
        return OdomPoses(odom_topic, **options)
    if sensor_offset is not None:
        raise ParameterError(
            "a sensor offset cannot be combined with TF poses: the mount comes from TF"
        )
    return TfPoses(fixed_frame, **options)


class InlinePoses(PoseResolver):
    """Each scan carries its frame's pose (CSV, JSON, CARMEN): the sensor offset mounts it."""

    source = "inline"
    waits_for_mounts = False

    def _scan(self, scan: Scan) -> list[PosedScan]:
        if scan.pose is None:
            self._count(NO_POSE, 1, f"{scan.where or 'scan'}: the scan carries no pose")
            return []
        return [self._posed(scan, scan.pose, self.sensor_offset or IDENTITY_POSE, False)]

    def _transform(self, event: TransformStamped) -> bool:
        return False  # inline poses use no TF


class FixedPose(PoseResolver):
    """One base pose for every scan (a scanner on a tripod); the mount from TF or the offset."""

    source = "fixed"

    def __init__(self, fixed_pose: Pose2D | None, **options: Unpack[ResolverOptions]) -> None:
        if fixed_pose is None:
            raise ParameterError("pose source 'fixed' needs a pose (--pose x,y,yaw)")
        check_finite_pose("fixed pose", fixed_pose)
        super().__init__(**options)
        self.fixed_pose = fixed_pose

    def _scan(self, scan: Scan) -> list[PosedScan]:
        mount, mirrored = self._mount(scan.frame_id)
        return [self._posed(scan, self.fixed_pose, mount, mirrored)]


class TrajectoryPoses(PoseResolver):
    """Base poses interpolated in a trajectory (a file, or a corrected one), read alongside."""

    source = "trajectory"
    hint = "do the trajectory's stamps cover the log's?"

    def __init__(
        self, trajectory: Iterable[TrajectorySample] | None, **options: Unpack[ResolverOptions]
    ) -> None:
        if trajectory is None:
            raise ParameterError("pose source 'trajectory' needs a trajectory (--trajectory)")
        super().__init__(**options)
        self._trajectory: Iterator[TrajectorySample] | None = iter(trajectory)

    def _scan(self, scan: Scan) -> list[PosedScan]:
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
        base = series_pose(series, stamp)
        mount, mirrored = self._mount(scan.frame_id)
        return [self._posed(scan, base, mount, mirrored)]


class WaitingPoses(PoseResolver):
    """A source whose samples may come after a scan: scans wait (odometry, TF).

    A scan waits until the samples around its stamp have come, the stream has run
    ``wait_ns`` past it, or ``max_pending`` scans wait. A scan decided early past the
    newest sample (or before the first) is set aside: whether it was in a gap or after the
    end (before the first sample or without any) is known only later.
    """

    def __init__(self, **options: Unpack[ResolverOptions]) -> None:
        super().__init__(**options)
        self._pending: deque[Scan] = deque()
        self.max_pending_seen = 0
        self._maybe_after = 0  # forced scans past the newest sample: gap, or after the end
        self._maybe_after_stamp = 0
        self._maybe_after_first: tuple[int, Scan] | None = None  # (place in _failed, scan)
        self._maybe_before = 0  # forced scans while no sample had come yet
        self._maybe_before_first: tuple[int, Scan] | None = None

    @property
    def pending(self) -> int:
        """Scans waiting for poses right now."""
        return len(self._pending)

    def _scan(self, scan: Scan) -> list[PosedScan]:
        self._pending.append(scan)
        self.max_pending_seen = max(self.max_pending_seen, len(self._pending))
        return self._release(final=False)

    def _state(self, scan: Scan, final: bool) -> str:
        """``READY``, ``WAIT`` or why the scan cannot be posed."""
        raise NotImplementedError

    def _resolve(self, scan: Scan) -> PosedScan:
        """Pose a scan whose state is ``READY``."""
        raise NotImplementedError

    def _released(self) -> None:
        """After a release: drop the samples no waiting scan needs."""

    def _release(self, final: bool) -> list[PosedScan]:
        """Decide waiting scans in order; a scan waits while its state is ``WAIT``."""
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
        self._released()
        return out

    def _sample_arrived(self, stamp_ns: int) -> None:
        """A pose sample came: scans set aside past the newest one were in a gap."""
        if self._maybe_after and stamp_ns > self._maybe_after_stamp:
            self._count_set_aside(GAP, self._maybe_after, self._maybe_after_first)
            self._maybe_after, self._maybe_after_first = 0, None

    def _count_undecided(self) -> None:
        if self._maybe_after:
            self._count_set_aside(AFTER, self._maybe_after, self._maybe_after_first)
            self._maybe_after, self._maybe_after_first = 0, None
        if self._maybe_before:
            self._count_set_aside(NO_POSE, self._maybe_before, self._maybe_before_first)
            self._maybe_before, self._maybe_before_first = 0, None


class OdomPoses(WaitingPoses):
    """Base poses interpolated in odometry or pose samples of one topic; mounts from TF."""

    source = "odom"
    hint = "is --odom-topic right?"

    def __init__(self, odom_topic: str | None = None, **options: Unpack[ResolverOptions]) -> None:
        super().__init__(**options)
        self.odom_topic = odom_topic
        self.pose_frame = ""  # the samples' frame

    def _pose_sample(self, event: PoseStamped) -> None:
        if self._take_topic(event):
            transform = normalize(event.transform, event.where)
            self._series.add(event.stamp_ns, transform)
            self._child_frame = frame_name(event.child_frame)
            self.pose_frame = frame_name(event.frame_id)
            self._sample_arrived(event.stamp_ns)

    def _sample_arrived(self, stamp_ns: int) -> None:
        """A sample came: scans set aside before any were before the first sample."""
        if self._maybe_before:
            self._count_set_aside(BEFORE, self._maybe_before, self._maybe_before_first)
            self._maybe_before, self._maybe_before_first = 0, None
        super()._sample_arrived(stamp_ns)

    def _take_topic(self, event: PoseStamped) -> bool:
        # ``--odom-topic odom`` names ``/odom``: the log's spelling is adopted, as for frames.
        if self.odom_topic is None or event.topic.lstrip("/") == self.odom_topic.lstrip("/"):
            self.odom_topic = event.topic
        return event.topic == self.odom_topic

    def _state(self, scan: Scan, final: bool) -> str:
        return self._series.status(scan.stamp_ns, self.max_gap_ns, final, self._small)

    def _resolve(self, scan: Scan) -> PosedScan:
        base = series_pose(self._series, scan.stamp_ns)
        mount, mirrored = self._mount(scan.frame_id)
        return self._posed(scan, base, mount, mirrored)

    def _released(self) -> None:
        if self._now is not None:
            pending = self._pending
            horizon = pending[0].stamp_ns if pending else self._now
            self._series.prune(min(horizon, self._now) - self.window_ns)


def _usual_base(
    edges: list[ChainEdge], stamp: int, gap: int, small: Callable[[Transform3D, Transform3D], bool]
) -> Transform3D | tuple[TimeSeries[Transform3D], ...] | None:
    """The pose a chain's edges give at ``stamp`` when every dynamic edge is READY there.

    ``edges`` bottom to top as :attr:`ChainPlan.up` holds them. When some edges have no
    sample at or after ``stamp`` yet and the others are READY with samples no further
    apart than ``gap``: those edges' series (the scan waits for them); None for anything
    else (before the samples, a gap longer than ``gap`` that ``small`` does not bridge,
    waiting with a bridged gap: the general path decides). READY is what
    :meth:`TimeSeries.status` says (a longer gap bridged when ``small`` says the motion
    across it is small), the pose what :meth:`ChainPlan.lookup` gives: the same search,
    test, interpolation and composition, in one pass over the edges (once an edge waits,
    the rest are only checked).
    """
    waits: tuple[TimeSeries[Transform3D], ...] = ()
    bridged = False
    result: Transform3D | None = None
    for _child, static, series in edges:  # ChainPlan._compose and _edge, READY
        if series is None:
            assert static is not None
            edge = static
        else:
            stamps = series._stamps
            if not stamps or stamp < stamps[0]:
                return None
            if stamp > stamps[-1]:
                waits += (series,)
                continue
            i = bisect_left(stamps, stamp)
            if stamps[i] == stamp:
                edge = series._values[i]
            else:
                t0, t1 = stamps[i - 1], stamps[i]
                values = series._values
                if t1 - t0 > gap:
                    if not small(values[i - 1], values[i]):
                        return None
                    bridged = True
                if waits:
                    continue
                edge = interpolate(values[i - 1], values[i], (stamp - t0) / (t1 - t0))
        if not waits:
            result = edge if result is None else compose(edge, result)
    if waits:
        # TfPoses._decides holds that a waiting scan's other edges stay READY whatever
        # their samples' values: not so across a bridged gap
        return None if bridged else waits
    return result


class _TfRoute(NamedTuple):
    """How a scan frame is posed from TF: the two paths, and the mount when static."""

    to_base: ChainPlan  # fixed frame -> robot base
    to_frame: ChainPlan  # robot base -> scan frame
    mount: tuple[Pose2D, bool] | None  # planar (mount, mirrored) of a static to_frame
    mounted: bool  # that mount is not the identity: PoseResolver._posed composes it
    usual: bool  # a static mount, dynamic edges only above the base (TfPoses._release)


class TfPoses(WaitingPoses):
    """Poses from the TF tree: fixed frame -> robot base -> scan frame, at each scan's stamp."""

    source = "tf"
    hint = "is --fixed-frame right?"

    def __init__(self, fixed_frame: str | None = None, **options: Unpack[ResolverOptions]) -> None:
        super().__init__(**options)
        self.fixed_frame = frame_name(fixed_frame) if fixed_frame else None
        self._routes: dict[str, tuple[int, _TfRoute | None]] = {}
        # the edges the first waiting scan waits for, as the last release found (or none)
        self._waits_for: tuple[TimeSeries[Transform3D], ...] = ()

    def resolve(self, events: Iterable[LogEvent]) -> Iterator[PosedScan]:
        """:meth:`PoseResolver.resolve`, the two commonest events handled in the loop itself.

        A sample on a dynamic edge met before, at the same tree version (two thirds of a
        robot's events), goes straight to its series (:meth:`TfBuffer.add`'s own fast
        path, which changes no version) and to the release only when it can decide the
        first waiting scan (:meth:`_decides`); a scan whose static mounts are known goes
        to the queue and the release. The others go to :meth:`feed`, which gives the same
        for these two (the tests hold the two paths equal).
        """
        tf, feed, decides, release = self.tf, self.feed, self._decides, self._release
        edge_series, add_sample = tf._edge_series, tf._add_sample
        awaiting, pending = self._awaiting, self._pending
        for event in events:
            if type(event) is TransformStamped and not event.static:
                known = edge_series.get((event.parent, event.child))
                if known is not None and known[0] == tf.version:
                    stamp = event.stamp_ns
                    if self._now is None or stamp > self._now:
                        self._now = stamp
                    add_sample(event, known[1])
                    if self._maybe_after:
                        self._sample_arrived(stamp)
                    if decides(stamp, known[1]):
                        yield from release(final=False)
                    continue
            elif type(event) is Scan and not self._held:
                # PoseResolver.feed and WaitingPoses._scan for a scan whose mounts are known
                if self.waits_for_mounts:
                    cached = awaiting.get(event.frame_id)
                    missing = (cached[1] if cached is not None and cached[0] == tf.version
                               else self._missing_mount(event.frame_id))
                    if missing:
                        yield from feed(event)
                        continue
                stamp = event.stamp_ns
                if self._now is None or stamp > self._now:
                    self._now = stamp
                self.scans += 1
                pending.append(event)
                if len(pending) > self.max_pending_seen:
                    self.max_pending_seen = len(pending)
                posed = release(final=False)
                if posed:
                    yield from posed
                continue
            posed = feed(event)
            if posed:
                yield from posed
        yield from self.finish()

    def _decides(self, stamp: int, series: TimeSeries[Transform3D]) -> bool:
        """Whether a sample at ``stamp`` on a known edge's ``series`` can decide a waiting scan.

        Not when nothing waits, or the sample is older than the first waiting scan (which
        waits for a sample at or after its stamp, or for the stream to move past it; later
        scans wait behind it). Nor when the first waiting scan is a usual one waiting for
        other edges' samples (:attr:`_waits_for`, the batch release's last word, kept until
        the next release) and the stream has not moved ``wait_ns`` past it: its other
        edges were READY with a short gap, and a sample on one of them, at or after its
        stamp, leaves them so (it comes after the bracket, or inside it, or replaces one
        of its samples, whose values the short gap's READY does not look at), so the
        release would find it waiting for the same edges. The queue's length is what the
        release found, not over ``max_pending``.
        """
        pending = self._pending
        if not pending or stamp < pending[0].stamp_ns:
            return False
        waits = self._waits_for
        if not waits or series in waits:
            return True
        assert self._now is not None
        return self._now > pending[0].stamp_ns + self.wait_ns

    def _transform(self, event: TransformStamped) -> bool:
        version = self.tf.version
        self.tf.add(event)
        if not event.static:
            if self._maybe_after:  # all _sample_arrived does for TF (a call per sample)
                self._sample_arrived(event.stamp_ns)
            pending = self._pending
            if pending and event.stamp_ns < pending[0].stamp_ns and self.tf.version == version:
                # The first waiting scan waits for a sample at or after its stamp (or for
                # the stream to move past it): an older one on a known edge changes
                # nothing for it, and later scans wait behind it.
                return False
        return True

    def _release(self, final: bool) -> list[PosedScan]:
        """:meth:`WaitingPoses._release`, the usual scans first, in a batch.

        The usual scan hangs below a static mount from a base whose path up to the fixed
        frame has dynamic edges only above it (odom -> base_link, map -> odom -> base_link:
        no inverse), and its stamp lies on or between two samples of each of them no
        further apart than ``max_gap_ns`` (or further, the motion across them small):
        READY, and posed with the general path's own
        operations (the same search, interpolation, composition and projection,
        :func:`_usual_base`). The scans at the head of the queue that are usual are posed
        here in one loop; a usual scan waiting for samples stops it as the general release
        does (unless forced), and the edges it waits for are kept (:attr:`_waits_for`,
        :meth:`_decides`); the first other one (forced, in a gap, before the samples,
        another frame) and all after it go through the general release.
        """
        self._waits_for = ()
        pending = self._pending
        if final or not pending:
            return super()._release(final)
        frame_id = pending[0].frame_id
        route = self._tf_route(frame_id)
        if route is None or not route.usual:
            return super()._release(final)
        assert route.mount is not None
        edges, (mount, mirrored), gap = route.to_base.up, route.mount, self.max_gap_ns
        mounted, small = route.mounted, self.tf._small
        out: list[PosedScan] = []
        while pending:
            scan = pending[0]
            if scan.frame_id != frame_id:
                break
            base = _usual_base(edges, scan.stamp_ns, gap, small)
            if base is None:
                break
            if isinstance(base, tuple):  # WAIT: decided here unless forced
                assert self._now is not None
                if len(pending) > self.max_pending or self._now > scan.stamp_ns + self.wait_ns:
                    break
                self._waits_for = base
                return out  # (TfPoses' _released has nothing to drop)
            pending.popleft()
            planar = to_planar(base)[0]
            self.posed += 1
            out.append(PosedScan(scan, planar.compose(mount) if mounted else planar, planar,
                                 mirrored))
        return out + super()._release(final) if pending else out

    def _state(self, scan: Scan, final: bool) -> str:
        route = self._tf_route(scan.frame_id)
        if route is None:
            return NO_TRANSFORM if final else WAIT
        gap = self.max_gap_ns
        first = route.to_base.status(scan.stamp_ns, gap, final)
        if first not in (READY, WAIT) or route.mount is not None:
            return first  # a static mount (to_frame) is READY at every stamp
        second = route.to_frame.status(scan.stamp_ns, gap, final)
        if second != READY:
            return second
        return first

    def _resolve(self, scan: Scan) -> PosedScan:
        route = self._tf_route(scan.frame_id)
        assert route is not None
        base = to_planar(route.to_base.lookup(scan.stamp_ns, self.max_gap_ns))[0]
        mount, mirrored = route.mount or to_planar(
            route.to_frame.lookup(scan.stamp_ns, self.max_gap_ns)
        )
        return self._posed(scan, base, mount, mirrored)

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
            to_base = self.tf.plan(fixed, base)
            route = _TfRoute(to_base, to_frame, mount,
                             mount is not None and mount[0] != IDENTITY_POSE,
                             mount is not None and not to_base.down and bool(to_base.dynamic))
        self._routes[frame_id] = (self.tf.version, route)
        return route

    def _explain(self, scan: Scan, state: str) -> str:
        where = where_of(scan)
        fixed = self._fixed()
        frame = frame_name(scan.frame_id)
        if fixed is None:
            return f"{where}: {no_fixed_frame_reason(self.tf, frame)}"
        if not frame:
            return f"{where}: the scan names no frame to look up in TF"
        try:
            self.tf.chain(fixed, frame)
            base = self._tf_base(frame)
            self.tf.lookup(fixed, base, scan.stamp_ns)
            self.tf.lookup(base, frame, scan.stamp_ns)
        except TfLookupError as err:
            return f"{where}: {err}"
        return super()._explain(scan, state)
