"""``gridmap build --correct``: pose correction wired into the build (issue 13).

The logs are simulated (sample_logs/simulator.py: the building, a route driving a loop
twice, odometry with a scale error, a heading bias and noise per metre) and written as
MCAP with mcap's own writer, as the bundled samples are. The truth is the simulator's:
its poses and its walls (``truth_grid``).
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from gridmap_cli.cli.progress import ProgressLine
from gridmap_cli.core.records import GridMap
from gridmap_cli.loop_closures import read_loops_csv
from gridmap_cli.mapping.settings import BuildStats
from gridmap_cli.maps.rendering import LOOP_COLOR, render_map
from gridmap_cli.readers.base import ReadProgress
from gridmap_cli.trajectories import format_tum, read_tum
from sample_logs import simulator
from sample_logs.make_robot_logs import write_ros2_mcap

from .helpers import ROOT, SAMPLES, fails, ok, run

N_SCANS = 600
MAX_RANGE = 8.0


def _write_log(path: Path, *, odometry: bool, n_scans: int = N_SCANS, waypoints=None,
               start: tuple[float, float, float] | None = None, seed: int = 0) -> np.ndarray:
    """A simulated run as MCAP: /scan (frame base_link) and, with ``odometry``, /odom.

    The loop route by default; ``start``: the odometry begins there (``simulator.rebase``).
    Returns the true ``(n, 4)`` poses ``(stamp_ns, x, y, yaw)`` (the stamps as float: use
    :func:`_stamps` for the exact ones).
    """
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    t = store.types
    truth = simulator.trajectory(n_scans, waypoints or simulator.LOOP_WAYPOINTS)
    odo = simulator.drifting_odometry(truth, seed=seed)
    if start is not None:
        odo = simulator.rebase(odo, start)
    angles = simulator.scan_angles(360)
    zero36 = np.zeros(36)

    def header(ns: int, frame: str):
        stamp = t["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9)
        return t["std_msgs/msg/Header"](stamp=stamp, frame_id=frame)

    records = []
    for i, ((time_s, x, y, yaw), (ox, oy, oa)) in enumerate(zip(truth, odo, strict=True)):
        ns = simulator.stamp_ns(time_s)
        if odometry:
            v3 = t["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0)
            records.append(("/odom", "nav_msgs/msg/Odometry", ns, t["nav_msgs/msg/Odometry"](
                header=header(ns, "odom"), child_frame_id="base_link",
                pose=t["geometry_msgs/msg/PoseWithCovariance"](
                    pose=t["geometry_msgs/msg/Pose"](
                        position=t["geometry_msgs/msg/Point"](x=ox, y=oy, z=0.0),
                        orientation=t["geometry_msgs/msg/Quaternion"](
                            x=0.0, y=0.0, z=math.sin(oa / 2), w=math.cos(oa / 2))),
                    covariance=zero36),
                twist=t["geometry_msgs/msg/TwistWithCovariance"](
                    twist=t["geometry_msgs/msg/Twist"](linear=v3, angular=v3),
                    covariance=zero36))))
        ranges = simulator.add_noise(simulator.cast(x, y, yaw, angles, MAX_RANGE), 0.01,
                                     seed=i).astype(np.float32)
        records.append(("/scan", "sensor_msgs/msg/LaserScan", ns + 1000,
                        t["sensor_msgs/msg/LaserScan"](
                            header=header(ns, "base_link"), angle_min=float(angles[0]),
                            angle_max=float(angles[-1]),
                            angle_increment=float(angles[1] - angles[0]), time_increment=0.0,
                            scan_time=0.25, range_min=0.05, range_max=MAX_RANGE,
                            ranges=ranges, intensities=np.zeros(0, dtype=np.float32))))
    write_ros2_mcap(path, store, records, "tests/cli/test_correct.py", 256 * 1024)
    return np.asarray([(simulator.stamp_ns(s), x, y, a) for s, x, y, a in truth])


def _stamps(prefix: Path) -> list[int]:
    """The exact stamps of a trajectory CSV (float64 cannot hold them)."""
    lines = Path(f"{prefix}.trajectory.csv").read_text().splitlines()[1:]
    return [int(line.split(",")[0]) for line in lines]


TRUE_STAMPS = [simulator.stamp_ns(s) for s, *_ in
               simulator.trajectory(N_SCANS, simulator.LOOP_WAYPOINTS)]


def _trajectory(prefix: Path) -> np.ndarray:
    return np.genfromtxt(f"{prefix}.trajectory.csv", delimiter=",", skip_header=1,
                         dtype=np.float64)


def _map(prefix: Path) -> GridMap:
    from gridmap_cli.maps.loading import load_map

    return load_map(Path(f"{prefix}.yaml")).map


def _wall_agreement(grid: GridMap) -> float:
    """Share of the map's occupied cells within one cell of a true wall."""
    occupied = grid.occupancy == 100
    truth, _inside = simulator.truth_grid(grid.resolution, grid.origin[:2],
                                          occupied.shape)
    near = truth.copy()
    near[1:, :] |= truth[:-1, :]
    near[:-1, :] |= truth[1:, :]
    near[:, 1:] |= truth[:, :-1]
    near[:, :-1] |= truth[:, 1:]
    return float((occupied & near).sum() / occupied.sum())


