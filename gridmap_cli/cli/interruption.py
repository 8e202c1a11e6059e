"""What Ctrl-C says: nothing was written, or the previous map files were kept.

A command that writes a map (``-o PREFIX``) says which files it will replace once it has
succeeded (:func:`will_write`, from the ``-o`` option); when it is interrupted, nothing of
its own is on disk (:mod:`gridmap_cli.atomic`), so the message depends only on whether
files of that prefix were there before. Commands that write no map say nothing was written.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

import click

_OUTPUTS = "gridmap.outputs"
"""Key in ``click.Context.meta`` (shared by a command's context and its group's)."""


def will_write(ctx: click.Context, paths: Iterable[Path]) -> None:
    """Record the files the command will replace when it succeeds."""
    ctx.meta[_OUTPUTS] = tuple(paths)


def interrupted_message(ctx: click.Context) -> str:
    """The line Ctrl-C prints: whether earlier files of the output were kept."""
    if any(Path(path).exists() for path in ctx.meta.get(_OUTPUTS, ())):
        return "gridmap: interrupted; the existing output files were not replaced"
    return "gridmap: interrupted; nothing was written"
