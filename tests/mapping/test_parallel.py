"""Parallel builds: parts composed in order give the serial map (bit for bit for one part)."""

from __future__ import annotations

import itertools
import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from gridmap_cli.errors import InputError, ParameterError
from gridmap_cli.mapping.parallel import build_parallel
from gridmap_cli.mapping.parts import BuildJob, plan_parts
from gridmap_cli.mapping.pipeline import build_map

ROOT = Path(__file__).resolve().parents[2]
SAMPLES = ROOT / "sample_logs"
INTEL = ROOT.parent / "shared" / "real_logs" / "ros1_bags" / "intel.orig.bag"
LOGS = [SAMPLES / "building.mcap", SAMPLES / "building.bag", SAMPLES / "building.csv"]


def trinary(occupancy: np.ndarray) -> np.ndarray:
    """-1 unknown, 0 free, 1 occupied, 2 in between, by the saver's 0.65 / 0.25."""
    return np.where(occupancy < 0, -1, np.where(occupancy >= 65, 1,
                                                np.where(occupancy <= 25, 0, 2)))


def agreement(a, b) -> float:
    """Share of the cells observed in either map that fall in the same class."""
    assert (a.width, a.height, a.origin) == (b.width, b.height, b.origin)
    seen = (a.occupancy >= 0) | (b.occupancy >= 0)
    return float((trinary(a.occupancy) == trinary(b.occupancy))[seen].mean())


def test_one_part_is_the_serial_map_bit_for_bit() -> None:
    serial = build_map([SAMPLES / "building.mcap"], kernel="thread")
    parallel = build_parallel([SAMPLES / "building.mcap"])
    assert parallel.parts == 1 and parallel.workers == ("local",)
    assert parallel.map.origin == serial.map.origin
    assert np.array_equal(parallel.map.log_odds, serial.map.log_odds, equal_nan=True)
    assert np.array_equal(parallel.map.occupancy, serial.map.occupancy)
    assert np.array_equal(parallel.evidence.log_odds(), serial.map.log_odds, equal_nan=True)
    assert list(parallel.trajectory) == list(serial.trajectory)


def test_a_part_ray_cast_inline_is_the_serial_map_bit_for_bit() -> None:
    serial = build_map([SAMPLES / "building.bag"], kernel="thread")
    parallel = build_parallel([SAMPLES / "building.bag"], kernel="inline")
    assert np.array_equal(parallel.map.log_odds, serial.map.log_odds, equal_nan=True)
    assert np.count_nonzero(~np.isnan(serial.map.log_odds)) > 1000


@pytest.mark.parametrize(("cores", "workers", "scheduler", "kernel"), [
    (2, 2, None, "inline"), (2, 3, None, "inline"), (8, 2, None, "thread"),
    (2, None, "tcp://127.0.0.1:8786", "thread"),  # a remote worker's cores are unknown
])
def test_parts_ray_cast_inline_when_every_core_has_a_worker(
    monkeypatch, cores, workers, scheduler, kernel
) -> None:
    import gridmap_cli.mapping.parallel as parallel

    monkeypatch.setattr(parallel, "usable_cpus", lambda: cores)
    assert parallel.part_kernel(workers, scheduler) == kernel


_WORKER_STATE = """
import json, sys
from gridmap_cli.mapping.parallel import _cluster

def state():
    import sys, dask
    from distributed.versions import _version_cached
    return {"numba": "numba" in sys.modules,
            "pose sources": "gridmap_cli.core.pose_sources" in sys.modules,
            "profile": dask.config.get("distributed.worker.profile.enabled"),
            "monitor": dask.config.get("distributed.worker.memory.monitor-interval"),
            "system": dask.config.get("distributed.admin.system-monitor.interval"),
            "tick": dask.config.get("distributed.admin.tick.interval"),
            "info": dask.config.get("distributed.client.scheduler-info-interval"),
            "versions": _version_cached.cache_info()[:2]}  # (hits, misses)

with _cluster(1, None, dashboard=DASHBOARD) as client:
    # the worker's settings, then the timers of the build's scheduler and client
    print(json.dumps([list(client.run(state).values())[0],
                      client._periodic_callbacks["scheduler-info"].callback_time,
                      client.cluster.scheduler.periodic_callbacks["tick"].callback_time,
                      client.cluster.scheduler.periodic_callbacks["monitor"].callback_time]))
"""


