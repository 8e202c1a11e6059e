"""Peak memory of a large-map build, summed over its whole process tree.

``gridmap build`` may ray-cast in a helper process (and ``--workers`` in a local cluster),
so the peak that matters is the largest sum over the build and all its descendants at one
moment. This script runs the build as a subprocess and samples the tree every
``--interval`` seconds with psutil: the sum of the processes' PSS (proportional set size,
``/proc/PID/smaps_rollup``: a page shared by two processes, such as the grid's shared file
while the helper hands it over or a library both load, counts half in each; this is the
figure the goal is judged by) and, for comparison, the sum of their RSS (which counts such
pages twice). It also reports each process's own high-water mark (VmHWM) as last seen,
and the size of the float32 log-odds array of the map, for the goal of issues 9 and 16:
the tree peaks at no more than 1.5x that array plus 300 MiB.

The default case is issue 9's: a 690 m x 600 m map (13800 x 12000 cells at 0.05 m,
165.6 M cells) from ``sample_logs/building.csv`` with fixed extents. ``--growing LOG``
builds LOG with extents fitted to the data as it streams (the map grows as it goes; the
array is then the final map's, read from the ``.npy`` written): issue 16's case is
``sample_logs/make_outward.py``'s long drive outward. Any further arguments after ``--``
go to ``gridmap build`` (``-- --workers 2``). Run from the project root (Linux only)::

    python benchmarks/bench_memory.py
    python benchmarks/bench_memory.py --size 13800x12000 --kernel thread
    python sample_logs/make_outward.py /tmp/outward.clf
    python benchmarks/bench_memory.py --growing /tmp/outward.clf
    python benchmarks/bench_memory.py --growing FLEET/*.mcap -- --workers 2
"""

from __future__ import annotations

import argparse
import contextlib
import os
import resource
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
MIB = 1 << 20


def _children(pid: int) -> list[int]:
    """Children of every thread of ``pid`` (a cluster's workers are started from threads)."""
    found: list[int] = []
    for task in Path(f"/proc/{pid}/task").glob("*"):
        try:
            found += [int(p) for p in (task / "children").read_text().split()]
        except OSError:
            continue
    return found


def _rollup_kib(pid: int) -> tuple[int, int, int]:
    """``(PSS, RSS, private)`` of ``pid`` in KiB from ``/proc/PID/smaps_rollup`` (0s once gone).

    Read directly (one read of a small file, 1-3 ms of the kernel's time for a process
    of 150 MiB): psutil's ``memory_full_info`` reads the same file and ``statm`` besides.
    """
    try:
        text = Path(f"/proc/{pid}/smaps_rollup").read_text()
    except OSError:
        return 0, 0, 0
    fields = {}
    for line in text.splitlines()[1:]:
        name, _, rest = line.partition(":")
        if rest:
            fields[name] = int(rest.split()[0])
    private = fields.get("Private_Clean", 0) + fields.get("Private_Dirty", 0)
    return fields.get("Pss", 0), fields.get("Rss", 0), private


def _role(pid: int, build: int, parent: int) -> str:
    """What process ``pid`` of the build's tree is: the build, its helper, a worker..."""
    if pid == build:
        return "build"
    try:
        command = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
    except OSError:
        return "gone"
    for mark, role in (("serve_stdio", "ray-casting helper"), ("resource_tracker",
                                                               "resource tracker")):
        if mark in command:
            return role
    if parent == build:  # forked workers keep the build's command line
        return "worker"
    return command[:40]


def _tree_with_parents(pid: int) -> list[tuple[int, int]]:
    """``(pid, parent)`` of ``pid`` and all its descendants."""
    found, todo = [], [(pid, 0)]
    while todo:
        p, parent = todo.pop()
        found.append((p, parent))
        todo.extend((child, p) for child in _children(p))
    return found


def _signal_all(pids: list[int], signum: int) -> None:
    for p in pids:
        with contextlib.suppress(OSError):
            os.kill(p, signum)


