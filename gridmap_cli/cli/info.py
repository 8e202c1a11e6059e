"""``gridmap info PATH``: what a map or a log holds."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import click

from gridmap_cli.cli.options import format_option

MAP_SUFFIXES = (".yaml", ".yml", ".npy")


@click.command()
@click.argument("path", type=click.Path(path_type=Path))
@format_option
@click.option("--scan-topic", "scan_topics", multiple=True, help="Scan topic(s) to inspect.")
@click.option("--quick", is_flag=True,
              help="Logs: only what the index says (no pass over the scans and poses).")
@click.option("--json", "as_json", is_flag=True, help="Print the facts as JSON on stdout.")
def info(path: Path, format_name: str | None, scan_topics: tuple[str, ...], quick: bool,
         as_json: bool) -> None:
    """Describe a map (YAML or .npy) or a log.

    A map: size, resolution, origin, extent in metres, free/occupied/unknown areas.
    A log: format, topics with types and counts, time span, TF frames, the scan and pose
    sources that build would choose, and (unless --quick) the scans and the pose extent.

    \b
    Examples:
      gridmap info /tmp/demo.yaml
      gridmap info sample_logs/building.bag --json
      gridmap info sample_logs/building.mcap --quick
    """
    if path.suffix.lower() in MAP_SUFFIXES:
        facts = _map_facts(path)
    else:
        facts = _log_facts(path, format_name, scan_topics, quick)
    if as_json:
        click.echo(json.dumps(facts, indent=2, default=str))
    else:
        _print_facts(facts)


def _map_facts(path: Path) -> dict[str, Any]:
    from gridmap_cli.maps.loading import load_map, map_stats

    loaded = load_map(path)
    stats = map_stats(loaded.map, loaded.thresholds).as_dict()
    facts: dict[str, Any] = {"kind": "map", "path": str(path), "mode": loaded.mode, **stats}
    # A .npy without its YAML has no metres: resolution 1 and origin (0, 0) are placeholders.
    facts["georeferenced"] = loaded.georeferenced
    return facts


def _log_facts(path: Path, format_name: str | None, scan_topics: tuple[str, ...],
               quick: bool) -> dict[str, Any]:
    from gridmap_cli.build.inspection import inspect_log
    from gridmap_cli.cli.progress import ProgressLine
    from gridmap_cli.readers.base import ReadOptions

    with ProgressLine(enabled=sys.stderr.isatty()) as progress:
        return inspect_log(path, ReadOptions(scan_topics=scan_topics), format_name,
                           full=not quick, on_progress=progress.read)


def _print_facts(facts: dict[str, Any], indent: str = "") -> None:
    for key, value in facts.items():
        if isinstance(value, dict):
            click.echo(f"{indent}{key}:")
            _print_facts(value, indent + "  ")
        elif isinstance(value, list) and value and not isinstance(value[0], (int, float)):
            click.echo(f"{indent}{key}:")
            for item in value:
                click.echo(f"{indent}  - {item}")
        else:
            click.echo(f"{indent}{key}: {_shown(value)}")


def _shown(value: Any) -> Any:
    """Show floats to 9 significant digits (10.600000000000001 -> 10.6); --json keeps all."""
    if isinstance(value, float):
        return f"{value:.9g}"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(str(_shown(v)) for v in value) + "]"
    return value
