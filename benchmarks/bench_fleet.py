"""Serial vs parallel builds: a simulated fleet and intel.orig.bag in windows.

Generates the fleet (``sample_logs/make_fleet.py``: 6 robots x 300 s, MCAP) into a temporary
folder, then times, interleaved, ``gridmap build LOGS`` and ``gridmap build LOGS --workers 2``
as fresh processes (cluster start-up and shut-down counted), and reports the ratio and the
agreement of the maps (cells observed in either map in the same free/occupied/unknown
class). Run from the repository root::

    python benchmarks/bench_fleet.py --repeat 3
    python benchmarks/bench_fleet.py --robots 6 --seconds 300 --repeat 3 --workers 2
    python benchmarks/bench_fleet.py --breakdown 6   # decoding vs ray casting, per log
    python benchmarks/bench_fleet.py --fleet-only --repeat 3 --against /work/main
    python benchmarks/bench_fleet.py --parallel-only --repeat 8 --against /work/main
    python benchmarks/bench_fleet.py --costs 3           # the part costs of the projection
    python benchmarks/bench_fleet.py --planes 5          # the evidence planes' kernels
    python benchmarks/bench_fleet.py --where 3           # who spends a parallel build's CPU
    python benchmarks/bench_fleet.py --project 4 16 64   # wall time of 100 logs on W workers
    python benchmarks/bench_fleet.py --project 4 16 64 --whole-logs  # no windows if logs >= W
    python benchmarks/bench_fleet.py --project 1 2 --logs 6 --local  # this machine's check

Every build reports its wall time and the CPU time (user + system) of its whole process
tree, the Dask workers included; ``--against CHECKOUT`` interleaves another checkout's
builds in the same rounds, ``--fleet DIR`` reuses a fleet already generated.

``--breakdown N`` measures, in this process, N rounds on one fleet log each: the CPU time
of a part with the kernel call skipped (decoding, pose resolution, beam classification:
D), the kernel's own CPU time in a serial build (K) and in a part (three planes), and
the best a parallel build on two cores can do against the serial one,
(D + K) / (2 max(D, K)): the serial build decodes on one core while it ray-casts on the
other, two workers do both.

``--where N`` runs N ``--workers`` builds of the fleet, each in a fresh process that builds
in-process, and splits the CPU of the process tree by process, phase and thread: the
build's process (its imports, ``distributed`` imported, numba and the kernels loaded, the
cluster started, the parts, the finish; its main thread against Dask's event-loop thread,
where the scheduler, the nannies and the client's comms run) and each worker (its start
before the first part, its event loop, its task thread, which runs the parts and the
compositions).
"""

from __future__ import annotations

import argparse
import itertools
import math
import os
import pickle
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
INTEL = ROOT.parent / "shared" / "real_logs" / "ros1_bags" / "intel.orig.bag"


def build(logs: list[Path], prefix: Path, extra: list[str],
          checkout: Path = ROOT) -> tuple[float, float]:
    """Wall and CPU time (user + system) of one ``gridmap build`` in a fresh process.

    The CPU time is that of the whole process tree: the build's process and every
    descendant it waited for (``getrusage(RUSAGE_CHILDREN)``, as ``/usr/bin/time``
    counts), which includes the ray-casting helper and, with ``--workers``, the Dask
    worker processes (the scheduler and the nannies run in the build's own process).
    """
    env = {**os.environ, "PYTHONPATH": str(checkout)}
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    subprocess.run([sys.executable, "-m", "gridmap_cli", "build", *map(str, logs), "-q",
                    "-o", str(prefix), *extra], check=True, env=env, cwd=checkout)
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu


def agreement(a: Path, b: Path) -> float:
    def classes(path: Path) -> np.ndarray:
        g = np.load(path)
        return np.where(g < 0, -1, np.where(g >= 65, 1, np.where(g <= 25, 0, 2)))

    ca, cb = classes(a), classes(b)
    if ca.shape != cb.shape:
        return float("nan")
    seen = (ca >= 0) | (cb >= 0)
    return float((ca == cb)[seen].mean())


