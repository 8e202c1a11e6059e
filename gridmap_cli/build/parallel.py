"""Parallel builds: the parts of a build on a Dask cluster, reduced as a tree into one map.

:func:`build_parallel` is :func:`~gridmap_cli.build.pipeline.build_map` on several
processes. It cuts the logs into parts (:mod:`~gridmap_cli.build.parts`), runs them on a
local cluster of ``workers`` processes (one thread each, on 127.0.0.1) or on the existing
cluster at ``scheduler``, and composes the partial grids pairwise, neighbours with
neighbours, in the order of the logs and then time, so the composition is the serial
one (see :mod:`gridmap_cli.core.evidence`). With neither, the parts run one after the
other in this process (``gridmap build --keep-evidence``). Dask (``distributed``) is
imported only here, and only for a cluster: ``pip install 'gridmap-cli[dask]'``.

A part that stops on bad input fails the build with its log named and nothing written;
any other error is retried once by Dask, and a part that fails twice fails the build. A
worker that dies has its parts moved to another worker, up to
:data:`ALLOWED_WORKER_DEATHS` deaths a part.
"""

from __future__ import annotations

import logging
import multiprocessing
import sys
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from gridmap_cli.build.insertion import Trajectory
from gridmap_cli.build.kernel_process import usable_cpus
from gridmap_cli.build.parts import BuildJob, Part, PartResult, combine, plan_parts, raise_failure
from gridmap_cli.build.pipeline import BuildResult, check_observed
from gridmap_cli.errors import GridmapError, InputError, ParameterError

INSTALL_HINT = "parallel builds need Dask: pip install 'gridmap-cli[dask]'"
ALLOWED_WORKER_DEATHS = 2
"""Worker deaths a part may see before it fails the build (Dask's ``allowed-failures``).

Dask counts every death of a worker a part was assigned to, also those another part
caused: two parts that crash their workers at once may each count both deaths. So one to
spare: a part that kills every worker it runs on fails the build at its third."""
PartsCallback = Callable[[int, int, int], None]
"""``on_parts(parts_done, parts_total, scans_used)``, called as parts finish."""


@dataclass
class ParallelBuildResult(BuildResult):
    """A :class:`BuildResult` with the map's composed updates and who built it.

    Attributes:
        parts: how many parts ran.
        workers: the address of every worker that ran a part (``local`` in-process).
    """

    parts: int = 1
    workers: tuple[str, ...] = ()

    def summary(self, written: Sequence[Path] = ()) -> dict[str, object]:
        """The serial summary plus ``parts`` and ``workers``."""
        return {**super().summary(written), "parts": self.parts, "workers": list(self.workers)}

    def summary_line(self, prefix: Path) -> str:
        """The serial line with ``N parts on M workers`` before the time."""
        head, _, seconds = super().summary_line(prefix).rpartition("; ")
        ran = f"{_plural(self.parts, 'part')} on {_plural(len(self.workers), 'worker')}"
        return f"{head}; {ran}; {seconds}"


def _plural(n: int, word: str) -> str:
    return f"{n} {word}{'' if n == 1 else 's'}"


def build_parallel(
    logs: Sequence[Path],
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    on_parts: PartsCallback | None = None,
    **settings: Any,
) -> ParallelBuildResult:
    """Build one map from ``logs`` in parts; ``settings`` are those of ``build_map``.

    Args:
        logs: the logs, in the order their scans compose.
        workers: start a local cluster of this many worker processes.
        scheduler: address of an existing Dask scheduler (``tcp://host:8786``).
        on_parts: progress callback (see :data:`PartsCallback`).
        **settings: ``format_name``, ``read_options``, ``resolution``, ``model``,
            ``poses``, ``extents``, ``window`` as for ``build_map``.

    Raises:
        ParameterError: Dask is missing, or bad settings.
        GridmapError: bad input in a part (named), a part that failed twice, or one whose
            workers died more than :data:`ALLOWED_WORKER_DEATHS` times.
    """
    if not logs:
        raise ParameterError("no log given")
    if workers is not None and workers < 1:
        raise ParameterError(f"--workers must be at least 1, got {workers}")
    started = time.perf_counter()
    job = BuildJob(**{k: v for k, v in settings.items() if v is not None})
    paths = [Path(p) for p in logs]
    if workers is None and scheduler is None:
        parts = plan_parts(paths, job, 1)
        result = _run_inline(parts, job, on_parts)
    else:
        job = replace(job, kernel=part_kernel(workers, scheduler))
        # A local cluster's size is known: plan first, so that its workers, forked after,
        # find the readers imported (planning opens every log).
        parts = plan_parts(paths, job, workers) if scheduler is None and workers else None
        with _cluster(workers, scheduler) as client:
            if parts is None:
                count = max(1, len(client.scheduler_info().get("workers", {})))
                parts = plan_parts(paths, job, count)
            result = _run_dask(client, parts, job, on_parts)
    raise_failure(result)
    return _finish(result, job, paths, started)


