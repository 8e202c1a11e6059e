"""Ray casting in a helper process: the same map as in-process, errors carried back.

The helper (``gridmap_cli.mapping.kernel_process``) is a second Python that receives the grid and
the batches over a pipe. What must hold: the grid it hands back is bit for bit the one
the in-process kernel makes; the grid's own errors come back as the same class and
message (a build then names the scans, as in-process); a helper that dies or fails is
reported, never waited on forever; and the choice between the two follows its rule.
"""

from __future__ import annotations

import math
import mmap
import os
import signal
import sys
from pathlib import Path

import numpy as np
import pytest

from gridmap_cli.core.grid import OccupancyGrid
from gridmap_cli.core.kernel_types import InsertStats
from gridmap_cli.errors import GridmapError, InputError, ParameterError
from gridmap_cli.mapping import kernel_process
from gridmap_cli.mapping.kernel_process import KernelProcess
from gridmap_cli.mapping.pipeline import ModelSettings, build_map
from tests.cli.helpers import sidecar_values

SAMPLES = Path(__file__).resolve().parents[2] / "sample_logs"


def _same_map(a, b) -> None:
    assert (a.width, a.height, a.resolution, a.origin) == (b.width, b.height, b.resolution,
                                                           b.origin)
    assert np.array_equal(a.occupancy, b.occupancy)
    assert np.array_equal(a.log_odds, b.log_odds, equal_nan=True)


@pytest.mark.parametrize("name", ["building.bag", "building.csv", "building.clf"])
def test_helper_and_thread_make_the_same_map(name: str) -> None:
    log = SAMPLES / name
    in_thread = build_map([log], kernel="thread")
    in_helper = build_map([log], kernel="process")
    _same_map(in_thread.map, in_helper.map)
    assert in_helper.stats.scans_used == in_thread.stats.scans_used > 0
    assert in_helper.stats.beams == in_thread.stats.beams
    assert list(in_helper.trajectory) == list(in_thread.trajectory)


def test_helper_inserts_into_the_grid_it_was_given() -> None:
    """A fixed grid keeps its extent; the stats are the kernel's own counts."""
    grid = OccupancyGrid.from_origin(40, 20, 0.1, (-1.0, -1.0))
    helper = KernelProcess()
    try:
        helper.start(grid)
        stats = helper.insert_scans(
            np.array([[0.05, 0.05, 0.0]]), [np.array([0.0, 0.0])],
            [np.array([1.0, math.inf])], range_max=np.array([30.0]),
        )  # fmt: skip
        back = helper.grid()
    finally:
        helper.close()
    assert isinstance(stats, InsertStats)
    assert (stats.scans, stats.beams, stats.hit_beams, stats.no_return_beams) == (1, 2, 1, 1)
    assert (back.width, back.height) == (40, 20)
    # the hit at x = 1.05 lands in column 20 (corner -1.0, 0.1 m cells), row 10
    assert back.occupancy[10, 20] > 50
    assert back.occupancy[10, 15] < 50  # passed by the ray: a miss
    assert grid.observed_cells == 0  # the caller's copy is untouched


def test_growth_error_comes_back_as_the_same_error() -> None:
    helper = KernelProcess()
    try:
        helper.start(OccupancyGrid.growing(0.05))
        with pytest.raises(ParameterError, match="32767"):
            helper.insert_scans(np.array([[0.0, 0.0, 0.0]]), [np.array([0.0])],
                                [np.array([3000.0])], range_max=np.array([math.inf]))
    finally:
        helper.close()


def test_a_far_outlier_in_the_helper_names_the_scans(tmp_path: Path) -> None:
    log = tmp_path / "far.csv"
    log.write_text("timestamp,x,y,theta,angle,distance\n0,0,0,0,0,2\n0,0,0,0,0.1,3000\n")
    with pytest.raises(InputError, match=r"far.csv: line 2.*--max-range"):
        build_map([log], kernel="process")
    result = build_map([log], kernel="process", model=ModelSettings(max_range=10.0))
    assert result.stats.scans_used == 1


def test_a_bug_in_the_helper_comes_back_with_its_traceback() -> None:
    helper = KernelProcess()
    try:
        helper.start(OccupancyGrid.growing(0.05))
        with pytest.raises(RuntimeError, match=r"(?s)helper process failed:.*Traceback.*TypeError"):
            helper.insert_scans("not poses")
    finally:
        helper.close()