@pytest.fixture(scope="module")
def corrected(tmp_path_factory: pytest.TempPathFactory):
    """The drifting log built twice, as it is and ``--correct``ed (with ``--json``)."""
    folder = tmp_path_factory.mktemp("correct")
    log = folder / "drift.mcap"
    truth = _write_log(log, odometry=True)
    ok(run("build", log, "-o", folder / "raw", "-q"))
    result = ok(run("build", log, "--correct", "--json", "-o", folder / "fixed"))
    return folder, log, truth, result


def test_corrected_trajectory_is_close_to_the_truth_and_odometry_is_not(corrected) -> None:
    folder, _log, truth, _result = corrected
    raw, fixed = _trajectory(folder / "raw"), _trajectory(folder / "fixed")
    assert _stamps(folder / "raw") == _stamps(folder / "fixed") == TRUE_STAMPS
    raw_error = np.hypot(raw[:, 1] - truth[:, 1], raw[:, 2] - truth[:, 2])
    error = np.hypot(fixed[:, 1] - truth[:, 1], fixed[:, 2] - truth[:, 2])
    # odometry drifts by decimetres over the two laps; the corrected poses stay within
    # a few centimetres of the truth (both start at the true first pose)
    assert raw_error.max() > 0.5
    assert error.mean() < 0.05 and error.max() < 0.15
    yaw_error = np.abs(np.angle(np.exp(1j * (fixed[:, 3] - truth[:, 3]))))
    assert np.degrees(yaw_error).max() < 2.0


def test_corrected_map_matches_the_walls_better(corrected) -> None:
    folder, *_ = corrected
    raw, fixed = _wall_agreement(_map(folder / "raw")), _wall_agreement(_map(folder / "fixed"))
    assert fixed > 0.95
    assert fixed > raw + 0.1


def test_json_says_what_correction_did(corrected) -> None:
    _folder, log, _truth, result = corrected
    summary = json.loads(result.stdout)
    (c,) = summary["correction"]
    assert c["log"] == str(log)
    assert c["scans"] == N_SCANS == summary["scans_used"]
    assert 50 < c["keyframes"] <= N_SCANS
    assert c["submaps"] >= 2
    loops = c["loop_closures"]
    assert loops["accepted"] >= 1 and loops["tried"] >= loops["accepted"]
    assert loops["rejected"] >= 0
    assert math.isfinite(c["final_error"]) and c["final_error"] >= 0
    assert {"matching", "optimisation"} <= set(c["seconds"])
    assert 0 < c["map_seconds"] < summary["seconds"]
    assert all(v >= 0 for v in c["seconds"].values())
    assert c["odometry_kept_s"] == [] and c["failed_stretches_ns"] == []
    assert summary["pose_sources"] == ["drift.mcap: odom (/odom), corrected"]
    files = {Path(f).name for f in summary["files"]}
    assert {"fixed.trajectory.csv", "fixed.trajectory.tum", "fixed.loops.csv"} <= files
    line = result.stderr.splitlines()[-1]
    assert "correction (drift.mcap): 600 scans" in line
    assert f"{loops['accepted']} accepted" in line


