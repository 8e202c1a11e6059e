"""The TF buffer's per-sample and per-scan fast paths give what the general paths give.

Issue 16: a sample on a dynamic edge met before skips the checks of :meth:`TfBuffer.add`,
a chain of one edge is looked up without the composing loop, a status of one series skips
the loop over series, a scan with a static mount skips the mount's status, a sample on a
known edge goes from :meth:`TfPoses.feed` straight to its series, and the usual scans at
the head of the queue (static mount, one dynamic edge, between two samples) are posed in
one loop by :meth:`TfPoses._release`. Each is
checked here against the general path it replaces (kept in this file as it was before the
fast paths), on hypothesis-generated TF streams with re-parented edges, edges turning
static and back, frame names spelled with and without ``/``, out-of-order samples,
non-unit quaternions, gaps and stale stamps: every stored sample, every lookup and every
posed scan the same float64 bits, every refusal the same reason and message.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gridmap_cli.core.pose_resolver import PoseResolver
from gridmap_cli.core.pose_sources import TfPoses, WaitingPoses, pose_resolver
from gridmap_cli.core.records import Pose2D, Scan, Transform3D, TransformStamped
from gridmap_cli.core.tf_buffer import (
    BEFORE,
    GAP,
    NO_POSE,
    READY,
    STALE,
    WAIT,
    ChainPlan,
    TfBuffer,
    TfLookupError,
    frame_name,
)
from gridmap_cli.core.transform3d import compose, from_planar, interpolate, inverse
from gridmap_cli.errors import PoseError

MS = 1_000_000


class GeneralPlan(ChainPlan):
    """ChainPlan's lookup and status as they were before the fast paths (the loops)."""

    def status(self, stamp_ns: int, gap: int, final: bool = False) -> str:
        worst = READY
        for series in self.dynamic:
            state = series.status(stamp_ns, gap, final, self._buffer._small)
            if state in (BEFORE, STALE, GAP, NO_POSE):
                return state
            if state != READY:
                worst = state
        return worst

    def lookup(self, stamp_ns: int, gap: int) -> Transform3D:
        t_anc_frame = self._general(self.up, stamp_ns, gap)
        if not self.down:
            return t_anc_frame
        return compose(inverse(self._general(self.down, stamp_ns, gap)), t_anc_frame)

    def _general(self, edges, stamp_ns, gap):  # the composing loop, edge by edge, as it was
        result = None
        small = self._buffer._small
        for child, static, series in edges:
            if static is not None:
                edge = static
            else:
                stamps, values = series._stamps, series._values
                if not stamps or not stamps[0] <= stamp_ns <= stamps[-1]:
                    state = series.status(stamp_ns, gap, True, small)
                    raise self._buffer._edge_error(child, series, stamp_ns, gap, state)
                i = int(np.searchsorted(stamps, stamp_ns))
                if stamps[i] == stamp_ns:
                    edge = values[i]
                else:
                    t0, t1 = stamps[i - 1], stamps[i]
                    if t1 - t0 > gap and not small(values[i - 1], values[i]):
                        raise self._buffer._edge_error(child, series, stamp_ns, gap, GAP)
                    edge = interpolate(values[i - 1], values[i], (stamp_ns - t0) / (t1 - t0))
            result = edge if result is None else compose(edge, result)
        return result if result is not None else Transform3D((0.0, 0.0, 0.0), (0, 0, 0, 1.0))


class GeneralBuffer(TfBuffer):
    """A TfBuffer that never takes the known-edge path of add() and plans GeneralPlans."""

    def add(self, msg: TransformStamped) -> None:
        self._edge_series.clear()  # every sample through all of add()'s checks
        super().add(msg)

    def plan(self, fixed_frame: str, frame: str) -> ChainPlan:
        self._check_caches()
        key = (fixed_frame, frame)
        plan = self._plans.get(key)
        if plan is None:
            up, down = self.chain(fixed_frame, frame)
            plan = self._plans[key] = GeneralPlan(self, up, down)
        return plan


