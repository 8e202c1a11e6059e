"""``gridmap merge``: maps built by gridmap, in order, into one map over their union."""

from __future__ import annotations

from pathlib import Path

import click

from gridmap_cli.cli.options import (
    FloatPairType,
    json_option,
    mode_option,
    output_prefix_option,
    quiet_option,
    saver_threshold_options,
)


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
def merge(maps: tuple[Path, ...], prefix: Path, clamp: tuple[float, float], mode: str,
          occupied_thresh: float, free_thresh: float, quiet: bool, as_json: bool) -> None:
    """Merge maps built by gridmap into one, as if their logs had been built together.

    Each MAP is a gridmap YAML with its log-odds sidecar (PREFIX.logodds.npz, or an older
    PREFIX.logodds.npy) beside it; the image alone has lost the evidence. The maps must
    share the resolution and the cell lattice (origins a whole number of cells apart).
    Their evidence is composed in the order given (give older maps first), cell by cell,
    by the rule of the parallel build: exact for sidecars that kept the composed updates
    (parallel builds, --keep-evidence, merges), one clamped addition per map otherwise.

    \b
    Examples:
      gridmap build sample_logs/building.csv --end 7 -o /tmp/first
      gridmap build sample_logs/building.csv --start 7 -o /tmp/second
      gridmap merge /tmp/first.yaml /tmp/second.yaml -o /tmp/both
    """
    from gridmap_cli.atomic import output_dir
    from gridmap_cli.maps.merging import merge_maps
    from gridmap_cli.maps.outputs import output_prefix, write_map

    if prefix is None:
        raise click.UsageError("give the output prefix: -o PREFIX")
    merged = merge_maps(list(maps), clamp)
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
        how = "composed updates" if merged.exact else "values for some (one clamped addition)"
        click.echo(
            f"gridmap: {output_prefix(prefix)}.*: {len(maps)} maps merged ({how}); map "
            f"{m.width} x {m.height} cells = {m.width * m.resolution:.2f} x "
            f"{m.height * m.resolution:.2f} m at {m.resolution:g} m", err=True,
        )