def parallel_against(logs: list[Path], out: Path, repeat: int, workers: int,
                     against: Path) -> None:
    """Only the parallel builds, this checkout's and ``against``'s, the order alternating.

    The serial builds of two checkouts with the same serial code scatter by 1-3 s of CPU
    between runs on a loaded machine; a difference in the parallel build alone is read
    best from the parallel builds side by side, round after round.
    """
    order = [("this checkout", ROOT), (str(against), against)]
    runs: dict[str, list[float]] = {name: [] for name, _ in order}
    for k in range(repeat):
        for n, (name, checkout) in enumerate(order[::-1] if k % 2 else order):
            runs[name].append(build(logs, out / f"parallel{n}", ["--workers", str(workers)],
                                    checkout)[1])
    print(f"--workers {workers}, {repeat} rounds, load average "
          f"{' '.join(f'{x:.1f}' for x in os.getloadavg())}, CPU s:")
    for name, cpu in runs.items():
        print(f"  {name}: {' '.join(f'{x:.2f}' for x in cpu)} (median "
              f"{float(np.median(cpu)):.2f})")
    diff = [a - b for a, b in zip(*runs.values(), strict=True)]
    print(f"  difference per round: {' '.join(f'{x:+.2f}' for x in diff)} (median "
          f"{float(np.median(diff)):+.2f}, lower in {sum(x < 0 for x in diff)} of {repeat})")


def compare(name: str, logs: list[Path], out: Path, repeat: int, workers: int,
            against: Path | None = None) -> None:
    """Serial and parallel builds, interleaved (and those of ``against``, a checkout)."""
    checkouts = {"": ROOT} if against is None else {"": ROOT, f" ({against})": against}
    runs: dict[str, list[tuple[float, float]]] = {}
    for _ in range(repeat):  # interleaved: the machine's load moves all alike
        for label, checkout in checkouts.items():
            for kind, extra in (("serial", []), ("parallel", ["--workers", str(workers)])):
                runs.setdefault(kind + label, []).append(
                    build(logs, out / f"{kind}{len(label)}", extra, checkout))
    print(f"{name}, {repeat} rounds, load average {' '.join(f'{x:.1f}' for x in os.getloadavg())}:")
    for label in checkouts:
        serial, parallel = runs["serial" + label], runs["parallel" + label]
        walls = sorted(p[0] / s[0] for p, s in zip(parallel, serial, strict=True))
        cpus = sorted(p[1] / s[1] for p, s in zip(parallel, serial, strict=True))
        print(f"  this checkout{label}:\n"
              f"    serial wall {_span(serial, 0)} s, CPU {_span(serial, 1)} s\n"
              f"    --workers {workers} wall {_span(parallel, 0)} s, CPU {_span(parallel, 1)} s\n"
              f"    CPU ratio per round {cpus[0]:.2f}-{cpus[-1]:.2f}x, median "
              f"{float(np.median(cpus)):.2f}x, of the sums "
              f"{sum(p[1] for p in parallel) / sum(s[1] for s in serial):.2f}x; "
              f"wall ratio median {float(np.median(walls)):.2f}x")
    print(f"  agreement {100 * agreement(out / 'serial0.npy', out / 'parallel0.npy'):.3f} %")


def _span(runs: list[tuple[float, float]], which: int) -> str:
    values = sorted(run[which] for run in runs)
    return f"{values[0]:.2f}-{values[-1]:.2f} (median {float(np.median(values)):.2f})"


