"""Helpers shared by the command-line tests: invoking ``gridmap`` and checking its exits."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import yaml
from click.testing import CliRunner, Result

from gridmap_cli.cli.main import cli
from gridmap_cli.core.geometry import GridGeometry
from sample_logs.simulator import truth_grid

ROOT = Path(__file__).resolve().parents[2]
SAMPLES = ROOT / "sample_logs"


MAP_SUFFIXES = (".pgm", ".png", ".yaml", ".npy", ".logodds.npz", ".trajectory.csv")
YAML_KEYS = {"image", "mode", "resolution", "origin", "negate", "occupied_thresh", "free_thresh"}


def run(*args: object, input: str | None = None) -> Result:
    """Invoke ``gridmap ARGS`` in-process (stdout and stderr kept apart)."""
    return CliRunner().invoke(cli, [str(a) for a in args], input=input, prog_name="gridmap")


def ok(result: Result) -> Result:
    """Assert a clean exit 0 (no exception at all) and return the result."""
    assert result.exception is None, (result.exception, result.output)
    assert result.exit_code == 0, result.output
    return result


def fails(result: Result, code: int, *fragments: str) -> str:
    """Assert exit ``code`` with exactly one error line on stderr and nothing on stdout.

    The exception must be the ``SystemExit`` of a handled error, never a crash, and the
    error line must contain every fragment. Returns the error line.
    """
    assert result.exit_code == code, (result.exit_code, result.output, result.exception)
    assert isinstance(result.exception, SystemExit), repr(result.exception)
    assert "Traceback" not in result.output
    lines = result.stderr.splitlines()
    assert len(lines) == 1, result.stderr
    line = lines[0]
    assert line.startswith("gridmap: error: "), line
    for fragment in fragments:
        assert fragment in line, (fragment, line)
    return line


def map_files(prefix: Path) -> dict[str, Path]:
    """The six files a build writes, keyed by suffix."""
    return {suffix: prefix.with_name(prefix.name + suffix) for suffix in MAP_SUFFIXES}


def sidecar_values(path: Path) -> np.ndarray:
    """The log-odds a ``.logodds.npz`` sidecar holds (values or composed updates)."""
    from gridmap_cli.maps.npy import read_sidecar

    with np.load(path) as members:
        shape = members[next(iter(members.files))].shape
    return read_sidecar(path, shape).log_odds


def snapshot(folder: Path) -> dict[str, bytes]:
    """Every file in ``folder`` (names and bytes)."""
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir()) if p.is_file()}


def read_yaml(path: Path) -> dict[str, object]:
    """A YAML file as a dict."""
    return yaml.safe_load(path.read_text())


def truth_agreement(grid: np.ndarray, resolution: float, origin: Sequence[float]) -> float:
    """Share of the grid's occupied cells within one cell of a wall of the simulated building.

    ``truth_grid`` lays cells out as ``GridMap``: origin = lower-left corner of cell
    (row 0, col 0), row 0 = lowest y; a grid stored upside down or with the origin
    elsewhere scores far lower.
    """
    occupied, _inside = truth_grid(resolution, (origin[0], origin[1]), grid.shape)
    near = occupied.copy()
    for dr in (-1, 0, 1):
        for dc in (-1, 0, 1):
            near |= np.roll(np.roll(occupied, dr, 0), dc, 1)
    mine = grid >= 65
    return float((mine & near).sum() / mine.sum())


def cell_value(grid: np.ndarray, resolution: float, origin: Sequence[float],
               x: float, y: float) -> int:
    """Value of the cell holding world (x, y), row 0 = lowest y."""
    height, width = grid.shape
    geometry = GridGeometry.from_origin(resolution, (origin[0], origin[1]), width, height)
    col, row = geometry.cell(x, y)
    return int(grid[row, col])


def write_csv_log(path: Path, rows: Sequence[tuple[float, ...]]) -> Path:
    """A tiny CSV log: rows of (timestamp, x, y, theta, angle, distance)."""
    lines = ["timestamp,x,y,theta,angle,distance"]
    lines += [",".join(repr(float(v)) for v in row) for row in rows]
    path.write_text("\n".join(lines) + "\n")
    return path
