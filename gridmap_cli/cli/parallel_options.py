"""``gridmap build``'s parallel options: ``--workers``, ``--scheduler``, ``--keep-evidence``.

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

if TYPE_CHECKING:
    from gridmap_cli.cli.progress import ProgressLine


@dataclass(frozen=True)
class Parallel:
    """What the user asked for: a local cluster, a remote one, or the evidence in-process."""

    workers: int | None = None
    scheduler: str | None = None
    keep_evidence: bool = False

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
                          "every worker must read the logs at the same paths."),
        click.option("--keep-evidence", is_flag=True,
                     help="Keep each cell's composed update in PREFIX.logodds.npz, so later "
                          "merges are exact (always with --workers/--scheduler). The map is "
                          "the same."),
    ]

    def wrapped(**kwargs: Any) -> Any:
        parallel = Parallel(kwargs.pop("workers"), kwargs.pop("scheduler"),
                            kwargs.pop("keep_evidence"))
        if parallel.workers is not None and parallel.scheduler is not None:
            raise click.UsageError("--workers starts a cluster, --scheduler uses one; give one")
        return command(parallel=parallel, **kwargs)

    wrapped.__name__, wrapped.__doc__ = command.__name__, command.__doc__
    for option in options:
        wrapped = option(wrapped)
    return wrapped


def run_build(build_map: Callable[..., Any], logs: list[Path], parallel: Parallel,
              progress: ProgressLine, kernel: Any = "auto", **settings: Any) -> Any:
    """``build_map(logs, kernel=kernel, **settings)``, or the same build in parts when asked for.

    ``progress`` shows the serial build's reading, or the parts done and their scans.
    ``kernel`` is the serial build's (the parts choose their own).
    """
    if not parallel.wanted:
        return build_map(logs, on_progress=progress.update, kernel=kernel, **settings)
    from gridmap_cli.build.parallel import build_parallel

    def parts_done(done: int, total: int, scans: int) -> None:
        progress.stage(f"parts {done}/{total} done, {scans} scans")

    progress.stage(f"building in parts on {parallel.scheduler or 'a local cluster'}")
    return build_parallel(logs, workers=parallel.workers, scheduler=parallel.scheduler,
                          on_parts=parts_done, **settings)
