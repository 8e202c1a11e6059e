"""Parallel builds: the parts of a build on a Dask cluster, composed in order into one map.

:func:`build_parallel` is :func:`~gridmap_cli.mapping.pipeline.build_map` on several
processes. It cuts the logs into parts (:mod:`~gridmap_cli.mapping.parts`), runs them on a
local cluster of ``workers`` processes (one thread each, on 127.0.0.1) or on the existing
cluster at ``scheduler``, and composes the partial grids in the build's process into a
running total, in the order of the logs and then time, so the composition is the serial
one (see :mod:`gridmap_cli.core.evidence`). With neither, the parts run one after the
other in this process (``gridmap build --keep-evidence``). Dask (``distributed``) is
imported only here, and only for a cluster: ``pip install 'gridmap-cli[dask]'``.

A part that stops on bad input fails the build with its log named and nothing written;
any other error is retried once by Dask, and a part that fails twice fails the build. A
worker that dies has its parts moved to another worker, up to
:data:`ALLOWED_WORKER_DEATHS` deaths a part; the result counts the parts run again, and
why. With no worker connected for ``worker_timeout`` seconds (none came, or all left),
the build stops. A local cluster listens on 127.0.0.1 only, and serves Dask's dashboard
only when asked (``on_dashboard``).
"""

from __future__ import annotations

import contextlib
import logging
import multiprocessing
import queue
import sys
import threading
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from gridmap_cli.errors import GridmapError, InputError, ParameterError
from gridmap_cli.mapping.insertion import Trajectory
from gridmap_cli.mapping.kernel_process import usable_cpus
from gridmap_cli.mapping.parts import BuildJob, Part, PartResult, combine, plan_parts, raise_failure
from gridmap_cli.mapping.pipeline import BuildResult, check_observed
from gridmap_cli.mapping.planning import check_trajectories
from gridmap_cli.readers.registry import open_log

if TYPE_CHECKING:  # distributed is imported only for a cluster (the dask extra)
    from distributed import Client, LocalCluster

INSTALL_HINT = "parallel builds need Dask: pip install 'gridmap-cli[dask]'"
ALLOWED_WORKER_DEATHS = 2
"""Worker deaths a part may see before it fails the build (Dask's ``allowed-failures``).

Dask counts every death of a worker a part was assigned to, also those another part
caused: two parts that crash their workers at once may each count both deaths. So one to
spare: a part that kills every worker it runs on fails the build at its third."""
WORKER_TIMEOUT_S = 60.0
"""How long a build waits with no worker connected before it stops (``--worker-timeout``)."""
POLL_S = 0.5
"""How often the client asks the scheduler how many workers are connected."""
PartsCallback = Callable[[int, int, int, int], None]
"""``on_parts(parts_done, parts_total, scans_used, workers)``, called as parts finish and
as the number of connected workers changes (``parts_total`` 0: not planned yet)."""
PART_ERROR_TOPIC = "gridmap-part-error"
"""Dask event topic of a part's unexpected error, ``{"key", "error"}`` (see
:func:`_run_telling_errors`)."""
PART_DONE_TOPIC = "gridmap-part-done"
"""Dask event topic of a part done on its worker, ``{"key", "scans", "failure"}``: the
build's progress and a part's bad input as soon as it ends, before its grid is fetched
(see :func:`_run_telling_errors`)."""
RERUN_REASONS = {"worker_died": "because their worker died", "error": "after an error"}
"""Why Dask runs a part again: the keys of ``parts_run_again_because``, and their words."""