def breakdown(fleet: list[Path], rounds: int) -> None:
    """Decoding against ray casting per log (see the module docstring)."""
    os.environ["GRIDMAP_KERNEL"] = "thread"
    from gridmap_cli.core import evidence_kernel, raycast
    from gridmap_cli.mapping.parts import BuildJob, Part, run_part
    from gridmap_cli.mapping.pipeline import build_map

    # the serial build's one plane goes through the stacked kernel, a part's three
    # planes through the evidence kernel: both are timed, and both skipped for D
    kernel, evidence = raycast.insert_beams_stacked, evidence_kernel.insert_beams_evidence
    spent = [0.0]

    def timing(function):
        def timed(*args):
            start = time.thread_time()
            result = function(*args)
            spent[0] += time.thread_time() - start
            return result
        return timed

    def skipped(planes, mark, scan_id, sensors, *args):
        return scan_id + sensors.shape[0], 0, 0

    inline = BuildJob(kernel="inline")
    build_map(fleet[0])  # kernels loaded, readers imported
    run_part(Part(0, fleet[0]), inline)
    for k in range(rounds):
        log = fleet[1 + k % (len(fleet) - 1)]
        raycast.insert_beams_stacked = evidence_kernel.insert_beams_evidence = skipped
        start = time.process_time()
        run_part(Part(0, log), inline)
        decode = time.process_time() - start
        raycast.insert_beams_stacked = timing(kernel)
        evidence_kernel.insert_beams_evidence = timing(evidence)
        spent[0] = 0.0
        build_map(log)
        one = spent[0]
        spent[0] = 0.0
        run_part(Part(0, log), inline)
        three = spent[0]
        raycast.insert_beams_stacked, evidence_kernel.insert_beams_evidence = kernel, evidence
        print(f"{log.name}: D {decode:.2f} s, K {one:.2f} s (three planes {three:.2f} s), "
              f"(D + K) / (2 max(D, K)) = {(decode + one) / (2 * max(decode, one)):.2f}")


def planes(fleet: list[Path], rounds: int) -> None:
    """The evidence planes' cost: one log's kernel calls replayed through three kernels.

    A part of the first fleet log records every batch it hands the evidence kernel (the
    planes as they were before it); each round replays them, interleaved, through the
    one-plane kernel (a serial build's), the generic stacked kernel with three planes
    (``insert_beams_stacked``) and the evidence kernel (``insert_beams_evidence``), in
    thread CPU time, and checks that the evidence kernel's planes are the generic ones.
    """
    from gridmap_cli.core import evidence_kernel, raycast
    from gridmap_cli.mapping.parts import BuildJob, Part, run_part

    raycast.warm_up(1)
    raycast.warm_up(3)
    evidence = evidence_kernel.insert_beams_evidence
    calls = []

    def recorded(stack, mark, sid, *rest):
        calls.append((stack.copy(), mark.copy(), sid, rest))
        return evidence(stack, mark, sid, *rest)

    evidence_kernel.insert_beams_evidence = recorded
    try:
        run_part(Part(0, fleet[0]), BuildJob(kernel="inline"))
    finally:
        evidence_kernel.insert_beams_evidence = evidence

    def as_generic(stack):  # the evidence kernel's mark of a constant cell: high as low
        stack = stack.copy()
        stack[2] = np.where(np.isnan(stack[2]), stack[1], stack[2])
        return stack

    def replay(kind):
        spent, out = 0.0, []
        for stack, mark, sid, rest in calls:
            sensors, offsets, ex, ey, kind_, lattice, increments, clamp = rest
            stack, mark = (stack.copy() if kind == "evidence" else as_generic(stack)), mark.copy()
            one = np.ascontiguousarray(stack[1:2])
            start = time.thread_time()
            if kind == "one":
                raycast.insert_beams_stacked(one, mark, sid, sensors, offsets, ex, ey, kind_,
                                             lattice, increments, (clamp,))
            elif kind == "generic":
                raycast.insert_beams_stacked(stack, mark, sid, sensors, offsets, ex, ey, kind_,
                                             lattice, increments,
                                             ((-math.inf, math.inf), clamp, clamp))
            else:
                evidence(stack, mark, sid, *rest)
            spent += time.thread_time() - start
            out.append(stack)
        return spent, out

    times: dict[str, list[float]] = {"one": [], "generic": [], "evidence": []}
    for _ in range(rounds):
        results = {kind: replay(kind) for kind in times}
        for kind, (spent, _out) in results.items():
            times[kind].append(spent)
        for generic, mine in zip(results["generic"][1], results["evidence"][1], strict=True):
            constant = np.isnan(mine[2])
            bounds = as_generic(mine)[1:]
            same = (np.array_equal(generic[1:].view(np.uint32), bounds.view(np.uint32))
                    and np.array_equal(generic[0][~constant].view(np.uint32),
                                       mine[0][~constant].view(np.uint32)))
            assert same, "the evidence kernel's planes differ from the generic kernel's"
    last = calls[-1][0]
    seen = np.isfinite(last[1])
    one = float(np.median(times["one"]))
    print(f"{fleet[0].name}: {len(calls)} kernel calls replayed, {rounds} rounds (thread CPU, "
          f"median / best): one plane {one:.3f} / {min(times['one']):.3f} s; three planes, "
          + "; ".join(f"{kind} {float(np.median(times[kind])):.3f} / {min(times[kind]):.3f} s "
                      f"({float(np.median(times[kind])) / one:.2f}x)"
                      for kind in ("generic", "evidence"))
          + f"; constant cells before the last call {np.isnan(last[2])[seen].mean():.1%} of "
          "the observed; planes equal")


