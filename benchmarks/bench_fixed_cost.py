"""The fixed cost of a build: ``gridmap build`` of the small samples, in fresh processes.

What a user waits for when the log is small: the whole command as the installed
``gridmap`` script runs it (interpreter start, imports, reading, the kernel loaded from
numba's cache, ray casting, writing, exit). Each checkout given with ``--checkout`` is run
through the console script its own ``pyproject.toml`` declares (the script pip would
write, with ``PYTHONPATH`` on the checkout), so a checkout whose entry point changed is
measured as a fresh install of it would run. Runs are interleaved (round after round,
every log, every checkout), so a shared machine's load falls on all of them alike; the
table gives the median wall and CPU seconds (user + system of the build and of every
process it waited for, the ray-casting helper included) and the load average before and
after.

Every run is warm, as a user's second build is: one untimed build per checkout and log
first fills numba's cache (``__pycache__`` beside the kernel, or ``NUMBA_CACHE_DIR``) and
writes the ``.pyc`` files. ``PYTHONDONTWRITEBYTECODE`` is removed from the builds'
environment: with it set (as in some shells of this machine) every module of gridmap is
compiled from source at each start, 0.2 s more, which no installed copy pays.

``--parts`` adds, per checkout, fresh processes that each do one part of the build's
fixed cost (interpreter, ``gridmap --help``, numpy, numba, numba plus the kernel loaded
from its cache, a build with the ray casting forced into the helper process); and
``--importtime`` the self time of every top-level package a build of each log imports
(``python -X importtime``, one run each), per checkout. ``--stages LOG`` prints instead the
timeline of one build of this checkout (``build_timeline.py``: when each stage begins and
ends, in milliseconds since the process was started, CPU milliseconds, the thread).

Run from the project root, e.g. against main in a temporary worktree::

    git -C /work/main worktree add --detach /tmp/base main
    python benchmarks/bench_fixed_cost.py --checkout main=/tmp/base --checkout this=. \\
        --rounds 7 --parts --importtime
    python benchmarks/bench_fixed_cost.py --stages building.csv
"""

from __future__ import annotations

import argparse
import collections
import os
import re
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SAMPLES = ("building.csv", "building.json", "building.clf", "building.bag",
           "building.mcap", "building_ros2")


def console_script(checkout: Path) -> str:
    """The code of the ``gridmap`` script that pip writes for ``checkout``'s entry point."""
    # the line under [project.scripts] (tomllib is Python 3.11+; the project allows 3.10)
    found = re.search(r'^gridmap\s*=\s*"([\w.]+:\w+)"', (checkout / "pyproject.toml").read_text(),
                      re.MULTILINE)
    assert found, f"no gridmap console script in {checkout / 'pyproject.toml'}"
    entry = found.group(1)
    module, _, function = entry.partition(":")
    return (f"import sys\nfrom {module} import {function}\n"
            f"sys.argv[0] = 'gridmap'\nsys.exit({function}())\n")