class GeneralTfPoses(TfPoses):
    """TfPoses with the general buffer and _state/_transform/_release as they were."""

    _release = WaitingPoses._release  # scan by scan: _state, then _resolve
    feed = PoseResolver.feed  # every sample through _transform and TfBuffer.add
    resolve = PoseResolver.resolve  # every event through feed, every sample released

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.tf = GeneralBuffer(window_ns=self.window_ns, max_gap_ns=self.max_gap_ns,
                                gap_motion=self.gap_motion)

    def _transform(self, event: TransformStamped) -> bool:
        version = self.tf.version
        self.tf.add(event)
        if not event.static:
            self._sample_arrived(event.stamp_ns)
            pending = self._pending
            if pending and event.stamp_ns < pending[0].stamp_ns and self.tf.version == version:
                return False
        return True

    def _state(self, scan: Scan, final: bool) -> str:
        route = self._tf_route(scan.frame_id)
        if route is None:
            return "no_transform" if final else WAIT
        first = route.to_base.status(scan.stamp_ns, self.max_gap_ns, final)
        if first not in (READY, WAIT):
            return first
        second = route.to_frame.status(scan.stamp_ns, self.max_gap_ns, final)
        return first if second == READY else second


EDGES = [  # (parent, child) as a log may spell them; some re-parent a frame
    ("odom", "base_link"), ("/odom", "/base_link"), ("odom", "/base_link"),
    ("map", "odom"), ("base_link", "laser"), ("/base_link", "laser"), ("odom", "laser"),
    ("base_link", "mount"), ("mount", "laser"),
]


@st.composite
def tf_events(draw, scans: bool = False):
    """A log's TF stream (and scans of ``laser``), mostly in time order."""
    n = draw(st.integers(1, 60))
    stamp = draw(st.integers(0, 10**12))
    out: list[TransformStamped | Scan] = []
    for _ in range(n):
        stamp += draw(st.sampled_from([0, 1, 10 * MS, 40 * MS, 300 * MS, 700 * MS, 11_000 * MS]))
        at = stamp - draw(st.sampled_from([0, 0, 0, 0, 5 * MS, 2_000 * MS]))  # late samples
        if scans and draw(st.integers(0, 2)) == 0:
            frame = draw(st.sampled_from(["laser", "/laser", "mount"]))
            out.append(Scan(at, np.zeros(1), np.ones(1), 0.0, 10.0, frame_id=frame,
                            where=f"scan {len(out)}"))
            continue
        parent, child = draw(st.sampled_from(EDGES))
        pose = Pose2D(draw(st.floats(-5, 5)), draw(st.floats(-5, 5)),
                      draw(st.floats(-math.pi, math.pi)))
        t = from_planar(pose)
        scale = draw(st.sampled_from([1.0, 1.0, 1.0 + 1e-9, 0.999]))  # some not unit
        rotation = tuple(q * scale for q in t.rotation)
        z = draw(st.sampled_from([0.0, 0.0, 0.3]))
        static = draw(st.integers(0, 7)) == 0
        out.append(TransformStamped(at, parent, child,
                                    Transform3D((t.translation[0], t.translation[1], z),
                                                rotation),  # type: ignore[arg-type]
                                    static=static, where=f"tf {len(out)}"))
    return out


def state_of(buffer: TfBuffer):
    """Everything a buffer holds, the sample floats as they are (== compares bits but 0/-0)."""
    series = {c: (list(s._stamps), [(v.translation, v.rotation) for v in s._values],
                  s.first_stamp) for c, s in buffer._dynamic.items()}
    return (dict(buffer._parent), dict(buffer._static), series, buffer.version,
            buffer.dynamic_samples_added)


def bits(t: Transform3D) -> tuple[bytes, ...]:
    return tuple(np.float64(v).tobytes() for v in (*t.translation, *t.rotation))


def pose_bits(pose: Pose2D) -> tuple[bytes, ...]:
    return tuple(np.float64(v).tobytes() for v in (pose.x, pose.y, pose.yaw))


def answer(buffer: TfBuffer, fixed: str, frame: str, stamp: int, gap: int):
    try:
        plan = buffer.plan(fixed, frame)
    except TfLookupError as err:
        return ("unconnected", err.reason, str(err))
    status = [plan.status(stamp, gap, final) for final in (False, True)]
    try:
        return (status, bits(plan.lookup(stamp, gap)))
    except TfLookupError as err:
        return (status, err.reason, str(err))


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(tf_events(), st.integers(-3_000, 3_000), st.sampled_from([0, 50 * MS, 500 * MS]))
def test_fast_buffer_equals_general_buffer(events, offset_ms, gap):
    fast, general = TfBuffer(), GeneralBuffer()
    queries = [("odom", "base_link"), ("odom", "laser"), ("map", "laser"), ("laser", "odom"),
               ("base_link", "laser"), ("/odom", "/base_link"), ("mount", "map")]
    for event in events:
        outcome = []
        for buffer in (fast, general):
            try:
                buffer.add(event)
                outcome.append(None)
            except PoseError as err:
                outcome.append(str(err))
        assert outcome[0] == outcome[1]
        assert state_of(fast) == state_of(general)
        stamp = event.stamp_ns + offset_ms * MS
        for fixed, frame in queries:
            if fast.has_frame(fixed) and fast.has_frame(frame):
                fixed, frame = frame_name(fixed), frame_name(frame)
            assert answer(fast, fixed, frame, stamp, gap) == answer(general, fixed, frame,
                                                                      stamp, gap)