def part_kernel(workers: int | None, scheduler: str | None) -> str:
    """Where the parts ray-cast (:attr:`BuildJob.kernel`).

    ``"inline"`` on a local cluster with a worker on every core (a kernel thread would
    only take turns with the other workers), else ``"thread"``.
    """
    if scheduler is None and workers is not None and workers >= usable_cpus():
        return "inline"
    return "thread"


def _run_inline(parts: list[Part], job: BuildJob, on_parts: PartsCallback | None) -> PartResult:
    from gridmap_cli.build.parts import run_part

    total: PartResult | None = None
    for done, part in enumerate(parts, start=1):
        result = run_part(part, job)
        raise_failure(result)
        total = result if total is None else combine(total, result)
        if on_parts is not None:
            on_parts(done, len(parts), total.stats.scans_used)
    assert total is not None
    return total


def _scans_or_failure(result: PartResult) -> tuple[int, tuple[str, str] | None]:
    """What the client needs of a finished part for progress, without its grid."""
    return result.stats.scans_used, result.failure


def _run_dask(client: Any, parts: list[Part], job: BuildJob,
              on_parts: PartsCallback | None) -> PartResult:
    from distributed import as_completed

    from gridmap_cli.build.parts import run_part

    futures = [client.submit(run_part, part, job, pure=False, retries=1,
                             key=f"gridmap-part-{part.index}-{time.time_ns()}")
               for part in parts]
    probes = {client.submit(_scans_or_failure, future, pure=False): part
              for future, part in zip(futures, parts, strict=True)}
    level = futures
    while len(level) > 1:  # neighbours with neighbours: the order of the parts is kept
        level = [client.submit(combine, level[i], level[i + 1], pure=False)
                 if i + 1 < len(level) else level[i] for i in range(0, len(level), 2)]
    scans = 0
    # On an error nothing is cancelled: closing the client (see _cluster) releases every
    # part. Cancelling them first raced with that release in the scheduler, which printed
    # an AssertionError traceback under the build's one-line error.
    for done, probe in enumerate(as_completed(list(probes)), start=1):
        part = probes[probe]
        try:
            used, failure = probe.result()
        except Exception as err:
            kind = type(err).__name__
            what = (f"the workers running this part died {ALLOWED_WORKER_DEATHS + 1} times"
                    if kind == "KilledWorker" else "the part failed twice on the workers")
            raise InputError(f"{part.label()}: {what} ({kind}: {str(err)[:200]})") from None
        if failure is not None:
            raise_failure(PartResult(failure=failure))
        scans += used
        if on_parts is not None:
            on_parts(done, len(parts), scans)
    return level[0].result()


class _cluster:
    """A Dask client on a new local cluster or an existing scheduler, closed on exit."""

    def __init__(self, workers: int | None, scheduler: str | None) -> None:
        self.workers, self.scheduler = workers, scheduler
        self.client: Any = None
        self.local: Any = None

    def __enter__(self) -> Any:
        try:
            import dask
            import distributed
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
        if "fork" in multiprocessing.get_all_start_methods() and "numba" not in sys.modules:
            # Workers forked from this process start in 0.8 s instead of 8 s: they need not
            # import numpy and distributed again. Not once numba (LLVM and its threads) is
            # loaded: a fork could inherit a held lock and hang.
            config["distributed.worker.multiprocessing-method"] = "fork"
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
                self.local = distributed.LocalCluster(
                    n_workers=self.workers, threads_per_worker=1, processes=True,
                    host="127.0.0.1", dashboard_address=":0", silence_logs=logging.CRITICAL,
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
    if fixed:
        width, height = extents.size  # type: ignore[misc]
        placed = PlacedEvidence(placed.evidence.window(-placed.col, -placed.row, width, height),
                                0, 0)
        anchor = extents.origin
    else:
        anchor = (0.0, 0.0)
    grid = EvidenceGrid.values_grid(placed, job.resolution, anchor)  # type: ignore[arg-type]
    result_map = grid.to_map(margin_cells=extents.margin_cells, crop=not fixed)
    col = round((result_map.origin[0] - grid.geometry.origin[0]) / job.resolution)
    row = round((result_map.origin[1] - grid.geometry.origin[1]) / job.resolution)
    evidence = placed.evidence.window(col, row, result_map.width, result_map.height)
    stats.seconds = time.perf_counter() - started
    return ParallelBuildResult(
        result_map, Trajectory.from_arrays(result.stamps, result.poses), stats,
        evidence=evidence, parts=result.parts, workers=result.workers,
    )