@pytest.mark.parametrize("dashboard", [False, True])
def test_a_local_cluster_s_workers_start_with_the_kernels_and_without_the_profiler(
    dashboard: bool,
) -> None:
    """Forked after the kernels are loaded, the workers do not import numba each; Dask's
    stack sampler (10 ms) is off unless the dashboard, which shows it, is asked for, and
    its timers that only feed the dashboard and its warnings fire seldom; nor do they look
    up the packages' versions each."""
    code = _WORKER_STATE.replace("DASHBOARD", str(dashboard))
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120, env=env, cwd=ROOT, check=True)
    worker, info_ms, tick_ms, monitor_ms = json.loads(done.stdout.strip().splitlines()[-1])
    system = "2s" if dashboard else "10s"  # the dashboard plots the system monitor's samples
    hits, misses = worker.pop("versions")
    assert worker == {"numba": True, "pose sources": True, "profile": dashboard,
                      "monitor": "1s", "system": system, "tick": "2s", "info": "30s"}
    # the versions a worker registers with were looked up before the fork: each found
    # in the cache it inherited (11 ms of CPU a worker else)
    assert hits == misses > 0
    # the scheduler's and the client's timers run at these intervals (Dask's 200 ms tick
    # and 2 s scheduler info cost 5 ms/s of CPU in the build's process, idle)
    assert (info_ms, tick_ms, monitor_ms) == (30_000, 2_000, 2_000 if dashboard else 10_000)


def test_an_inline_part_keeps_the_gil_switch_interval(monkeypatch) -> None:
    """The 50 us switch interval serves a kernel thread; inline it only costs CPU."""
    import gridmap_cli.mapping.parts as parts_module

    seen = []
    opened = parts_module.open_log

    def open_log(*args, **kwargs):
        seen.append(sys.getswitchinterval())
        return opened(*args, **kwargs)

    monkeypatch.setattr(parts_module, "open_log", open_log)
    default = sys.getswitchinterval()
    for kernel in ("inline", "thread"):
        result = parts_module.run_part(parts_module.Part(0, SAMPLES / "building.mcap"),
                                       BuildJob(kernel=kernel))
        assert result.failure is None and result.stats.scans_used == 60
    assert seen[0] == default and seen[1] == pytest.approx(min(default, 5e-5))
    assert sys.getswitchinterval() == default


def test_parts_of_several_logs_compose_in_order_on_a_local_cluster() -> None:
    serial = build_map(LOGS, kernel="thread")
    parallel = build_parallel(LOGS, workers=2)
    assert parallel.parts == 3
    assert 1 <= len(parallel.workers) <= 2
    assert all(w.startswith("tcp://127.0.0.1:") for w in parallel.workers)
    assert agreement(parallel.map, serial.map) >= 0.999
    assert parallel.stats.scans_used == serial.stats.scans_used == 180
    assert parallel.stats.pose_sources == serial.stats.pose_sources
    assert [s for s, _ in parallel.trajectory] == [s for s, _ in serial.trajectory]
    line = parallel.summary_line(Path("out"))
    assert "; 3 parts on " in line and line.endswith(" s")


@pytest.mark.skipif(not INTEL.is_file(), reason="needs ../shared/real_logs")
def test_windows_of_a_real_bag_agree_with_the_serial_build() -> None:
    parts = plan_parts([INTEL], BuildJob(), workers=2)
    assert len(parts) == 6  # 45 min: 5 windows of at most 10 min, then 6 for 2 workers
    starts = [p.scans_ns[0] for p in parts]
    assert starts[0] is None and all(a < b for a, b in itertools.pairwise(starts[1:]))
    assert [p.scans_ns[1] for p in parts[:-1]] == starts[1:]  # the windows tile the log
    serial = build_map([INTEL], kernel="thread")
    parallel = build_parallel([INTEL], workers=2)
    assert parallel.parts == 6
    assert parallel.stats.scans_read == serial.stats.scans_read
    assert agreement(parallel.map, serial.map) >= 0.999


@pytest.mark.skipif(not INTEL.is_file(), reason="needs ../shared/real_logs")
def test_planning_reads_each_log_s_span_from_its_index_alone(monkeypatch) -> None:
    """No message is decoded to plan (describe() peeks at the first ones: 20-35 ms a log)."""
    from gridmap_cli.readers.container import ContainerReader

    def describe(self):
        raise AssertionError("planning described a log")

    monkeypatch.setattr(ContainerReader, "describe", describe)
    parts = plan_parts([INTEL, SAMPLES / "building.mcap"], BuildJob(), workers=2)
    # intel: 2691 s (from the bag's index) in windows of at most 600 s: 5; building.mcap
    # (15 s) one part: 6 in all, an even share for 2 workers
    assert [p.log for p in parts] == [INTEL] * 5 + [SAMPLES / "building.mcap"]