def posed_of(resolver, events):
    try:
        out = [(p.scan.where, pose_bits(p.sensor_pose), pose_bits(p.base_pose), p.mirrored)
               for p in resolver.resolve(events)]
    except PoseError as err:
        out = [str(err)]
    return out, dict(resolver.skipped), dict(resolver.examples), resolver.warnings


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(tf_events(scans=True), st.sampled_from([None, "odom", "map"]),
       st.sampled_from([50 * MS, 500 * MS]), st.sampled_from([1, 3, 50]))
def test_fast_tf_poses_equal_general_ones(events, fixed_frame, gap, max_pending):
    options = dict(fixed_frame=fixed_frame, max_gap_ns=gap, max_pending=max_pending)
    fast = pose_resolver("tf", **options)
    general = GeneralTfPoses(fixed_frame, max_gap_ns=gap, max_pending=max_pending)
    assert type(fast) is TfPoses
    assert posed_of(fast, events) == posed_of(general, events)


def test_a_known_edge_still_gets_its_quaternion_normalised():
    """The known-edge path of add() keeps add()'s normalisation (a golden unit quaternion)."""
    buffer = TfBuffer()
    buffer.add(TransformStamped(0, "odom", "base_link", from_planar(Pose2D(0, 0, 0))))
    half = Transform3D((1.0, 0.0, 0.0), (0.0, 0.0, 0.0, 2.0))  # twice the identity rotation
    buffer.add(TransformStamped(10 * MS, "odom", "base_link", half))
    assert buffer._dynamic["base_link"]._values[-1].rotation == (0.0, 0.0, 0.0, 1.0)
    bad = Transform3D((1.0, 0.0, 0.0), (0.0, 0.0, 0.0, 0.0))
    try:
        buffer.add(TransformStamped(20 * MS, "odom", "base_link", bad, where="x.bag: /tf 3"))
    except PoseError as err:
        assert str(err).startswith("x.bag: /tf 3")
    else:  # pragma: no cover - a zero quaternion must be refused
        raise AssertionError("a zero quaternion was taken")
    assert len(buffer._dynamic["base_link"]) == 2


@st.composite
def robot_events(draw, creeping: bool = False):
    """A robot's stream: a static mount (sometimes late or re-sent), odometry and a map
    correction on dynamic edges (map -> odom -> base_link) at varying rates (gaps, repeats,
    late samples, a re-parenting), scans between. ``creeping``: a sample often moves by
    less than the default gap motion from the one before (long gaps bridged)."""
    last = Pose2D(0.0, 0.0, 0.0)
    out: list[TransformStamped | Scan] = []
    stamp = draw(st.integers(0, 10**12))
    mount = Transform3D((0.1, 0.0, 0.2), from_planar(Pose2D(0.0, 0.0, 0.5)).rotation)
    mount_at = draw(st.integers(0, 6))
    for k in range(draw(st.integers(1, 80))):
        if k == mount_at or draw(st.integers(0, 40)) == 0:
            out.append(TransformStamped(stamp, "base_link", "laser", mount, static=True,
                                        where=f"tf_static {len(out)}"))
        stamp += draw(st.sampled_from([0, 1, 20 * MS, 20 * MS, 30 * MS, 600 * MS,
                                       3_000 * MS, 11_000 * MS]))
        kind = draw(st.integers(0, 9))
        if kind < 4:
            at = stamp - draw(st.sampled_from([0, 0, 10 * MS, 25 * MS, 2_500 * MS]))
            frame = draw(st.sampled_from(["laser", "laser", "laser", "/laser", "base_link"]))
            out.append(Scan(at, np.zeros(1), np.ones(1), 0.0, 10.0, frame_id=frame,
                            where=f"scan {len(out)}"))
            continue
        at = stamp - draw(st.sampled_from([0, 0, 0, 0, 5 * MS]))
        pose = Pose2D(draw(st.floats(-5, 5)), draw(st.floats(-5, 5)),
                      draw(st.floats(-math.pi, math.pi)))
        if creeping and draw(st.integers(0, 3)):
            step = draw(st.sampled_from([0.0, 0.01, 0.05, 0.2]))
            pose = Pose2D(last.x + step, last.y, last.yaw + step)
        last = pose
        parent, child = draw(st.sampled_from([("odom", "base_link")] * 8 + [
            ("map", "odom")] * 4 + [("/odom", "base_link"), ("map", "base_link")]))
        out.append(TransformStamped(at, parent, child, from_planar(pose),
                                    where=f"tf {len(out)}"))
    return out


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(robot_events(), st.sampled_from([None, "odom", "map"]),
       st.sampled_from([50 * MS, 500 * MS]), st.sampled_from([1, 3, 1000]),
       st.sampled_from([100 * MS, 2_000 * MS]))
