"""The timeline of one ``gridmap build``: where its wall time goes, in both processes.

Runs ``gridmap build ARGS`` in a fresh process as the console script does, with marks
added by post-import hooks (so no module is imported earlier than the build imports it):
when click and the commands are imported, the options parsed, the ray-casting helper
started and ready (its kernel loaded), the log opened, the first scan posed, the first
and last batch cast, the grid handed back, each map file written, the process's end. The
helper process is started with marks of its own (its interpreter, gridmap, numba, the
kernel). Every mark: milliseconds since the build's process was exec'ed, the step since
the previous mark, the CPU milliseconds of the marking process so far, and the thread.

    python benchmarks/build_timeline.py ../shared/real_logs/ros1_bags/intel.orig.bag
    python benchmarks/build_timeline.py sample_logs/building.csv
    python benchmarks/build_timeline.py --checkout=/work/main sample_logs/building.csv

``bench_decode.py --timeline`` and ``bench_fixed_cost.py --stages`` print it too.
"""

from __future__ import annotations

import os
import re
import resource
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

# Shared by the build's process and its helper: monotonic seconds of this process's exec,
# and marks written as "@@ seconds cpu what" lines on stderr when the process ends.
_MARKS = r"""
import os as _os, sys as _sys, threading as _threading, time as _time
def _exec_monotonic():
    with open("/proc/self/stat") as f:  # the process's start, in clock ticks since boot
        started = int(f.read().rsplit(")", 1)[1].split()[19]) / _os.sysconf("SC_CLK_TCK")
    with open("/proc/uptime") as f:
        return _time.monotonic() - (float(f.read().split()[0]) - started)
_MARKS = [(_exec_monotonic(), 0.0, "%(who)s exec")]
def mark(what):
    _MARKS.append((_time.monotonic(), _time.process_time(),
                   f"%(who)s {what} [{_threading.current_thread().name}]"))
def dump_marks():
    _os.write(2, "".join(f"@@ {t!r} {c!r} {w}\n" for t, c, w in _MARKS).encode())
mark("interpreter started, site imported")
"""

_HELPER = _MARKS % {"who": "helper:"} + r"""
import importlib.util, json, sys
sys.path[:] = json.loads(sys.argv[3])
spec = importlib.util.spec_from_file_location(
    "gridmap_cli", sys.argv[1], submodule_search_locations=[sys.argv[2]])
module = importlib.util.module_from_spec(spec)
sys.modules["gridmap_cli"] = module
spec.loader.exec_module(module)
import gridmap_cli.mapping.kernel_process as kp
mark("gridmap_cli.mapping.kernel_process imported")
import numba
mark("numba imported")
from gridmap_cli.core import raycast
mark("gridmap_cli.core.raycast imported")
_warm = raycast.warm_up
def _warm_up(*args, **kwargs):
    result = _warm(*args, **kwargs)
    mark("kernel loaded from the cache (warm_up)")
    return result
raycast.warm_up = _warm_up
_answer = kp._answer
def _answered(*args):
    mark("serving requests")
    try:
        _answer(*args)
    finally:
        mark("stdin closed: exits")
        dump_marks()
kp._answer = _answered
kp.serve_stdio()
"""