@dataclass
class ParallelBuildResult(BuildResult):
    """A :class:`BuildResult` with the map's composed updates and who built it.

    Attributes:
        parts: how many parts ran.
        workers: the address of every worker that ran a part (``local`` in-process; a
            worker restarted after a death has a new address).
        run_again: how many parts Dask ran more than once.
        run_again_because: how many of them for each reason of :data:`RERUN_REASONS` (a
            part may count under both).
    """

    parts: int = 1
    workers: tuple[str, ...] = ()
    run_again: int = 0
    run_again_because: dict[str, int] = field(default_factory=dict)

    def summary(self, written: Sequence[Path] = ()) -> dict[str, object]:
        """The serial summary plus ``parts``, ``workers`` and the parts run again."""
        because = {reason: self.run_again_because.get(reason, 0) for reason in RERUN_REASONS}
        return {**super().summary(written), "parts": self.parts, "workers": list(self.workers),
                "parts_run_again": self.run_again, "parts_run_again_because": because}

    def summary_line(self, prefix: Path) -> str:
        """The serial line with ``N parts on M workers[, K run again ...]`` before the time."""
        head, _, seconds = super().summary_line(prefix).rpartition("; ")
        ran = f"{_plural(self.parts, 'part')} on {_plural(len(self.workers), 'worker')}"
        reasons = [(n, RERUN_REASONS[r]) for r in RERUN_REASONS
                   if (n := self.run_again_because.get(r, 0))]
        if len(reasons) == 1:
            ran += f", {self.run_again} run again {reasons[0][1]}"
        elif reasons:
            each = ", ".join(f"{n} {words}" for n, words in reasons)
            ran += f", {self.run_again} run again ({each})"
        return f"{head}; {ran}; {seconds}"


def _plural(n: int, word: str) -> str:
    return f"{n} {word}{'' if n == 1 else 's'}"


def build_parallel(
    logs: Sequence[Path],
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    on_parts: PartsCallback | None = None,
    worker_timeout: float = WORKER_TIMEOUT_S,
    on_dashboard: Callable[[str], None] | None = None,
    **settings: Any,
) -> ParallelBuildResult:
    """Build one map from ``logs`` in parts; ``settings`` are those of ``build_map``.

    Args:
        logs: the logs, in the order their scans compose.
        workers: start a local cluster of this many worker processes.
        scheduler: address of an existing Dask scheduler (``tcp://host:8786``). Its
            workers get the logs' (and the trajectory's) absolute paths: they may run in
            another folder.
        on_parts: progress callback (see :data:`PartsCallback`).
        worker_timeout: stop after this many seconds with no worker connected.
        on_dashboard: called with the link of Dask's dashboard once the cluster runs; a
            local cluster serves none without it.
        **settings: ``format_name``, ``read_options``, ``resolution``, ``model``,
            ``poses``, ``extents``, ``window`` as for ``build_map``.

    Raises:
        ParameterError: Dask is missing, or bad settings.
        GridmapError: bad input in a part (named), a part that failed twice, one whose
            workers died more than :data:`ALLOWED_WORKER_DEATHS` times, or no worker
            connected for ``worker_timeout`` seconds.
    """
    if not logs:
        raise ParameterError("no log given")
    if workers is not None and workers < 1:
        raise ParameterError(f"--workers must be at least 1, got {workers}")
    if not worker_timeout > 0:
        raise ParameterError(f"--worker-timeout must be more than 0 s, got {worker_timeout}")
    started = time.perf_counter()
    job = BuildJob(**{k: v for k, v in settings.items() if v is not None})
    trajectory_warning = check_trajectories(job.poses, len(logs))
    paths = [Path(p) for p in logs]
    rerun: tuple[int, dict[str, int]] = (0, {})
    parts: list[Part] | None
    if workers is None and scheduler is None:
        parts = plan_parts(paths, job, 1)
        result = _run_inline(parts, job, on_parts)
    else:
        job = replace(job, kernel=part_kernel(workers, scheduler))
        if scheduler is not None:  # its workers may run in another folder
            paths = [path.absolute() for path in paths]
            if job.poses.trajectory is not None or job.poses.trajectories:
                job = replace(job, poses=replace(
                    job.poses, trajectories=tuple(p.absolute() for p in job.poses.trajectories),
                    trajectory=job.poses.trajectory and job.poses.trajectory.absolute()))
        # A local cluster's size is known: plan first, so that its workers, forked after,
        # find the readers imported (planning opens every log).
        parts = plan_parts(paths, job, workers) if scheduler is None and workers else None
        warm = (parts[0], job) if parts else None
        with _cluster(workers, scheduler, dashboard=on_dashboard is not None,
                      warm=warm) as client:
            if on_dashboard is not None:
                on_dashboard(str(client.dashboard_link))
            watch = _WorkerWatch(client, worker_timeout, scheduler, on_parts)
            if parts is None:
                parts = plan_parts(paths, job, watch.wait_for_one())
            result, rerun = _run_dask(client, parts, job, watch)
    raise_failure(result)
    built = _finish(result, job, paths, started)
    if trajectory_warning:
        built.stats.warnings.insert(0, trajectory_warning)
    built.run_again, built.run_again_because = rerun
    return built


