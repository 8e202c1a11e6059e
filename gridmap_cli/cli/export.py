"""``gridmap export MAP -o OUT.mcap``: a map and its drive for Foxglove and ``ros2 bag play``.

The file's topics and conventions are described in :mod:`gridmap_cli.maps.mcap_export`;
the logs are replayed by :mod:`gridmap_cli.mapping.replay`, with the options ``build``
reads logs with. A diff is exported here too (``--diff OLD``), not by ``gridmap diff``:
one command writes MCAP, and a diff's file then holds the drive that found the change.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

import click
from click.core import ParameterSource

from gridmap_cli.cli.build import _pose_options, _reading_options
from gridmap_cli.cli.options import format_option, json_option, quiet_option

if TYPE_CHECKING:  # annotations only: the command imports its modules when it runs
    from gridmap_cli.core.records import Pose2D
    from gridmap_cli.mapping.settings import BuildStats
    from gridmap_cli.maps.loading import LoadedMap
    from gridmap_cli.maps.mcap_export import ExportSummary

MCAP_SUFFIX = ".mcap"


@click.command(context_settings={"show_default": True})
@click.argument("map_path", metavar="MAP", type=click.Path(path_type=Path))
@click.option("-o", "--output", "output", required=True, type=click.Path(path_type=Path),
              metavar="OUT.mcap",
              help="The MCAP file to write (.mcap is added when missing; a missing folder "
                   "is made). An existing file is replaced only when the export succeeds.")
@click.option("--log", "logs", multiple=True, type=click.Path(path_type=Path), metavar="LOG",
              help="A log the map was built from: its scans go on /scan (repeat for several "
                   "logs). Give the reading and pose options the build had.")
@click.option("--diff", "old_map", type=click.Path(path_type=Path), default=None,
              metavar="OLD",
              help="Also publish what changed from the map OLD to MAP (gridmap diff's rule) "
                   "as /diff/appeared and /diff/vanished.")
@format_option
@_reading_options
@_pose_options
@quiet_option
@json_option(help="Print the summary as JSON on stdout.")
@click.pass_context
def export(ctx: click.Context, map_path: Path, output: Path, logs: tuple[Path, ...],
           old_map: Path | None, quiet: bool, as_json: bool, **options: Any) -> None:
    """Write MAP (YAML or .npy) and the drive that made it as one MCAP file.

    The file opens in Foxglove and plays with ros2 bag play (ROS 2 CDR, the rosbag2
    layout): the map on /map (nav_msgs/OccupancyGrid, latched: transient local), the
    build's trajectory (MAP's PREFIX.trajectory.csv) on /path and as /tf from map to
    the base frame (--base-frame, default base_link), and with --log the scans on /scan
    at their stamps and poses, the laser mount on /tf_static. The latched topics carry
    the first stamp of the drive; everything else is at its own stamp.

    \b
    Examples:
      gridmap export /tmp/demo.yaml -o /tmp/demo.mcap --log sample_logs/building.csv
      gridmap export floor.yaml -o floor.mcap --log sample_logs/building.bag --json
      gridmap build sample_logs/building.csv --end 7 -o /tmp/first
      gridmap export /tmp/demo.yaml --diff /tmp/first.yaml -o /tmp/changes.mcap
    """
    from gridmap_cli.atomic import output_dir
    from gridmap_cli.cli.build import log_settings
    from gridmap_cli.cli.interruption import will_write
    from gridmap_cli.cli.progress import ProgressLine
    from gridmap_cli.maps.loading import NO_OVERRIDES, load_map
    from gridmap_cli.maps.mcap_export import DEFAULT_BASE_FRAME, MAP_TOPIC, ExportGrid
    from gridmap_cli.maps.mcap_export import export_mcap as write_mcap

    target = _target(output)
    will_write(ctx, [target])
    _refuse_reading_options_without_log(ctx, logs)
    loaded = _load(load_map(map_path, NO_OVERRIDES), quiet)
    grids = [ExportGrid(MAP_TOPIC, loaded.map, float(loaded.yaw))]
    sources = [map_path, *logs, loaded.yaml_path, loaded.image_path, loaded.npy_path]
    if old_map is not None:
        from gridmap_cli.maps.diff import diff_maps
        from gridmap_cli.maps.mcap_export import diff_grids

        old = _load(load_map(old_map, NO_OVERRIDES), quiet)
        sources += [old.yaml_path, old.image_path, old.npy_path]
        changes = diff_maps(old, loaded, names=(str(old_map), str(map_path)))
        grids += diff_grids(changes, float(loaded.yaw))
    _refuse_overwriting_inputs(target, sources)
    trajectory = None
    if loaded.trajectory_path is not None:
        from gridmap_cli.trajectories import read_trajectory_csv

        trajectory = list(read_trajectory_csv(loaded.trajectory_path))
    stats = scans = None
    with ProgressLine(enabled=not quiet and sys.stderr.isatty()) as progress:
        if logs:
            from gridmap_cli.mapping.replay import replay_scans
            from gridmap_cli.mapping.settings import BuildStats

            stats = BuildStats()
            scans = replay_scans(list(logs), stats=stats, on_progress=progress.update,
                                 **log_settings(**options, log_count=len(logs)))
        else:
            progress.stage(f"writing {target}")
        with output_dir(target.parent):
            summary = write_mcap(target, grids, trajectory=trajectory, scans=scans,
                                 base_frame=options["base_frame"] or DEFAULT_BASE_FRAME,
                                 trajectory_name=str(loaded.trajectory_path))
    report = _report(summary, stats, loaded, trajectory)
    if as_json:
        click.echo(json.dumps(report, indent=2))
    if not quiet:
        for warning in report["warnings"]:
            click.echo(f"gridmap: warning: {warning}", err=True)
        click.echo(_summary_line(report), err=True)


def _target(output: Path) -> Path:
    """The MCAP file to write: ``-o`` with ``.mcap`` added when it lacks it."""
    from gridmap_cli.errors import ParameterError

    text = str(output)
    if text.endswith(("/", "\\")) or output.is_dir():
        raise ParameterError(f"-o {output}: is a folder; give a file, e.g. "
                             f"{output / ('map' + MCAP_SUFFIX)}")
    return output if output.suffix == MCAP_SUFFIX else Path(text + MCAP_SUFFIX)


def _refuse_reading_options_without_log(ctx: click.Context, logs: tuple[Path, ...]) -> None:
    """The reading and pose options say how to read --log: without one they mean nothing."""
    from gridmap_cli.errors import ParameterError

    if logs:
        return
    given = [param for param in ctx.command.params
             if isinstance(param, click.Option) and param.name not in
             ("output", "old_map", "quiet", "as_json", "base_frame")
             and ctx.get_parameter_source(param.name or "") not in
             (ParameterSource.DEFAULT, None)]
    if given:
        raise ParameterError(f"{given[0].opts[-1]} says how to read the logs: it needs --log")


def _load(loaded: LoadedMap, quiet: bool) -> LoadedMap:
    """The loaded map; its notes printed as warnings, but for the ignored yaw (published)."""
    if not quiet:
        yaw_note = f"{loaded.yaml_path}: origin yaw "
        for note in loaded.notes:
            if not note.startswith(yaw_note):
                click.echo(f"gridmap: warning: {note}", err=True)
    return loaded


def _refuse_overwriting_inputs(target: Path, sources: list[Path | None]) -> None:
    """``-o`` over an input (an MCAP log, a file inside a rosbag2 folder) would destroy it."""
    from gridmap_cli.errors import ParameterError

    resolved = target.resolve()
    for source in sources:
        if source is None:
            continue
        path = Path(source).resolve()
        if path == resolved or (path.is_dir() and resolved.parent == path):
            raise ParameterError(f"-o {target}: is an input ({source}); choose another file")


def _report(summary: ExportSummary, stats: BuildStats | None, loaded: LoadedMap,
            trajectory: list[tuple[int, Pose2D]] | None) -> dict[str, Any]:
    """The export as a JSON-ready dict, with the warnings the user should read."""
    from gridmap_cli.maps.mcap_export import MOUNT_TOLERANCE, SCAN_TOPIC

    warnings: list[str] = []
    scans: dict[str, Any] | None = None
    if stats is not None:
        warnings += stats.warnings
        scans = {"read": stats.scans_read, "posed": stats.scans_used,
                 "published": summary.messages.get(SCAN_TOPIC, 0),
                 "skipped_by_reason": dict(sorted(stats.skipped.items())),
                 "uneven_beams": summary.uneven_scans,
                 "moving_mount": summary.moving_mount_scans,
                 "off_trajectory": summary.off_trajectory_scans,
                 "pose_sources": list(stats.pose_sources)}
        if summary.uneven_scans:
            warnings.append(f"{summary.uneven_scans} scans left out: their beams are not "
                            "evenly spaced, as a LaserScan's must be")
        if summary.moving_mount_scans:
            warnings.append(f"{summary.moving_mount_scans} scans have another laser mount than "
                            "their frame's first scan: published in LASER_moving frames")
        if summary.off_trajectory_scans:
            warnings.append(
                f"{summary.off_trajectory_scans} scans are not at the map's trajectory poses "
                f"(within {MOUNT_TOLERANCE:g} m and rad): give export the logs, reading and "
                "pose options the build had (--trajectory, --sensor-offset, --pose-source...)")
    if trajectory is None:
        warnings.append(f"{loaded.yaml_path or loaded.npy_path}: no trajectory file beside "
                        "the map: no /path" + (", /tf from the scans' poses" if scans else ""))
    return {
        "file": str(summary.path),
        "topics": dict(summary.messages),
        "start_ns": summary.start_ns,
        "end_ns": summary.end_ns,
        "map": {"width": loaded.map.width, "height": loaded.map.height,
                "resolution": loaded.map.resolution},
        "laser_frames": list(summary.laser_frames),
        "scans": scans,
        "warnings": warnings,
    }


def _summary_line(report: dict[str, Any]) -> str:
    topics = ", ".join(f"{topic} {count}" for topic, count in report["topics"].items())
    span = (report["end_ns"] - report["start_ns"]) / 1e9
    m = report["map"]
    line = (f"gridmap: {report['file']}: map {m['width']} x {m['height']} cells; messages: "
            f"{topics}; {span:.3f} s of log time")
    scans = report["scans"]
    if scans is not None:
        left_out = scans["read"] - scans["published"]
        reasons = [f"{n} {r.replace('_', ' ')}" for r, n in scans["skipped_by_reason"].items()]
        if scans["uneven_beams"]:
            reasons.append(f"{scans['uneven_beams']} uneven beams")
        line += (f"; {scans['published']} of {scans['read']} scans published"
                 + (f", {left_out} left out ({', '.join(reasons)})" if left_out else ""))
    return line