def test_tum_file_is_the_csv_trajectory_with_yaw_quaternions(corrected) -> None:
    folder, *_ = corrected
    csv = _trajectory(folder / "fixed")
    lines = Path(f"{folder / 'fixed'}.trajectory.tum").read_text().splitlines()
    assert len(lines) == len(csv)
    stamps = _stamps(folder / "fixed")
    for line, stamp, (_t, x, y, yaw) in zip(lines, stamps, csv, strict=True):
        t, *values = line.split()
        assert t == f"{stamp // 10**9}.{stamp % 10**9:09d}"
        tx, ty, tz, qx, qy, qz, qw = map(float, values)
        assert (tx, ty, tz, qx, qy) == (x, y, 0.0, 0.0, 0.0)
        assert (qz, qw) == pytest.approx((math.sin(yaw / 2), math.cos(yaw / 2)), abs=1e-15)
    # and gridmap reads it back as the same trajectory
    back = list(read_tum(f"{folder / 'fixed'}.trajectory.tum"))
    assert [s for s, _ in back] == stamps


def test_tum_format_by_hand() -> None:
    stamps = np.asarray([1_700_000_000_000_000_001, 5, 2_000_000_000], dtype=np.int64)
    poses = np.asarray([(1.5, -2.0, math.pi / 2), (0.0, 0.0, 0.0), (3.0, 4.0, math.pi)])
    lines = format_tum(stamps, poses).splitlines()
    h = math.sqrt(0.5)
    t, *v = lines[0].split()
    assert t == "1700000000.000000001"
    assert [float(f) for f in v] == pytest.approx([1.5, -2.0, 0.0, 0.0, 0.0, h, h])
    assert lines[1].split()[0] == "0.000000005"
    assert lines[1].split()[1:] == ["0.0", "0.0", "0.0", "0.0", "0.0", "0.0", "1.0"]
    t, *v = lines[2].split()
    assert t == "2.000000000"
    assert [float(f) for f in v] == pytest.approx([3.0, 4.0, 0.0, 0.0, 0.0, 1.0, 0.0])


def test_loops_file_ties_places_that_are_near_in_truth(corrected) -> None:
    folder, _log, truth, result = corrected
    loops = read_loops_csv(f"{folder / 'fixed'}.loops.csv")
    accepted = json.loads(result.stdout)["correction"][0]["loop_closures"]["accepted"]
    assert len(loops) == accepted
    traj = _trajectory(folder / "fixed")
    index = {s: i for i, s in enumerate(TRUE_STAMPS)}
    for c in loops:
        a, b = index[c.stamp_a_ns], index[c.stamp_b_ns]
        assert b - a > 100  # a loop: far apart in time
        assert 0.55 <= c.score <= 1.0
        assert c.a == (traj[a, 1], traj[a, 2]) and c.b == (traj[b, 1], traj[b, 2])
        # near in the world: the submap's first keyframe and the matched one saw one place
        assert math.hypot(truth[a, 1] - truth[b, 1], truth[a, 2] - truth[b, 2]) < 8.0


def test_rebuild_from_the_corrected_trajectory_is_the_same_map(corrected) -> None:
    folder, log, *_ = corrected
    ok(run("build", log, "--trajectory", f"{folder / 'fixed'}.trajectory.csv", "-o",
           folder / "again", "-q"))
    a, b = _map(folder / "fixed"), _map(folder / "again")
    assert (a.width, a.height, a.origin) == (b.width, b.height, b.origin)
    assert np.array_equal(a.occupancy, b.occupancy)
    assert np.array_equal(np.load(f"{folder / 'fixed'}.npy"), np.load(f"{folder / 'again'}.npy"))


