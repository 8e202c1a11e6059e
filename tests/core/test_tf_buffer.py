from __future__ import annotations

import math

import numpy as np
import pytest

from gridmap_cli.core.records import Pose2D, Transform3D, TransformStamped
from gridmap_cli.core.tf_buffer import (
    AFTER,
    BEFORE,
    GAP,
    READY,
    STALE,
    WAIT,
    TfBuffer,
    TfLookupError,
    TimeSeries,
)
from gridmap_cli.core.transform3d import from_planar, to_matrix, to_planar
from gridmap_cli.errors import PoseError

S = 1_000_000_000


def tf(parent, child, x=0.0, y=0.0, yaw=0.0, stamp=0, static=False, z=0.0):
    t = from_planar(Pose2D(x, y, yaw))
    t = Transform3D((t.translation[0], t.translation[1], z), t.rotation)
    return TransformStamped(stamp, parent, child, t, static=static)


def planar(t):
    return to_planar(t)[0]


def test_chain_golden():
    buf = TfBuffer()
    buf.add(tf("base_link", "laser", x=0.5, static=True))
    buf.add(tf("odom", "base_link", x=1.0, yaw=math.pi / 2, stamp=0))
    p = planar(buf.lookup("odom", "laser", 0))
    assert (p.x, p.y, p.yaw) == pytest.approx((1.0, 0.5, math.pi / 2), abs=1e-15)
    # the other way round is the inverse
    np.testing.assert_allclose(
        to_matrix(buf.lookup("laser", "odom", 0)),
        np.linalg.inv(to_matrix(buf.lookup("odom", "laser", 0))),
        atol=1e-12,
    )


def test_lookup_through_a_common_ancestor():
    buf = TfBuffer()
    buf.add(tf("map", "odom", x=10.0, static=True))
    buf.add(tf("odom", "base_link", x=1.0, static=True))
    buf.add(tf("base_link", "laser", y=2.0, static=True))
    buf.add(tf("odom", "beacon", x=-1.0, static=True))
    p = planar(buf.lookup("beacon", "laser", 0))
    assert (p.x, p.y) == pytest.approx((2.0, 2.0))
    assert planar(buf.lookup("laser", "laser", 0)) == Pose2D(0.0, 0.0, 0.0)
    assert buf.frames() == ["base_link", "beacon", "laser", "map", "odom"]


def test_several_static_messages_merge_and_later_overrides():
    buf = TfBuffer()
    # first /tf_static message: two mounts
    buf.add(tf("base_link", "laser", x=0.1, static=True))
    buf.add(tf("base_link", "imu", x=0.3, static=True))
    # second /tf_static message: a new frame and a corrected laser mount
    buf.add(tf("base_link", "camera", x=0.2, static=True))
    buf.add(tf("base_link", "laser", x=0.22, yaw=math.pi / 2, static=True))
    assert planar(buf.lookup("base_link", "laser", 123)) == Pose2D(0.22, 0.0, math.pi / 2)
    assert planar(buf.lookup("base_link", "imu", 0)).x == 0.3
    assert planar(buf.lookup("base_link", "camera", 0)).x == 0.2
    assert all(static for _, _, static in buf.edges())


def test_leading_slash_matches():
    buf = TfBuffer()
    buf.add(tf("/odom", "/base_link", x=1.0, static=True))
    buf.add(tf("base_link", "/laser", x=1.0, static=True))
    assert planar(buf.lookup("odom", "/laser", 0)).x == 2.0
    assert planar(buf.lookup("/odom", "laser", 0)).x == 2.0
    assert buf.has_frame("/laser") and buf.has_frame("laser")
    assert buf.frames() == ["base_link", "laser", "odom"]


def test_missing_link_message_names_both_ends():
    buf = TfBuffer()
    buf.add(tf("odom", "base_link", stamp=0))
    buf.add(tf("base", "laser", x=0.2, static=True))  # typo: 'base' is not 'base_link'
    with pytest.raises(TfLookupError) as info:
        buf.lookup("odom", "laser", 0)
    message = str(info.value)
    assert message.startswith("no transform between 'odom' and 'laser': ")
    assert "'laser' connects up to 'base'" in message
    assert "frames known: base, base_link, laser, odom" in message
    assert isinstance(info.value, PoseError)
    assert not buf.connected("odom", "laser")


def test_unknown_frame_message():
    buf = TfBuffer()
    buf.add(tf("odom", "base_link", static=True))
    with pytest.raises(TfLookupError, match=r"frame 'laser' is not in the TF tree; frames known: "
                       r"base_link, odom"):
        buf.lookup("odom", "laser", 0)
    with pytest.raises(TfLookupError, match="no TF data"):
        TfBuffer().lookup("odom", "laser", 0)


