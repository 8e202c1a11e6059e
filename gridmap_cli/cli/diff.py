"""``gridmap diff OLD NEW -o PREFIX``: what changed between two maps of one place."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import click

from gridmap_cli.cli.map_options import maps_reading_options

if TYPE_CHECKING:
    from gridmap_cli.maps.loading import MapOverrides


@click.command(context_settings={"show_default": True})
@click.argument("old_path", metavar="OLD", type=click.Path(path_type=Path))
@click.argument("new_path", metavar="NEW", type=click.Path(path_type=Path))
@click.option("-o", "--output", "prefix", required=True, type=click.Path(path_type=Path),
              help="Writes PREFIX.png, the picture of the changes (a .png suffix is dropped).")
@click.option("--min-area", "min_area", type=float, default=None, metavar="M2",
              help="Smallest changed region listed, in square metres.  [default: 4 cells]")
@click.option("-s", "--scale", type=click.IntRange(1, 64), default=None,
              help="Pixels per cell in the picture.  [default: about 800 pixels across]")
@click.option("--json", "as_json", is_flag=True, help="Print the summary as one JSON object.")
@maps_reading_options
def diff(old_path: Path, new_path: Path, prefix: Path, min_area: float | None,
         scale: int | None, as_json: bool, overrides: MapOverrides) -> None:
    """Show what changed from the map OLD to the map NEW (YAML or .npy, any map_server map).

    The maps must have the same resolution and cells that line up (origins a whole
    number of cells apart); their extents may differ. Cells are compared where both maps
    observed them, each map classified by its own thresholds (--occupied-thresh and
    --free-thresh read both with others; --resolution and --origin place a .npy with no
    YAML beside it). An obstacle appeared where OLD saw free space, NEW sees an obstacle
    and OLD had no obstacle within one cell; it vanished in the converse case. Isolated
    cells are dropped, so range noise along walls does not count; the rest are grouped
    into regions (gaps of up to two cells joined) and regions of at least --min-area are
    listed, largest first, with their world bounds in metres. Newly observed: cells NEW
    observed and OLD did not.

    PREFIX.png shows NEW dimmed, obstacles that appeared in vermilion, vanished in blue,
    newly observed cells tinted yellow, a scale bar and a legend.

    \b
    Examples:
      gridmap build sample_logs/building.csv --end 7 -o /tmp/first
      gridmap build sample_logs/building.csv -o /tmp/demo
      gridmap diff /tmp/first.yaml /tmp/demo.yaml -o /tmp/changes
      gridmap diff /tmp/first.yaml /tmp/demo.npy -o /tmp/changes --min-area 0.05 --json
    """
    from gridmap_cli.cli.map_options import load_map_and_warn, warn_unused_placement
    from gridmap_cli.maps.diff import diff_maps
    from gridmap_cli.maps.diff_picture import render_diff
    from gridmap_cli.maps.outputs import output_prefix
    from gridmap_cli.maps.rendering import save_picture

    picture_path = _picture_path(output_prefix(prefix))
    warn_unused_placement((old_path, new_path), overrides)
    old, new = (load_map_and_warn(p, overrides.unless_placed(p)) for p in (old_path, new_path))
    _refuse_overwriting_inputs(picture_path, (old, new))
    changes = diff_maps(old, new, min_area_m2=min_area, names=(str(old_path), str(new_path)))
    picture = render_diff(
        changes, occupied_thresh=new.occupied_thresh, free_thresh=new.free_thresh,
        scale=scale,
    )  # fmt: skip
    save_picture(picture, picture_path)
    summary = {"old": str(old_path), "new": str(new_path), **changes.summary(),
               "picture": str(picture_path)}  # fmt: skip
    if as_json:
        from gridmap_cli.json_numbers import dumps

        click.echo(dumps(summary, indent=2))
    else:
        _print_summary(summary)


def _picture_path(prefix: Path) -> Path:
    return prefix.with_name(prefix.name + ".png")


def _refuse_overwriting_inputs(picture: Path, maps: tuple[Any, ...]) -> None:
    """A picture over one of the input files (say ``-o`` NEW's prefix) would destroy a map."""
    from gridmap_cli.errors import ParameterError

    target = picture.resolve()
    for loaded in maps:
        for source in (loaded.yaml_path, loaded.image_path, loaded.npy_path):
            if source is not None and Path(source).resolve() == target:
                raise ParameterError(
                    f"-o {picture.with_suffix('')}: {picture} is a file of an input map "
                    f"({source}); choose another prefix"
                )


def _amount(entry: dict[str, Any]) -> str:
    return f"{entry['cells']} cells ({entry['area_m2']:.2f} m2)"


def _print_summary(summary: dict[str, Any]) -> None:
    click.echo(f"compared: {_amount(summary['compared'])} observed in both maps")
    for key, label in (("appeared", "appeared"), ("vanished", "vanished"),
                       ("newly_observed", "newly observed")):  # fmt: skip
        click.echo(f"{label}: {_amount(summary[key])}")
    regions = summary["regions"]
    click.echo(
        f"{len(regions)} changed region{'' if len(regions) == 1 else 's'} of at least "
        f"{summary['min_area_m2']:.4g} m2{', largest first:' if regions else ''}"
    )
    for region in regions:
        x0, y0, x1, y1 = region["bounds"]
        click.echo(
            f"  {region['kind']:<8} {region['area_m2']:8.3f} m2 {region['cells']:7d} cells"
            f"  x {x0:.2f} .. {x1:.2f}  y {y0:.2f} .. {y1:.2f}"
        )
    click.echo(f"picture: {summary['picture']}")