def costs(fleet: list[Path], rounds: int) -> None:
    """The part costs of the projection in benchmarks/README.md, in this process (CPU s).

    A part of a whole log (three evidence planes, ray-cast inline as on a local cluster,
    and in a kernel thread as with fewer workers than cores) against a serial build of the
    same log; a window part with its history re-read
    against the same window without it; a partial grid pickled (what Dask sends) and
    two composed; the planning of the fleet's parts; and, on a local cluster of two
    workers, its start, the CPU its processes take idle, and a part's CPU beyond its own
    thread (Dask's threads in the worker).
    """
    from gridmap_cli.mapping.parts import (
        HISTORY_NS,
        BuildJob,
        Part,
        combine,
        plan_parts,
        run_part,
    )
    from gridmap_cli.mapping.pipeline import build_map

    def cpu(fn, *args):
        start = time.process_time()
        result = fn(*args)
        return time.process_time() - start, result

    import gridmap_cli.mapping.parallel as parallel

    inline = BuildJob(kernel="inline")
    assert "numba" not in sys.modules, "a cluster would not fork"
    start, wall = time.process_time(), time.perf_counter()
    with parallel._cluster(2, None, dashboard=False) as client:
        print(f"local cluster of 2 (distributed imported, numba and the kernels loaded, "
              f"2 workers forked): {time.process_time() - start:.2f} s CPU here, "
              f"{time.perf_counter() - wall:.2f} s wall")
        before, here = client.run(time.process_time), time.process_time()
        time.sleep(5)
        after = client.run(time.process_time)
        idle = [round((after[w] - before[w]) / 5 * 1e3) for w in before]
        print(f"idle: {(time.process_time() - here) / 5 * 1e3:.0f} ms/s here, {idle} ms/s "
              f"per worker")

        def timed(part):
            thread, process = time.thread_time(), time.process_time()
            run_part(part, inline)
            return time.thread_time() - thread, time.process_time() - process

        spent = client.gather([client.submit(timed, Part(i, log), pure=False)
                               for i, log in enumerate(fleet)])
        print("parts on the cluster (thread, process CPU s): "
              + ", ".join(f"{t:.2f}/{p:.2f}" for t, p in spent))
        _task_and_move(client, pickle.dumps(run_part(Part(0, fleet[0]), inline)))
    build_map(fleet[0])
    for k in range(rounds):
        log = fleet[1 + k % (len(fleet) - 1)]
        part, result = cpu(run_part, Part(0, log), inline)
        threaded, _ = cpu(run_part, Part(0, log), BuildJob(kernel="thread"))
        serial, _ = cpu(build_map, log)
        half = (parts := plan_parts([log], inline, 2))[1]
        bare = Part(1, log, False, half.scans_ns, (half.scans_ns[0], half.read_ns[1]),
                    half.window_text)
        with_history, _ = cpu(run_part, half, inline)
        without, _ = cpu(run_part, bare, inline)
        blob_cpu, blob = cpu(pickle.dumps, result)
        composed, _ = cpu(combine, result, result)
        print(f"{log.name}: part (whole log, 3 planes inline) {part:.2f} s, with a kernel "
              f"thread {threaded:.2f} s, serial build {serial:.2f} s; {half.window_text} "
              f"{with_history:.2f} s, without its "
              f"{HISTORY_NS / 1e9:g} s history {without:.2f} s ({len(parts)} windows); "
              f"pickled part {len(blob) / 1e6:.1f} MB in {blob_cpu * 1e3:.0f} ms; "
              f"composing two {composed * 1e3:.0f} ms")
    for workers in (2, 16, 64):
        spent, parts = cpu(plan_parts, fleet, inline, workers)
        print(f"planning the fleet for {workers} workers: {len(parts)} parts, {spent:.3f} s")