def part_kernel(workers: int | None, scheduler: str | None) -> str:
    """Where the parts ray-cast (:attr:`BuildJob.kernel`).

    ``"inline"`` on a local cluster with a worker on every core (a kernel thread would
    only take turns with the other workers), else ``"thread"``.
    """
    if scheduler is None and workers is not None and workers >= usable_cpus():
        return "inline"
    return "thread"


def _run_inline(parts: list[Part], job: BuildJob, on_parts: PartsCallback | None) -> PartResult:
    from gridmap_cli.mapping.parts import run_part

    total: PartResult | None = None
    for done, part in enumerate(parts, start=1):
        result = run_part(part, job)
        raise_failure(result)
        total = result if total is None else combine(total, result, in_place=True)
        if on_parts is not None:
            on_parts(done, len(parts), total.stats.scans_used, 1)
    assert total is not None
    return total


class _WorkerWatch:
    """The workers connected to the scheduler, asked every :data:`POLL_S` seconds.

    Reports their number through ``on_parts`` as it changes, and stops the build (one
    clear error) once none has been connected for ``timeout`` seconds: a scheduler
    without workers would keep the parts waiting forever, in silence.
    """

    def __init__(self, client: Client, timeout: float, scheduler: str | None,
                 on_parts: PartsCallback | None) -> None:
        self.client, self.timeout, self.on_parts = client, timeout, on_parts
        self.scheduler = scheduler
        self.where = f"the Dask scheduler at {scheduler}" if scheduler else "the local cluster"
        self.none_since: float | None = None
        self.seen_any = False
        self.shown: tuple[int, int, int, int] | None = None

    def poll(self, done: int = 0, total: int = 0, scans: int = 0) -> int:
        """The number of workers now; raises after ``timeout`` seconds with none."""
        count = len(self.client.nthreads())
        now = time.monotonic()
        if count:
            self.none_since, self.seen_any = None, True
        elif self.none_since is None:
            self.none_since = now
        elif now - self.none_since >= self.timeout:
            raise GridmapError(self._gave_up(done, total))
        self.report(done, total, scans, count)
        return count

    def report(self, done: int, total: int, scans: int, workers: int) -> None:
        """Tell ``on_parts``, once for each new state."""
        if self.on_parts is not None and (done, total, scans, workers) != self.shown:
            self.shown = (done, total, scans, workers)
            self.on_parts(done, total, scans, workers)

    def wait_for_one(self) -> int:
        """Wait until a worker is connected; the number of workers then."""
        while not (count := self.poll()):
            time.sleep(POLL_S)
        return count

    def _gave_up(self, done: int, total: int) -> str:
        waited = f"{self.timeout:g} s (--worker-timeout)"
        if not self.seen_any:
            return (f"no Dask worker connected to {self.where} in {waited}; start workers "
                    f"(dask worker {self.scheduler}) or wait longer; no map written")
        return (f"every Dask worker left {self.where} and none came back in {waited}, "
                f"with {done} of {total} parts done; no map written")


