from __future__ import annotations

import math

import numpy as np
import pytest

from gridmap_cli.core.pose_resolver import (
    PoseResolver,
    choose_fixed_frame,
    choose_pose_source,
    interpolate_pose2d,
)
from gridmap_cli.core.records import (
    Pose2D,
    PoseStamped,
    Scan,
    Transform3D,
    TransformStamped,
    wrap_angle,
)
from gridmap_cli.core.transform3d import (
    compose,
    from_planar,
    quat_multiply,
    rotation_matrix,
)
from gridmap_cli.errors import ParameterError, PoseError

S = 1_000_000_000
MS = 1_000_000
T = 400 * MS  # sample spacing within the default 0.5 s max gap
ANGLES = np.array([-0.5, 0.0, 0.25])
RANGES = np.array([1.0, 2.0, 3.0])


def scan(stamp, frame="laser", pose=None):
    return Scan(stamp, ANGLES, RANGES, 0.0, 10.0, frame_id=frame, pose=pose, where=f"#{stamp}")


def odom(stamp, x, y=0.0, yaw=0.0, topic="/odom"):
    return PoseStamped(stamp, "odom", "base_link", from_planar(Pose2D(x, y, yaw)), topic)


def tf(parent, child, x=0.0, y=0.0, yaw=0.0, stamp=0, static=False, rotation=None):
    t = from_planar(Pose2D(x, y, yaw))
    if rotation is not None:
        t = Transform3D(t.translation, rotation)
    return TransformStamped(stamp, parent, child, t, static=static)


def endpoints(posed):
    p = posed.sensor_pose
    a = p.yaw + posed.angles
    return np.stack([p.x + posed.ranges * np.cos(a), p.y + posed.ranges * np.sin(a)], axis=1)


# -- inline and fixed ---------------------------------------------------------------------


def test_inline_with_sensor_offset():
    r = PoseResolver("inline", sensor_offset=Pose2D(0.2, 0.0, math.pi / 2))
    out = list(r.resolve([scan(0, frame="", pose=Pose2D(1.0, 2.0, math.pi / 2))]))
    (p,) = out
    assert p.base_pose == Pose2D(1.0, 2.0, math.pi / 2)
    assert p.sensor_pose.x == pytest.approx(1.0)
    assert p.sensor_pose.y == pytest.approx(2.2)
    assert p.sensor_pose.yaw == pytest.approx(-math.pi)
    assert p.angles is ANGLES


def test_inline_without_offset_sensor_is_base():
    r = PoseResolver("inline")
    (p,) = r.resolve([scan(0, frame="", pose=Pose2D(1.0, 2.0, 0.3))])
    assert p.sensor_pose == p.base_pose == Pose2D(1.0, 2.0, 0.3)


def test_inline_scan_without_pose_is_counted():
    r = PoseResolver("inline")
    out = list(r.resolve([scan(0, pose=Pose2D(0, 0, 0)), scan(1)]))
    assert len(out) == 1
    assert r.stats == {"no_pose": 1}


def test_fixed_pose_for_a_tripod():
    r = PoseResolver("fixed", fixed_pose=Pose2D(3.0, -1.0, 0.5))
    events = [odom(0, 9.0), tf("odom", "laser", x=5.0, stamp=0), scan(1), scan(2 * S)]
    out = list(r.resolve(events))
    assert [p.sensor_pose for p in out] == [Pose2D(3.0, -1.0, 0.5)] * 2
    assert r.stats == {}


def test_fixed_pose_takes_an_upside_down_static_mount():
    # like the Pilz bag: mount_link -> laser -> laser_scan, the last rolled 180 degrees
    events = [tf("laser_mount_link", "laser", x=0.05, static=True),
              tf("laser", "laser_scan", static=True, rotation=(1.0, 0.0, 0.0, 0.0)),
              scan(0, frame="laser_scan")]
    (p,) = PoseResolver("fixed", fixed_pose=Pose2D(0.0, 0.0, 0.0)).resolve(events)
    np.testing.assert_array_equal(p.angles, -ANGLES)
    assert p.sensor_pose == Pose2D(0.05, 0.0, 0.0)
    assert p.base_pose == Pose2D(0.0, 0.0, 0.0)


