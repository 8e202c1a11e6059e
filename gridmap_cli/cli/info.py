"""``gridmap info PATH``: what a map or a log holds."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

import click

from gridmap_cli.cli.map_options import MAP_OPTION_NAMES, load_map_and_warn, map_reading_options
from gridmap_cli.cli.options import format_option
from gridmap_cli.json_numbers import dumps, tidy
from gridmap_cli.maps.conventions import MAP_IMAGE_SUFFIXES, MAP_SUFFIXES

if TYPE_CHECKING:
    from gridmap_cli.maps.loading import MapOverrides


@click.command()
@click.argument("path", type=click.Path(path_type=Path))
@format_option
@click.option("--scan-topic", "scan_topics", multiple=True, help="Scan topic(s) to inspect.")
@click.option("--quick", is_flag=True,
              help="Logs: only what the index says (no pass over the scans and poses).")
@click.option("--json", "as_json", is_flag=True, help="Print the facts as JSON on stdout.")
@map_reading_options
def info(path: Path, format_name: str | None, scan_topics: tuple[str, ...], quick: bool,
         as_json: bool, overrides: MapOverrides) -> None:
    """Describe a map (YAML or .npy) or a log.

    A map: size, resolution, origin, extent in metres, free/occupied/unknown areas (by the
    map's thresholds, as map_server reads it; a warning says when they read its unknown
    grey as free), and the thresholds with where each came from: the same for a map's
    YAML and its .npy (those it was drawn with).

    A log: format, topics with types and counts, time span (ISO 8601 UTC and duration),
    TF frames, the scan and pose sources that build would choose, and (unless --quick)
    the scans and the pose extent.

    The examples read the map 'gridmap build sample_logs/building.csv -o /tmp/demo' writes.

    \b
    Examples:
      gridmap info /tmp/demo.yaml
      gridmap info /tmp/demo.yaml --free-thresh 0.25 --json
      gridmap info sample_logs/building.bag --json
      gridmap info sample_logs/building.mcap --quick
    """
    # a rosbag2 directory's metadata.yaml names the bag, not a map; a map's image alone is
    # refused by the map reader, with what to pass instead
    suffix = path.suffix.lower()
    if suffix in (*MAP_SUFFIXES, *MAP_IMAGE_SUFFIXES) and path.name != "metadata.yaml":
        facts = _map_facts(path, overrides)
    else:
        if not overrides.is_empty():
            raise click.UsageError(f"{', '.join(MAP_OPTION_NAMES)} apply to maps only")
        facts = _log_facts(path, format_name, scan_topics, quick)
    facts = tidy(facts)
    if as_json:
        click.echo(dumps(facts, indent=2))
    else:
        _print_facts(facts)


def _map_facts(path: Path, overrides: MapOverrides) -> dict[str, Any]:
    from gridmap_cli.maps.classify import map_stats

    loaded = load_map_and_warn(path, overrides)
    stats = map_stats(loaded.map, loaded.thresholds).as_dict()
    facts: dict[str, Any] = {"kind": "map", "path": str(path), "mode": loaded.mode, **stats}
    facts["thresholds_from"] = dict(zip(("occupied_thresh", "free_thresh"),
                                        loaded.thresholds_from, strict=True))
    if loaded.notes:
        facts["warnings"] = list(loaded.notes)
    return facts


def _log_facts(path: Path, format_name: str | None, scan_topics: tuple[str, ...],
               quick: bool) -> dict[str, Any]:
    from gridmap_cli.cli.progress import ProgressLine
    from gridmap_cli.inspection import inspect_log
    from gridmap_cli.readers.base import ReadOptions

    with ProgressLine(enabled=sys.stderr.isatty()) as progress:
        return inspect_log(path, ReadOptions(scan_topics=scan_topics), format_name,
                           full=not quick, on_progress=progress.read)


def _print_facts(facts: dict[str, Any], indent: str = "") -> None:
    for key, value in facts.items():
        if isinstance(value, dict) and not value:
            click.echo(f"{indent}{key}: none")
        elif isinstance(value, dict):
            click.echo(f"{indent}{key}:")
            _print_facts(value, indent + "  ")
        elif isinstance(value, list) and value and not isinstance(value[0], (int, float)):
            click.echo(f"{indent}{key}:")
            for item in value:
                click.echo(f"{indent}  - {_shown_item(item)}")
        else:
            click.echo(f"{indent}{key}: {_shown(value)}")


def _shown_item(item: Any) -> str:
    """A list item: a topic as ``/scan (sensor_msgs/msg/LaserScan): 60``."""
    if isinstance(item, dict) and set(item) == {"name", "type", "count"}:
        return f"{item['name']} ({item['type']}): {item['count']}"
    return str(item)


def _shown(value: Any) -> str:
    if value is None:
        return "-"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_shown(v) for v in value) + "]"
    return str(value)