class _Reruns:
    """The parts Dask runs again, and why, from the events of the scheduler and workers.

    The scheduler's ``remove-worker`` event names the tasks a dead worker was running or
    held (they run again elsewhere); a part's unexpected error, which Dask retries once,
    comes as a :data:`PART_ERROR_TOPIC` event from its worker. Entered before the parts
    are submitted, so that none is missed.
    """

    def __init__(self, client: Client, keys: Sequence[str]) -> None:
        self.client, self.keys = client, set(keys)
        self.died: set[str] = set()
        self.errors: set[str] = set()

    def __enter__(self) -> _Reruns:
        self.client.subscribe_topic("all", self._on_cluster_event)
        self.client.subscribe_topic(PART_ERROR_TOPIC, self._on_part_error)
        return self

    def __exit__(self, *exc: object) -> None:
        # before the client closes: else the scheduler, sending this client its own
        # remove-client event, logs a "Closed comm" error with a traceback
        self.client.unsubscribe_topic("all")
        self.client.unsubscribe_topic(PART_ERROR_TOPIC)

    def _on_cluster_event(self, event: tuple[float, Any]) -> None:
        msg = event[1]
        if isinstance(msg, dict) and msg.get("action") == "remove-worker":
            lost = {*msg.get("processing-tasks", ()), *msg.get("lost-computed-tasks", ())}
            self.died |= self.keys & {str(key) for key in lost}

    def _on_part_error(self, event: tuple[float, Any]) -> None:
        msg = event[1]
        if isinstance(msg, dict) and msg.get("key") in self.keys:
            self.errors.add(msg["key"])

    def counted(self) -> tuple[int, dict[str, int]]:
        """How many parts ran again, and how many for each reason."""
        return len(self.died | self.errors), {"worker_died": len(self.died),
                                              "error": len(self.errors)}


def _run_telling_errors(run: Callable[[Part, BuildJob], PartResult], part: Part,
                        job: BuildJob) -> PartResult:
    """``run(part, job)`` on a Dask worker, telling the build as it ends.

    Bad input comes back as the result's ``failure``; any other error is raised, and Dask
    runs the part again once: a :data:`PART_ERROR_TOPIC` event first, so that the
    build's summary counts it. A part done sends a :data:`PART_DONE_TOPIC` event (its
    scans, its failure), which the build's progress counts: an event costs the build's
    process and the worker less than a task of its own that reads the result. ``run`` is
    :func:`~gridmap_cli.mapping.parts.run_part` (a test may give another).
    """
    from distributed import get_worker

    try:
        result = run(part, job)
    except Exception as err:
        worker = get_worker()
        worker.log_event(PART_ERROR_TOPIC, {"key": str(worker.get_current_task()),
                                            "error": f"{type(err).__name__}: {str(err)[:200]}"})
        raise
    worker = get_worker()
    worker.log_event(PART_DONE_TOPIC, {
        "key": str(worker.get_current_task()), "scans": result.stats.scans_used,
        "failure": None if result.failure is None else list(result.failure)})
    return result


class _PartsDone:
    """The parts done on the workers, from their :data:`PART_DONE_TOPIC` events.

    Each event (handled on the client's event loop) wakes the build (``wake``);
    :meth:`take` gives the parts not yet counted, each once (a part run again after its
    worker died may tell twice; a part fetched before its event came is counted then).
    """

    def __init__(self, client: Client, keys: Sequence[str], wake: threading.Event) -> None:
        self.client, self.keys, self.wake = client, set(keys), wake
        self.told: queue.SimpleQueue[tuple[str, int, tuple[str, str] | None]] = \
            queue.SimpleQueue()
        self.counted: set[str] = set()

    def __enter__(self) -> _PartsDone:
        self.client.subscribe_topic(PART_DONE_TOPIC, self._on_done)
        return self

    def __exit__(self, *exc: object) -> None:
        self.client.unsubscribe_topic(PART_DONE_TOPIC)

    def _on_done(self, event: tuple[float, Any]) -> None:
        msg = event[1]
        if isinstance(msg, dict) and msg.get("key") in self.keys:
            failure = msg.get("failure")
            self.told.put((msg["key"], int(msg["scans"]),
                           None if failure is None else (str(failure[0]), str(failure[1]))))
            self.wake.set()

    def take(self) -> list[tuple[str, int, tuple[str, str] | None]]:
        """The parts told done since the last call and not counted: key, scans, failure."""
        new = []
        with contextlib.suppress(queue.Empty):
            while True:
                key, scans, failure = self.told.get_nowait()
                if self.count(key):
                    new.append((key, scans, failure))
        return new

    def count(self, key: str) -> bool:
        """Count the part of ``key`` done; whether it was not counted before."""
        if key in self.counted:
            return False
        self.counted.add(key)
        return True


