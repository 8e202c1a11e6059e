"""What the commands that read a map (query, render, info) share: overrides and warnings.

``--occupied-thresh``/``--free-thresh`` read a map with other thresholds than its YAML's
(a map saved by Nav2 Humble with ``free_thresh: 0.25`` reads its unknown grey as free);
``--resolution``/``--origin`` place a ``.npy`` that has no YAML beside it. The map's notes
(how it reads, what was left out) are printed as warnings on stderr.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import click

from gridmap_cli.cli.options import FloatPairType, resolution_value, threshold_options

if TYPE_CHECKING:  # numpy behind it: imported when a command runs, not for --help
    from gridmap_cli.maps.loading import LoadedMap, MapOverrides

MAP_OPTION_NAMES = ("--occupied-thresh", "--free-thresh", "--resolution", "--origin")


def map_reading_options(command: Callable[..., Any]) -> Callable[..., Any]:
    """Add the map overrides to a command, which receives them as ``overrides``."""

    @functools.wraps(command)
    def with_overrides(*args: Any, occupied_thresh: float | None, free_thresh: float | None,
                       resolution: float | None, origin: tuple[float, float] | None,
                       **kwargs: Any) -> Any:
        from gridmap_cli.maps.loading import MapOverrides

        overrides = MapOverrides(occupied_thresh, free_thresh, resolution, origin)
        return command(*args, overrides=overrides, **kwargs)

    options = [
        threshold_options(
            occupied_help="Read the map with this occupied threshold instead of its YAML's.",
            free_help="Read the map with this free threshold instead of its YAML's (0.196 "
                      "for a map saved with 0.25, which reads unknown grey 205 as free).",
        ),
        click.option("-r", "--resolution", type=float, default=None, callback=resolution_value,
                     help="Metres per cell instead of the YAML's (with --origin: a .npy "
                          "with no YAML beside it)."),
        click.option("--origin", type=FloatPairType("X,Y"), default=None,
                     help="World X,Y of the map's lower-left corner instead of the YAML's."),
    ]
    for option in reversed(options):
        with_overrides = option(with_overrides)
    return with_overrides


def load_map_and_warn(path: Path, overrides: MapOverrides) -> LoadedMap:
    """Load a map with the overrides and print its notes as warnings on stderr."""
    from gridmap_cli.maps.loading import load_map

    loaded = load_map(path, overrides)
    for note in loaded.notes:
        click.echo(f"gridmap: warning: {note}", err=True)
    return loaded
