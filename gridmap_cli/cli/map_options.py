"""What the commands that read maps (query, render, info, diff, merge) share.

The overrides: ``--occupied-thresh``/``--free-thresh`` read a map with other thresholds
than its YAML's (a map saved by Nav2 Humble with ``free_thresh: 0.25`` reads its unknown
grey as free); ``--resolution``/``--origin`` place a ``.npy`` that has no YAML beside it
(for the commands of several maps, only those maps:
:meth:`~gridmap_cli.maps.loading.MapOverrides.unless_placed`). The warnings: the map's
notes (how it reads, what was left out), printed on stderr.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import click

from gridmap_cli.cli.options import FloatPairType, resolution_value, threshold_options

if TYPE_CHECKING:  # numpy behind it: imported when a command runs, not for --help
    from gridmap_cli.maps.loading import LoadedMap, MapOverrides

MAP_OPTION_NAMES = ("--occupied-thresh", "--free-thresh", "--resolution", "--origin")


def map_reading_options(command: Callable[..., Any]) -> Callable[..., Any]:
    """Add the map overrides to a command, which receives them as ``overrides``."""
    return _with_overrides(command, several=False, thresholds=True)


def maps_reading_options(command: Callable[..., Any]) -> Callable[..., Any]:
    """Add the overrides of a command of several maps (``diff``), as ``overrides``.

    The thresholds read every map; the resolution and origin place the maps with no YAML.
    """
    return _with_overrides(command, several=True, thresholds=True)


def maps_placing_options(command: Callable[..., Any]) -> Callable[..., Any]:
    """Add only ``--resolution``/``--origin``, for the maps with no YAML, as ``overrides``.

    For ``merge``, whose ``--occupied-thresh``/``--free-thresh`` are the saver's.
    """
    return _with_overrides(command, several=True, thresholds=False)


def _with_overrides(command: Callable[..., Any], several: bool,
                    thresholds: bool) -> Callable[..., Any]:
    @functools.wraps(command)
    def with_overrides(*args: Any, resolution: float | None,
                       origin: tuple[float, float] | None, **kwargs: Any) -> Any:
        from gridmap_cli.maps.loading import MapOverrides

        occupied, free = ((kwargs.pop("occupied_thresh"), kwargs.pop("free_thresh"))
                          if thresholds else (None, None))
        overrides = MapOverrides(occupied, free, resolution, origin)
        return command(*args, overrides=overrides, **kwargs)

    maps = ("every map", "their YAMLs'") if several else ("the map", "its YAML's")
    options = [
        threshold_options(
            occupied_help=f"Read {maps[0]} with this occupied threshold instead of {maps[1]}.",
            free_help=f"Read {maps[0]} with this free threshold instead of {maps[1]} (0.196 "
                      "for a map saved with 0.25, which reads unknown grey 205 as free).",
        ),
    ] if thresholds else []
    if several:
        resolution_help = ("Metres per cell of each .npy with no YAML beside it (with "
                           "--origin); a map with its YAML keeps the YAML's.")
        origin_help = "World X,Y of the lower-left corner of each .npy with no YAML beside it."
    else:
        resolution_help = ("Metres per cell instead of the YAML's (with --origin: a .npy "
                           "with no YAML beside it).")
        origin_help = "World X,Y of the map's lower-left corner instead of the YAML's."
    options += [
        click.option("-r", "--resolution", type=float, default=None,
                     callback=resolution_value, help=resolution_help),
        click.option("--origin", type=FloatPairType("X,Y"), default=None, help=origin_help),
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


def warn_unused_placement(paths: Sequence[Path], overrides: MapOverrides) -> None:
    """Say so when ``--resolution``/``--origin`` place none of several maps (all have YAMLs)."""
    from gridmap_cli.maps.loading import yaml_beside

    given = [name for name, value in (("--resolution", overrides.resolution),
                                      ("--origin", overrides.origin)) if value is not None]
    if given and all(yaml_beside(path) is not None for path in paths):
        click.echo(
            f"gridmap: warning: {' and '.join(given)} unused: "
            f"{'they place' if len(given) > 1 else 'it places'} only a .npy with no YAML "
            "beside it, and every map given has its YAML", err=True,
        )
