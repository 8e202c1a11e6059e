"""``gridmap merge``: maps built by gridmap, in order, into one map over their union."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import click

from gridmap_cli.cli.map_options import maps_placing_options
from gridmap_cli.cli.options import (
    FloatPairType,
    json_option,
    mode_option,
    output_prefix_option,
    quiet_option,
    saver_threshold_options,
)

if TYPE_CHECKING:
    from gridmap_cli.maps.loading import MapOverrides


@click.command(context_settings={"show_default": True})
@click.argument("maps", nargs=-1, required=True, type=click.Path(path_type=Path))
@output_prefix_option(default=None, help="Output prefix: writes PREFIX.pgm, .png, .yaml, .npy, "
                      ".logodds.npz (the composed updates) and .trajectory.csv when every "
                      "map has one; a missing folder is made.")
@click.option("--clamp", type=FloatPairType("PMIN,PMAX"), default="0.12,0.97",
              help="The clamp the maps were built with; used only for sidecars that kept "
                   "values, not composed updates.")
@mode_option
@saver_threshold_options
@quiet_option
@json_option(help="Print the summary as JSON on stdout.")
@maps_placing_options
def merge(maps: tuple[Path, ...], prefix: Path, clamp: tuple[float, float], mode: str,
          occupied_thresh: float, free_thresh: float, quiet: bool, as_json: bool,
          overrides: MapOverrides) -> None:
    """Merge maps built by gridmap into one, as if their logs had been built together.

    Each MAP is a gridmap YAML with its log-odds sidecar (PREFIX.logodds.npz, or an older
    PREFIX.logodds.npy) beside it; the image alone has lost the evidence (a PREFIX.npy
    whose YAML is lost is placed by --resolution and --origin). The maps must share the
    resolution and the cell lattice (origins a whole number of cells apart).
    Their evidence is composed in the order given (give older maps first), cell by cell,
    by the rule of the parallel build: exact for sidecars that kept the composed updates
    (parallel builds, --keep-evidence, merges), one clamped addition per map otherwise
    (a warning names those maps: the merge may then differ from a build of all the logs).

    The example builds a log's two halves with --keep-evidence and merges them into the
    map the whole log builds, cell for cell.

    \b
    Examples:
      gridmap build sample_logs/building.csv --end 7 --keep-evidence -o /tmp/first
      gridmap build sample_logs/building.csv --start 7 --keep-evidence -o /tmp/second
      gridmap merge /tmp/first.yaml /tmp/second.yaml -o /tmp/both
    """
    from gridmap_cli.atomic import output_dir
    from gridmap_cli.cli.map_options import warn_unused_placement
    from gridmap_cli.maps.merging import merge_maps
    from gridmap_cli.maps.outputs import output_prefix, write_map

    if prefix is None:
        raise click.UsageError("give the output prefix: -o PREFIX")
    warn_unused_placement(maps, overrides)
    merged = merge_maps(list(maps), clamp, overrides)
    with output_dir(output_prefix(prefix).parent):
        written = write_map(
            merged.map, prefix, mode=mode, occupied_thresh=occupied_thresh,
            free_thresh=free_thresh, trajectory=merged.trajectory, evidence=merged.evidence,
        )
    m = merged.map
    if as_json:
        from gridmap_cli.json_numbers import dumps

        click.echo(dumps({
            "maps": [str(p) for p in maps],
            "exact": merged.exact,
            "map": {"width": m.width, "height": m.height, "resolution": m.resolution,
                    "origin": [m.origin[0], m.origin[1], 0.0]},
            "files": [str(p) for p in written],
        }, indent=2))
    if not quiet:
        if merged.values_only:
            click.echo(f"gridmap: warning: {_values_only_warning(merged.values_only)}", err=True)
        count = f"{len(maps)} map{'' if len(maps) == 1 else 's'}"
        how = "exact: as one build of all the logs" if merged.exact else (
            f"{len(merged.values_only)} from values only: may differ from a whole-log build")
        click.echo(
            f"gridmap: {output_prefix(prefix)}.*: {count} merged ({how}); map "
            f"{m.width} x {m.height} cells = {m.width * m.resolution:.2f} x "
            f"{m.height * m.resolution:.2f} m at {m.resolution:g} m", err=True,
        )


def _values_only_warning(paths: tuple[Path, ...]) -> str:
    """What merging these maps from their values loses, in one line."""
    one = len(paths) == 1
    its, it = ("its", "it") if one else ("their", "them")
    return (
        f"{', '.join(str(p) for p in paths)} merged from {its} values only ({its} "
        f"sidecar{'' if one else 's'} kept no composed updates; build {it} with "
        f"--keep-evidence): each cell's value adds as one clamped update, so the result "
        f"may differ from a build of all the logs together"
    )