def _run_dask(client: Client, parts: list[Part], job: BuildJob,
              watch: _WorkerWatch) -> tuple[PartResult, tuple[int, dict[str, int]]]:
    """Run the parts on the cluster; compose their results here, in order, as they come.

    A part's result is fetched once it and every part ahead of it are done, composed into
    the running total and released on its worker: the build holds the total and the
    result it composes, and a worker no more than the part it runs, plus a result done
    before those ahead of it, until their turn. (A tree of combines on the workers kept
    every result until its neighbour's was done, and moved them from worker to worker.)
    Progress and bad input come from each part's :data:`PART_DONE_TOPIC` event, as soon
    as it is done. The parts go to the scheduler in one graph (``Client.map``).
    """
    from gridmap_cli.mapping.parts import run_part

    count = len(parts)
    keys = [f"gridmap-part-{part.index}-{time.time_ns()}" for part in parts]
    wake = threading.Event()
    with _Reruns(client, keys) as reruns, _PartsDone(client, keys, wake) as told:
        futures: list[Any] = client.map(_run_telling_errors, [run_part] * count, parts,
                                        [job] * count, key=keys, pure=False, retries=1)
        for future in futures:
            future.add_done_callback(lambda _future: wake.set())
        total: PartResult | None = None
        composed = done = scans = 0
        polled, workers = -float("inf"), 0
        # On an error nothing is cancelled: closing the client (see _cluster) releases every
        # part. Cancelling them first raced with that release in the scheduler, which printed
        # an AssertionError traceback under the build's one-line error.
        while composed < count:
            wake.wait(POLL_S)  # a part told done or a future finished; else: still workers?
            wake.clear()
            if time.monotonic() - polled >= POLL_S:
                workers, polled = watch.poll(done, count, scans), time.monotonic()
            for _key, used, failure in told.take():
                if failure is not None:
                    raise_failure(PartResult(failure=failure))
                done, scans = done + 1, scans + used
                watch.report(done, count, scans, workers)
            while composed < count and futures[composed].done():
                later = _fetch(futures[composed], parts[composed])
                raise_failure(later)
                if told.count(keys[composed]):  # its event not come (yet)
                    done, scans = done + 1, scans + later.stats.scans_used
                    watch.report(done, count, scans, workers)
                futures[composed].release()
                futures[composed] = None
                total = later if total is None else combine(total, later, in_place=True)
                composed += 1
        assert total is not None
        return total, reruns.counted()


def _fetch(future: Any, part: Part) -> Any:
    """The result of a finished task of ``part``.

    A part that failed on the workers (its workers died, or it raised twice) fails the
    build with its log named.
    """
    try:
        return future.result()
    except Exception as err:
        kind = type(err).__name__
        what = (f"the workers running this part died {ALLOWED_WORKER_DEATHS + 1} times"
                if kind == "KilledWorker" else "the part failed twice on the workers")
        raise InputError(f"{part.label()}: {what} ({kind}: {str(err)[:200]})") from None


