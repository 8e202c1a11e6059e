"""``gridmap query X Y``: what a map says at world positions."""

from __future__ import annotations

import json
import math
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import click

from gridmap_cli.errors import InputError


def _points_from_stdin(stream: Any) -> Iterator[tuple[float, float, str]]:
    """Yield ``(x, y, where)`` from lines ``X Y`` or ``X,Y`` (``#`` comments, blanks skipped)."""
    for number, line in enumerate(stream, start=1):
        text = line.split("#", 1)[0].replace(",", " ").split()
        if not text:
            continue
        if len(text) != 2:
            raise InputError(f"<stdin>: line {number}: expected 'X Y', got {line.strip()!r}")
        try:
            yield float(text[0]), float(text[1]), f"<stdin>: line {number}"
        except ValueError:
            raise InputError(
                f"<stdin>: line {number}: expected two numbers 'X Y', got {line.strip()!r}"
            ) from None


def _points_from_args(coords: tuple[str, ...]) -> Iterator[tuple[float, float, str]]:
    if len(coords) % 2:
        raise click.UsageError("coordinates come in pairs: X Y [X Y ...]")
    values = []
    for text in coords:
        try:
            values.append(float(text))
        except ValueError:
            raise click.BadParameter(f"{text!r} is not a number", param_hint="X Y") from None
    for i in range(0, len(values), 2):
        yield values[i], values[i + 1], "argument"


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
def query(coords: tuple[str, ...], map_path: Path, from_stdin: bool, as_json: bool) -> None:
    """Tell what the map says at world positions X Y (metres, map frame).

    For each point: the cell (column, row; row 0 = lowest y), its value (-1 unknown,
    0..100 percent occupied), its state (free, occupied, unknown, or outside the map,
    by the YAML's thresholds, as map_server reads them) and its occupancy probability.

    \b
    Examples:
      gridmap query 1.0 0.5 --map /tmp/demo.yaml
      gridmap query -- -2.5 1 3 4 --map floor.yaml --json
      printf '0 0\\n1.5,2\\n' | gridmap query --map floor.yaml --json
    """
    from gridmap_cli.mapfile import cell_at, classify, load_map

    if not coords and not from_stdin and sys.stdin.isatty():
        raise click.UsageError("give X Y, or points on stdin (--stdin)")
    loaded = load_map(map_path)
    grid = loaded.map
    stdin = click.get_text_stream("stdin")
    points = _points_from_args(coords) if coords else _points_from_stdin(stdin)
    for x, y, _where in points:
        col, row, value = cell_at(grid, x, y)
        inside = value is not None
        state = classify(value, loaded.thresholds) if inside else "outside"
        probability = _probability(grid, col, row, value)
        record: dict[str, Any] = {
            "x": x, "y": y, "cell": [col, row] if inside else None, "value": value,
            "state": state, "probability": probability,
        }
        if as_json:
            click.echo(json.dumps(record))
        else:
            cell = f"cell ({col}, {row})" if inside else "outside the map"
            shown = "-" if value is None else str(value)
            p_text = "-" if probability is None else f"{probability:.3f}"
            click.echo(f"{x:g} {y:g}: {cell}  value {shown}  {state}  p={p_text}")


def _probability(grid: Any, col: int, row: int, value: int | None) -> float | None:
    """Occupancy probability of a cell: exact from the log-odds when known, else value/100."""
    if value is None or value < 0:
        return None
    if grid.log_odds is not None:
        log_odds = float(grid.log_odds[row, col])
        if math.isfinite(log_odds):
            return 1.0 / (1.0 + math.exp(-log_odds))
    return value / 100.0 if value <= 100 else None