def test_scan_only_log_is_posed_by_scan_matching(tmp_path: Path) -> None:
    log = tmp_path / "scans.mcap"
    truth = _write_log(log, odometry=False)
    fails(run("build", log, "-o", tmp_path / "no"), 1, "no poses for the scans")
    result = ok(run("build", log, "--correct", "--json", "-o", tmp_path / "yes"))
    summary = json.loads(result.stdout)
    assert summary["pose_sources"] == ["scans.mcap: none (scan matching alone), corrected"]
    got = _trajectory(tmp_path / "yes")
    # the map frame is the first scan's: move the truth there
    x0, y0, a0 = truth[0, 1:]
    c, s = math.cos(a0), math.sin(a0)
    dx, dy = truth[:, 1] - x0, truth[:, 2] - y0
    want_x, want_y = c * dx + s * dy, -s * dx + c * dy
    assert got[0, 1:] == pytest.approx([0.0, 0.0, 0.0], abs=1e-12)
    error = np.hypot(got[:, 1] - want_x, got[:, 2] - want_y)
    assert error.mean() < 0.1


def test_progress_reports_each_stage(corrected) -> None:
    from gridmap_cli.mapping.pipeline import build_map
    from gridmap_cli.slam import CorrectionSettings

    _folder, log, *_ = corrected
    seen: list[tuple[str, str | None, int | None]] = []

    def on_progress(stats: BuildStats) -> None:
        read = stats.read
        seen.append((stats.phase, read.unit if read else None, read.total if read else None))

    build_map(log, correct=CorrectionSettings(), on_progress=on_progress, kernel="thread")
    phases = list(dict.fromkeys(phase for phase, _unit, _total in seen))
    assert phases == ["correcting: matching", "correcting: loop search",
                      "correcting: optimisation", "map"]
    assert ("correcting: loop search", "keyframes") in {(p, u) for p, u, _ in seen}
    assert all(total for phase, _u, total in seen if phase != "map")


def test_progress_line_shows_the_stage_its_percentage_and_time_left() -> None:
    line = ProgressLine(enabled=False)
    stats = BuildStats(log_name="drift.mcap", log_number=1, log_count=1,
                       phase="correcting: loop search")
    stats.read = ReadProgress(50, 200, "keyframes")
    line.update(stats)
    line.text(now=line.started)  # the stage starts now
    text = line.text(now=line.started + 4.0)
    assert "correcting: loop search" in text and "25% (50/200 keyframes)" in text
    assert "scans used" not in text  # none are, yet
    assert "about 12 s left" in text  # 50 in 4 s: 150 more in 12 s
    stats.phase = "map"  # the next stage's time left counts from its own start
    stats.read = ReadProgress(10, 100, "messages")
    text = line.text(now=line.started + 6.0)
    assert "map" in text and "left" not in text  # measured too briefly to tell
    assert "0 scans used" in text
    assert "about 18 s left" in line.text(now=line.started + 8.0)


@pytest.mark.parametrize(("extra", "fragment"), [
    (["--trajectory", "PLACEHOLDER"], "--trajectory"),
    (["--pose", "0,0,0"], "--pose"),
    (["--workers", "2"], "--workers"),
])
def test_bad_usage_exits_2(tmp_path: Path, extra: list[str], fragment: str) -> None:
    traj = tmp_path / "t.csv"
    traj.write_text("stamp_ns,x,y,yaw\n0,0.0,0.0,0.0\n")
    args = [str(traj) if a == "PLACEHOLDER" else a for a in extra]
    result = run("build", SAMPLES / "building.bag", "--correct", *args, "-o", tmp_path / "m")
    line = fails(result, 2, fragment)
    assert "--correct" in line
    assert not list(tmp_path.glob("m.*"))


def _per_log(prefix: Path, stem: str) -> np.ndarray:
    return np.genfromtxt(f"{prefix}.{stem}.trajectory.csv", delimiter=",", skip_header=1,
                         dtype=np.float64)


