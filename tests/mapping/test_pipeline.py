"""The build pipeline: several scan topics fused (each in its own frame and accuracy),
several logs into one map, and the compact trajectory.

The bag is written with rosbags' own writer: a robot standing at (1, 0) in ``odom``, a
front laser 0.2 m ahead looking +x and a rear laser 0.2 m behind it yawed 180 degrees
(looking -x). Each laser has one beam, straight ahead, ending 1.25 m away: the front one at
world x = 1 + 0.2 + 1.25 = 2.45, the rear one at x = 1 - 0.2 - 1.25 = -0.45 (y = 0.05):
cell centres of a 0.1 m grid, so no endpoint sits on a cell border. Golden values follow
from the sensor model's definition.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from rosbags.rosbag1 import Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from gridmap_cli.core.records import Pose2D, Scan
from gridmap_cli.errors import InputError
from gridmap_cli.mapping.pipeline import ModelSettings, Trajectory, build_map
from gridmap_cli.readers.base import ReadOptions, ReadProgress

STORE = get_typestore(Stores.EMPTY)
STORE.register(get_typestore(Stores.ROS1_NOETIC).fielddefs)
STORE.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms",
                                  "tf2_msgs/msg/TFMessage"))  # not in rosbags' noetic store
T = STORE.types
T0 = 1_700_000_000 * 10**9
RES = 0.1


def _header(stamp_ns: int, frame: str):
    stamp = T["builtin_interfaces/msg/Time"](sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9)
    return T["std_msgs/msg/Header"](seq=0, stamp=stamp, frame_id=frame)


def _tf(stamp_ns: int, parent: str, child: str, x: float, yaw: float):
    transform = T["geometry_msgs/msg/TransformStamped"](
        header=_header(stamp_ns, parent), child_frame_id=child,
        transform=T["geometry_msgs/msg/Transform"](
            translation=T["geometry_msgs/msg/Vector3"](x=x, y=0.05, z=0.0),
            rotation=T["geometry_msgs/msg/Quaternion"](
                x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2)),
        ),
    )
    return T["tf2_msgs/msg/TFMessage"](transforms=[transform])


def _scan(stamp_ns: int, frame: str, distance: float):
    return T["sensor_msgs/msg/LaserScan"](
        header=_header(stamp_ns, frame), angle_min=0.0, angle_max=0.0, angle_increment=0.01,
        time_increment=0.0, scan_time=0.1, range_min=0.05, range_max=10.0,
        ranges=np.array([distance], dtype=np.float32), intensities=np.zeros(0, np.float32),
    )


def write_two_laser_bag(path: Path, robot_x: float = 1.0) -> Path:
    """One static /tf_static with both mounts, /tf odom->base_link, one scan per laser."""
    messages = [("/tf_static", T0, "tf2_msgs/msg/TFMessage",
                 _tf(T0, "base_link", "laser_front", 0.2, 0.0))]
    messages.append(("/tf_static", T0, "tf2_msgs/msg/TFMessage",
                     _tf(T0, "base_link", "laser_rear", -0.2, math.pi)))
    for i in range(3):
        stamp = T0 + i * 100_000_000
        odom = _tf(stamp, "odom", "base_link", robot_x, 0.0)
        odom.transforms[0].transform.translation.y = 0.0
        messages.append(("/tf", stamp, "tf2_msgs/msg/TFMessage", odom))
    stamp = T0 + 100_000_000
    # y of the mounts is 0.05 so the beams run along the middle of cell row 0 (0..0.1 m)
    messages.append(("/scan_front", stamp, "sensor_msgs/msg/LaserScan",
                     _scan(stamp, "laser_front", 1.25)))
    messages.append(("/scan_rear", stamp, "sensor_msgs/msg/LaserScan",
                     _scan(stamp, "laser_rear", 1.25)))
    return _write_bag(path, messages)


def _value_at(result, x: float, y: float) -> int:
    col, row = result.map.world_to_cell(x, y)
    assert result.map.contains(col, row), (x, y)
    return int(result.map.occupancy[row, col])


def test_several_scan_topics_need_a_choice(tmp_path: Path) -> None:
    bag = write_two_laser_bag(tmp_path / "two.bag")
    with pytest.raises(InputError, match="/scan_front") as err:
        build_map([bag], resolution=RES)
    assert "/scan_rear" in str(err.value)


def test_scan_topics_fused_each_in_its_frame_and_accuracy(tmp_path: Path) -> None:
    bag = write_two_laser_bag(tmp_path / "two.bag")
    result = build_map(
        [bag], resolution=RES,
        read_options=ReadOptions(scan_topics=("/scan_front", "/scan_rear")),
        model=ModelSettings(topic_accuracy={"/scan_rear": 0.6}),
    )
    assert result.stats.scans_used == 2
    # front laser: one hit with the default hit probability 0.7 -> 70 percent
    assert _value_at(result, 2.45, 0.05) == 70
    # rear laser (yawed 180 degrees, so it looks along -x): its own accuracy 0.6 -> 60
    assert _value_at(result, -0.45, 0.05) == 60
    # between them, the robot's cells were passed by rays: one miss (0.4, or 1 - 0.6)
    assert _value_at(result, 1.95, 0.05) == 40
    assert _value_at(result, 0.15, 0.05) == 40


def test_one_scan_topic_chosen(tmp_path: Path) -> None:
    bag = write_two_laser_bag(tmp_path / "two.bag")
    result = build_map([bag], resolution=RES,
                       read_options=ReadOptions(scan_topics=("/scan_front",)))
    assert result.stats.scans_used == 1
    assert _value_at(result, 2.45, 0.05) == 70
    col, row = result.map.world_to_cell(-0.45, 0.05)
    assert not result.map.contains(col, row) or result.map.occupancy[row, col] == -1


def test_several_logs_into_one_map(tmp_path: Path) -> None:
    """A second log of the robot 3 m further: both walls land in the one map."""
    first = write_two_laser_bag(tmp_path / "a.bag", robot_x=1.0)
    second = write_two_laser_bag(tmp_path / "b.bag", robot_x=4.0)
    options = ReadOptions(scan_topics=("/scan_front",))
    result = build_map([first, second], resolution=RES, read_options=options)
    assert result.stats.logs == 2 and result.stats.scans_used == 2
    assert _value_at(result, 2.45, 0.05) == 70
    assert _value_at(result, 5.45, 0.05) == 70
    stamps = [stamp for stamp, _pose in result.trajectory]
    assert stamps == [T0 + 100_000_000] * 2


def test_trajectory_keeps_every_pose_in_order() -> None:
    trajectory = Trajectory()
    n = Trajectory.CHUNK * 2 + 3
    for i in range(n):
        trajectory.append(i * 10, Pose2D(i * 0.5, -i, 0.25))
    assert len(trajectory) == n
    items = list(trajectory)
    assert items[0] == (0, Pose2D(0.0, 0.0, 0.25))
    assert items[-1] == ((n - 1) * 10, Pose2D((n - 1) * 0.5, -(n - 1), 0.25))
    assert trajectory[Trajectory.CHUNK] == (Trajectory.CHUNK * 10,
                                            Pose2D(Trajectory.CHUNK * 0.5, -Trajectory.CHUNK,
                                                   0.25))
    stamps, poses = trajectory.arrays()
    assert stamps.tolist() == [i * 10 for i in range(n)]
    assert poses.shape == (n, 3)


def _write_bag(path: Path, messages: list) -> Path:
    with Writer(path) as writer:
        conns: dict[str, object] = {}
        for topic, stamp, msgtype, msg in sorted(messages, key=lambda m: m[1]):
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, msgtype, typestore=STORE)
            writer.write(conns[topic], stamp, STORE.serialize_ros1(msg, msgtype))
    return path


def _static_laser_run(bad_tf: bool = False) -> list:
    """A robot at (1, 0) with a front laser, three /tf samples; optionally one NaN sample."""
    messages = [("/tf_static", T0, "tf2_msgs/msg/TFMessage",
                 _tf(T0, "base_link", "laser_front", 0.2, 0.0))]
    for i in range(3):
        stamp = T0 + i * 100_000_000
        odom = _tf(stamp, "odom", "base_link", 1.0, 0.0)
        odom.transforms[0].transform.translation.y = 0.0
        messages.append(("/tf", stamp, "tf2_msgs/msg/TFMessage", odom))
    if bad_tf:
        broken = _tf(T0 + 150_000_000, "odom", "base_link", float("nan"), 0.0)
        messages.append(("/tf", T0 + 150_000_000, "tf2_msgs/msg/TFMessage", broken))
    stamp = T0 + 100_000_000
    messages.append(("/scan_front", stamp, "sensor_msgs/msg/LaserScan",
                     _scan(stamp, "laser_front", 1.25)))
    return messages


def test_a_nan_transform_is_a_bad_record(tmp_path: Path) -> None:
    """A NaN transform stops the build naming the message, or is skipped and counted."""
    bag = _write_bag(tmp_path / "nan.bag", _static_laser_run(bad_tf=True))
    with pytest.raises(InputError, match=r"nan.bag: /tf message 3.*non-finite"):
        build_map([bag], resolution=RES)
    result = build_map([bag], resolution=RES, read_options=ReadOptions(skip_bad=True))
    assert result.stats.bad_records == 1
    assert _value_at(result, 2.45, 0.05) == 70


def test_a_far_outlier_names_the_scans_and_suggests_max_range(tmp_path: Path) -> None:
    """One 3 km reading cannot grow a 5 cm map past 32767 cells: a data error, exit 1."""
    log = tmp_path / "far.csv"
    log.write_text("timestamp,x,y,theta,angle,distance\n0,0,0,0,0,2\n0,0,0,0,0.1,3000\n")
    with pytest.raises(InputError, match=r"far.csv: line 2.*--max-range") as err:
        build_map([log])
    assert err.value.exit_code == 1
    assert build_map([log], model=ModelSettings(max_range=10.0)).stats.scans_used == 1


def test_fixed_extents_that_miss_the_data_say_so(tmp_path: Path) -> None:
    from gridmap_cli.mapping.pipeline import Extents

    log = tmp_path / "one.csv"
    log.write_text("timestamp,x,y,theta,angle,distance\n0,0,0,0,0,2\n")
    with pytest.raises(InputError, match="none inside the fixed map"):
        build_map([log], extents=Extents(size=(10, 10), origin=(100.0, 100.0)))


def test_several_odometry_topics_need_a_choice(tmp_path: Path) -> None:
    from gridmap_cli.mapping.pipeline import PoseSettings

    messages = [m for m in _static_laser_run() if m[0] != "/tf"]
    for topic in ("/odom", "/odom_filtered"):
        for i in range(3):
            stamp = T0 + i * 100_000_000
            pose = T["geometry_msgs/msg/Pose"](
                position=T["geometry_msgs/msg/Point"](x=1.0, y=0.0, z=0.0),
                orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0))
            twist = T["geometry_msgs/msg/Twist"](
                linear=T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0),
                angular=T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0))
            odom = T["nav_msgs/msg/Odometry"](
                header=_header(stamp, "odom"), child_frame_id="base_link",
                pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=pose,
                                                               covariance=np.zeros(36)),
                twist=T["geometry_msgs/msg/TwistWithCovariance"](twist=twist,
                                                                 covariance=np.zeros(36)))
            messages.append((topic, stamp, "nav_msgs/msg/Odometry", odom))
    bag = _write_bag(tmp_path / "odoms.bag", messages)
    with pytest.raises(InputError, match="--odom-topic") as err:
        build_map([bag], resolution=RES)
    assert "/odom_filtered" in str(err.value)
    chosen = build_map([bag], resolution=RES, poses=PoseSettings(odom_topic="/odom"))
    # odometry base pose (1, 0) + the /tf_static mount 0.2 m ahead + 1.25 m: x = 2.45
    assert _value_at(chosen, 2.45, 0.05) == 70
    assert chosen.stats.pose_sources == ["odoms.bag: odom (/odom)"]


def test_info_of_a_log_without_poses_reports_why(tmp_path: Path) -> None:
    from gridmap_cli.inspection import inspect_log

    messages = [m for m in _static_laser_run() if m[0] not in ("/tf", "/tf_static")]
    bag = _write_bag(tmp_path / "scans_only.bag", messages)
    facts = inspect_log(bag, ReadOptions())
    assert str(facts["pose_source"]).startswith(f"none: {bag}: no poses")
    assert "--pose" in str(facts["pose_source"])


def test_a_build_refused_for_want_of_poses_names_the_log(tmp_path: Path) -> None:
    from gridmap_cli.errors import PoseError

    messages = [m for m in _static_laser_run() if m[0] not in ("/tf", "/tf_static")]
    bag = _write_bag(tmp_path / "scans_only.bag", messages)
    expected = rf"^{re.escape(str(bag))}: no poses for the scans.*--pose x,y,yaw"
    with pytest.raises(PoseError, match=expected):
        build_map([bag])


def test_foxglove_scans_carrying_their_own_pose_build_by_default(tmp_path: Path) -> None:
    """foxglove.LaserScan with its pose in 'world' and no other TF: the default finds it.

    Three scans from (1, 0.05) looking +x, one beam of 1.45 m: the cell at x = 2.45 gets
    three hits with p = 0.7: 0.7^3 / (0.7^3 + 0.3^3) = 0.927 -> 93.
    """
    import json

    from mcap.writer import CompressionType
    from mcap.writer import Writer as McapWriter

    path = tmp_path / "fox.mcap"
    with path.open("wb") as stream:
        writer = McapWriter(stream, compression=CompressionType.ZSTD)
        writer.start()
        schema = writer.register_schema("foxglove.LaserScan", "jsonschema", b"{}")
        channel = writer.register_channel("/lidar", "json", schema)
        for i in range(3):
            ns = T0 + i * 100_000_000
            scan = {
                "timestamp": {"sec": ns // 10**9, "nsec": ns % 10**9}, "frame_id": "world",
                "pose": {"position": {"x": 1.0, "y": 0.05, "z": 0.0},
                         "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}},
                "start_angle": 0.0, "end_angle": 0.0, "ranges": [1.45], "intensities": [],
            }
            writer.add_message(channel, ns, json.dumps(scan).encode(), ns)
        writer.finish()
    result = build_map([path], resolution=RES)
    assert result.stats.scans_used == 3
    assert result.stats.pose_sources == ["fox.mcap: tf (fixed frame world)"]
    assert _value_at(result, 2.45, 0.05) == 93


def test_time_window_counts_from_each_logs_first_scan() -> None:
    """building.csv: 60 scans at 4 Hz from t0; [5 s, 10 s) holds t0 + 5.00 .. t0 + 9.75."""
    from gridmap_cli.mapping.pipeline import TimeWindow

    sample = Path(__file__).resolve().parents[2] / "sample_logs" / "building.csv"
    window = TimeWindow(start_ns=5 * 10**9, end_ns=10 * 10**9, relative=True)
    result = build_map([sample], window=window)
    assert result.stats.scans_used == 20
    assert result.stats.skipped == {"outside_time_window": 40}
    stamps = [stamp for stamp, _pose in result.trajectory]
    t0 = 1_700_000_000 * 10**9
    assert stamps[0] == t0 + 5 * 10**9 and stamps[-1] == t0 + 9_750_000_000


def test_base_frame_chooses_what_the_trajectory_records() -> None:
    """The bag's laser sits 0.2 m ahead of base_link: recording 'laser' as the base moves
    every trajectory pose 0.2 m along its heading, and leaves the map unchanged."""
    from gridmap_cli.mapping.pipeline import PoseSettings

    sample = Path(__file__).resolve().parents[2] / "sample_logs" / "building.bag"
    default = build_map([sample])
    laser = build_map([sample], poses=PoseSettings(base_frame="laser"))
    assert np.array_equal(default.map.occupancy, laser.map.occupancy)
    for (s1, p1), (s2, p2) in zip(default.trajectory, laser.trajectory, strict=True):
        assert s1 == s2
        assert p2.x - p1.x == pytest.approx(0.2 * math.cos(p1.yaw), abs=1e-9)
        assert p2.y - p1.y == pytest.approx(0.2 * math.sin(p1.yaw), abs=1e-9)


# -- the library's own conveniences: one path, writing, progress -------------------------


SAMPLE_CSV = Path(__file__).resolve().parents[2] / "sample_logs" / "building.csv"


@pytest.mark.parametrize("given", [str(SAMPLE_CSV), SAMPLE_CSV, [str(SAMPLE_CSV)]])
def test_one_log_as_a_string_or_a_path(given: object) -> None:
    result = build_map(given)  # type: ignore[arg-type]
    assert result.stats.logs == 1 and result.stats.scans_used == 60
    assert result.stats.pose_sources == ["building.csv: inline"]


def test_result_write_makes_the_folder_and_every_file(tmp_path: Path) -> None:
    result = build_map(SAMPLE_CSV)
    written = result.write(tmp_path / "maps" / "floor1.yaml", mode="raw")
    names = ["floor1.pgm", "floor1.png", "floor1.yaml", "floor1.npy", "floor1.logodds.npz",
             "floor1.trajectory.csv"]
    assert written == [tmp_path / "maps" / name for name in names]
    assert sorted(p.name for p in (tmp_path / "maps").iterdir()) == sorted(names)
    assert np.array_equal(np.load(tmp_path / "maps" / "floor1.npy"), result.map.occupancy)
    assert "mode: raw" in (tmp_path / "maps" / "floor1.yaml").read_text()


def test_a_failed_write_removes_the_folders_it_made(tmp_path: Path) -> None:
    from gridmap_cli.errors import ParameterError

    result = build_map(SAMPLE_CSV)
    with pytest.raises(ParameterError, match="unknown map mode"):
        result.write(tmp_path / "a" / "b" / "m", mode="fancy")
    assert list(tmp_path.iterdir()) == []


class _CountingReader:
    """A reader of ``n`` posed scans that reports its progress as a bag reader would."""

    format_name = "csv"  # a format whose scans carry their poses

    def __init__(self, path: Path, n: int) -> None:
        from gridmap_cli.readers.base import ReadStats

        self.path, self.options, self.read_stats, self.n, self.done = path, ReadOptions(), \
            ReadStats(), n, 0

    def __enter__(self) -> _CountingReader:
        return self

    def __exit__(self, *exc: object) -> None:
        pass

    def events(self, plan: object = None) -> Iterator[Scan]:
        for i in range(self.n):
            self.done = i + 1
            yield Scan(i * 10**8, np.array([0.0]), np.array([1.0]), 0.0, 10.0,
                       pose=Pose2D(0.0, 0.0, 0.0), where=f"{self.path.name}: scan {i}")

    def progress(self) -> ReadProgress:
        return ReadProgress(self.done, self.n, "messages")


def test_progress_reports_the_readers_position_and_the_stages(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from gridmap_cli.mapping import pipeline

    monkeypatch.setattr(pipeline, "open_log",
                        lambda path, options, format_name: _CountingReader(path, 600))
    seen: list[tuple[str, str, int, object]] = []

    def on_progress(stats: object) -> None:
        seen.append((stats.log_name, stats.stage,  # type: ignore[attr-defined]
                     stats.log_number, stats.read))  # type: ignore[attr-defined]

    result = build_map([tmp_path / "a.bag", tmp_path / "b.bag"], on_progress=on_progress)
    assert result.stats.scans_used == 1200
    # batches done call back too: the distinct positions, at the start, every 256 events
    # and at the end, for each log in turn
    reads = list(dict.fromkeys((name, read.done, read.total) for name, stage, _n, read in seen
                               if stage == "reading" and read is not None))
    assert reads == [(name, done, 600) for name in ("a.bag", "b.bag")
                     for done in (0, 256, 512, 600)]
    stages = [stage for _name, stage, _n, _read in seen]
    assert "ray casting the last scans" in stages
    assert stages[-1] == "cropping the map"
    assert {number for name, _s, number, _r in seen if name == "b.bag"} == {2}


def test_info_reports_the_readers_progress(monkeypatch: pytest.MonkeyPatch,
                                           tmp_path: Path) -> None:
    from gridmap_cli import inspection

    monkeypatch.setattr(inspection, "open_log",
                        lambda path, options, format_name: _CountingReader(path, 300))
    monkeypatch.setattr(_CountingReader, "describe", lambda self: _described(self.path),
                        raising=False)
    seen: list[tuple[int, int | None]] = []
    facts = inspection.inspect_log(tmp_path / "a.bag", ReadOptions(),
                                   on_progress=lambda read: seen.append((read.done, read.total)))
    assert facts["scans"] == 300
    assert list(dict.fromkeys(seen)) == [(0, 300), (256, 300), (300, 300)]


def _described(path: Path) -> object:
    from gridmap_cli.readers.base import LogInfo

    return LogInfo(path=path, format="csv")


def test_a_second_pass_posed_from_the_first_ones_base_poses_gives_the_same_scans() -> None:
    """The shape pose correction plugs into: a pass's posed scans give base poses, and a
    plan posed from them (as --trajectory) poses every scan the same, mount included."""
    from gridmap_cli.mapping.pipeline import BuildStats, PoseSettings, posed_scans
    from gridmap_cli.mapping.planning import plan_log
    from gridmap_cli.readers.registry import open_log

    log = Path(__file__).resolve().parents[2] / "sample_logs" / "building.bag"
    with open_log(log, ReadOptions()) as reader:
        plan = plan_log(reader, PoseSettings(), ReadOptions())
        assert plan.source == "tf"
        first = list(posed_scans(reader, plan, BuildStats()))
        corrected = [(p.scan.stamp_ns, p.base_pose) for p in first]
        again = plan.with_trajectory(corrected)
        assert (again.source, again.describe()) == ("trajectory", "trajectory")
        second = list(posed_scans(reader, again, BuildStats()))
    assert len(first) == len(second) == 60
    for a, b in zip(first, second, strict=True):
        assert a.scan.stamp_ns == b.scan.stamp_ns
        assert b.base_pose == a.base_pose
        assert abs(b.sensor_pose.x - a.sensor_pose.x) < 1e-9
        assert abs(b.sensor_pose.y - a.sensor_pose.y) < 1e-9


def test_a_plan_posed_from_a_trajectory_file_can_be_read_twice(tmp_path: Path) -> None:
    """A LogPlan is data: each pass reads its trajectory file from the start."""
    from gridmap_cli.mapping.pipeline import BuildStats, PoseSettings, posed_scans
    from gridmap_cli.mapping.planning import plan_log
    from gridmap_cli.readers.registry import open_log
    from gridmap_cli.trajectories import write_trajectory_csv

    log = Path(__file__).resolve().parents[2] / "sample_logs" / "building.bag"
    first = build_map(log, kernel="thread")
    path = write_trajectory_csv(tmp_path / "t.csv", list(first.trajectory))
    poses = PoseSettings(trajectory=path)
    with open_log(log, ReadOptions()) as reader:
        plan = plan_log(reader, poses, ReadOptions())
        passes = [[p.base_pose for p in posed_scans(reader, plan, BuildStats())]
                  for _ in range(2)]
    assert len(passes[0]) == first.stats.scans_used == 60
    assert passes[1] == passes[0]