@pytest.mark.parametrize(("spans_s", "workers", "windows"), [
    ([3000], 2, [6]),  # 5 windows of at most 600 s, then one more for an even share
    ([3000], 4, [8]),  # two parts per worker
    ([3000, None], 2, [5, 1]),  # a text log is one part: 6 in all already
    ([1000, 400], 2, [3, 1]),  # the longest windows are cut first (333 s > 200 s)
    ([100], 2, [1]),  # windows are never cut below 60 s
])
def test_logs_are_cut_so_that_the_workers_share_the_parts_evenly(
    monkeypatch, spans_s, workers, windows
) -> None:
    import gridmap_cli.mapping.parts as parts_module

    spans = {f"log{i}": None if s is None else (0, s * 10**9) for i, s in enumerate(spans_s)}
    monkeypatch.setattr(parts_module, "_span", lambda log, job: spans[str(log)])
    parts = plan_parts([Path(name) for name in spans], BuildJob(), workers)
    assert [sum(p.log == Path(name) for p in parts) for name in spans] == windows
    assert [p.index for p in parts] == list(range(len(parts)))


def test_a_damaged_log_fails_the_build_with_its_name(tmp_path: Path) -> None:
    bad = tmp_path / "damaged.csv"
    bad.write_text("timestamp,x,y,theta,angle,distance\n0,0,0,0,0,1\n1,0,0,zero,0,1\n")
    with pytest.raises(InputError, match=r"damaged\.csv"):
        build_parallel([SAMPLES / "building.csv", bad], workers=2)


def test_without_dask_the_options_say_how_to_install_it(monkeypatch) -> None:
    monkeypatch.setitem(sys.modules, "distributed", None)
    with pytest.raises(ParameterError, match=r"pip install 'gridmap-cli\[dask\]'"):
        build_parallel([SAMPLES / "building.csv"], workers=2)


@pytest.mark.parametrize("extra", [[], ["--keep-evidence"]])  # the latter in parts, in-process
def test_a_serial_build_never_imports_dask(tmp_path: Path, extra: list[str]) -> None:
    code = ("import sys; from gridmap_cli.cli.main import cli; "
            "from click.testing import CliRunner; "
            f"r = CliRunner().invoke(cli, ['build', '-q', {str(LOGS[2])!r}, '-o', "
            f"{str(tmp_path / 'm')!r}, *{extra!r}]); assert r.exit_code == 0, r.output; "
            "print(any(m.split('.')[0] in ('dask', 'distributed') for m in sys.modules))")
    env = {**os.environ, "PYTHONPATH": str(ROOT), "GRIDMAP_KERNEL": "thread"}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120, env=env, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "False"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class DaskProcesses:
    """``dask scheduler`` and ``dask worker`` processes on 127.0.0.1, stopped by their pids."""

    def __init__(self, dask: Path) -> None:
        self.dask = dask
        self.procs: list[subprocess.Popen] = []

    def scheduler(self) -> str:
        """Start a scheduler; its address once it accepts connections."""
        port = _free_port()
        self.procs.append(subprocess.Popen(
            [str(self.dask), "scheduler", "--host", "127.0.0.1", "--port", str(port),
             "--no-dashboard"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
            env={**os.environ, "PYTHONPATH": str(ROOT)}))
        deadline = time.monotonic() + 90
        while True:
            try:
                socket.create_connection(("127.0.0.1", port), timeout=1).close()
                return f"tcp://127.0.0.1:{port}"
            except OSError:
                if time.monotonic() > deadline or self.procs[-1].poll() is not None:
                    raise
                time.sleep(0.2)

    def workers(self, address: str, count: int, cwd: Path = ROOT,
                env: dict[str, str] | None = None) -> list[subprocess.Popen]:
        """Start ``count`` one-thread workers without nanny in ``cwd``; wait until connected."""
        started = [subprocess.Popen(
            [str(self.dask), "worker", address, "--nthreads", "1", "--host", "127.0.0.1",
             "--no-dashboard", "--no-nanny"], cwd=cwd, stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL, env={**os.environ, "PYTHONPATH": str(ROOT), **(env or {})})
            for _ in range(count)]
        self.procs.extend(started)
        from distributed import Client

        with Client(address, timeout="60s") as client:
            client.wait_for_workers(count, timeout=90)
        return started

    def stop(self) -> None:
        for proc in reversed(self.procs):
            proc.terminate()
        for proc in self.procs:
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout=20)