def _scans_used(result) -> int:
    return result.stats.scans_used


def _same(value: int) -> int:
    return value


def _task_and_move(client, blob: bytes, rounds: int = 12) -> None:
    """What a Dask task and a partial grid moved between two workers cost, in CPU.

    Each round, worker A unpickles a part's result (a new object, as a part makes one) and
    a task reads its scan count, on A (``local``) or on B (``moved``: the grid travels);
    ``tasks``: a task that returns its argument on each worker. CPU of the build's process
    (scheduler, nannies, client) and of each worker, per round.
    """
    a, b = sorted(client.nthreads())
    stored = client.scatter(blob, workers=[a])
    for what in ("tasks", "local", "moved"):
        before, here = client.run(time.process_time), time.process_time()
        for k in range(rounds):
            if what == "tasks":
                client.submit(_same, k, workers=[a], pure=False).result()
                client.submit(_same, k, workers=[b], pure=False).result()
                continue
            made = client.submit(pickle.loads, stored, workers=[a], pure=False)
            client.submit(_scans_used, made, workers=[b if what == "moved" else a],
                          pure=False).result()
            del made
        after = client.run(time.process_time)
        print(f"{what} ({len(blob) / 1e6:.1f} MB grid; per round, CPU ms): here "
              f"{(time.process_time() - here) / rounds * 1e3:.1f}, worker A "
              f"{(after[a] - before[a]) / rounds * 1e3:.1f}, worker B "
              f"{(after[b] - before[b]) / rounds * 1e3:.1f}")


def _thread_cpu() -> dict[str, float]:
    """CPU seconds of each thread of this process, by Python thread name (Linux /proc)."""
    import threading

    tick = os.sysconf("SC_CLK_TCK")
    names = {thread.native_id: thread.name for thread in threading.enumerate()}
    spent: dict[str, float] = {}
    for tid in os.listdir("/proc/self/task"):
        with open(f"/proc/self/task/{tid}/stat") as stat:
            fields = stat.read().rsplit(")", 1)[1].split()
        name = names.get(int(tid), "other")
        name = "task" if "Dask-Default-Threads" in name else name
        spent[name] = spent.get(name, 0.0) + (int(fields[11]) + int(fields[12])) / tick
    return spent