@pytest.mark.skipif(not hasattr(signal, "SIGKILL"), reason="needs SIGKILL")
def test_a_helper_that_dies_is_reported_not_waited_for() -> None:
    helper = KernelProcess()
    try:
        helper.start(OccupancyGrid.growing(0.05))
        os.kill(helper._child.pid, signal.SIGKILL)
        helper._child.wait()
        with pytest.raises(GridmapError, match=r"ended unexpectedly \(exit status -9\)"):
            helper.insert_scans(np.zeros((1, 3)), [np.zeros(1)], [np.ones(1)])
    finally:
        helper.close()


def test_the_helper_exits_when_the_caller_closes_it() -> None:
    helper = KernelProcess()
    helper.start(OccupancyGrid.growing(0.05))
    helper.close()
    assert helper._child.returncode == 0


# -- which kernel "auto" chooses ---------------------------------------------------------


@pytest.fixture
def kernel_not_loaded(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delitem(sys.modules, "gridmap_cli.core.raycast", raising=False)
    monkeypatch.delenv("GRIDMAP_KERNEL", raising=False)
    monkeypatch.setattr(kernel_process, "usable_cpus", lambda: 2)


@pytest.mark.usefixtures("kernel_not_loaded")
def test_auto_uses_the_helper_for_large_logs_only(tmp_path: Path) -> None:
    small = tmp_path / "small.bag"
    small.write_bytes(b"x" * 1000)
    large = tmp_path / "large.bag"
    large.write_bytes(b"x" * kernel_process.HELPER_MIN_BYTES)
    folder = tmp_path / "rosbag2"
    folder.mkdir()
    (folder / "a.db3").write_bytes(b"x" * (kernel_process.HELPER_MIN_BYTES // 2))
    (folder / "b.db3").write_bytes(b"x" * (kernel_process.HELPER_MIN_BYTES // 2))
    assert kernel_process.choose_kernel("auto", [small]) == "thread"
    assert kernel_process.choose_kernel("auto", [large]) == "process"
    assert kernel_process.choose_kernel("auto", [small, small]) == "thread"
    assert kernel_process.choose_kernel("auto", [folder]) == "process"  # a directory's files count
    assert kernel_process.choose_kernel("auto", [tmp_path / "missing.bag"]) == "thread"


@pytest.mark.usefixtures("kernel_not_loaded")
def test_auto_keeps_one_cpu_to_a_thread(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    large = tmp_path / "large.bag"
    large.write_bytes(b"x" * kernel_process.HELPER_MIN_BYTES)
    monkeypatch.setattr(kernel_process, "usable_cpus", lambda: 1)
    assert kernel_process.choose_kernel("auto", [large]) == "thread"
    assert kernel_process.choose_kernel("process", [large]) == "process"  # asked for


def test_auto_keeps_a_kernel_already_loaded_here(tmp_path: Path,
                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    import gridmap_cli.core.raycast  # noqa: F401  (loaded: nothing to gain from a helper)

    monkeypatch.delenv("GRIDMAP_KERNEL", raising=False)
    large = tmp_path / "large.bag"
    large.write_bytes(b"x" * kernel_process.HELPER_MIN_BYTES)
    assert kernel_process.choose_kernel("auto", [large]) == "thread"


@pytest.mark.usefixtures("kernel_not_loaded")
def test_environment_and_argument_choose_the_kernel(monkeypatch: pytest.MonkeyPatch,
                                                    tmp_path: Path) -> None:
    small = tmp_path / "small.csv"
    small.write_text("x")
    monkeypatch.setenv("GRIDMAP_KERNEL", "process")
    assert kernel_process.choose_kernel("auto", [small]) == "process"
    assert kernel_process.choose_kernel("thread", [small]) == "thread"  # the argument wins
    monkeypatch.setenv("GRIDMAP_KERNEL", "gpu")
    with pytest.raises(ParameterError, match=r"GRIDMAP_KERNEL.*'gpu'"):
        kernel_process.choose_kernel("auto", [small])
    with pytest.raises(ParameterError, match="'fast'"):
        kernel_process.choose_kernel("fast", [small])


BUILD_CHECK = """
import sys
from click.testing import CliRunner
from gridmap_cli.cli.main import cli
result = CliRunner().invoke(cli, ["build", "--quiet", sys.argv[1], "-o", sys.argv[2]])
assert result.exit_code == 0, result.output
print("numba" in sys.modules)
"""


def test_a_build_with_the_helper_never_loads_numba_itself(tmp_path: Path) -> None:
    """The point of the helper: the build's process skips numba; the files are identical."""
    import subprocess

    outputs = {}
    for kernel in ("process", "thread"):
        prefix = tmp_path / kernel / "map"
        prefix.parent.mkdir()
        proc = subprocess.run(
            [sys.executable, "-c", BUILD_CHECK, str(SAMPLES / "building.mcap"), str(prefix)],
            capture_output=True, text=True, timeout=120,
            env={**os.environ, "GRIDMAP_KERNEL": kernel},
        )  # fmt: skip
        assert proc.returncode == 0, proc.stderr
        outputs[kernel] = (proc.stdout.strip(), {
            suffix: prefix.with_name("map" + suffix).read_bytes()
            for suffix in (".pgm", ".npy", ".trajectory.csv")
        }, sidecar_values(prefix.with_name("map.logodds.npz")))  # fmt: skip
    assert outputs["process"][0] == "False"
    assert outputs["thread"][0] == "True"
    assert outputs["process"][1] == outputs["thread"][1]
    assert np.array_equal(outputs["process"][2], outputs["thread"][2], equal_nan=True)


def test_a_helper_handed_to_the_build_ray_casts_it_and_is_closed_by_it() -> None:
    """The command starts the helper before its imports and hands it to build_map: that
    helper (not a second one) makes the map, the same as in-process, and ends with it."""
    helper = kernel_process.start_helper()
    assert helper is not None
    log = SAMPLES / "building.bag"
    try:
        with_helper = build_map(log, kernel=helper)
        assert helper._child.returncode is not None  # the build ended it
    finally:
        helper.close()  # harmless a second time
    _same_map(with_helper.map, build_map(log, kernel="thread").map)


def test_the_helper_imports_from_the_callers_sys_path(tmp_path: Path,
                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    """A module the caller found through a sys.path entry added at run time is found by
    the helper too (here: the class of the grid it receives)."""
    (tmp_path / "grid_from_elsewhere.py").write_text(
        "from gridmap_cli.core.kernel_types import InsertStats\n"
        "class Grid:\n"
        "    def insert_scans(self, *args, **kwargs):\n"
        "        return InsertStats(scans=7)\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    from grid_from_elsewhere import Grid  # type: ignore[import-not-found]

    helper = KernelProcess()
    try:
        helper.start(Grid())
        assert helper.insert_scans() == InsertStats(scans=7)
    finally:
        helper.close()


def test_the_helper_runs_the_callers_copy_of_the_package(tmp_path: Path,
                                                        monkeypatch: pytest.MonkeyPatch) -> None:
    """The helper imports gridmap_cli from the very folder the caller's came from."""
    import gridmap_cli

    (tmp_path / "package_probe.py").write_text(
        "import sys\n"
        "class Grid:\n"
        "    def insert_scans(self, *args, **kwargs):\n"
        "        return sys.modules['gridmap_cli'].__file__\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    from package_probe import Grid  # type: ignore[import-not-found]

    helper = KernelProcess()
    try:
        helper.start(Grid())
        assert Path(helper.insert_scans()) == Path(gridmap_cli.__file__).resolve()
    finally:
        helper.close()


def test_the_grid_comes_back_through_shared_memory_and_leaves_no_file() -> None:
    from gridmap_cli.mapping import shared_storage

    if not shared_storage.SHARED_DIRECTORY.is_dir():
        pytest.skip("no /dev/shm on this machine")
    grid = OccupancyGrid.from_origin(300, 200, 0.1, (-15.0, -10.0))
    helper = KernelProcess()
    try:
        helper.start(grid)
        helper.insert_scans(np.array([[0.05, 0.05, 0.0]]), [np.array([0.0, 1.0])],
                            [np.array([5.0, 7.0])], range_max=np.array([30.0]))
        mid = list(shared_storage.SHARED_DIRECTORY.glob(
            shared_storage.file_prefix(helper._child.pid) + "*"))
        back = helper.grid()
    finally:
        helper.close()
    assert len(mid) == 1  # the helper's grid lived in one shared file
    assert not mid[0].exists()  # the caller unlinked it when it took the array
    base = back.to_map(crop=False, share=True).log_odds
    while isinstance(base, np.ndarray):
        base = base.base
    # the caller maps the helper's pages: no copy
    assert isinstance(base.obj if isinstance(base, memoryview) else base, mmap.mmap)
    assert back.occupancy[100, 200] > 50  # the hit 5 m ahead of (0.05, 0.05): column 200, row 100
    assert back.observed_cells > 40
    back.insert_scans(np.array([[0.05, 0.05, 0.0]]), [np.array([0.0])], [np.array([5.0])],
                      range_max=np.array([30.0]))  # the shared array is writable


@pytest.mark.parametrize("kernel", ["thread", "process"])
def test_a_fixed_map_over_the_side_limit_is_refused_alike(kernel: str) -> None:
    """The grid is made where ray casting runs, but its size is refused before, as itself."""
    from gridmap_cli.mapping.settings import Extents

    with pytest.raises(ParameterError, match=r"40000 x 10 cells .* over the 32767") as info:
        build_map([SAMPLES / "building.csv"], kernel=kernel,
                  extents=Extents(size=(40000, 10), origin=(0.0, 0.0)))
    assert "a reading lies so far away" not in str(info.value)


def test_a_grown_grid_comes_back_as_a_window_of_its_shared_reservation() -> None:
    """The helper's growing grid: its window travels by file name, and grows on here."""
    import functools

    from gridmap_cli.mapping import shared_storage

    if not shared_storage.SHARED_DIRECTORY.is_dir():
        pytest.skip("no /dev/shm on this machine")
    angles = np.deg2rad(np.arange(-90.0, 91.0, 2.0))
    heading = math.atan2(1.0, 3.0)

    def batch(start: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        i = np.arange(start, start + 100, dtype=np.float64)
        poses = np.column_stack([0.5 * i * math.cos(heading), 0.5 * i * math.sin(heading),
                                 np.full(i.size, heading)])
        return poses, angles, np.full((i.size, angles.size), 3.0)

    local = OccupancyGrid.growing(0.05)
    helper = KernelProcess()
    try:
        helper.start(functools.partial(OccupancyGrid.growing, 0.05))
        for start in range(0, 500, 100):
            helper.insert_scans(*batch(start), range_max=8.0)
            local.insert_scans(*batch(start), range_max=8.0)
        files = list(shared_storage.SHARED_DIRECTORY.glob(
            shared_storage.file_prefix(helper._child.pid) + "*"))
        back = helper.grid()
    finally:
        helper.close()
    assert len(files) == 1 and not files[0].exists()  # one reservation left, taken and unlinked
    assert back.width * back.height > 1_000_000  # the grid grew past its first room
    _same_map(back.to_map(), local.to_map())
    base = back.to_map(share=True).log_odds
    while isinstance(base, np.ndarray):
        base = base.base
    assert isinstance(base.obj if isinstance(base, memoryview) else base, mmap.mmap)
    for start in range(500, 800, 100):  # on here: the caller's grid grows from the window
        back.insert_scans(*batch(start), range_max=8.0)
        local.insert_scans(*batch(start), range_max=8.0)
    _same_map(back.to_map(), local.to_map())


# -- the helper started before the command line is parsed ---------------------------------


class _FakeHelper:
    """Stands for a helper process in the tests of start_early's choice."""

    killed = 0

    def kill(self) -> None:
        _FakeHelper.killed += 1


@pytest.fixture
def fake_helpers(monkeypatch: pytest.MonkeyPatch, kernel_not_loaded: None) -> list[_FakeHelper]:
    """start_helper made fake (no process); start_early's state restored afterwards."""
    started: list[_FakeHelper] = []

    def start() -> _FakeHelper:
        started.append(_FakeHelper())
        return started[-1]

    monkeypatch.setattr(kernel_process, "start_helper", start)
    monkeypatch.setattr(kernel_process, "_early", [])
    return started


def test_start_early_starts_a_helper_for_a_large_log_only(tmp_path: Path,
                                                          fake_helpers: list) -> None:
    small = tmp_path / "small.bag"
    small.write_bytes(b"x" * 1000)
    large = tmp_path / "large.bag"
    large.write_bytes(b"x" * kernel_process.HELPER_MIN_BYTES)
    kernel_process.start_early([str(small), "-o", str(tmp_path / "m"), "-r", "0.1"])
    assert fake_helpers == [] and kernel_process.take_early() is None
    kernel_process.start_early([str(small), "-o", str(large), "--output", str(large)])
    assert fake_helpers == []  # an output prefix is not a log
    kernel_process.start_early([str(large), "-o", str(tmp_path / "m"), "-q"])
    assert len(fake_helpers) == 1
    assert kernel_process.take_early() is fake_helpers[0]  # handed over once
    assert kernel_process.take_early() is None


@pytest.mark.parametrize("option", ["--help", "-h", "--workers", "--workers=2",
                                    "--scheduler", "--keep-evidence"])
def test_start_early_starts_none_for_help_or_a_build_in_parts(
        tmp_path: Path, fake_helpers: list, option: str) -> None:
    large = tmp_path / "large.bag"
    large.write_bytes(b"x" * kernel_process.HELPER_MIN_BYTES)
    kernel_process.start_early([str(large), option, "2"])
    assert fake_helpers == []


@pytest.mark.parametrize(("variable", "started"), [("thread", 0), ("process", 1), ("fast", 0)])
def test_start_early_follows_gridmap_kernel(tmp_path: Path, fake_helpers: list,
                                            monkeypatch: pytest.MonkeyPatch, variable: str,
                                            started: int) -> None:
    small = tmp_path / "small.csv"
    small.write_text("x")
    monkeypatch.setenv("GRIDMAP_KERNEL", variable)
    kernel_process.start_early([str(small)])  # a bad value is the build's to report
    assert len(fake_helpers) == started


def test_an_early_helper_not_taken_is_killed(tmp_path: Path, fake_helpers: list) -> None:
    large = tmp_path / "large.bag"
    large.write_bytes(b"x" * kernel_process.HELPER_MIN_BYTES)
    kernel_process.start_early([str(large)])
    killed = _FakeHelper.killed
    kernel_process.discard_early()
    assert _FakeHelper.killed == killed + 1 and kernel_process.take_early() is None
    kernel_process.discard_early()  # nothing left: harmless
    assert _FakeHelper.killed == killed + 1


@pytest.mark.skipif(not hasattr(os, "killpg"), reason="needs process groups")
def test_ctrl_c_at_the_terminal_interrupts_the_caller_not_its_helper() -> None:
    """Ctrl-C reaches the terminal's process group: the caller's, not the helper's (which
    would print a traceback of the import it was in, even of Python's start-up). The
    caller reports the interruption and closes the helper, which then ends normally."""
    import subprocess

    code = ("import os, signal, sys, time\n"
            "from gridmap_cli.mapping.kernel_process import KernelProcess\n"
            "helper = KernelProcess()\n"
            "try:\n"
            "    time.sleep(0.05)\n"  # the helper is starting Python or importing
            "    os.killpg(os.getpgid(0), signal.SIGINT)\n"
            "    time.sleep(5)\n"
            "except KeyboardInterrupt:\n"
            "    pass\n"
            "helper.close()\n"
            "print(helper._child.returncode)\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120, start_new_session=True)  # a group of its own
    assert (proc.returncode, proc.stdout, proc.stderr) == (0, "0\n", "")


def test_the_helper_skips_site_unless_an_unknown_import_finder_is_installed(
        monkeypatch: pytest.MonkeyPatch) -> None:
    import importlib.machinery

    class Editable:  # as pip's editable install of this package names its finder
        __module__ = "__editable___gridmap_cli_0_1_0_finder"

    class Other:
        __module__ = "__editable___numba_0_68_finder"

    python_s = [importlib.machinery.BuiltinImporter, importlib.machinery.FrozenImporter,
                importlib.machinery.PathFinder]
    monkeypatch.setattr(sys, "meta_path", [*python_s, Editable()])
    assert kernel_process._site_flag() == ["-S"]
    monkeypatch.setattr(sys, "meta_path", [*python_s, Editable(), Other()])
    assert kernel_process._site_flag() == []