@pytest.fixture
def dask_processes():
    """Start Dask processes with :class:`DaskProcesses`; all are stopped after the test."""
    dask = Path(sys.executable).with_name("dask")
    if not dask.exists():
        pytest.skip("the dask command is not installed")
    processes = DaskProcesses(dask)
    try:
        yield processes
    finally:
        processes.stop()


def test_a_build_through_an_existing_scheduler(tmp_path: Path, dask_processes) -> None:
    address = dask_processes.scheduler()
    elsewhere = tmp_path / "elsewhere"  # the workers run in another folder than the build
    elsewhere.mkdir()
    dask_processes.workers(address, 2, cwd=elsewhere)
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    relative = [str(log.relative_to(ROOT)) for log in LOGS[:2]]  # sample_logs/building.mcap
    out = subprocess.run(
        [sys.executable, "-m", "gridmap_cli", "build", *relative, "--scheduler",
         address, "-o", str(tmp_path / "remote"), "--json"],
        capture_output=True, text=True, timeout=180, env=env, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    summary = json.loads(out.stdout)
    assert summary["parts"] == 2 and summary["scans_used"] == 120
    assert 1 <= len(summary["workers"]) <= 2
    assert summary["parts_run_again"] == 0
    assert summary["parts_run_again_because"] == {"worker_died": 0, "error": 0}
    assert "; 2 parts on " in out.stderr.splitlines()[-1]
    assert "run again" not in out.stderr
    # a relative --trajectory is read by the workers too
    trajectory = os.path.relpath(tmp_path / "remote.trajectory.csv", ROOT)
    again = subprocess.run(
        [sys.executable, "-m", "gridmap_cli", "build", relative[0], "--trajectory", trajectory,
         "--scheduler", address, "-o", str(tmp_path / "again"), "--json"],
        capture_output=True, text=True, timeout=180, env=env, cwd=ROOT)
    assert again.returncode == 0, again.stderr
    assert json.loads(again.stdout)["scans_used"] == 60
    missing = subprocess.run(
        [sys.executable, "-m", "gridmap_cli", "build", str(tmp_path / "nowhere.bag"),
         "--scheduler", address, "-o", str(tmp_path / "none")],
        capture_output=True, text=True, timeout=180, env=env, cwd=ROOT)
    assert missing.returncode == 1
    [line] = missing.stderr.splitlines()
    assert line.startswith(f"gridmap: error: {tmp_path / 'nowhere.bag'}: cannot be opened on "
                           "worker tcp://127.0.0.1:")
    assert "the paths must be the same on every worker" in line
    assert not (tmp_path / "none.yaml").exists()


def test_with_no_worker_the_build_stops_after_the_timeout(tmp_path: Path,
                                                          dask_processes) -> None:
    from gridmap_cli.cli.parallel_options import Parallel, run_build
    from gridmap_cli.errors import GridmapError

    address = dask_processes.scheduler()
    started = time.monotonic()
    out = subprocess.run(
        [sys.executable, "-m", "gridmap_cli", "build", str(LOGS[2]), "--scheduler", address,
         "--worker-timeout", "3", "-o", str(tmp_path / "map")],
        capture_output=True, text=True, timeout=90, cwd=ROOT,
        env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert out.returncode == 1
    assert out.stderr.splitlines() == [
        f"gridmap: error: no Dask worker connected to the Dask scheduler at {address} in 3 s "
        f"(--worker-timeout); start workers (dask worker {address}) or wait longer; "
        "no map written"]
    assert list(tmp_path.iterdir()) == []
    assert time.monotonic() - started < 60
    # the progress line says so while it waits
    stages: list[str] = []

    class Recorder:
        def stage(self, text: str) -> None:
            stages.append(text)

    with pytest.raises(GridmapError, match="no Dask worker connected"):
        run_build(build_map, [LOGS[2]], Parallel(scheduler=address, worker_timeout=1),
                  Recorder())  # type: ignore[arg-type]
    assert stages == [f"building in parts on {address}",
                      f"building in parts on {address}; no worker connected, timeout 1 s"]


def test_when_every_worker_dies_the_build_stops_after_the_timeout(tmp_path: Path,
                                                                  dask_processes) -> None:
    (tmp_path / "m").mkdir()
    hang = {"GRIDMAP_TEST_DEATHS": str(tmp_path / "m"), "GRIDMAP_TEST_DEATHS_PER_PART": "1",
            "GRIDMAP_TEST_CRASH": "hang"}
    address = dask_processes.scheduler()
    [worker] = dask_processes.workers(address, 1, env=hang)
    proc = subprocess.Popen(
        [sys.executable, "-c", _CLI_WITH_CRASHING_PARTS, "build", str(LOGS[2]), "--scheduler",
         address, "--worker-timeout", "3", "-q", "-o", str(tmp_path / "map")],
        env={**os.environ, "PYTHONPATH": str(ROOT), **hang}, cwd=ROOT,
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        for _ in range(900):  # until the part runs (it would wait a minute)
            if any((tmp_path / "m").iterdir()) or proc.poll() is not None:
                break
            time.sleep(0.1)
        assert proc.poll() is None, proc.communicate()[1]
        worker.kill()
        _out, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == 1
    assert err.splitlines() == [
        f"gridmap: error: every Dask worker left the Dask scheduler at {address} and none came "
        "back in 3 s (--worker-timeout), with 0 of 1 parts done; no map written"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m"]


def test_the_worker_timeout_default_is_the_library_s() -> None:
    import gridmap_cli.cli.parallel_options as options
    import gridmap_cli.mapping.parallel as parallel

    assert options.WORKER_TIMEOUT_S == parallel.WORKER_TIMEOUT_S
    assert options.Parallel().worker_timeout == parallel.WORKER_TIMEOUT_S


def _sockets(pid: int) -> list:
    """Every inet socket of the process ``pid`` and its descendants."""
    psutil = pytest.importorskip("psutil")
    root = psutil.Process(pid)
    found = []
    for proc in [root, *root.children(recursive=True)]:
        try:
            found.extend(getattr(proc, "net_connections", proc.connections)(kind="inet"))
        except psutil.NoSuchProcess:
            continue
    return found


@pytest.mark.parametrize("extra", [[], ["--dashboard"]])
def test_a_local_cluster_listens_on_loopback_only(tmp_path: Path, extra: list[str]) -> None:
    pytest.importorskip("psutil")
    proc = _cli_with_crashing_parts(tmp_path, "hang", [str(LOGS[2]), "--workers", "2", "-q",
                                                       *extra, "-o", str(tmp_path / "map")])
    try:
        for _ in range(900):  # until the part runs (then every process of the build is up)
            if any((tmp_path / "m").iterdir()) or proc.poll() is not None:
                break
            time.sleep(0.1)
        assert proc.poll() is None, proc.communicate()[1]
        sockets = _sockets(proc.pid)
        proc.send_signal(signal.SIGINT)
        _out, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
    listening = [s for s in sockets if s.status == "LISTEN"]
    # the scheduler's TCP and HTTP servers, and two nannies and two workers
    assert len(listening) >= 6, sockets
    assert {s.laddr.ip for s in sockets} == {"127.0.0.1"}, sockets
    if extra:
        assert err.splitlines()[0].startswith("gridmap: Dask dashboard: http://127.0.0.1:")
    else:
        assert "dashboard" not in err


def test_a_dashboard_needs_a_cluster(tmp_path: Path) -> None:
    from click.testing import CliRunner

    from gridmap_cli.cli.main import cli

    result = CliRunner().invoke(cli, ["build", str(LOGS[2]), "--keep-evidence", "--dashboard",
                                      "-o", str(tmp_path / "map")])
    assert result.exit_code == 2
    assert "--dashboard is Dask's: it needs --workers or --scheduler" in result.output
    assert list(tmp_path.iterdir()) == []


_BUILD_WITH_DYING_WORKERS = """
import json, sys
from pathlib import Path
import gridmap_cli.mapping.parts as parts
parts._real_run_part = parts.run_part
import tests.mapping.dying_parts as dying
parts.run_part = dying.run_part_after_deaths
from gridmap_cli.mapping.parallel import build_parallel
from gridmap_cli.errors import GridmapError
try:
    result = build_parallel(sys.argv[1:], workers=2)
except GridmapError as err:
    print(json.dumps({"error": str(err)}))
else:
    summary = result.summary()
    print(json.dumps({"parts": result.parts, "scans": result.stats.scans_used,
                      "run_again": summary["parts_run_again"],
                      "because": summary["parts_run_again_because"],
                      "line": result.summary_line(Path("out")),
                      "log_odds": [None if v != v else v
                                   for v in result.map.log_odds.ravel().tolist()],
                      "origin": list(result.map.origin)}))
"""


def _build_with_dying_workers(tmp_path: Path, deaths: int, logs: list[Path],
                              crash: str = "exit") -> dict:
    env = {**os.environ, "PYTHONPATH": str(ROOT), "GRIDMAP_TEST_DEATHS": str(tmp_path),
           "GRIDMAP_TEST_DEATHS_PER_PART": str(deaths), "GRIDMAP_TEST_CRASH": crash,
           "GRIDMAP_KERNEL": "thread"}
    out = subprocess.run([sys.executable, "-c", _BUILD_WITH_DYING_WORKERS, *map(str, logs)],
                         capture_output=True, text=True, timeout=240, env=env, cwd=ROOT)
    assert out.returncode == 0, out.stderr[-2000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_a_part_whose_worker_dies_once_is_run_again(tmp_path: Path) -> None:
    logs = [SAMPLES / "building.csv", SAMPLES / "building.mcap"]
    got = _build_with_dying_workers(tmp_path, 1, logs)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["part0-death0", "part1-death0"]
    serial = build_map(logs, kernel="thread")
    assert got["parts"] == 2 and got["scans"] == serial.stats.scans_used
    assert got["run_again"] == 2 and got["because"] == {"worker_died": 2, "error": 0}
    assert "; 2 parts on " in got["line"]
    assert " workers, 2 run again because their worker died; " in got["line"]
    assert tuple(got["origin"]) == serial.map.origin
    values = np.array([np.nan if v is None else v for v in got["log_odds"]], dtype=np.float32)
    want = serial.map.log_odds.ravel()
    seen = ~np.isnan(want)
    assert np.array_equal(np.isnan(values), ~seen)
    assert np.allclose(values[seen], want[seen], atol=1e-5)


def test_a_part_that_kills_every_worker_fails_the_build_with_its_log(tmp_path: Path) -> None:
    got = _build_with_dying_workers(tmp_path, 5, [SAMPLES / "building.csv"])
    assert "building.csv" in got["error"]
    assert "the workers running this part died 3 times" in got["error"]
    assert len(list(tmp_path.iterdir())) == 3


def test_a_part_that_raises_twice_fails_the_build_with_its_log(tmp_path: Path) -> None:
    got = _build_with_dying_workers(tmp_path, 2, [SAMPLES / "building.csv"], crash="raise")
    assert "building.csv" in got["error"] and "failed twice" in got["error"]
    assert "RuntimeError" in got["error"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["part0-death0", "part0-death1"]


def test_a_part_that_raises_once_is_run_again(tmp_path: Path) -> None:
    got = _build_with_dying_workers(tmp_path, 1, [SAMPLES / "building.csv"], crash="raise")
    assert got["parts"] == 1 and got["scans"] == 60
    assert got["run_again"] == 1 and got["because"] == {"worker_died": 0, "error": 1}
    assert "; 1 part on 1 worker, 1 run again after an error; " in got["line"]


def test_progress_counts_the_parts_done_and_their_scans() -> None:
    from gridmap_cli.cli.parallel_options import Parallel, run_build

    stages: list[str] = []

    class Recorder:  # a ProgressLine's two methods
        def stage(self, text: str) -> None:
            stages.append(text)

        def update(self, *args: object) -> None:
            raise AssertionError("a build in parts reports parts, not the reading")

    result = run_build(build_map, LOGS, Parallel(workers=2), Recorder())  # type: ignore[arg-type]
    assert result.parts == 3
    assert stages == ["building in parts on a local cluster",
                      "parts 0/3 done, 0 scans; 2 workers",
                      "parts 1/3 done, 60 scans; 2 workers",
                      "parts 2/3 done, 120 scans; 2 workers",
                      "parts 3/3 done, 180 scans; 2 workers"]


_CLI_WITH_CRASHING_PARTS = """
import sys
import gridmap_cli.mapping.parts as parts
parts._real_run_part = parts.run_part
import tests.mapping.dying_parts as dying
parts.run_part = dying.run_part_after_deaths
from gridmap_cli.cli.main import main
main()
"""


def _cli_with_crashing_parts(tmp_path: Path, crash: str, args: list[str]) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(ROOT), "GRIDMAP_TEST_DEATHS": str(tmp_path / "m"),
           "GRIDMAP_TEST_DEATHS_PER_PART": "1", "GRIDMAP_TEST_CRASH": crash}
    (tmp_path / "m").mkdir()
    return subprocess.Popen(
        [sys.executable, "-c", _CLI_WITH_CRASHING_PARTS, "build", *args], env=env, cwd=ROOT,
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )


def test_a_damaged_log_among_good_ones_is_one_line_on_the_command_line(tmp_path: Path) -> None:
    bad = tmp_path / "damaged.csv"
    bad.write_text("timestamp,x,y,theta,angle,distance\n0,0,0,0,0,1\n1,0,0,zero,0,1\n")
    out = subprocess.run(
        [sys.executable, "-m", "gridmap_cli", "build", str(LOGS[2]), str(bad), str(LOGS[0]),
         "--workers", "2", "-q", "-o", str(tmp_path / "map")],
        capture_output=True, text=True, timeout=180, cwd=ROOT,
        env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert out.returncode == 1
    assert out.stderr.splitlines() == [
        f"gridmap: error: {bad}: line 3: column 'theta': expected a number, got 'zero'"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["damaged.csv"]


def test_an_interrupted_parallel_build_writes_nothing_and_says_one_line(tmp_path: Path) -> None:
    (tmp_path / "map.yaml").write_text("the previous map\n")
    proc = _cli_with_crashing_parts(tmp_path, "hang", [str(LOGS[2]), "--workers", "2", "-q",
                                                       "-o", str(tmp_path / "map")])
    try:
        for _ in range(600):  # until the part runs (it then waits a minute)
            if any((tmp_path / "m").iterdir()) or proc.poll() is not None:
                break
            time.sleep(0.1)
        assert proc.poll() is None, proc.communicate()[1]
        proc.send_signal(signal.SIGINT)
        _out, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == 130
    assert err.splitlines() == ["gridmap: interrupted; the existing output files were not replaced"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m", "map.yaml"]
    assert (tmp_path / "map.yaml").read_text() == "the previous map\n"


@pytest.mark.parametrize(("address", "fragment"), [
    ("nonsense", "missing port number"), ("tcp://127.0.0.1", "missing port number"),
    ("foo://127.0.0.1:8786", "unknown address scheme"),
])
def test_a_scheduler_address_that_is_no_address_is_bad_usage(
    tmp_path: Path, address: str, fragment: str
) -> None:
    # on the command line: one client per process, as a user has it (Dask's client keeps
    # state between failed attempts in one process)
    out = subprocess.run(
        [sys.executable, "-m", "gridmap_cli", "build", str(LOGS[2]), "--scheduler", address,
         "-o", str(tmp_path / "map")],
        capture_output=True, text=True, timeout=120, cwd=ROOT,
        env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert out.returncode == 2
    [line] = out.stderr.splitlines()
    assert line.startswith("gridmap: error: --scheduler: ") and fragment in line
    assert "tcp://10.0.0.5:8786" in line
    assert list(tmp_path.iterdir()) == []


_BUILD_WITH_A_SLOW_FIRST_PART = """
import json, os, sys, time
import gridmap_cli.mapping.memory as memory
import gridmap_cli.mapping.parallel as parallel
import gridmap_cli.mapping.parts as parts
real_run, real_combine, real_fetch = parts.run_part, parallel.combine, parallel._fetch
real_release = memory.release_library_pages
def slow_first(part, job):
    if part.index == 0:
        time.sleep(3)  # the later parts come first
    return real_run(part, job)
combined_in, fetched, released = [], [], []
def recording(earlier, later, **kw):
    combined_in.append(os.getpid())
    return real_combine(earlier, later, **kw)
def fetch(future, part):
    out = real_fetch(future, part)
    fetched.append(["result" if isinstance(out, parts.PartResult) else type(out).__name__,
                    part.index])
    return out
def release(name):
    import multiprocessing
    forked = len(multiprocessing.active_children())  # the workers, once the cluster is up
    released.append([name, real_release(name), forked])
    return released[-1][1]
real_run_dask = parallel._run_dask
scheduler = {}
def on_scheduler(dask_scheduler):
    return {"stealing": "stealing" in dask_scheduler.extensions,
            "memory manager": sorted(k for k in dask_scheduler.periodic_callbacks
                                     if k.startswith("amm"))}
def run_dask(client, *args):
    scheduler.update(client.run_on_scheduler(on_scheduler))
    return real_run_dask(client, *args)
parallel._run_dask = run_dask
parts.run_part, parallel.combine, parallel._fetch = slow_first, recording, fetch
memory.release_library_pages = release
def progress(done, total, scans, workers):
    fetched.append(["progress", done])
result = parallel.build_parallel(sys.argv[1:], workers=2, on_parts=progress)
print(json.dumps({"combined_in": combined_in, "me": os.getpid(), "parts": result.parts,
                  "fetched": fetched, "released": released, "scheduler": scheduler,
                  "origin": list(result.map.origin), "shape": list(result.map.log_odds.shape),
                  "log_odds": [None if v != v else v
                               for v in result.map.log_odds.ravel().tolist()]}))
"""


@pytest.fixture(scope="module")
def slow_first_build() -> dict:
    """A 2-worker build of :data:`LOGS` whose first part ends last, recorded in its process."""
    out = subprocess.run([sys.executable, "-c", _BUILD_WITH_A_SLOW_FIRST_PART,
                          *map(str, LOGS)], capture_output=True, text=True, timeout=240,
                         env={**os.environ, "PYTHONPATH": str(ROOT),
                              "GRIDMAP_KERNEL": "thread"}, cwd=ROOT)
    assert out.returncode == 0, out.stderr[-2000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_results_are_composed_in_the_build_in_part_order_as_they_come(slow_first_build) -> None:
    # the workers keep no result once it is done: the build fetches and composes them
    got = slow_first_build
    assert got["parts"] == 3 and got["combined_in"] == [got["me"], got["me"]]
    serial = build_map(LOGS, kernel="thread")
    assert tuple(got["origin"]) == serial.map.origin
    assert tuple(got["shape"]) == serial.map.log_odds.shape
    values = np.array([np.nan if v is None else v for v in got["log_odds"]], dtype=np.float32)
    want = serial.map.log_odds.ravel()
    seen = ~np.isnan(want)
    assert np.array_equal(np.isnan(values), ~seen)
    assert np.allclose(values[seen], want[seen], atol=1e-5)


def test_a_result_done_early_is_fetched_only_when_the_parts_ahead_are(slow_first_build) -> None:
    # parts 1 and 2 end while part 0 sleeps: they count as done at once (their workers
    # tell, with an event), their grids are fetched after 0's
    fetched = [tuple(event) for event in slow_first_build["fetched"]]
    progress = [i for kind, i in fetched if kind == "progress"]
    assert [n for i, n in enumerate(progress) if not i or progress[i - 1] != n] == [0, 1, 2, 3]
    assert fetched.index(("progress", 2)) < fetched.index(("result", 0))


def test_the_build_fetches_the_parts_results_and_nothing_else(slow_first_build) -> None:
    # no task of its own for a part's progress (its worker tells it with an event)
    fetched = [tuple(event) for event in slow_first_build["fetched"] if event[0] != "progress"]
    assert fetched == [("result", 0), ("result", 1), ("result", 2)]


def test_a_local_cluster_s_scheduler_neither_steals_nor_reduces_replicas(slow_first_build) -> None:
    # parts queue at the scheduler and results go to the build alone: neither has work
    assert slow_first_build["scheduler"] == {"stealing": False, "memory manager": []}


def test_a_local_cluster_s_build_gives_back_llvm_s_pages(slow_first_build) -> None:
    # numba is loaded in the build for the forked workers, then LLVM is not needed there;
    # dropped before the fork, so the build does not hold them while the workers start
    [[name, released, forked]] = slow_first_build["released"]
    assert name == "libllvmlite" and released > 1 << 20 and forked == 0


def test_a_part_on_a_worker_gives_its_free_heap_back(monkeypatch) -> None:
    import gridmap_cli.mapping.memory as memory
    import gridmap_cli.mapping.parts as parts_module

    trims: list[str] = []
    monkeypatch.setattr(memory, "release_free_heap", lambda: trims.append("trim"))
    part = parts_module.Part(0, SAMPLES / "building.mcap")
    result = parts_module.run_part(part, BuildJob(kernel="inline"))
    assert result.workers == ("local",) and trims == []  # in the build: nothing to give
    monkeypatch.setattr(parts_module, "_worker_address", lambda: "tcp://127.0.0.1:1")
    result = parts_module.run_part(part, BuildJob(kernel="inline"))
    assert result.failure is None and result.stats.scans_used == 60
    assert result.workers == ("tcp://127.0.0.1:1",) and trims == ["trim"]