def where_child(fleet_dir: Path, workers: int) -> None:
    """One ``--workers`` build of ``fleet_dir``'s logs in this process, its CPU split (JSON)."""
    import json

    def cpu(who: int) -> float:
        usage = resource.getrusage(who)
        return usage.ru_utime + usage.ru_stime

    marks: list[tuple[str, float]] = [("start", cpu(resource.RUSAGE_SELF))]

    def mark(name: str) -> None:
        marks.append((name, cpu(resource.RUSAGE_SELF)))

    import gridmap_cli.mapping.parallel as parallel

    mark("imports")
    enter, load, run = parallel._cluster.__enter__, parallel._load_kernels, parallel._run_dask
    seen: dict[str, object] = {}

    def entered(self):
        from gridmap_cli.mapping.dask_import import import_distributed

        import_distributed()  # timed apart from the cluster's start

        mark("distributed imported")
        client = enter(self)
        mark("cluster started")
        return client

    def loaded(warm):
        mark("before the kernels")
        load(warm)
        mark("numba, kernels, first log described")

    def ran(client, parts, job, watch):
        seen["workers before"] = client.run(time.process_time)
        mark("before the parts")
        result = run(client, parts, job, watch)
        mark("the parts (scheduler, nannies, client)")
        seen["workers"] = client.run(_thread_cpu)
        seen["here"] = _thread_cpu()  # before the cluster closes: its event loop's thread
        seen["workers after"] = client.run(time.process_time)
        return result

    parallel._cluster.__enter__, parallel._load_kernels, parallel._run_dask = entered, loaded, ran
    parallel.build_parallel(sorted(fleet_dir.glob("*.mcap")), workers=workers)
    mark("closed, composed")
    phases: dict[str, float] = {}
    for (_, before), (name, after) in itertools.pairwise(marks):
        if name != "before the kernels":
            phases[name] = phases.get(name, 0.0) + after - before
        else:
            phases["cluster started"] = phases.get("cluster started", 0.0) + after - before
    before, after = seen["workers before"], seen["workers after"]
    print(json.dumps({
        "phases": phases, "here": seen["here"], "total here": cpu(resource.RUSAGE_SELF),
        "workers": list(seen["workers"].values()),
        "worker start": [before[w] for w in before],  # type: ignore[index]
        "worker parts": [after[w] - before[w] for w in after],  # type: ignore[index]
        "children": cpu(resource.RUSAGE_CHILDREN),
    }))


def where(fleet_dir: Path, rounds: int, workers: int) -> None:
    """``--where``: ``rounds`` builds by :func:`where_child`, each in a fresh process."""
    import json

    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    for k in range(rounds):
        out = subprocess.run([sys.executable, __file__, "--where-child", str(fleet_dir),
                              "--workers", str(workers)], check=True, env=env, cwd=ROOT,
                             capture_output=True, text=True).stdout
        got = json.loads(out.strip().splitlines()[-1])
        here = got["here"]
        loop = here.get("IO loop", 0.0)
        tree = got["total here"] + got["children"]
        rest = got["children"] - sum(got["worker parts"]) - sum(got["worker start"])
        print(f"round {k + 1}, load average {os.getloadavg()[0]:.1f}: tree {tree:.2f} s CPU; "
              f"the build's process {got['total here']:.2f} s (main thread "
              f"{here.get('MainThread', 0.0):.2f}, Dask's event loop {loop:.2f}, at the parts' "
              f"end), the workers "
              f"{got['children']:.2f} s")
        print("  build's process by phase: " + ", ".join(
            f"{name} {spent:.3f}" for name, spent in got["phases"].items()))
        print("  workers: " + "; ".join(
            f"start {start:.3f}, event loop {threads.get('MainThread', 0.0):.2f}, task thread "
            f"{threads.get('task', 0.0):.2f}"
            for start, threads in zip(got["worker start"], got["workers"], strict=True))
            + f"; the rest (closing) {rest:.3f}")


