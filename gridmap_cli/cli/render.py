"""``gridmap render MAP``: a grid as a picture."""

from __future__ import annotations

from pathlib import Path

import click


@click.command(context_settings={"show_default": True})
@click.argument("map_path", metavar="MAP", type=click.Path(path_type=Path))
@click.option("-o", "--output", type=click.Path(path_type=Path), default=None,
              help="Picture to write, PNG or PGM by its suffix (default: MAP with .render.png).")
@click.option("--style", type=click.Choice(["trinary", "probability"]), default="trinary",
              help="trinary: free white, occupied black, unknown grey (by the map's "
                   "thresholds); probability: grey = 1 - p, unknown tinted.")
@click.option("-s", "--scale", default=1, type=click.IntRange(1, 64),
              help="Pixels per cell (integer upscaling).")
@click.option("--trajectory", "trajectory_opt", is_flag=False, flag_value="", default=None,
              metavar="[FILE]",
              help="Draw the trajectory on top: the build's PREFIX.trajectory.csv beside the "
                   "map when no FILE is given.")
@click.option("--scale-bar/--no-scale-bar", default=True, help="Draw a scale bar in metres.")
def render(map_path: Path, output: Path | None, style: str, scale: int,
           trajectory_opt: str | None, scale_bar: bool) -> None:
    """Draw a map (a .npy grid, or a map_server YAML) as a picture, north up.

    Resolution and origin come from the YAML beside a .npy when present.

    \b
    Examples:
      gridmap render /tmp/demo.npy -o /tmp/demo_big.png --scale 4 --trajectory
      gridmap render floor.yaml --style probability -o floor_p.png
    """
    from gridmap_cli.errors import InputError
    from gridmap_cli.mapfile import load_map
    from gridmap_cli.render import picture_wants_color, render_map, save_picture
    from gridmap_cli.writers.trajectory import read_trajectory_csv

    loaded = load_map(map_path)
    out = output or map_path.with_name(map_path.name.split(".")[0] + ".render.png")
    trajectory = None
    if trajectory_opt is not None:
        path = Path(trajectory_opt) if trajectory_opt else loaded.trajectory_path
        if path is None:
            raise InputError(
                f"{map_path}: no trajectory beside the map; pass --trajectory FILE"
            )
        trajectory = list(read_trajectory_csv(path))
    picture = render_map(
        loaded.map, style=style, scale=scale, trajectory=trajectory,
        scale_bar=scale_bar and loaded.georeferenced, color=picture_wants_color(out),
        occupied_thresh=loaded.occupied_thresh, free_thresh=loaded.free_thresh,
    )
    save_picture(picture, out)
    click.echo(str(out))
