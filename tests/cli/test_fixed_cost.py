"""The fixed cost of a command: what a fresh ``gridmap`` process imports, and how it ends.

Not timed (``benchmarks/bench_fixed_cost.py`` measures the seconds): these check the
causes. The ``gridmap`` script ends without the interpreter's tear-down but with
everything a normal exit does that a user can see (status, flushed output, atexit
handlers, other threads finished); a build imports only the libraries its log and its
ray casting need.
"""

from __future__ import annotations

import json
import os
import pstats
import subprocess
import sys
from pathlib import Path

import pytest

from gridmap_cli import __version__

from .helpers import SAMPLES

ROOT = Path(__file__).resolve().parents[2]


def _python(code: str, *args: str, **env: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True,
                          timeout=120, cwd=ROOT, env={**os.environ, **env})


# -- how the script ends ---------------------------------------------------------------

_SCRIPT_END = """
import atexit, sys
class Teardown:
    def __del__(self):
        sys.stderr.write("torn down\\n")
keep = Teardown()  # freed by the interpreter's tear-down, if there is one
atexit.register(sys.stderr.write, "atexit ran\\n")
from gridmap_cli.cli.main import main
sys.argv = ["gridmap", *sys.argv[1:]]
main()
"""


def test_the_script_ends_without_tear_down_but_runs_atexit_and_flushes() -> None:
    proc = _python(_SCRIPT_END, "--version")
    assert (proc.returncode, proc.stdout) == (0, f"gridmap, version {__version__}\n")
    assert proc.stderr == "atexit ran\n"  # no "torn down": the tear-down was skipped


def test_the_script_keeps_the_exit_status_of_bad_usage_and_bad_data(tmp_path: Path) -> None:
    proc = _python(_SCRIPT_END, "query", "1")
    assert proc.returncode == 2 and proc.stdout == ""
    assert proc.stderr.startswith("gridmap: error: ") and proc.stderr.endswith("atexit ran\n")
    proc = _python(_SCRIPT_END, "query", "0", "0", "--map", str(tmp_path / "no.yaml"))
    assert proc.returncode == 1 and proc.stdout == ""
    assert proc.stderr == (f"gridmap: error: {tmp_path / 'no.yaml'}: map YAML does not exist\n"
                           "atexit ran\n")


def test_the_script_waits_for_a_thread_still_running() -> None:
    # started just before main() (after the imports), sleeping long enough that the
    # version is printed first even on a loaded machine
    late = ("import threading, time\n"
            "def late():\n"
            "    time.sleep(1.0)\n"
            "    print('thread done', flush=True)\n"
            "threading.Thread(target=late).start()\n")
    code = _SCRIPT_END.replace("\nmain()\n", "\n" + late + "main()\n")
    assert code != _SCRIPT_END
    proc = _python(code, "--version")
    assert proc.returncode == 0
    assert proc.stdout == f"gridmap, version {__version__}\nthread done\n"