def test_batched_release_equals_the_general_one(events, fixed_frame, gap, max_pending, wait):
    """The usual scans posed in one loop: every pose, skip, example and warning the same."""
    options = dict(fixed_frame=fixed_frame, max_gap_ns=gap, max_pending=max_pending,
                   wait_ns=wait)
    fast = pose_resolver("tf", **options)
    general = GeneralTfPoses(**options)
    assert posed_of(fast, events) == posed_of(general, events)


class CountingTfPoses(TfPoses):
    """TfPoses counting the scans its general path resolves one by one."""

    resolved_one_by_one = 0

    def _resolve(self, scan: Scan):
        self.resolved_one_by_one += 1
        return super()._resolve(scan)


@pytest.mark.parametrize("corrected", [False, True])
def test_usual_scans_are_posed_in_the_batch_and_where_they_are(corrected: bool):
    """Odometry at 50 Hz moving 1 m/s along x, the laser 0.1 m ahead of the base, and
    (``corrected``) map -> odom a constant 1 m along y at 25 Hz: every scan between two
    samples is posed by the batch loop, at x = t + 0.1 (y = 1) (first principles)."""
    resolver = CountingTfPoses()
    mount = Transform3D((0.1, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0))
    events: list[TransformStamped | Scan] = [
        TransformStamped(0, "base_link", "laser", mount, static=True)]
    for k in range(50):  # samples every 20 ms; a scan 5 ms after every second one
        if corrected and k % 2 == 0:
            events.append(TransformStamped(k * 20 * MS, "map", "odom",
                                           Transform3D((0.0, 1.0, 0.0), (0.0, 0.0, 0.0, 1.0))))
        events.append(TransformStamped(k * 20 * MS, "odom", "base_link",
                                       Transform3D((k * 0.02, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0))))
        if k % 2 == 0 and k < 48:
            events.append(Scan(k * 20 * MS + 5 * MS, np.zeros(1), np.ones(1), frame_id="laser"))
    posed = list(resolver.resolve(events))
    assert len(posed) == 24
    assert resolver.resolved_one_by_one == 0
    for k, scan in zip(range(0, 48, 2), posed, strict=True):
        t = k * 0.02 + 0.005
        assert math.isclose(scan.base_pose.x, t, abs_tol=1e-12)
        assert math.isclose(scan.sensor_pose.x, t + 0.1, abs_tol=1e-12)
        assert scan.sensor_pose.y == (1.0 if corrected else 0.0)
        assert scan.sensor_pose.yaw == 0.0


def fed_one_by_one(resolver, events):
    """``posed_of`` through :meth:`TfPoses.feed` and ``finish`` (not ``resolve``'s loop)."""
    def stream():
        for event in events:
            yield from resolver.feed(event)
        yield from resolver.finish()

    class Fed:  # posed_of's view of a resolver
        skipped, examples, warnings = resolver.skipped, resolver.examples, resolver.warnings

        @staticmethod
        def resolve(_events):
            return stream()

    return posed_of(Fed, events)


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.booleans().flatmap(robot_events), st.sampled_from([None, "odom", "map"]),
       st.sampled_from([50 * MS, 500 * MS]), st.sampled_from([1, 2, 1000]),
       st.sampled_from([30 * MS, 100 * MS, 2_000 * MS]),
       st.sampled_from([(), (("base_link", "laser", True),),
                        (("base_link", "laser", True), ("odom", "base_link", False))]))