_BUILD = _MARKS % {"who": ""} + r"""
import atexit, functools, importlib.abc, sys
HELPER = %(helper)r

def wrap(owner, name, what, first_only=False, last_too=False):
    function = getattr(owner, name, None)
    if function is None:  # an older checkout without it
        return
    calls = [0]
    @functools.wraps(function)
    def wrapped(*args, **kwargs):
        calls[0] += 1
        if not first_only or calls[0] == 1:
            mark(f"{what} begins")
        try:
            return function(*args, **kwargs)
        finally:
            if not first_only or calls[0] == 1:
                mark(f"{what} ends")
            elif last_too:
                LAST[what] = (_time.monotonic(), _time.process_time(),
                              f"{what} #{calls[0]} (the last) ends "
                              f"[{_threading.current_thread().name}]")
    setattr(owner, name, wrapped)

LAST = {}

def p_main(m): pass
def p_build(m): wrap(m, "_kernel", "options parsed: choose the kernel")
def p_kernel(m):
    m._BOOT = HELPER
    wrap(m, "start_early", "start_early (before click)")
    wrap(m.KernelProcess, "__init__", "start the helper process")
    wrap(m.KernelProcess, "start", "hand the helper its grid (waits for its kernel)")
    wrap(m.KernelProcess, "insert_scans", "a batch cast by the helper", True, True)
    wrap(m.KernelProcess, "grid", "the helper's grid handed back")
def p_insertion(m):
    wrap(m, "_load_kernel", "import numba, load the kernel")
    add = m.BatchInserter.add
    def first_add(self, posed):
        if not getattr(self, "_seen", False):
            self._seen = True
            mark("first scan posed")
        return add(self, posed)
    m.BatchInserter.add = first_add
    wrap(m.BatchInserter, "finish", "last scan posed: wait for the last batches")
def p_pipeline(m):
    wrap(m, "open_log", "open the log")
    wrap(m.BuildResult, "write", "write the map files")
def p_grid(m):
    wrap(m.OccupancyGrid, "to_map", "crop the grid to the map")
    wrap(m.OccupancyGrid, "insert_scans", "a batch cast in this process", True, True)
def p_atomic(m):
    # the outermost call of each file only (write_text calls write_bytes, ...), named
    staged = getattr(m.OutputSet, "stage_together", None)
    if staged is not None:  # the function it returns writes the PGM and the PNG
        def stage_together(self, names):
            write = staged(self, names)
            def written(chunks):
                mark("PGM and PNG: encoding begins")
                try:
                    return write(chunks)
                finally:
                    mark("PGM and PNG: encoding ends")
            return written
        m.OutputSet.stage_together = stage_together
    for name in ("write_text", "write_chunks", "write_bytes", "commit"):
        function = getattr(m.OutputSet, name, None)
        if function is None:
            continue
        def outermost(self, *args, _function=function, _name=name, **kwargs):
            depth = getattr(_DEPTH, "value", 0)
            _DEPTH.value = depth + 1
            what = f"OutputSet.{_name} {getattr(args[0], 'name', '') if args else ''}"
            if depth == 0:
                mark(f"{what} begins")
            try:
                return _function(self, *args, **kwargs)
            finally:
                _DEPTH.value = depth
                if depth == 0:
                    mark(f"{what} ends")
        setattr(m.OutputSet, name, outermost)
    wrap(m.OutputSet, "write_together", "OutputSet.write_together (PGM, PNG)")
_DEPTH = _threading.local()

PATCHES = {"gridmap_cli.cli.main": p_main, "gridmap_cli.cli.build": p_build,
           "gridmap_cli.mapping.kernel_process": p_kernel,
           "gridmap_cli.mapping.insertion": p_insertion,
           "gridmap_cli.mapping.pipeline": p_pipeline, "gridmap_cli.core.grid": p_grid,
           "gridmap_cli.atomic": p_atomic}

class Hook(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path, target=None):
        if name not in PATCHES:
            return None
        for finder in sys.meta_path:
            if finder is self or not hasattr(finder, "find_spec"):
                continue
            spec = finder.find_spec(name, path, target)
            if spec is not None:
                break
        else:
            return None
        run = spec.loader.exec_module
        def exec_module(module):
            run(module)
            mark(f"{name} imported")
            PATCHES[name](module)
        spec.loader.exec_module = exec_module
        return spec

sys.meta_path.insert(0, Hook())
def report():
    mark("atexit: the process ends next")
    _MARKS.extend(LAST.values())
    dump_marks()
atexit.register(report)
sys.argv = ["gridmap", *sys.argv[1:]]
from %(module)s import %(function)s
sys.exit(%(function)s())
"""


def entry_point(checkout: Path = ROOT) -> tuple[str, str]:
    """``(module, function)`` of the ``gridmap`` console script ``checkout`` declares."""
    # the line under [project.scripts] (tomllib is Python 3.11+; the project allows 3.10)
    found = re.search(r'^gridmap\s*=\s*"([\w.]+):(\w+)"',
                      (checkout / "pyproject.toml").read_text(), re.MULTILINE)
    assert found, f"no gridmap console script in {checkout / 'pyproject.toml'}"
    return found.group(1), found.group(2)


def run(args: list[str], env: dict[str, str] | None = None, checkout: Path = ROOT) -> str:
    """The timeline of ``gridmap build ARGS`` (a table, one mark a line) and its CPU.

    The build runs ``checkout``'s console script (its ``gridmap_cli`` first on the path),
    without ``PYTHONDONTWRITEBYTECODE`` (its ``.pyc`` files written and used, as an installed
    package's are: see ``bench_decode.build``).
    """
    env = dict(os.environ if env is None else env)
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    env["PYTHONPATH"] = str(checkout)
    module, function = entry_point(checkout)
    code = _BUILD % {"helper": _HELPER, "module": module, "function": function}
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    proc = subprocess.run([sys.executable, "-c", code, "build", *args], env=env, check=True,
                          capture_output=True, text=True)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    marks = []
    for line in proc.stderr.splitlines():
        if line.startswith("@@ "):
            at, cpu, what = line[3:].split(" ", 2)
            marks.append((float(at), float(cpu), what.strip()))
        else:
            print(line, file=sys.stderr)
    start = next(at for at, _cpu, what in marks if what == "exec")
    lines, previous = [], 0.0
    for at, cpu, what in sorted(marks):
        ms = (at - start) * 1000
        lines.append(f"{ms:7.0f} ms  (+{ms - previous:4.0f})  cpu {cpu * 1000:5.0f} ms  {what}")
        previous = ms
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    lines.append(f"CPU of the process tree: {cpu:.2f} s (user + system)")
    return "\n".join(lines) + "\n"


def main() -> None:
    if len(sys.argv) < 2 or sys.argv[1] in ("-h", "--help"):
        print(__doc__)
        return
    checkout = ROOT
    if sys.argv[1].startswith("--checkout="):
        checkout = Path(sys.argv.pop(1).partition("=")[2]).resolve()
    with tempfile.TemporaryDirectory() as tmp:
        args = sys.argv[1:]
        if "-o" not in args and "--output" not in args:
            args += ["-o", str(Path(tmp) / "map")]
        print(f"load average {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
        print(run([*args, "-q"], checkout=checkout), end="")


if __name__ == "__main__":
    main()