PROJECTION = {
    # measured part costs, CPU s on one core of this machine (benchmarks/README.md,
    # "Part costs and a projection"; --costs and --where, 22 Dec 09:10 UTC)
    "imports_s": 0.13,  # the command's own imports, before the cluster
    "dask_s": 0.30,  # distributed imported (its settings read by libyaml; 0.34 before)
    "kernels_s": 0.42,  # numba and the evidence kernel loaded, the first log described
    "cluster_s": 0.09,  # scheduler, nannies, client; the workers forked
    "worker_start_s": 0.02,  # a forked worker, until it takes its first part
    "part_s": 0.71,  # a whole 300 s fleet log as a part on a worker, inline (0.63-0.82)
    "part_thread_s": 0.72,  # the same with a kernel thread (fewer workers than cores)
    "history_s": 0.02,  # a window's 10 s history and 2 s lookahead, re-read
    "task_here_s": 0.012,  # Dask, a part: its task, done event, grid fetched; the build
    "task_worker_s": 0.011,  # ... and on its worker (--where, 22 Dec 10:03: no probe task)
    "idle_here_s": 0.006,  # a second of the cluster: the build's process (scheduler etc.)
    "idle_worker_s": 0.003,  # ... and each worker
    "finish_s": 0.25,  # the cluster closed, the map made (0.08), written (estimated)
    "move_s": 0.04,  # a partial grid (5 MB) moved at 1 Gb/s (remote workers; local 0.01)
    "compose_s": 0.005,  # composing one into the running total in place
}