def test_resolve_loop_and_skipped_releases_equal_the_general_path(events, fixed_frame, gap,
                                                                  max_pending, wait, edges):
    """``TfPoses.resolve``'s own loop, ``feed`` one event at a time (both skipping the
    releases a sample cannot decide) and the general path (every event through
    ``PoseResolver.feed``, every sample released), scans waiting for a late static mount
    the index lists (``log_edges``) or not, long gaps bridged by small motion (the batch
    release poses such scans too) or not: every pose's bits, skip, example and warning
    the same, and the same TF buffer at the end."""
    options = dict(fixed_frame=fixed_frame, max_gap_ns=gap, max_pending=max_pending,
                   wait_ns=wait, log_edges=edges)
    looped, fed = pose_resolver("tf", **options), pose_resolver("tf", **options)
    general = GeneralTfPoses(**options)
    expected = posed_of(general, events)
    assert posed_of(looped, events) == expected
    assert fed_one_by_one(fed, events) == expected
    for resolver in (looped, fed):
        assert resolver.max_pending_seen == general.max_pending_seen
        assert resolver.scans == general.scans and resolver.posed == general.posed
        assert state_of(resolver.tf) == state_of(general.tf)


class ReleaseCounting(TfPoses):
    """TfPoses counting its releases."""

    releases = 0

    def _release(self, final: bool):
        self.releases += 1
        return super()._release(final)


def test_a_sample_on_an_edge_the_waiting_scan_does_not_wait_for_releases_nothing():
    """The fleet's shape: odometry at 20 Hz, map -> odom at 5 Hz, scans at 10 Hz on the
    odometry's stamps. A scan between two map -> odom samples waits for the next one; the
    odometry sample 50 ms after it cannot decide it, and no longer releases. 20 scans: 20
    releases on arrival, 10 when map -> odom comes past a waiting scan, 1 at the end (not
    the 10 more of the odometry samples), and the poses those of the general path."""
    mount = Transform3D((0.1, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0))
    events: list[TransformStamped | Scan] = [
        TransformStamped(0, "base_link", "laser", mount, static=True)]
    for k in range(41):  # every 50 ms
        t = k * 50 * MS
        if k % 4 == 0:
            events.append(TransformStamped(t, "map", "odom",
                                           Transform3D((0.0, 0.01 * k, 0.0), (0.0, 0.0, 0.0, 1.0))))
        events.append(TransformStamped(t, "odom", "base_link",
                                       Transform3D((0.05 * k, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0))))
        if k % 2 == 0 and k < 40:
            events.append(Scan(t, np.zeros(1), np.ones(1), frame_id="laser",
                               where=f"scan {k // 2}"))
    counting = ReleaseCounting()
    posed = posed_of(counting, events)
    assert counting.releases == 20 + 10 + 1
    assert posed == posed_of(GeneralTfPoses(), events)
    assert [where for where, *_ in posed[0]] == [f"scan {i}" for i in range(20)]
    odd = posed[0][1]  # 100 ms: halfway between map -> odom at 0 (y 0) and 200 ms (y 0.04)
    assert odd[1][:2] == pose_bits(Pose2D(0.2, 0.02, 0.0))[:2]


def test_a_long_gap_the_robot_barely_moved_across_is_bridged_in_the_batch():
    """Odometry every 2 s (longer than the 0.5 s gap), 0.05 m a sample (less than the
    0.1 m gap motion): each scan 1 s after a sample is READY by the small motion, and the
    batch loop poses it (none one by one) at x = 0.025 past the sample, as the general
    path does."""
    resolver = CountingTfPoses()
    mount = Transform3D((0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0))
    events: list[TransformStamped | Scan] = [
        TransformStamped(0, "base_link", "laser", mount, static=True)]
    for k in range(6):
        events.append(TransformStamped(k * 2_000 * MS, "odom", "base_link",
                                       Transform3D((k * 0.05, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0))))
        if k < 5:
            events.append(Scan(k * 2_000 * MS + 1_000 * MS, np.zeros(1), np.ones(1),
                               frame_id="laser", where=f"scan {k}"))
    posed = posed_of(resolver, events)
    assert resolver.resolved_one_by_one == 0
    assert posed == posed_of(GeneralTfPoses(), events)
    assert [where for where, *_ in posed[0]] == [f"scan {k}" for k in range(5)]
    for k, (_where, sensor, _base, _mirrored) in enumerate(posed[0]):
        assert math.isclose(np.frombuffer(sensor[0])[0], k * 0.05 + 0.025, abs_tol=1e-12)