def environment(checkout: Path) -> dict[str, str]:
    """The builds' environment: the checkout first on the path, bytecode written."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    env["PYTHONPATH"] = str(checkout)
    env.pop("GRIDMAP_KERNEL", None)
    return env


def timed(argv: list[str], env: dict[str, str], cwd: Path) -> tuple[float, float]:
    """Wall and CPU seconds (its own and its waited-for children's) of one fresh process."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    subprocess.run(argv, env=env, cwd=cwd, check=True, stdout=subprocess.DEVNULL)
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu


def build_argv(checkout: Path, log: str, out: Path) -> list[str]:
    """``gridmap build sample_logs/LOG -o OUT -q`` through the checkout's console script."""
    return [sys.executable, "-c", console_script(checkout), "build",
            str(checkout / "sample_logs" / log), "-o", str(out), "-q"]


def part_argvs(checkout: Path, out: Path) -> dict[str, tuple[list[str], dict[str, str]]]:
    """One fresh process per part of the fixed cost: its argv and extra environment."""
    py = sys.executable
    warm = "import gridmap_cli.core.raycast as r; r.warm_up()"
    return {
        "python -c pass": ([py, "-c", "pass"], {}),
        "gridmap --help": ([py, "-c", console_script(checkout), "--help"], {}),
        "import numpy": ([py, "-c", "import numpy"], {}),
        "import numba": ([py, "-c", "import numba"], {}),
        "numba + kernel from cache": ([py, "-c", warm], {}),
        "build .csv, helper process": (build_argv(checkout, "building.csv", out),
                                       {"GRIDMAP_KERNEL": "process"}),
        "build .csv, no helper": (build_argv(checkout, "building.csv", out),
                                  {"GRIDMAP_KERNEL": "thread"}),
    }




def stages(log: str) -> str:
    """The timeline of one build of ``sample_logs/LOG`` with this checkout (build_timeline)."""
    from build_timeline import run

    with tempfile.TemporaryDirectory() as tmp:
        return run([str(ROOT / "sample_logs" / log), "-o", str(Path(tmp) / "m"), "-q"],
                   environment(ROOT))


def load() -> str:
    return " ".join(f"{v:.2f}" for v in os.getloadavg())


def import_times(checkout: Path, log: str, out: Path) -> collections.Counter[str]:
    """Self microseconds of each top-level package a build of ``log`` imports."""
    argv = build_argv(checkout, log, out)
    proc = subprocess.run([argv[0], "-X", "importtime", *argv[1:]], env=environment(checkout),
                          cwd=checkout, check=True, capture_output=True, text=True)
    totals: collections.Counter[str] = collections.Counter()
    for line in proc.stderr.splitlines():
        if not line.startswith("import time:") or "self [us]" in line:
            continue
        own, _cumulative, name = line.removeprefix("import time:").split("|")
        totals[name.strip().split(".")[0]] += int(own)
    return totals


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkout", action="append", default=[], metavar="NAME=PATH",
                    help="a checkout to measure (repeat; default: this one)")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--logs", nargs="*", default=list(SAMPLES), help="samples to build")
    ap.add_argument("--parts", action="store_true", help="time the parts of the fixed cost")
    ap.add_argument("--importtime", action="store_true", help="import time per package")
    ap.add_argument("--stages", metavar="LOG", help="only print the timeline of one build of "
                    "sample_logs/LOG with this checkout (wall ms since exec, CPU ms)")
    args = ap.parse_args()
    if args.stages:
        print(f"load average {load()}")
        print(stages(args.stages), end="")
        return
    checkouts = dict(c.split("=", 1) for c in args.checkout) or {"this": str(ROOT)}
    paths = {name: Path(path).resolve() for name, path in checkouts.items()}
    times: dict[tuple[str, str], list[tuple[float, float]]] = collections.defaultdict(list)
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "map"
        for checkout in paths.values():  # fills numba's cache and the .pyc files
            for log in args.logs:
                timed(build_argv(checkout, log, out), environment(checkout), checkout)
        print(f"{os.cpu_count()} CPUs, python {sys.version.split()[0]}; "
              f"load average before: {load()}")
        for _ in range(args.rounds):
            for log in args.logs:
                for name, checkout in paths.items():
                    times[(log, name)].append(
                        timed(build_argv(checkout, log, out), environment(checkout), checkout))
            if args.parts:
                for name, checkout in paths.items():
                    for part, (argv, extra) in part_argvs(checkout, out).items():
                        times[(part, name)].append(
                            timed(argv, {**environment(checkout), **extra}, checkout))
        print(f"load average after: {load()}; medians of {args.rounds} interleaved runs, "
              "wall / CPU seconds")
        names = list(paths)
        print("| build | " + " | ".join(names) + " |")
        print("|---|" + "---|" * len(names))
        rows = [*args.logs, *(part_argvs(ROOT, out) if args.parts else ())]
        for row in rows:
            cells = []
            for name in names:
                runs = times[(row, name)]
                wall = statistics.median(w for w, _ in runs)
                cpu = statistics.median(c for _, c in runs)
                cells.append(f"{wall:.2f} / {cpu:.2f}")
            print(f"| {row} | " + " | ".join(cells) + " |")
        if args.importtime:
            print(f"import self ms (one run each; load average {load()}):")
            for log in args.logs:
                for name, checkout in paths.items():
                    totals = import_times(checkout, log, out)
                    shown = ", ".join(f"{pkg} {us / 1000:.0f}"
                                      for pkg, us in totals.most_common(10))
                    print(f"  {log}, {name}: all {sum(totals.values()) / 1000:.0f}: {shown}")


if __name__ == "__main__":
    main()