def test_a_profiler_still_gets_its_report(tmp_path: Path) -> None:
    """Under ``python -m cProfile`` the ordinary exit is kept: the profile is written."""
    proc = subprocess.run([sys.executable, "-m", "cProfile", "-o", str(tmp_path / "p"), "-m",
                           "gridmap_cli", "--version"], capture_output=True, text=True,
                          timeout=120, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout == f"gridmap, version {__version__}\n"
    assert "gridmap_cli" in str(pstats.Stats(str(tmp_path / "p")).stats)


def test_a_build_through_the_script_writes_its_json_and_maps(tmp_path: Path) -> None:
    """stdout is a pipe (block-buffered): the summary must be flushed before the end."""
    proc = _python(_SCRIPT_END, "build", str(SAMPLES / "building.csv"), "-o",
                   str(tmp_path / "m"), "--json", "-q")
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(proc.stdout)
    assert summary["scans_used"] == 60
    assert (tmp_path / "m.pgm").read_bytes().startswith(b"P5\n332 212\n255\n")


# -- the ray-casting helper, started before click -----------------------------------------

_EARLY = """
import atexit, sys
from gridmap_cli.mapping import kernel_process
started = []
init = kernel_process.KernelProcess.__init__
def counted(self):
    init(self)
    started.append((self, "click" in sys.modules))
kernel_process.KernelProcess.__init__ = counted
def report():  # registered first, so it runs after the script's own exit handlers
    for helper, click_loaded in started:
        print(f"helper: click imported {click_loaded}, status {helper._child.poll()}",
              file=sys.stderr)
atexit.register(report)
from gridmap_cli.cli.entry import main
sys.argv = ["gridmap", *sys.argv[1:]]
main()
"""


def test_the_script_starts_the_builds_helper_before_click_and_the_build_takes_it(
        tmp_path: Path) -> None:
    proc = _python(_EARLY, "build", str(SAMPLES / "building.csv"), "-o", str(tmp_path / "m"),
                   "-q", GRIDMAP_KERNEL="process")
    assert proc.returncode == 0, proc.stderr
    # one helper, before click; closed by the build (it ends on its own: status 0)
    assert proc.stderr == "helper: click imported False, status 0\n"
    assert (tmp_path / "m.pgm").read_bytes().startswith(b"P5\n332 212\n255\n")


def test_an_early_helper_is_killed_when_the_build_stops_at_its_options(
        tmp_path: Path) -> None:
    proc = _python(_EARLY, "build", str(SAMPLES / "building.csv"), "-o", str(tmp_path / "m"),
                   "-r", "-1", GRIDMAP_KERNEL="process")
    assert proc.returncode == 2
    assert proc.stderr.startswith("gridmap: error: ")
    assert proc.stderr.endswith("helper: click imported False, status -9\n")  # not left behind
    assert list(tmp_path.iterdir()) == []


def test_no_early_helper_for_help(tmp_path: Path) -> None:
    proc = _python(_EARLY, "build", str(SAMPLES / "building.csv"), "--help",
                   GRIDMAP_KERNEL="process")
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith("Usage: gridmap build") and proc.stderr == ""


def test_an_early_helper_not_wanted_by_the_build_is_killed(tmp_path: Path) -> None:
    """Guessed from the command line: a large file given as an option's value (here a
    trajectory of 15 s at 8 kHz) makes the script start a helper, which the build of the
    small log does not want."""
    large = tmp_path / "big.trajectory.csv"
    start = 1_700_000_000_000_000_000
    with large.open("w") as out:
        out.write("stamp_ns,x,y,yaw\n")
        out.writelines(f"{start + i * 125_000},0.0,0.0,0.0\n" for i in range(120_000))
    assert large.stat().st_size >= 1 << 20
    proc = _python(_EARLY, "build", str(SAMPLES / "building.csv"), "--trajectory",
                   str(large), "-o", str(tmp_path / "m"), "-q")
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == "helper: click imported False, status -9\n"
    assert (tmp_path / "m.pgm").exists()


# -- what a build imports --------------------------------------------------------------

_BUILD_IMPORTS = """
import sys
from click.testing import CliRunner
from gridmap_cli.cli.main import cli
result = CliRunner().invoke(cli, ["build", sys.argv[1], "-o", sys.argv[2], "-q"])
assert result.exit_code == 0, result.output
heavy = ("numba", "llvmlite", "rosbags", "mcap", "mcap_ros2", "PIL", "yaml", "dask", "gtsam")
print(",".join(sorted(m for m in heavy if m in sys.modules)))
"""


@pytest.mark.parametrize(("log", "expected"), [
    ("building.csv", ""), ("building.json", ""), ("building.clf", ""),
    ("building.bag", "rosbags"),
    ("building.mcap", "mcap,rosbags"),  # rosbags deserialises its ROS 2 messages
])
def test_a_build_in_the_helper_process_imports_only_its_reader(
        tmp_path: Path, log: str, expected: str) -> None:
    """Ray casting in the helper: the build's own process never loads numba (nor pillow,
    which only reading a map needs, nor yaml, which writing one does not)."""
    proc = _python(_BUILD_IMPORTS, str(SAMPLES / log), str(tmp_path / "m"),
                   GRIDMAP_KERNEL="process")
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == expected


def test_a_small_build_in_one_process_loads_the_kernel_but_no_container_library(
        tmp_path: Path) -> None:
    """A small CSV is ray-cast in the build's own process (no helper for it): numba, and
    yaml, which numba imports, but no log container library and no pillow."""
    proc = _python(_BUILD_IMPORTS, str(SAMPLES / "building.csv"), str(tmp_path / "m"),
                   GRIDMAP_KERNEL="")  # auto
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "llvmlite,numba,yaml"
