"""``gridmap query X Y``: what a map says at world positions."""

from __future__ import annotations

import itertools
import math
import sys
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

import click

from gridmap_cli.cli.map_options import load_map_and_warn, map_reading_options
from gridmap_cli.errors import InputError, excerpt
from gridmap_cli.json_numbers import dumps, single

if TYPE_CHECKING:
    from gridmap_cli.maps.loading import MapOverrides


def _points_from_stdin(stream: Any) -> Iterator[tuple[float, float, str]]:
    """Yield ``(x, y, where)`` from lines ``X Y`` or ``X,Y`` (``#`` comments, blanks skipped)."""
    for number, line in enumerate(stream, start=1):
        text = line.split("#", 1)[0].replace(",", " ").split()
        if not text:
            continue
        got = excerpt(line.strip())
        if len(text) != 2:
            raise InputError(f"<stdin>: line {number}: expected 'X Y', got {got!r}")
        try:
            x, y = float(text[0]), float(text[1])
        except ValueError:
            raise InputError(
                f"<stdin>: line {number}: expected two numbers 'X Y', got {got!r}"
            ) from None
        if not (math.isfinite(x) and math.isfinite(y)):
            raise InputError(f"<stdin>: line {number}: expected two finite numbers, got {got!r}")
        yield x, y, f"<stdin>: line {number}"


def _points_from_args(coords: tuple[str, ...]) -> list[tuple[float, float, str]]:
    """Check every argument before the map is loaded: numbers, finite, in pairs."""
    values = []
    for text in coords:
        try:
            value = float(text)
        except ValueError:
            if text.startswith("-"):  # options are passed through to allow negative numbers
                raise click.NoSuchOption(excerpt(text)) from None
            raise click.BadParameter(
                f"{excerpt(text)!r} is not a number", param_hint="X Y"
            ) from None
        if not math.isfinite(value):
            raise click.BadParameter(
                f"{excerpt(text)!r} is not a finite number", param_hint="X Y"
            )
        values.append(value)
    if len(values) % 2:
        raise click.UsageError(
            f"coordinates come in pairs: X Y [X Y ...], got {len(values)} numbers"
        )
    return [(values[i], values[i + 1], "argument") for i in range(0, len(values), 2)]


@click.command(context_settings={"ignore_unknown_options": True, "show_default": True})
@click.argument("coords", nargs=-1, metavar="[X Y]...")
@click.option("-m", "--map", "map_path", default="map.yaml", type=click.Path(path_type=Path),
              help="Map to query: a map_server YAML (with its image), or a .npy with the YAML "
                   "beside it. Maps made by other tools (Nav2, map_saver) work too.")
@click.option("--stdin", "from_stdin", is_flag=True,
              help="Read points from stdin, one 'X Y' or 'X,Y' per line (also when no X Y "
                   "are given and stdin is not a terminal).")
@click.option("--json", "as_json", is_flag=True,
              help="One JSON object per point (JSON Lines) on stdout.")
@map_reading_options
def query(coords: tuple[str, ...], map_path: Path, from_stdin: bool, as_json: bool,
          overrides: MapOverrides) -> None:
    """Tell what the map says at world positions X Y (metres, map frame).

    For each point: the cell (column, row; row 0 = lowest y), its value (-1 unknown,
    0..100 percent occupied), its state (free, occupied, unknown, or outside the map,
    by the YAML's thresholds, as map_server reads them) and its occupancy probability:
    exact from the log-odds sidecar beside the map when there is one (maps built by
    gridmap), else value/100. Results go to stdout, one line per point. A warning says
    when the map's thresholds read its unknown grey as free (Nav2 Humble saves such maps):
    --free-thresh 0.196 reads them as map_saver meant.

    The examples read the map 'gridmap build sample_logs/building.csv -o /tmp/demo' writes.

    \b
    Examples:
      gridmap query 1.0 0.5 --map /tmp/demo.yaml
      gridmap query -2.5 1 3 4 --map /tmp/demo.yaml --json
      printf '0 0\\n1.5,2\\n' | gridmap query --map /tmp/demo.yaml --json
      gridmap query 0 0 --map /tmp/demo.npy --free-thresh 0.25
    """
    from gridmap_cli.maps.classify import cell_at, classify

    if not coords and not from_stdin and sys.stdin.isatty():
        raise click.UsageError("give X Y, or points on stdin (--stdin)")
    points: Iterable[tuple[float, float, str]] = _points_from_args(coords)
    if from_stdin or not coords:
        points = itertools.chain(points, _points_from_stdin(sys.stdin))
    loaded = load_map_and_warn(map_path, overrides)
    grid = loaded.map
    log_odds = grid.log_odds
    answered = 0
    for x, y, _where in points:
        answered += 1
        col, row, value = cell_at(grid, x, y)
        inside = value is not None
        state = classify(value, loaded.thresholds) if value is not None else "outside"
        probability = _probability(log_odds, col, row, value)
        record: dict[str, Any] = {
            "x": x, "y": y, "cell": [col, row] if inside else None, "value": value,
            "state": state, "probability": probability,
        }
        if as_json:
            click.echo(dumps(record))
        else:
            cell = f"cell ({col}, {row})" if inside else "outside the map"
            shown = "-" if value is None else str(value)
            p_text = "-" if probability is None else f"{probability:.3f}"
            click.echo(f"{x:g} {y:g}: {cell}  value {shown}  {state}  p={p_text}")
    if not answered:
        raise click.UsageError("no points: give X Y, or 'X Y' lines on stdin")


def _probability(log_odds: Any, col: int, row: int, value: int | None) -> float | None:
    """Occupancy probability of a cell: exact from the log-odds when known, else value/100.

    With log-odds, a cell never observed (NaN) has no probability, and a cell the image
    shows unknown (between the thresholds) still has its exact one, at the float32
    precision the log-odds are kept in (0.12, not 0.11999999520329757).
    """
    if value is None:
        return None
    if log_odds is not None:
        cell = float(log_odds[row, col])
        return single(1.0 / (1.0 + math.exp(-cell))) if math.isfinite(cell) else None
    return value / 100.0 if 0 <= value <= 100 else None