def project(logs: int, seconds: float, workers: list[int], whole: bool = False,
            local: bool = False) -> None:
    """Wall and CPU time of a fleet build from the part costs of :data:`PROJECTION`.

    The parts are those ``plan_parts`` cuts (its spans stubbed: ``logs`` logs of
    ``seconds`` s); each costs ``part_s`` per log of ``seconds`` s, pro rata (with fewer
    workers than this machine's cores, ``part_thread_s``: the part ray-casts in a kernel
    thread), plus ``history_s`` if it is a window after the first, plus Dask's
    ``task_worker_s``; Dask hands them out in order to the first free worker (one core
    each). Each part's grid moves to the build's process as the part ends (``move_s``,
    one after the other on its link, in the order they end; 0.01 s with ``local``), which
    composes it there (``compose_s``), as ``_run_dask`` does. Before the first part: the
    command's imports, ``distributed``, the kernels, the cluster and a worker's start, one
    after the other; after the last: ``finish_s``. The CPU is all of that, plus every
    part's Dask costs and the cluster's idle CPU over the wall time. With ``whole``, logs
    no longer than ``PART_MAX_NS`` stay whole when there are at least as many logs as
    workers (a planning rule that re-reads no history), to compare.
    """
    import heapq

    import gridmap_cli.mapping.parts as parts_module
    from gridmap_cli.mapping.kernel_process import usable_cpus
    from gridmap_cli.mapping.parts import BuildJob, plan_parts

    c = PROJECTION
    spans = {f"log{i}": (0, int(seconds * 1e9)) for i in range(logs)}
    real_span = parts_module._span
    parts_module._span = lambda log, job: spans[str(log)]
    move = 0.01 if local else c["move_s"]
    try:
        for n in workers:
            planned_for = 1 if whole and logs >= n else n
            parts = plan_parts([Path(name) for name in spans], BuildJob(), planned_for)
            per_log = c["part_thread_s"] if n < usable_cpus() else c["part_s"]
            costs = []
            for part in parts:
                lo, hi = part.scans_ns
                share = ((seconds * 1e9 if hi is None else hi) - (lo or 0)) / (seconds * 1e9)
                costs.append(per_log * share + (c["history_s"] if lo is not None else 0)
                             + c["task_worker_s"])
            free = [0.0] * n
            ends = []
            for cost in costs:  # in order, to the first free worker
                ends.append(heapq.heappop(free) + cost)
                heapq.heappush(free, ends[-1])
            gathered = 0.0
            for end in sorted(ends):  # one grid after the other through the build's link
                gathered = max(gathered, end) + move + c["compose_s"]
            start = (c["imports_s"] + c["dask_s"] + c["kernels_s"] + c["cluster_s"]
                     + c["worker_start_s"])
            wall = start + gathered + c["finish_s"]
            cpu = (start + (n - 1) * c["worker_start_s"] + sum(costs)
                   + len(parts) * (c["task_here_s"] + c["compose_s"]) + c["finish_s"]
                   + (c["idle_here_s"] + n * c["idle_worker_s"]) * gathered)
            print(f"{logs} logs x {seconds:g} s on {n} workers: {len(parts)} parts, "
                  f"{sum(costs):.1f} s of part CPU, the busiest worker {max(free):.1f} s; "
                  f"wall {wall:.1f} s ({logs * per_log / wall:.1f}x one worker's part "
                  f"work); CPU {cpu:.1f} s")
    finally:
        parts_module._span = real_span


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robots", type=int, default=6)
    parser.add_argument("--seconds", type=float, default=300.0)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--breakdown", type=int, default=0, metavar="N",
                        help="N rounds of decoding vs ray casting per log, instead of the builds")
    parser.add_argument("--planes", type=int, default=0, metavar="N",
                        help="N rounds of the evidence planes' kernels on one log, instead")
    parser.add_argument("--costs", type=int, default=0, metavar="N",
                        help="N rounds of the part costs (benchmarks/README.md), instead")
    parser.add_argument("--project", type=int, nargs="*", default=None, metavar="W",
                        help="project the wall time of --logs logs on W workers, instead")
    parser.add_argument("--logs", type=int, default=100, help="logs of --project")
    parser.add_argument("--whole-logs", action="store_true",
                        help="--project with every log one part when logs >= workers")
    parser.add_argument("--local", action="store_true",
                        help="--project with the grids moved over loopback (0.01 s each)")
    parser.add_argument("--where", type=int, default=0, metavar="N",
                        help="N --workers builds, their CPU split by process, phase, thread")
    parser.add_argument("--where-child", type=Path, default=None, help=argparse.SUPPRESS)
    parser.add_argument("--against", type=Path, default=None, metavar="CHECKOUT",
                        help="interleave the builds of another checkout (e.g. /work/main)")
    parser.add_argument("--fleet", type=Path, default=None, metavar="DIR",
                        help="use the fleet already generated in DIR (its *.mcap)")
    parser.add_argument("--fleet-only", action="store_true", help="skip intel.orig.bag")
    parser.add_argument("--parallel-only", action="store_true",
                        help="with --against: only the parallel builds of the fleet")
    args = parser.parse_args()
    if args.project is not None:
        project(args.logs, args.seconds, args.project or [4, 16, 64], args.whole_logs,
                args.local)
        return
    if args.where_child is not None:
        where_child(args.where_child, args.workers)
        return
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        sys.path.insert(0, str(ROOT / "sample_logs"))
        import make_fleet

        fleet = (sorted(args.fleet.glob("*.mcap")) if args.fleet is not None else
                 make_fleet.main([str(out / "fleet"), "--robots", str(args.robots),
                                  "--seconds", str(args.seconds)]))
        if args.breakdown:
            breakdown(fleet, args.breakdown)
            return
        if args.planes:
            planes(fleet, args.planes)
            return
        if args.costs:
            costs(fleet, args.costs)
            return
        if args.where:
            where(fleet[0].parent, args.where, args.workers)
            return
        if args.parallel_only and args.against is not None:
            parallel_against(fleet, out, args.repeat, args.workers, args.against)
            return
        compare(f"fleet ({args.robots} x {args.seconds:g} s MCAP)", fleet, out, args.repeat,
                args.workers, args.against)
        if INTEL.is_file() and not args.fleet_only:
            compare("intel.orig.bag (in windows)", [INTEL], out, args.repeat, args.workers,
                    args.against)


if __name__ == "__main__":
    main()