def test_dynamic_interpolation_and_reasons():
    buf = TfBuffer(max_gap_ns=S // 2)
    buf.add(tf("odom", "base_link", x=0.0, yaw=0.0, stamp=10 * S))
    buf.add(tf("odom", "base_link", x=1.0, yaw=math.pi / 2, stamp=10 * S + S // 10))
    buf.add(tf("odom", "base_link", x=2.0, yaw=math.pi / 2, stamp=12 * S))  # 1.9 s gap
    mid = planar(buf.lookup("odom", "base_link", 10 * S + S // 20))
    assert mid.x == pytest.approx(0.5)
    assert mid.yaw == pytest.approx(math.pi / 4)
    assert planar(buf.lookup("odom", "base_link", 12 * S)).x == 2.0  # exact sample
    cases = {9 * S: BEFORE, 11 * S: GAP, 13 * S: AFTER}
    for stamp, reason in cases.items():
        with pytest.raises(TfLookupError) as info:
            buf.lookup("odom", "base_link", stamp)
        assert info.value.reason == reason
        assert "transform 'odom' -> 'base_link'" in str(info.value)
    assert buf.status("odom", "base_link", 13 * S) == WAIT
    assert buf.status("odom", "base_link", 13 * S, final=True) == AFTER
    assert buf.status("odom", "base_link", 11 * S) == GAP
    assert buf.status("odom", "base_link", 10 * S + 1) == READY


def test_shortest_arc_across_pi():
    buf = TfBuffer()
    buf.add(tf("odom", "base_link", yaw=3.0, stamp=0))
    buf.add(tf("odom", "base_link", yaw=-3.0, stamp=100))
    yaw = planar(buf.lookup("odom", "base_link", 50)).yaw
    assert abs(math.remainder(yaw - math.pi, 2 * math.pi)) < 1e-12


def test_ready_waits_for_a_later_sample():
    buf = TfBuffer()
    buf.add(tf("base_link", "laser", static=True))
    assert not buf.ready("odom", "laser", 5)  # not connected yet
    buf.add(tf("odom", "base_link", stamp=0))
    assert buf.ready("odom", "laser", 0)
    assert not buf.ready("odom", "laser", 5)
    buf.add(tf("odom", "base_link", stamp=10))
    assert buf.ready("odom", "laser", 5)


def test_window_bounds_memory_on_a_long_stream():
    buf = TfBuffer(window_ns=2 * S)
    period = S // 50
    for i in range(100_000):  # 2000 s at 50 Hz, two dynamic edges
        buf.add(tf("odom", "base_link", x=i * 0.01, stamp=i * period))
        buf.add(tf("map", "odom", stamp=i * period))
    assert buf.dynamic_samples_added == 200_000
    assert buf.sample_count() <= 2 * (2 * 50 + 2)
    last = 99_999 * period
    assert planar(buf.lookup("map", "base_link", last - S)).x == pytest.approx(
        (99_999 - 50) * 0.01
    )
    with pytest.raises(TfLookupError) as info:
        buf.lookup("map", "base_link", 10 * S)
    assert info.value.reason == STALE


def test_reparenting_replaces_the_edge():
    buf = TfBuffer()
    buf.add(tf("odom", "base_link", x=1.0, static=True))
    buf.add(tf("map", "base_link", x=5.0, static=True))
    assert buf.parent("base_link") == "map"
    assert not buf.connected("odom", "base_link")


def test_static_root_and_static_chain():
    buf = TfBuffer()
    buf.add(tf("odom", "base_link", stamp=0))
    buf.add(tf("base_link", "mount", x=0.1, static=True))
    buf.add(tf("mount", "laser", x=0.1, static=True))
    assert buf.static_root("laser") == "base_link"
    assert buf.static_root("/laser", stop="mount") == "laser"
    assert planar(buf.static_chain("base_link", "laser")).x == pytest.approx(0.2)
    assert buf.static_chain("odom", "laser") is None
    assert buf.static_chain("laser", "laser") is not None


def test_bad_messages():
    buf = TfBuffer()
    with pytest.raises(PoseError, match="its own parent"):
        buf.add(tf("a", "/a"))
    bad = TransformStamped(0, "a", "b", Transform3D((0, 0, 0), (0, 0, 0, 0)), where="x.bag: #4")
    with pytest.raises(PoseError, match=r"x\.bag: #4: quaternion"):
        buf.add(bad)


def test_time_series_out_of_order_and_duplicates():
    s: TimeSeries[int] = TimeSeries()
    for t in (10, 30, 20, 30):
        s.add(t, t)
    assert len(s) == 3
    assert s.bracket(25) == (20, 30, 0.5)
    assert s.bracket(20) == (20, 20, 0.0)
    s.prune(25)
    assert (s.oldest, s.newest) == (20, 30)
    assert s.status(5, 100) == BEFORE
    assert s.status(15, 100) == STALE