# -- tf -----------------------------------------------------------------------------------


def bag_events(mount=None, duration_s=2.0):
    """/tf_static base_link->laser, /tf odom->base_link at 20 Hz, /scan at 10 Hz, like a bag."""
    events = [mount or tf("base_link", "laser", x=0.2, static=True)]
    n = int(duration_s * 20)
    for i in range(n + 1):
        t = i * 50 * MS
        events.append(tf("odom", "base_link", x=0.1 * i, yaw=0.05 * i, stamp=t))
        if i % 2 == 1 and i < n:  # scan stamped 25 ms after this sample
            events.append(scan(t + 25 * MS))
    return events


def test_tf_golden_poses():
    r = PoseResolver("tf")
    out = list(r.resolve(bag_events()))
    assert r.fixed_frame == "odom"
    assert len(out) == 20 and r.stats == {}
    first = out[0]  # stamp 75 ms: halfway between samples 1 and 2
    assert first.base_pose.x == pytest.approx(0.15)
    assert first.base_pose.yaw == pytest.approx(0.075)
    assert first.sensor_pose.x == pytest.approx(0.15 + 0.2 * math.cos(0.075))
    assert first.sensor_pose.y == pytest.approx(0.2 * math.sin(0.075))
    assert [p.stamp_ns for p in out] == sorted(p.stamp_ns for p in out)


def test_tf_prefers_map():
    events = [tf("map", "odom", x=100.0, static=True), *bag_events()]
    r = PoseResolver("tf")
    out = list(r.resolve(events))
    assert r.fixed_frame == "map"
    assert out[0].base_pose.x == pytest.approx(100.15)