def test_two_robots_are_joined_into_one_map(corrected, tmp_path: Path) -> None:
    # robot A is the drifting loop; robot B drives it the other way round, its odometry
    # starting at its own origin (0, 0, 0): joined by the search with no prior
    _, log_a, truth_a, _ = corrected
    log_b = tmp_path / "second.mcap"
    truth_b = _write_log(log_b, odometry=True, n_scans=300, seed=1, start=(0.0, 0.0, 0.0),
                         waypoints=simulator.SECOND_ROBOT_WAYPOINTS)
    result = ok(run("build", log_a, log_b, "--correct", "--json", "-o", tmp_path / "both"))
    summary = json.loads(result.stdout)
    joined = summary["joined"]
    assert joined["groups"] == [[str(log_a), str(log_b)]] and joined["unjoined"] == []
    assert [(j["log"], j["to"]) for j in joined["joins"]] == [(str(log_b), str(log_a))]
    assert joined["joins"][0]["closures"] >= 10
    assert "second.mcap joined to drift.mcap by" in result.stderr
    # each log's trajectory in its own files, in the first log's frame: the truth's
    for stem, truth in (("drift", truth_a), ("second", truth_b)):
        poses = _per_log(tmp_path / "both", stem)
        assert len(poses) == len(truth)
        errors = np.hypot(poses[:, 1] - truth[:, 1], poses[:, 2] - truth[:, 2])
        assert errors.mean() < 0.06 and errors.max() < 0.15
        tum = list(read_tum(tmp_path / f"both.{stem}.trajectory.tum"))
        assert len(tum) == len(truth)
    # the combined trajectory has both logs, in log order
    assert len(_trajectory(tmp_path / "both")) == len(truth_a) + len(truth_b)
    assert not (tmp_path / "both.trajectory.tum").exists()
    # the loops file names the logs; closures between them are there
    loops = read_loops_csv(tmp_path / "both.loops.csv")
    assert {(c.log_a, c.log_b) for c in loops} >= {("drift", "second")}
    assert _wall_agreement(_map(tmp_path / "both")) > 0.95
    # a rebuild of one log from its own file poses it as the joined build did
    ok(run("build", log_b, "--trajectory", tmp_path / "both.second.trajectory.csv", "-q",
           "-o", tmp_path / "again"))
    assert np.array_equal(_trajectory(tmp_path / "again"), _per_log(tmp_path / "both", "second"))


def test_a_log_that_cannot_be_joined_is_built_at_its_own_poses(corrected,
                                                                 tmp_path: Path) -> None:
    _, log_a, _, _ = corrected
    log_c = tmp_path / "north.mcap"
    truth_c = _write_log(log_c, odometry=True, n_scans=100, seed=2,
                         waypoints=simulator.NORTH_ROOMS_WAYPOINTS)
    result = ok(run("build", log_a, log_c, "--correct", "--json", "-o", tmp_path / "apart"))
    summary = json.loads(result.stdout)
    assert summary["joined"]["unjoined"] == [str(log_c)]
    assert summary["joined"]["joins"] == []
    warnings = [w for w in summary["warnings"] if "not joined" in w]
    assert len(warnings) == 1 and str(log_c) in warnings[0]
    assert f"warning: {log_c}: not joined" in result.stderr
    # both logs are in the map; the unjoined one where its odometry (which starts at the
    # true pose here) puts it, corrected by its own matching
    poses = _per_log(tmp_path / "apart", "north")
    assert np.hypot(poses[:, 1] - truth_c[:, 1], poses[:, 2] - truth_c[:, 2]).mean() < 0.3
    assert summary["scans_used"] == N_SCANS + 100