def _present_frames(pid: int) -> Any:
    """The physical frames (PFNs) of every page ``pid`` has in memory, from its pagemap.

    ``/proc/PID/pagemap`` holds one 64-bit entry a virtual page (bit 63: present; bits
    0-54: the frame, readable by root only, else 0). Pages swapped out are not counted
    (this machine has no swap).
    """
    import numpy as np

    page = os.sysconf("SC_PAGE_SIZE")
    chunks = []
    try:
        with open(f"/proc/{pid}/maps") as maps, \
                open(f"/proc/{pid}/pagemap", "rb", buffering=0) as pagemap:
            for line in maps:
                span, _, rest = line.partition(" ")
                if rest.rstrip().endswith("[vsyscall]"):
                    continue
                first, last = (int(v, 16) for v in span.split("-"))
                pagemap.seek(first // page * 8)
                chunks.append(pagemap.read((last - first) // page * 8))
    except OSError:  # gone meanwhile
        pass
    entries = np.frombuffer(b"".join(chunks), np.uint64)
    return entries[entries >> np.uint64(63) == 1] & np.uint64((1 << 55) - 1)


def _distinct_kib(pids: list[int]) -> int:
    """KiB of the distinct physical pages the processes ``pids`` map, each page once."""
    import numpy as np

    frames = np.concatenate([_present_frames(p) for p in pids] or [np.empty(0, np.uint64)])
    if frames.size and not frames.any():  # frames hidden (not root): cannot tell
        return 0
    return int(np.unique(frames).size) * os.sysconf("SC_PAGE_SIZE") // 1024


def sample(pid: int, freeze: bool) -> tuple[list[tuple[int, int]], list[tuple[int, int, int]],
                                            int]:
    """One pass over the tree of ``pid``: its processes, their ``(PSS, RSS, private)``, and
    the KiB of the distinct pages the tree maps.

    With ``freeze`` the tree is stopped (SIGSTOP) while it is read, so that the figures
    are the tree's at one instant (no page counted in two processes, or in none, as it
    moves between them, no process growing between the first read and the last), then
    continued (SIGCONT; always, also on an error here).
    """
    tree = _tree_with_parents(pid)
    pids = [p for p, _parent in tree]
    if not freeze:
        return tree, [_rollup_kib(p) for p in pids], _distinct_kib(pids)
    try:
        _signal_all(pids, signal.SIGSTOP)
        tree = _tree_with_parents(pid)  # one may have forked before it stopped
        pids = [p for p, _parent in tree]
        _signal_all(pids, signal.SIGSTOP)
        return tree, [_rollup_kib(p) for p in pids], _distinct_kib(pids)
    finally:
        _signal_all(pids, signal.SIGCONT)


def _status_kib(pid: int, key: str) -> int:
    try:
        with open(f"/proc/{pid}/status") as handle:
            for line in handle:
                if line.startswith(key + ":"):
                    return int(line.split()[1])
    except OSError:
        pass
    return 0


def measure(command: list[str], env: dict[str, str], interval: float,
            freeze: bool = True, timeline: Path | None = None,
            cwd: Path = ROOT) -> dict[str, Any]:
    """Run ``command``; its wall time, the tree's peak PSS and RSS, each process's own peak.

    The tree is read every ``interval`` seconds (see :func:`sample`); the figure is the
    largest sum of one pass. Each process's own largest PSS is kept too: their sum is
    the most the tree could have taken had every process peaked at the same moment.
    """
    start = time.perf_counter()
    cpu_before = resource.getrusage(resource.RUSAGE_CHILDREN)
    proc = subprocess.Popen(command, env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True, cwd=cwd)
    peak_rss_kib = peak_pss_kib = peak_distinct_kib = passes = 0
    at_peak: list[tuple[str, float, float]] = []
    peak_at = distinct_at = 0.0
    own_peak: dict[int, tuple[str, int]] = {}
    hwm: dict[int, int] = {}
    read_s = 0.0
    rows: list[str] = []
    while proc.poll() is None:
        began = time.perf_counter()
        tree, sizes, distinct = sample(proc.pid, freeze)
        read_s += time.perf_counter() - began
        passes += 1
        now = began - start
        roles = [_role(p, proc.pid, parent) for p, parent in tree]
        total_pss = sum(pss for pss, _rss, _own in sizes)
        if total_pss > peak_pss_kib:
            peak_pss_kib, peak_at = total_pss, now
        peak_rss_kib = max(peak_rss_kib, sum(rss for _pss, rss, _own in sizes))
        if distinct > peak_distinct_kib:
            peak_distinct_kib, distinct_at = distinct, now
            at_peak = [(role, pss / 1024, own / 1024)
                       for role, (pss, _rss, own) in zip(roles, sizes, strict=True)]
        for (p, _parent), role, (pss, _rss, _own) in zip(tree, roles, sizes, strict=True):
            if pss > own_peak.get(p, ("", 0))[1]:
                own_peak[p] = (role, pss)
            hwm[p] = max(hwm.get(p, 0), _status_kib(p, "VmHWM"))
        if timeline is not None:
            rows.append(f"{now:.3f}\t{distinct}\t{total_pss}\t" + "\t".join(
                f"{role}:{p}:{pss}" for (p, _parent), role, (pss, _rss, _own)
                in zip(tree, roles, sizes, strict=True)))
        # the tree runs at least as long as it was stopped: a pass of 30-80 ms (at load)
        # every 10 ms would leave it stopped most of the time
        time.sleep(max(interval, time.perf_counter() - began))
    stderr = proc.stderr.read() if proc.stderr else ""
    if proc.returncode != 0:
        raise SystemExit(f"build failed ({proc.returncode}): {stderr.strip()}")
    if timeline is not None:
        timeline.write_text("seconds\tdistinct_kib\ttree_pss_kib\trole:pid:pss_kib...\n"
                            + "\n".join(rows) + "\n")
    wall = time.perf_counter() - start
    cpu_after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return {
        "wall_s": wall,
        "cpu_s": (cpu_after.ru_utime + cpu_after.ru_stime
                  - cpu_before.ru_utime - cpu_before.ru_stime),
        "passes": passes,
        "read_ms": 1000 * read_s / max(passes, 1),
        "peak_at_s": peak_at,
        "tree_peak_mib": peak_rss_kib / 1024,
        "tree_peak_pss_mib": peak_pss_kib / 1024,
        "tree_peak_distinct_mib": peak_distinct_kib / 1024,
        "distinct_at_s": distinct_at,
        "at_peak": at_peak,
        "own_peaks": [(role, kib / 1024) for role, kib in own_peak.values() if kib],
        "process_hwm_mib": sorted((v / 1024 for v in hwm.values() if v), reverse=True),
    }


def _report(label: str, figures: dict[str, Any], array_mib: float) -> None:
    print(f"{label}: tree peak {figures['tree_peak_distinct_mib']:.0f} MiB distinct "
          f"({figures['tree_peak_distinct_mib'] / array_mib:.2f}x the array) at "
          f"{figures['distinct_at_s']:.2f} s; PSS {figures['tree_peak_pss_mib']:.0f} MiB at "
          f"{figures['peak_at_s']:.2f} s; RSS {figures['tree_peak_mib']:.0f} MiB; "
          f"{figures['wall_s']:.2f} s wall, {figures['cpu_s']:.2f} s CPU; "
          f"{figures['passes']} passes of {figures['read_ms']:.1f} ms")
    print("  PSS (private) at the peak: " + ", ".join(
        f"{role} {mib:.0f} ({own:.0f})" for role, mib, own in figures["at_peak"]) + " MiB")
    peaks = figures["own_peaks"]
    print("  each process's own peak PSS: " + ", ".join(f"{role} {mib:.0f}"
                                                      for role, mib in peaks)
          + f" MiB (sum {sum(mib for _role, mib in peaks):.0f}); HWM (RSS): "
          + ", ".join(f"{v:.0f}" for v in figures["process_hwm_mib"]) + " MiB")


def main() -> None:
    """Parse the options, run the builds, print the figures."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--log", default=str(ROOT / "sample_logs" / "building.csv"))
    parser.add_argument("--growing", nargs="+", metavar="LOG",
                        help="build these logs with fitted extents (the map grows)")
    parser.add_argument("--size", default="13800x12000", help="map size WxH in cells")
    parser.add_argument("--resolution", default="0.05")
    parser.add_argument("--kernel", default="process", choices=("process", "thread", "auto"))
    parser.add_argument("--interval", type=float, default=0.01,
                        help="seconds between two passes over the tree (default 0.01)")
    parser.add_argument("--no-freeze", action="store_true",
                        help="read the processes one after the other, running")
    parser.add_argument("--runs", type=int, default=3, help="builds measured (default 3)")
    parser.add_argument("--before", type=Path, metavar="CHECKOUT",
                        help="also measure this checkout's build, interleaved with this one")
    parser.add_argument("--timeline", type=Path, metavar="PREFIX",
                        help="write each run's passes to PREFIX-N.tsv")
    parser.add_argument("build_args", nargs="*", help="after --: more gridmap build arguments")
    args = parser.parse_args()
    res = float(args.resolution)
    if args.growing:
        logs, extent = [str(Path(p).resolve()) for p in args.growing], []
        what = " ".join(Path(p).name for p in logs)
    else:
        width, height = (int(v) for v in args.size.split("x"))
        origin = f"{-width * res / 2:g},{-height * res / 2:g}"
        logs, extent = [str(Path(args.log).resolve())], ["--size", args.size, f"--origin={origin}"]
        what = f"{Path(args.log).name} --size {args.size} --origin={origin}"
    print(f"command: gridmap build {what} -r {args.resolution} "
          f"{' '.join(args.build_args)} (GRIDMAP_KERNEL={args.kernel}); every "
          f"{args.interval * 1000:g} ms, {'running' if args.no_freeze else 'frozen'} passes")
    checkouts = [("this", ROOT)] + ([("before", args.before.resolve())] if args.before else [])
    peaks: dict[str, list[tuple[float, float]]] = {label: [] for label, _root in checkouts}
    array_mib = 0.0
    for run in range(1, args.runs + 1):
        for label, root in checkouts:
            with tempfile.TemporaryDirectory() as out:
                command = [sys.executable, "-m", "gridmap_cli", "build", *logs, "-o",
                           f"{out}/big", "-r", args.resolution, *extent, "-q", *args.build_args]
                env = {**os.environ, "GRIDMAP_KERNEL": args.kernel,
                       "PYTHONPATH": str(root) + os.pathsep + os.environ.get("PYTHONPATH", "")}
                if args.kernel == "auto":
                    env.pop("GRIDMAP_KERNEL")
                timeline = (None if args.timeline is None
                            else Path(f"{args.timeline}-{label}-{run}.tsv"))
                # run in the checkout: ``python -m`` puts the working folder first on the path
                figures = measure(command, env, args.interval, not args.no_freeze, timeline,
                                  cwd=root)
                import numpy as np

                height, width = np.load(f"{out}/big.npy", mmap_mode="r").shape
            if not array_mib:
                array_mib = width * height * 4 / MIB
                print(f"cells: {width} x {height} = {width * height:,}; float32 log-odds "
                      f"array: {array_mib:.0f} MiB; goal: tree peak <= "
                      f"{1.5 * array_mib + 300:.0f} MiB")
            _report(f"run {run}, {label} ({root})", figures, array_mib)
            peaks[label].append((figures["tree_peak_distinct_mib"],
                                 figures["tree_peak_pss_mib"]))
    for label, values in peaks.items():
        print(f"{label}: tree peak distinct " + ", ".join(f"{v:.0f}" for v, _pss in values)
              + f" MiB (the largest {max(v for v, _pss in values):.0f}); PSS "
              + ", ".join(f"{pss:.0f}" for _v, pss in values) + " MiB")


if __name__ == "__main__":
    main()
