"""``gridmap build``'s parallel options: ``--workers``, ``--scheduler`` and the like.

``--keep-evidence``, ``--worker-timeout`` and ``--dashboard`` complete them.

Kept apart from :mod:`gridmap_cli.cli.build` so that the build command only adds the
decorator and calls :func:`run_build`: without these options it is the serial build of
:func:`~gridmap_cli.build.pipeline.build_map`, and Dask is never imported.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import click

WORKER_TIMEOUT_S = 60.0
"""``--worker-timeout``'s default (``gridmap_cli.build.parallel.WORKER_TIMEOUT_S``; not
imported from there, so that ``gridmap --help`` loads no build code)."""

if TYPE_CHECKING:
    from gridmap_cli.cli.progress import ProgressLine


@dataclass(frozen=True)
class Parallel:
    """What the user asked for: a local cluster, a remote one, or the evidence in-process."""

    workers: int | None = None
    scheduler: str | None = None
    keep_evidence: bool = False
    worker_timeout: float = WORKER_TIMEOUT_S
    dashboard: bool = False

    @property
    def wanted(self) -> bool:
        """Whether the build runs in parts (on a cluster or, for the evidence, here)."""
        return self.workers is not None or self.scheduler is not None or self.keep_evidence


def parallel_options(command: Callable[..., Any]) -> Callable[..., Any]:
    """Add the options; the command receives them as one ``parallel`` argument."""
    options = [
        click.option("--workers", type=click.IntRange(min=1), default=None, metavar="N",
                     help="Build in parts on a local Dask cluster of N worker processes "
                          "(127.0.0.1 only); needs pip install 'gridmap-cli[dask]'."),
        click.option("--scheduler", default=None, metavar="ADDRESS",
                     help="Build in parts on the Dask cluster at ADDRESS (tcp://host:8786); "
                          "the workers get the logs' absolute paths, which must be the same "
                          "on every worker."),
        click.option("--worker-timeout", type=click.FloatRange(min=0, min_open=True),
                     default=WORKER_TIMEOUT_S, metavar="SECONDS",
                     help="With --workers/--scheduler: stop (exit 1, no map written) once no "
                          "Dask worker has been connected for SECONDS, before the build or "
                          "during it."),
        click.option("--dashboard", is_flag=True,
                     help="Serve Dask's dashboard and print its address on stderr (a local "
                          "cluster's on 127.0.0.1; it needs bokeh). Without it a local "
                          "cluster serves none."),
        click.option("--keep-evidence", is_flag=True,
                     help="Keep each cell's composed update in PREFIX.logodds.npz, so later "
                          "merges are exact (always with --workers/--scheduler). The map is "
                          "the same."),
    ]

    def wrapped(**kwargs: Any) -> Any:
        parallel = Parallel(kwargs.pop("workers"), kwargs.pop("scheduler"),
                            kwargs.pop("keep_evidence"), kwargs.pop("worker_timeout"),
                            kwargs.pop("dashboard"))
        if parallel.workers is not None and parallel.scheduler is not None:
            raise click.UsageError("--workers starts a cluster, --scheduler uses one; give one")
        if parallel.dashboard and parallel.workers is None and parallel.scheduler is None:
            raise click.UsageError("--dashboard is Dask's: it needs --workers or --scheduler")
        return command(parallel=parallel, **kwargs)

    wrapped.__name__, wrapped.__doc__ = command.__name__, command.__doc__
    for option in options:
        wrapped = option(wrapped)
    return wrapped


def run_build(build_map: Callable[..., Any], logs: list[Path], parallel: Parallel,
              progress: ProgressLine, **settings: Any) -> Any:
    """``build_map(logs, **settings)``, or the same build in parts when asked for.

    ``progress`` shows the serial build's reading, or the parts done and their scans and
    the workers connected (or that none is, and for how long the build waits).
    """
    if not parallel.wanted:
        return build_map(logs, on_progress=progress.update, **settings)
    from gridmap_cli.build.parallel import build_parallel

    where = parallel.scheduler or "a local cluster"

    def parts_done(done: int, total: int, scans: int, workers: int) -> None:
        head = f"parts {done}/{total} done, {scans} scans" if total else \
            f"building in parts on {where}"
        if workers:
            progress.stage(f"{head}; {workers} worker{'' if workers == 1 else 's'}")
        else:
            progress.stage(f"{head}; no worker connected, timeout {parallel.worker_timeout:g} s")

    def dashboard(link: str) -> None:
        progress.note(f"gridmap: Dask dashboard: {link}")

    progress.stage(f"building in parts on {where}")
    return build_parallel(logs, workers=parallel.workers, scheduler=parallel.scheduler,
                          on_parts=parts_done, worker_timeout=parallel.worker_timeout,
                          on_dashboard=dashboard if parallel.dashboard else None, **settings)