def test_yaw_90_mount_rotates_without_mirroring():
    q = from_planar(Pose2D(0, 0, math.pi / 2)).rotation
    r = PoseResolver("tf")
    events = [tf("base_link", "laser", static=True, rotation=q),
              tf("odom", "base_link", stamp=0), tf("odom", "base_link", stamp=T), scan(T // 2)]
    (p,) = r.resolve(events)
    assert p.sensor_pose.yaw == math.pi / 2
    np.testing.assert_array_equal(p.angles, ANGLES)


def test_upside_down_mount_mirrors_and_endpoints_match_3d():
    roll = (1.0, 0.0, 0.0, 0.0)  # 180 degrees about x
    yaw = from_planar(Pose2D(0, 0, 0.4)).rotation
    mount_q = quat_multiply(yaw, roll)
    mount = Transform3D((0.3, -0.1, 0.5), mount_q)
    base = from_planar(Pose2D(2.0, 1.0, -0.7))
    events = [
        TransformStamped(0, "base_link", "laser", mount, static=True),
        TransformStamped(0, "odom", "base_link", base),
        TransformStamped(T, "odom", "base_link", base),
        scan(T // 2),
    ]
    (p,) = PoseResolver("tf").resolve(events)
    np.testing.assert_array_equal(p.angles, -ANGLES)
    # 3-D truth: beam points in the laser frame, moved to odom
    world = compose(base, mount)
    pts = np.stack([RANGES * np.cos(ANGLES), RANGES * np.sin(ANGLES), np.zeros(3)], axis=1)
    truth = (rotation_matrix(world.rotation) @ pts.T).T + np.array(world.translation)
    np.testing.assert_allclose(endpoints(p), truth[:, :2], atol=1e-12)


def test_tf_missing_link_fails_with_message():
    events = [tf("base", "laser", static=True), tf("odom", "base_link", stamp=0),
              tf("odom", "base_link", stamp=T), scan(T // 2)]
    r = PoseResolver("tf")
    with pytest.raises(PoseError, match="no transform between 'odom' and 'laser'"):
        list(r.resolve(events))
    assert r.stats == {"no_transform": 1}


def test_tf_without_map_or_odom():
    events = [tf("world", "laser", stamp=0), scan(0)]
    with pytest.raises(PoseError, match="neither a 'map' nor an 'odom' frame"):
        list(PoseResolver("tf").resolve(events))
    out = list(PoseResolver("tf", fixed_frame="/world").resolve(events))
    assert len(out) == 1


def test_tf_leading_slash_frames():
    events = [tf("/base_link", "/laser", x=0.2, static=True), tf("/odom", "/base_link", stamp=0),
              tf("/odom", "/base_link", stamp=T), scan(T // 2, frame="/laser")]
    (p,) = PoseResolver("tf").resolve(events)
    assert p.sensor_pose.x == pytest.approx(0.2)


# -- odom ---------------------------------------------------------------------------------


def test_odom_skip_counts_before_after_gap():
    events = [tf("base_link", "laser", x=0.1, static=True), scan(-S // 2)]
    for i in range(11):  # 0 .. 1 s at 10 Hz
        events.append(odom(i * 100 * MS, 0.1 * i))
        if i == 5:
            events.append(scan(550 * MS))
    events.append(scan(2 * S))  # in the 1 s .. 3 s gap
    for i in range(11):  # 3 .. 4 s
        events.append(odom(3 * S + i * 100 * MS, 3.0 + 0.1 * i))
        if i == 5:
            events.append(scan(3 * S + 550 * MS))
    events.append(scan(5 * S))
    r = PoseResolver("odom")
    out = list(r.resolve(events))
    assert [p.stamp_ns for p in out] == [550 * MS, 3 * S + 550 * MS]
    assert r.stats == {"before_first_pose": 1, "pose_gap": 1, "after_last_pose": 1}
    assert out[0].base_pose.x == pytest.approx(0.55)
    assert out[0].sensor_pose.x == pytest.approx(0.65)  # static mount from TF
    assert "1 skipped: in a gap" in r.summary()


def test_odom_max_gap_is_configurable():
    events = [odom(0, 0.0), odom(2 * S, 2.0), scan(S)]
    assert list(PoseResolver("odom").resolve([*events[:2], scan(0)]))
    r = PoseResolver("odom", max_gap_ns=3 * S)
    (p,) = r.resolve(events)
    assert p.base_pose.x == pytest.approx(1.0)


def test_gap_bridged_when_the_robot_stood_still():
    events = [odom(0, 1.0), odom(2 * S, 1.02), scan(S)]
    (p,) = PoseResolver("odom").resolve(events)
    assert p.base_pose.x == pytest.approx(1.01)
    r = PoseResolver("odom", gap_motion=None)
    with pytest.raises(PoseError, match="pose_gap 1"):
        list(r.resolve(events))


def test_odom_interpolates_shortest_arc():
    events = [odom(0, 0.0, yaw=3.0), odom(100 * MS, 1.0, yaw=-3.0), scan(50 * MS)]
    (p,) = PoseResolver("odom").resolve(events)
    assert abs(wrap_angle(p.base_pose.yaw - math.pi)) < 1e-12
    assert p.base_pose.x == pytest.approx(0.5)


def test_odom_topic_filter_and_identity_mount():
    events = [odom(0, 5.0, topic="/other"), odom(0, 0.0), odom(T, 1.0), scan(T // 2)]
    r = PoseResolver("odom", odom_topic="/odom")
    (p,) = r.resolve(events)
    assert p.sensor_pose == p.base_pose
    assert p.base_pose.x == pytest.approx(0.5)


def test_odom_sensor_offset_overrides_tf_mount():
    events = [tf("base_link", "laser", x=0.1, static=True), odom(0, 0.0), odom(T, 0.0),
              scan(T // 2)]
    (p,) = PoseResolver("odom", sensor_offset=Pose2D(0.5, 0, 0)).resolve(events)
    assert p.sensor_pose.x == pytest.approx(0.5)


def test_streaming_buffer_stays_small_on_a_long_log():
    def events():
        yield tf("base_link", "laser", x=0.2, static=True)
        period = 20 * MS  # odometry at 50 Hz, scans at 10 Hz, each scan logged before the
        for i in range(50 * 600):  # odometry sample after it (600 s)
            t = i * period
            if i % 5 == 4:
                yield scan(t - 5 * MS)
            yield odom(t, i * 0.001)

    r = PoseResolver("odom", window_ns=3 * S)
    count = sum(1 for _ in r.resolve(events()))
    assert count == 6000 and r.stats == {}
    assert r.max_pending_seen == 1
    assert len(r._series) <= 3 * 50 + 2


def test_scans_do_not_pile_up_when_odometry_stops():
    def events():
        for i in range(20):
            yield odom(i * 100 * MS, 0.1 * i)
        for i in range(600):  # 60 s of scans after the last odometry sample
            yield scan(2 * S + i * 100 * MS)
            yield tf("odom", "unrelated", stamp=2 * S + i * 100 * MS)

    r = PoseResolver("odom")
    with pytest.raises(PoseError, match="none of the 600 scans"):
        for _ in r.resolve(events()):
            pass
    assert r.stats == {"after_last_pose": 600}
    assert r.max_pending_seen <= 22  # 2 s of scans at 10 Hz, plus the edges


def test_scans_before_late_odometry_are_counted_before():
    events = [scan(i * 100 * MS) for i in range(50)]  # 5 s of scans, no odometry yet
    events += [odom(5 * S, 0.0), scan(5 * S + 50 * MS), odom(5 * S + 100 * MS, 0.1)]
    r = PoseResolver("odom", max_pending=10)
    out = list(r.resolve(events))
    assert len(out) == 1
    assert r.stats == {"before_first_pose": 50}
    assert r.max_pending_seen <= 11


def test_max_pending_bounds_the_queue():
    r = PoseResolver("odom", max_pending=5, wait_ns=S)
    for i in range(100):
        r.feed(scan(S + i))  # many scans at almost the same stamp, nothing to pose them
        assert r.pending <= 5


# -- trajectory ---------------------------------------------------------------------------


def test_trajectory_replaces_log_poses_and_uses_static_mount():
    events = [tf("base_link", "laser", x=0.1, static=True), odom(0, 50.0), odom(T, 50.0),
              scan(T // 2), scan(3 * S)]
    trajectory = [(0, Pose2D(0.0, 0.0, 0.0)), (T, Pose2D(1.0, 0.0, 0.0))]
    r = PoseResolver("trajectory", trajectory=trajectory)
    (p,) = r.resolve(events)
    assert p.base_pose == Pose2D(0.5, 0.0, 0.0)
    assert p.sensor_pose.x == pytest.approx(0.6)
    assert r.stats == {"after_last_pose": 1}


def test_trajectory_of_transforms_is_read_lazily():
    pulled = []

    def samples():
        for i in range(1000):
            pulled.append(i)
            yield i * 100 * MS, from_planar(Pose2D(0.1 * i, 0.0, 0.0))

    r = PoseResolver("trajectory", trajectory=samples())
    out = r.feed(scan(250 * MS))
    assert out[0].base_pose.x == pytest.approx(0.25)
    assert len(pulled) == 4


def test_rebuild_from_written_trajectory_gives_identical_poses(tmp_path):
    from gridmap_cli.trajectories import read_trajectory, write_trajectory_csv

    mount = tf("base_link", "laser", x=0.2, y=-0.05, yaw=0.1, static=True)
    first = list(PoseResolver("tf").resolve(bag_events(mount)))
    path = write_trajectory_csv(tmp_path / "traj.csv", [(p.stamp_ns, p.base_pose) for p in first])
    # rebuild: the same log, poses from the trajectory (the odometry is ignored)
    again = list(PoseResolver("trajectory", trajectory=read_trajectory(path)).resolve(
        bag_events(mount)))
    assert [(p.stamp_ns, p.base_pose, p.sensor_pose) for p in again] == [
        (p.stamp_ns, p.base_pose, p.sensor_pose) for p in first
    ]


# -- choosing a source --------------------------------------------------------------------


def test_choose_pose_source():
    assert choose_pose_source(scans_have_pose=True) == ("inline", None)
    edges = [("odom", "base_link"), ("base_link", "laser")]
    assert choose_pose_source(scans_have_pose=False, scan_frame="laser", tf_edges=edges) == (
        "tf", "odom")
    edges_map = [("map", "odom"), *edges]
    assert choose_pose_source(scans_have_pose=False, scan_frame="/laser", tf_edges=edges_map) == (
        "tf", "map")
    broken = [("odom", "base_link"), ("base", "laser")]
    assert choose_pose_source(
        scans_have_pose=False, scan_frame="laser", tf_edges=broken, odom_topics=["/odom"]
    ) == ("odom", None)
    with pytest.raises(PoseError) as info:
        choose_pose_source(scans_have_pose=False, scan_frame="laser", tf_edges=broken)
    message = str(info.value)
    for hint in ("--trajectory FILE", "--odom-topic", "--pose x,y,yaw", "tripod",
                 "no transform between 'odom' and 'laser'"):
        assert hint in message
    with pytest.raises(PoseError, match="no TF data"):
        choose_pose_source(scans_have_pose=False, scan_frame="laser")


def test_choose_fixed_frame():
    assert choose_fixed_frame(["odom", "/map"]) == "map"
    assert choose_fixed_frame(["odom", "base_link"]) == "odom"
    assert choose_fixed_frame(["world"]) is None


def test_parameter_errors():
    with pytest.raises(ParameterError, match="unknown pose source"):
        PoseResolver("gps")
    with pytest.raises(ParameterError, match="--trajectory"):
        PoseResolver("trajectory")
    with pytest.raises(ParameterError, match="--pose"):
        PoseResolver("fixed")
    with pytest.raises(ParameterError, match="mount comes from TF"):
        PoseResolver("tf", sensor_offset=Pose2D(0.1, 0, 0))
    with pytest.raises(ParameterError, match="non-finite"):
        PoseResolver("fixed", fixed_pose=Pose2D(math.nan, 0, 0))


def test_interpolate_pose2d():
    a, b = Pose2D(0.0, 0.0, 3.0), Pose2D(2.0, -2.0, -3.0)
    mid = interpolate_pose2d(a, b, 0.5)
    assert (mid.x, mid.y) == (1.0, -1.0)
    assert abs(wrap_angle(mid.yaw - math.pi)) < 1e-12
    assert interpolate_pose2d(a, b, 0.0) is a and interpolate_pose2d(a, b, 1.0) is b


def test_an_explicit_fixed_frame_that_tf_does_not_reach_is_an_error_not_odometry():
    """Asking for 'map' on a log with only odom->base_link->laser must not build in odom."""
    from gridmap_cli.core.pose_resolver import choose_pose_source
    from gridmap_cli.errors import PoseError

    edges = [("odom", "base_link"), ("base_link", "laser")]
    assert choose_pose_source(
        scans_have_pose=False, scan_frame="laser", tf_edges=edges, odom_topics=["/odom"]
    ) == ("tf", "odom")
    with pytest.raises(PoseError, match="'map'"):
        choose_pose_source(
            scans_have_pose=False, scan_frame="laser", tf_edges=edges, odom_topics=["/odom"],
            fixed_frame="map",
        )


# -- static mounts that arrive after the first scans --------------------------------------


LIDAR_MOUNT = tf("base_link", "laser", x=0.1, yaw=math.pi / 2, static=True)
LOG_EDGES = [("base_link", "laser", True), ("odom", "base_link", False)]


def late_mount_events():
    """Like the TurtleBot 4 bags: the first scan comes 21 ms before /tf_static."""
    events = [tf("odom", "base_link", x=1.0, stamp=0), scan(10 * MS)]
    events.append(TransformStamped(31 * MS, LIDAR_MOUNT.parent, LIDAR_MOUNT.child,
                                   LIDAR_MOUNT.transform, static=True))
    for i in range(1, 12):
        events.append(tf("odom", "base_link", x=1.0, stamp=i * 100 * MS))
        events.append(scan(i * 100 * MS + 10 * MS))
    return events


@pytest.mark.parametrize("source", ["tf", "odom", "trajectory", "fixed"])
def test_a_late_static_mount_holds_for_the_first_scans_in_every_mode(source):
    """Base (1, 0, 0) and the mount x 0.1, yaw 90 deg: every scan at (1.1, 0), facing +y."""
    events = late_mount_events()
    if source == "odom":
        events = [odom(e.stamp_ns, 1.0) if isinstance(e, TransformStamped) and not e.static
                  else e for e in events]
    resolver = PoseResolver(source, log_edges=LOG_EDGES, fixed_pose=(
        Pose2D(1.0, 0.0, 0.0) if source == "fixed" else None), trajectory=(
        [(i * 10 * MS, Pose2D(1.0, 0.0, 0.0)) for i in range(200)]
        if source == "trajectory" else None))
    out = list(resolver.resolve(events))
    assert len(out) == 11 + (source != "tf" and source != "odom")  # tf/odom: last is after
    assert out[0].stamp_ns == 10 * MS
    for posed in out:
        assert (posed.sensor_pose.x, posed.sensor_pose.y) == pytest.approx((1.1, 0.0))
        assert posed.sensor_pose.yaw == pytest.approx(math.pi / 2)
    assert resolver.warnings == []


def test_without_the_index_a_late_mount_misses_the_first_scan():
    """What the index is for: told nothing, the resolver cannot know a mount will come."""
    out = list(PoseResolver("fixed", fixed_pose=Pose2D(1.0, 0.0, 0.0)).resolve(
        late_mount_events()))
    assert out[0].sensor_pose == Pose2D(1.0, 0.0, 0.0)
    assert out[1].sensor_pose.yaw == pytest.approx(math.pi / 2)


def test_a_static_mount_that_never_comes_lets_scans_go_with_a_warning():
    events = [scan(i * 100 * MS) for i in range(5)]
    resolver = PoseResolver("fixed", fixed_pose=Pose2D(0.0, 0.0, 0.0), log_edges=LOG_EDGES,
                            max_pending=2)
    out = list(resolver.resolve(events))
    assert [p.stamp_ns for p in out] == [i * 100 * MS for i in range(5)]  # in order
    assert all(p.sensor_pose == Pose2D(0.0, 0.0, 0.0) for p in out)
    assert resolver.warnings == [
        "5 scans were placed before the static transforms above their frame arrived, "
        "without their mount (the log records /tf_static late)"
    ]


# -- a scanner standing still: an all-static tree ------------------------------------------


PILZ_EDGES = [("laser_mount_link", "laser", True), ("laser", "laser_scan", True)]


def test_an_all_static_tree_is_posed_in_its_root():
    assert choose_pose_source(scans_have_pose=False, scan_frame="laser_scan",
                              tf_edges=PILZ_EDGES) == ("tf", "laser_mount_link")
    # odometry, when the log has it, still wins over standing still
    assert choose_pose_source(scans_have_pose=False, scan_frame="laser_scan",
                              tf_edges=PILZ_EDGES, odom_topics=["/odom"]) == ("odom", None)


def test_no_fixed_frame_names_the_root_that_would_work():
    edges = [("world", "base", False), ("base", "laser", True)]
    with pytest.raises(PoseError, match="pass --fixed-frame, e.g. --fixed-frame world "
                                        r"\(the root above the scan frame 'laser'\)"):
        choose_pose_source(scans_have_pose=False, scan_frame="laser", tf_edges=edges)


def test_tf_in_a_static_root_equals_a_fixed_pose_at_the_origin():
    """Upside down like the Pilz bag: the whole static chain is the mount, base at 0."""
    events = [tf("laser_mount_link", "laser", x=0.05, static=True),
              tf("laser", "laser_scan", static=True, rotation=(1.0, 0.0, 0.0, 0.0)),
              scan(0, frame="laser_scan"), scan(S, frame="laser_scan")]
    tf_out = list(PoseResolver("tf", fixed_frame="laser_mount_link").resolve(events))
    fixed_out = list(PoseResolver("fixed", fixed_pose=Pose2D(0.0, 0.0, 0.0)).resolve(events))
    assert len(tf_out) == 2
    for a, b in zip(tf_out, fixed_out, strict=True):
        assert a.base_pose == b.base_pose == Pose2D(0.0, 0.0, 0.0)
        assert a.sensor_pose == b.sensor_pose == Pose2D(0.05, 0.0, 0.0)
        np.testing.assert_array_equal(a.angles, -ANGLES)
        np.testing.assert_array_equal(b.angles, -ANGLES)


# -- a base frame the mounts do not reach ---------------------------------------------------


def test_a_base_frame_on_a_dynamic_edge_is_refused_with_the_reason():
    events = [tf("base_link", "laser", static=True), tf("odom", "base_link", stamp=0),
              tf("odom", "base_footprint", stamp=0), tf("odom", "base_link", stamp=T),
              tf("odom", "base_footprint", stamp=T), scan(T // 2)]
    for source, extra in (("tf", {}), ("fixed", {"fixed_pose": Pose2D(0.0, 0.0, 0.0)})):
        resolver = PoseResolver(source, base_frame="base_footprint", **extra)
        with pytest.raises(PoseError) as info:
            list(resolver.resolve(events))
        assert str(info.value) == (
            "--base-frame base_footprint cannot be the robot base: 'base_footprint' is joined "
            "to 'odom' by /tf, which changes over time, not to the scan frame 'laser' by "
            "static transforms; the scan frame is mounted statically on base_link"
        )


def test_an_unknown_base_frame_is_refused():
    events = [tf("base_link", "laser", static=True), scan(0)]
    resolver = PoseResolver("fixed", fixed_pose=Pose2D(0.0, 0.0, 0.0), base_frame="nope")
    with pytest.raises(PoseError, match="the log has no TF frame 'nope'; the scan frame is "
                                        "mounted statically on base_link"):
        list(resolver.resolve(events))


# -- the example of a failed build: its first scan ----------------------------------------


def _nothing_posed(resolver, events):
    with pytest.raises(PoseError) as caught:
        list(resolver.resolve(events))
    return str(caught.value)


def test_no_odometry_at_all_names_the_first_scan():
    # forced out of the queue long before the end (max_pending 10), counted at the end
    events = [scan(i * 100 * MS) for i in range(50)]
    message = _nothing_posed(PoseResolver("odom", max_pending=10), events)
    assert message.endswith("no_pose 50; first: #0: stamp 0.000000 s: no pose sample came")


def test_scans_before_odometry_that_posed_none_name_the_first_scan():
    events = [scan(i * 100 * MS) for i in range(50)]
    events += [odom(10 * S, 0.0), odom(10 * S + 100 * MS, 0.1)]
    message = _nothing_posed(PoseResolver("odom", max_pending=10), events)
    assert "before_first_pose 50; first: #0: stamp 0.000000 s is before the first" in message


@pytest.mark.parametrize("source", ["odom", "tf"])
def test_scans_in_a_gap_name_the_first_scan(source):
    def sample(stamp, x):
        return odom(stamp, x) if source == "odom" else tf("odom", "base_link", x=x, stamp=stamp)

    events = [tf("base_link", "laser", static=True), sample(0, 0.0)]
    events += [scan(S + i * 100 * MS) for i in range(80)]  # 1 .. 9 s, decided as they wait
    events.append(sample(10 * S, 1.0))
    message = _nothing_posed(PoseResolver(source), events)
    assert "pose_gap 80; first: #1000000000: " in message
    assert "stamp 1.000000 s" in message and " gap " in message


def test_several_reasons_name_the_first_scan_of_the_commonest():
    events = [odom(0, 0.0)] + [scan(S + i * 100 * MS) for i in range(30)]  # after the end
    events = [scan(-S), scan(-S // 2), *events]  # two before the first sample
    r = PoseResolver("odom")
    message = _nothing_posed(r, events)
    assert r.stats == {"before_first_pose": 2, "after_last_pose": 30}
    assert "; first after_last_pose: #1000000000: stamp 1.000000 s is after" in message