LOCAL_CLUSTER_CONFIG: dict[str, object] = {
    # A local build's workers live seconds, not days: Dask's defaults poll for a
    # long-running cluster. Idle, a cluster of two took 47 ms of CPU a second in the
    # build's process (scheduler, nannies) and 30 ms in each worker; with these, 16 and
    # 6 ms (see benchmarks/README.md, "Fleet builds").
    "distributed.worker.memory.monitor-interval": "1s",  # the nannies' memory checks
    "distributed.admin.system-monitor.interval": "10s",  # CPU/memory/network samples
    "distributed.admin.tick.interval": "2s",  # the event loops' blocked-loop check
    "distributed.client.scheduler-info-interval": "30s",  # the client's copy of the workers
    # the parts queue at the scheduler (worker-saturation 1.0) and go to the first free
    # worker: there is nothing to steal, and stealing's bookkeeping runs on every task
    "distributed.scheduler.work-stealing": False,
    # results move only to the build, never between workers: no replicas to reduce
    "distributed.scheduler.active-memory-manager.start": False,
}
"""Dask settings of a local cluster; its workers' statistical profiler (a stack sample
every 10 ms) is off too, unless the dashboard, which shows it, is asked for.

The system monitor, the tick and the client's scheduler info only feed Dask's dashboard
and its warnings of a blocked event loop; at Dask's defaults (500 ms, 20 ms, 2 s) and
then at 2 s, 200 ms, 2 s they took 12 ms of CPU a second in the build's process and 4.6
in each worker, with a cluster of two left idle; at these 7 and 2.8 ms/s (the rest is
the scheduler's and the workers' own heartbeats): about 0.03 s of a fleet build of 4 s,
less than the scatter of its CPU between runs. With the dashboard, the system monitor
samples every :data:`DASHBOARD_MONITOR_INTERVAL`, for its plots."""
DASHBOARD_MONITOR_INTERVAL = "2s"


def _load_kernels(warm: tuple[Part, BuildJob] | None) -> None:
    """Load numba, the parts' kernels and the pose sources here, for forked workers to inherit.

    With ``warm``, the first part's log is also described (its reader's decoders
    imported and made for its message types): planning reads only the logs' indexes.
    """
    import gridmap_cli.core.pose_sources  # noqa: F401  (every part resolves poses; 10 ms)
    from gridmap_cli.core import raycast
    from gridmap_cli.core.evidence import EvidenceGrid

    raycast.warm_up(EvidenceGrid.kernel_planes)
    if warm is not None:
        part, job = warm
        with contextlib.suppress(GridmapError), \
                open_log(part.log, job.read_options, job.format_name) as reader:
            reader.describe()  # a bad log is the part's to report


def _load_versions() -> None:
    """Look up the packages' versions here, for forked workers to inherit.

    A worker sends them to the scheduler when it registers, and Dask caches them per
    process: looked up in each worker, that is 11 ms of CPU a worker (the package
    metadata read); the build's process looks them up anyway, for its client.
    """
    from distributed.versions import get_versions

    get_versions()


