"""``gridmap render MAP``: a grid as a picture."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import click

from gridmap_cli.cli.map_options import load_map_and_warn, map_reading_options
from gridmap_cli.maps.conventions import MAP_SUFFIXES, RENDER_STYLES, RENDER_SUFFIX

if TYPE_CHECKING:
    from gridmap_cli.maps.loading import MapOverrides


@click.command(context_settings={"show_default": True})
@click.argument("map_path", metavar="MAP", type=click.Path(path_type=Path))
@click.option("-o", "--output", type=click.Path(path_type=Path), default=None,
              help=f"Picture to write, PNG or PGM by its suffix (default: beside MAP, named "
                   f"PREFIX{RENDER_SUFFIX}, so the map's own PREFIX.png is never replaced).")
@click.option("--style", type=click.Choice(RENDER_STYLES), default=RENDER_STYLES[0],
              help="trinary: free white, occupied black, unknown grey (by the map's "
                   "thresholds); probability: grey = 1 - p, unknown tinted.")
@click.option("-s", "--scale", default=1, type=click.IntRange(1, 64),
              help="Pixels per cell (integer upscaling).")
@click.option("--trajectory", "trajectory_opt", is_flag=False, flag_value="", default=None,
              metavar="[FILE]",
              help="Draw the trajectory on top: FILE (a build's trajectory CSV, or TUM), or "
                   "the build's PREFIX.trajectory.csv beside the map when no FILE is given.")
@click.option("--loop-closures", "loops_opt", is_flag=False, flag_value="", default=None,
              metavar="[FILE]",
              help="Draw the loop closures a corrected build accepted (orange lines between "
                   "the places tied together): FILE, or PREFIX.loops.csv beside the map "
                   "when no FILE is given (gridmap build --correct writes it).")
@click.option("--scale-bar/--no-scale-bar", default=True, help="Draw a scale bar in metres.")
@map_reading_options
def render(map_path: Path, output: Path | None, style: str, scale: int,
           trajectory_opt: str | None, loops_opt: str | None, scale_bar: bool,
           overrides: MapOverrides) -> None:
    """Draw a map (a .npy grid, or a map_server YAML) as a picture, north up.

    Resolution and origin come from the YAML beside a .npy; a .npy without one needs
    --resolution and --origin. A warning says when the map's thresholds read its unknown
    grey as free (Nav2 Humble saves such maps): --free-thresh 0.196 draws it unknown.

    The examples read the maps 'gridmap build sample_logs/building.csv -o /tmp/demo' and
    'gridmap build sample_logs/building.bag --correct -o /tmp/corrected' write.

    \b
    Examples:
      gridmap render /tmp/demo.npy -o /tmp/demo_big.png --scale 4 --trajectory
      gridmap render /tmp/demo.yaml --style probability -o /tmp/demo_p.png
      gridmap render /tmp/corrected.yaml --trajectory --loop-closures -o /tmp/loops.png
    """
    from gridmap_cli.maps.rendering import picture_wants_color, render_map, save_picture

    loaded = load_map_and_warn(map_path, overrides)
    out = output or _default_output(map_path)
    trajectory = None
    if trajectory_opt is not None:
        trajectory = _read_trajectory(_beside_or_given(
            trajectory_opt, loaded.trajectory_path, map_path,
            "no trajectory beside the map; pass --trajectory FILE"))
    loops = None
    if loops_opt is not None:
        from gridmap_cli.loop_closures import read_loops_csv

        loops = [(c.a, c.b) for c in read_loops_csv(_beside_or_given(
            loops_opt, loaded.loops_path, map_path,
            "no loop closures beside the map (gridmap build --correct writes "
            "PREFIX.loops.csv); pass --loop-closures FILE"))]
    picture = render_map(
        loaded.map, style=style, scale=scale, trajectory=trajectory, loops=loops,
        scale_bar=scale_bar,
        color=picture_wants_color(out), occupied_thresh=loaded.occupied_thresh,
        free_thresh=loaded.free_thresh,
    )
    save_picture(picture, out)
    click.echo(str(out))


def _beside_or_given(given: str, beside: Path | None, map_path: Path, missing: str) -> Path:
    """The file an option names, or (the option given bare) the one beside the map."""
    from gridmap_cli.errors import InputError

    path = Path(given) if given else beside
    if path is None:
        raise InputError(f"{map_path}: {missing}")
    return path


def _default_output(map_path: Path) -> Path:
    """``PREFIX.render.png`` beside the map: ``floor.v2.yaml`` -> ``floor.v2.render.png``."""
    name = map_path.name
    for suffix in MAP_SUFFIXES:
        if name.lower().endswith(suffix) and len(name) > len(suffix):
            name = name[: -len(suffix)]
            break
    return map_path.with_name(name + RENDER_SUFFIX)


def _read_trajectory(path: Path) -> list[Any]:
    """Poses to draw: a gridmap trajectory CSV as it is, a TUM file as (x, y) points."""
    from gridmap_cli.trajectories import detect_trajectory_format, read_trajectory_csv, read_tum

    if detect_trajectory_format(path) == "csv":
        return list(read_trajectory_csv(path))
    return [(t.translation[0], t.translation[1]) for _stamp, t in read_tum(path)]