def test_without_gtsam_a_one_line_install_hint(tmp_path: Path) -> None:
    code = ("import sys; sys.modules['gtsam'] = None; "
            "from gridmap_cli.cli.main import cli; cli()")
    done = subprocess.run(
        [sys.executable, "-c", code, "build", str(SAMPLES / "building.bag"), "--correct",
         "-o", str(tmp_path / "m")], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert done.returncode == 2, done.stderr
    assert done.stderr.strip().splitlines() == [
        "gridmap: error: pose correction needs GTSAM: pip install 'gridmap-cli[correct]'"]
    assert not list(tmp_path.glob("m.*"))


def test_render_draws_loop_closures_where_they_are(tmp_path: Path) -> None:
    occupancy = np.zeros((20, 40), dtype=np.int8)  # free, 0.1 m cells, origin (0, 0)
    grid = GridMap(occupancy, 0.1, (0.0, 0.0))
    # one closure from (0.55, 1.05) to (3.55, 1.05): row 20 - 1 - 10 = 9, columns 5..35
    picture = render_map(grid, loops=[((0.55, 1.05), (3.55, 1.05))], scale_bar=False)
    assert picture.shape == (20, 40, 3)
    assert tuple(picture[9, 20]) == LOOP_COLOR
    assert tuple(picture[9, 5]) == LOOP_COLOR and tuple(picture[9, 35]) == LOOP_COLOR
    assert tuple(picture[9, 37]) != LOOP_COLOR and tuple(picture[5, 20]) != LOOP_COLOR
    assert int((picture == np.asarray(LOOP_COLOR, dtype=np.uint8)).all(axis=2).sum()) == 31


def test_render_loop_closures_beside_the_map(corrected, tmp_path: Path) -> None:
    folder, *_ = corrected
    out = tmp_path / "loops.png"
    ok(run("render", f"{folder / 'fixed'}.yaml", "--loop-closures", "-o", out))
    from PIL import Image

    picture = np.asarray(Image.open(out).convert("RGB"))
    grid = _map(folder / "fixed")
    loops = read_loops_csv(f"{folder / 'fixed'}.loops.csv")
    for c in loops:
        mx, my = (c.a[0] + c.b[0]) / 2, (c.a[1] + c.b[1]) / 2  # the line's middle
        col = math.floor((mx - grid.origin[0]) / grid.resolution)
        row = grid.height - 1 - math.floor((my - grid.origin[1]) / grid.resolution)
        patch = picture[max(0, row - 1):row + 2, max(0, col - 1):col + 2]
        assert (patch == np.asarray(LOOP_COLOR, dtype=np.uint8)).all(axis=2).any()
    fails(run("render", f"{folder / 'raw'}.yaml", "--loop-closures", "-o", out), 1,
          "no loop closures beside the map")


def test_reader_warnings_are_counted_once(real_logs: Path, tmp_path: Path) -> None:
    bag = real_logs / "ros1_bags" / "hokuyo-scan-only-bad-index.bag"
    result = ok(run("build", bag, "--correct", "--json", "-o", tmp_path / "h"))
    warnings = json.loads(result.stdout)["warnings"]
    index = [w for w in warnings if "index record" in w]
    assert len(index) == 2 and len(set(index)) == 2
    assert sum("index record" in line for line in result.stderr.splitlines()) == 2


def test_intel_corrected_build_meets_the_relations(real_logs: Path, tmp_path: Path) -> None:
    """The real Intel lab bag, whole: ``build --correct`` (about 40 s here) scored with the
    Freiburg relations as benchmarks/bench_correct.py scores it."""
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from bench_correct import read_relations, relation_errors

    bag = real_logs / "ros1_bags" / "intel.orig.bag"
    result = ok(run("build", bag, "--correct", "--json", "-o", tmp_path / "intel", "-q"))
    (c,) = json.loads(result.stdout)["correction"]
    assert c["loop_closures"]["accepted"] > 100
    stamps = np.asarray(_stamps(tmp_path / "intel"), dtype=np.int64)
    poses = _trajectory(tmp_path / "intel")
    relations = read_relations(real_logs / "relations" / "intel.relations")
    trans, rot = relation_errors((stamps - stamps[0]) / 1e9, poses[:, 1], poses[:, 2],
                                 poses[:, 3], np.column_stack([
                                     relations[:, :2] - stamps[0] / 1e9, relations[:, 2:]]))
    # measured: 0.038 +- 0.037 m, 0.57 +- 0.96 deg (odometry: 7.4 m, 39 deg; 36-51 s here)
    assert trans.mean() < 0.06 and rot.mean() < 0.8


def test_bad_records_are_counted_once(tmp_path: Path) -> None:
    lines = (SAMPLES / "building.csv").read_text().splitlines(keepends=True)
    lines[500] = "not,a,scan,line,at,all\n"
    log = tmp_path / "bad.csv"
    log.write_text("".join(lines))
    plain = json.loads(ok(run("build", log, "--skip-bad", "--json", "-o", tmp_path / "a",
                              "-q")).stdout)
    fixed = json.loads(ok(run("build", log, "--skip-bad", "--correct", "--json", "-o",
                              tmp_path / "b", "-q")).stdout)
    assert plain["bad_records_skipped"] == fixed["bad_records_skipped"] == 1
    assert fixed["warnings"] == plain["warnings"]
