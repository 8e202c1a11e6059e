"""``gridmap build A B --trajectory ...``: one trajectory per log, or one run for all.

Two robots recorded at the same time (sample_logs/simulator.py: the loop, and the loop
driven the other way round) as MCAP logs with their odometry. A first build poses them
from their odometry and writes the combined ``PREFIX.trajectory.csv``; cut into one file
per log it is what a corrected build writes as ``PREFIX.<stem>.trajectory.csv``. A
rebuild from those must pose every scan where the first build did: the same map, cell for
cell. The combined file (the second robot's stamps start again) must be refused for two
logs: it would pose the second robot at the first one's poses of the same stamps.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from gridmap_cli.errors import ParameterError
from gridmap_cli.mapping.planning import check_trajectories
from gridmap_cli.mapping.settings import PoseSettings
from sample_logs import simulator

from .helpers import fails, ok, run
from .test_correct import _write_log

N_SCANS = 120
HEADER = "stamp_ns,x,y,yaw\n"


@pytest.fixture(scope="module")
def two_robots(tmp_path_factory) -> tuple[Path, Path, Path]:
    """Two same-time logs and the first build's prefix (its map and trajectory)."""
    folder = tmp_path_factory.mktemp("robots")
    log_a, log_b = folder / "loop.mcap", folder / "other.mcap"
    _write_log(log_a, odometry=True, n_scans=N_SCANS)
    _write_log(log_b, odometry=True, n_scans=N_SCANS, seed=1,
               waypoints=simulator.SECOND_ROBOT_WAYPOINTS)
    ok(run("build", log_a, log_b, "-q", "-o", folder / "first"))
    return log_a, log_b, folder / "first"


def _rows(prefix: Path) -> list[str]:
    return Path(f"{prefix}.trajectory.csv").read_text().splitlines()[1:]


def _per_log(two_robots, folder: Path) -> tuple[Path, Path]:
    """The first build's trajectory cut into one file per log (the logs' scans in order)."""
    _, _, first = two_robots
    rows = _rows(first)
    assert len(rows) == 2 * N_SCANS
    files = folder / "loop.trajectory.csv", folder / "other.trajectory.csv"
    for path, part in zip(files, (rows[:N_SCANS], rows[N_SCANS:]), strict=True):
        path.write_text(HEADER + "\n".join(part) + "\n")
    return files


def _occupancy(prefix: Path) -> np.ndarray:
    return np.load(f"{prefix}.npy")


def test_the_combined_trajectory_goes_back_in_time(two_robots) -> None:
    # the premise: robots recorded at the same time, the second 10 m and more away
    _, _, first = two_robots
    stamps = np.asarray([int(row.split(",")[0]) for row in _rows(first)])
    assert stamps[N_SCANS] < stamps[N_SCANS - 1]
    assert np.array_equal(stamps[:N_SCANS], stamps[N_SCANS:])


def test_one_trajectory_per_log_rebuilds_the_same_map(two_robots, tmp_path: Path) -> None:
    log_a, log_b, first = two_robots
    traj_a, traj_b = _per_log(two_robots, tmp_path)
    ok(run("build", log_a, log_b, "--trajectory", traj_a, "--trajectory", traj_b, "-q",
           "-o", tmp_path / "again"))
    assert np.array_equal(_occupancy(tmp_path / "again"), _occupancy(first))
    assert _rows(tmp_path / "again") == _rows(first)
    # swapped, each robot is posed on the other's path: another map (the pairing counts)
    ok(run("build", log_a, log_b, "--trajectory", traj_b, "--trajectory", traj_a, "-q",
           "-o", tmp_path / "swapped"))
    swapped = _occupancy(tmp_path / "swapped")
    assert swapped.shape != _occupancy(first).shape or not np.array_equal(
        swapped, _occupancy(first))


def test_per_log_trajectories_in_parts_on_workers(two_robots, tmp_path: Path) -> None:
    log_a, log_b, first = two_robots
    traj_a, traj_b = _per_log(two_robots, tmp_path)
    ok(run("build", log_a, log_b, "--trajectory", traj_a, "--trajectory", traj_b,
           "--workers", "1", "-q", "-o", tmp_path / "parts"))
    assert np.array_equal(_occupancy(tmp_path / "parts"), _occupancy(first))


def test_one_file_of_two_runs_for_two_logs_is_refused(two_robots, tmp_path: Path) -> None:
    log_a, log_b, first = two_robots
    combined = Path(f"{first}.trajectory.csv")
    result = run("build", log_a, log_b, "--trajectory", combined, "-o", tmp_path / "wrong")
    line = fails(result, 2, str(combined))
    # line 1 is the header, lines 2..N+1 the first log's scans
    assert f"line {N_SCANS + 2}: time goes back" in line
    assert "pass one --trajectory per log" in line
    assert "PREFIX.<log stem>.trajectory.csv" in line
    assert not list(tmp_path.glob("wrong.*"))
    # one log may take it (the first robot's log), with a warning: it is posed from the
    # first run, wrong for the second robot's log
    for log in (log_a, log_b):
        result = ok(run("build", log, "--trajectory", combined, "-o", tmp_path / "one"))
        assert (f"warning: {combined}: line {N_SCANS + 2}: time goes back" in result.stderr)
        assert "posed from the first run" in result.stderr


@pytest.mark.parametrize("count", [2, 3])
def test_trajectories_not_one_per_log_are_refused(two_robots, tmp_path: Path,
                                                  count: int) -> None:
    log_a, _, _ = two_robots
    traj_a, _ = _per_log(two_robots, tmp_path)
    logs = [log_a] * (count - 1)  # one log fewer than trajectories
    result = run("build", *logs, *["--trajectory", traj_a] * count, "-o", tmp_path / "m")
    line = fails(result, 2, f"{count} trajectories (--trajectory) for {count - 1} log")
    assert "one per log" in line
    assert not list(tmp_path.glob("m.*"))


def test_export_pairs_the_trajectories_with_its_logs(two_robots, tmp_path: Path) -> None:
    log_a, log_b, first = two_robots
    combined = Path(f"{first}.trajectory.csv")
    result = run("export", f"{first}.yaml", "-o", tmp_path / "out.mcap", "--log", log_a,
                 "--log", log_b, "--trajectory", combined)
    fails(result, 2, "pass one --trajectory per log")
    traj_a, traj_b = _per_log(two_robots, tmp_path)
    done = ok(run("export", f"{first}.yaml", "-o", tmp_path / "out.mcap", "--log", log_a,
                  "--log", log_b, "--trajectory", traj_a, "--trajectory", traj_b, "--json"))
    assert '"off_trajectory": 0' in done.stdout


def test_one_run_split_into_consecutive_logs_keeps_one_file(tmp_path: Path) -> None:
    run_file = tmp_path / "run.csv"
    run_file.write_text(HEADER + "1,0.0,0.0,0.0\n2,1.0,0.0,0.0\n2,1.0,0.5,0.0\n3,2.0,0.0,0.0\n")
    # equal stamps are no step back
    assert check_trajectories(PoseSettings(trajectory=run_file), 2) is None
    tum = tmp_path / "run.tum"
    tum.write_text("# t x y z qx qy qz qw\n1.0 0 0 0 0 0 0 1\n\n0.5 1 0 0 0 0 0 1\n")
    with pytest.raises(ParameterError, match=rf"{tum}: line 4: time goes back"):
        check_trajectories(PoseSettings(trajectory=tum), 2)
    assert "posed from the first run" in (check_trajectories(PoseSettings(trajectory=tum), 1)
                                           or "")
    assert check_trajectories(PoseSettings(trajectory=run_file), 1) is None