class _cluster:
    """A Dask client on a new local cluster or an existing scheduler, closed on exit."""

    def __init__(self, workers: int | None, scheduler: str | None, dashboard: bool,
                 warm: tuple[Part, BuildJob] | None = None) -> None:
        self.workers, self.scheduler, self.dashboard = workers, scheduler, dashboard
        self.warm = warm
        self.client: Client | None = None
        self.local: LocalCluster | None = None

    def __enter__(self) -> Client:
        from gridmap_cli.mapping.dask_import import import_distributed

        try:
            distributed = import_distributed()
            import dask
        except ImportError:
            raise ParameterError(INSTALL_HINT) from None
        logging.getLogger("distributed").setLevel(logging.ERROR)
        config: dict[str, object] = {
            "distributed.scheduler.allowed-failures": ALLOWED_WORKER_DEATHS,
            # with more parts than threads, queued parts wait at the scheduler, not on a
            # worker behind a part that may kill it (the default 1.1 sends a one-thread
            # worker two), so fewer deaths are counted against parts that caused none
            "distributed.scheduler.worker-saturation": 1.0,
        }
        if self.scheduler is None:
            config.update(LOCAL_CLUSTER_CONFIG)
            if self.dashboard:
                config["distributed.admin.system-monitor.interval"] = DASHBOARD_MONITOR_INTERVAL
            else:
                config["distributed.worker.profile.enabled"] = False
            if "fork" in multiprocessing.get_all_start_methods() and "numba" not in sys.modules:
                # Workers forked from this process start in 0.8 s instead of 8 s: they need
                # not import numpy and distributed again. Not once numba is loaded by
                # someone else (a kernel thread of an earlier build, its threading layer):
                # a fork could inherit a held lock and hang. Loaded here, by this thread
                # alone and before the fork, the kernels (and the first log's decoders) are
                # inherited by every worker, which then need not import numba and load them
                # each (0.5-0.6 s of CPU).
                config["distributed.worker.multiprocessing-method"] = "fork"
                _load_kernels(self.warm)
                _load_versions()
                # Loaded for the workers to inherit, the kernels need LLVM no more: its
                # library's pages are dropped before the fork (the workers, which do not
                # map them, and this process keep running the compiled kernels).
                from gridmap_cli.mapping.memory import release_library_pages

                release_library_pages("libllvmlite")
        with dask.config.set(config), warnings.catch_warnings():
            warnings.simplefilter("ignore")  # "port 8787 in use" and the like
            if self.scheduler is not None:
                try:
                    self.client = distributed.Client(self.scheduler, timeout="10s")
                except ValueError as err:  # not an address at all: a usage error
                    raise ParameterError(
                        f"--scheduler: {str(err)[:200]} (expected an address such as "
                        "tcp://10.0.0.5:8786)"
                    ) from None
                except (OSError, TimeoutError) as err:
                    raise GridmapError(
                        f"cannot reach the Dask scheduler at {self.scheduler}: "
                        f"{str(err)[:200]}"
                    ) from None
            else:
                # Every socket on 127.0.0.1: the scheduler's HTTP server (which always runs;
                # ":0" would listen on every interface) too, and Dask's dashboard on it
                # only when asked for.
                self.local = distributed.LocalCluster(
                    n_workers=self.workers, threads_per_worker=1, processes=True,
                    host="127.0.0.1", dashboard_address="127.0.0.1:0",
                    scheduler_kwargs={"dashboard": self.dashboard},
                    silence_logs=logging.CRITICAL,
                )
                self.client = distributed.Client(self.local)
        return self.client

    def __exit__(self, *exc: object) -> None:
        if self.client is not None:
            self.client.close()
        if self.local is not None:
            self.local.close()


def _finish(result: PartResult, job: BuildJob, logs: list[Path],
            started: float) -> ParallelBuildResult:
    from gridmap_cli.core.evidence import EvidenceGrid, PlacedEvidence

    stats, extents = result.stats, job.extents
    check_observed(logs, stats, 0 if result.evidence is None else 1, result.hit_beams, extents,
                   job.window)
    placed = result.evidence
    assert placed is not None
    fixed = extents.size is not None and extents.origin is not None
    anchor = (0.0, 0.0)
    if extents.size is not None and extents.origin is not None:
        width, height = extents.size
        placed = PlacedEvidence(placed.evidence.window(-placed.col, -placed.row, width, height),
                                0, 0)
        anchor = extents.origin
    grid = EvidenceGrid.values_grid(placed, job.resolution, anchor)
    result_map = grid.to_map(margin_cells=extents.margin_cells, crop=not fixed)
    col = round((result_map.origin[0] - grid.geometry.origin[0]) / job.resolution)
    row = round((result_map.origin[1] - grid.geometry.origin[1]) / job.resolution)
    evidence = placed.evidence.window(col, row, result_map.width, result_map.height)
    stats.seconds = time.perf_counter() - started
    return ParallelBuildResult(
        result_map, Trajectory.from_arrays(result.stamps, result.poses), stats,
        evidence=evidence, parts=result.parts, workers=result.workers,
    )
