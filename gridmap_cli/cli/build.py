"""``gridmap build``: logs in, a map_server/Nav2 map out."""

from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path

import click

from gridmap_cli.cli.options import (
    FORMAT_NAMES,
    FloatPairType,
    PoseType,
    SizeType,
    non_negative_float,
    positive_float,
    probability_open,
)
from gridmap_cli.cli.parallel_options import Parallel, parallel_options, run_build

POSE_SOURCES = ["auto", "inline", "tf", "odom", "trajectory", "fixed"]


def _parse_scan_topics(values: tuple[str, ...]) -> tuple[tuple[str, ...], dict[str, float]]:
    """Split ``--scan-topic TOPIC[=ACCURACY]`` values into topics and per-topic accuracies."""
    topics: list[str] = []
    accuracy: dict[str, float] = {}
    for value in values:
        topic, sep, acc = value.partition("=")
        if not topic:
            raise click.BadParameter(f"{value!r}: empty topic name", param_hint="--scan-topic")
        topics.append(topic)
        if sep:
            try:
                accuracy[topic] = float(acc)
            except ValueError:
                raise click.BadParameter(
                    f"{value!r}: accuracy {acc!r} is not a number", param_hint="--scan-topic"
                ) from None
    return tuple(topics), accuracy


_SOURCE_OPTIONS = {
    "fixed": "--pose", "trajectory": "--trajectory", "tf": "--fixed-frame", "odom": "--odom-topic",
}


def _pose_source_from_options(source: str, **given: bool) -> str:
    """The pose source the options imply; options that contradict each other are refused.

    ``--pose`` means ``fixed``, ``--trajectory`` ``trajectory``, ``--fixed-frame`` ``tf``
    and ``--odom-topic`` ``odom``: an explicit choice is then an error when it cannot be
    met, not a silent fall-back to another source.
    """
    implied = {
        name for name, flag in (("fixed", "fixed_pose"), ("trajectory", "trajectory"),
                                ("tf", "fixed_frame"), ("odom", "odom_topic"))
        if given[flag]
    }
    if len(implied) > 1:
        shown = " and ".join(sorted(_SOURCE_OPTIONS[name] for name in implied))
        raise click.UsageError(f"{shown} choose different pose sources; give one")
    if not implied:
        return source
    (wanted,) = implied
    if source not in ("auto", wanted):
        raise click.UsageError(
            f"{_SOURCE_OPTIONS[wanted]} does not go with --pose-source {source}"
        )
    return wanted


@click.command(context_settings={"show_default": True})
@click.argument("logs", nargs=-1, required=True, type=click.Path(path_type=Path))
@click.option("-o", "--output", "prefix", default="map", type=click.Path(path_type=Path),
              help="Output prefix: writes PREFIX.pgm, .png, .yaml, .npy, .logodds.npz and "
                   ".trajectory.csv. Existing files are replaced only when the whole build "
                   "succeeds (each is written to a temporary file, then renamed); a failed or "
                   "interrupted build leaves them untouched.")
@click.option("--format", "format_name", type=click.Choice(FORMAT_NAMES), default=None,
              help="Log format; detected from the file (magic bytes, suffix) when omitted.")
@click.option("-r", "--resolution", default=0.05, callback=positive_float,
              help="Metres per cell.")
@click.option("--hit", "p_hit", default=0.7,
              help="Probability one hit gives an unknown cell (OctoMap's 0.7), in (0.5, 1).")
@click.option("--miss", "p_miss", default=0.4,
              help="Probability one miss gives an unknown cell (OctoMap's 0.4), in (0, 0.5).")
@click.option("--accuracy", type=float, default=None,
              help="Use the original module's symmetric Bayes rule instead of --hit/--miss: "
                   "a hit multiplies the odds by a/(1-a), a miss divides them; a in (0.5, 1).")
@click.option("--clamp", type=FloatPairType("PMIN,PMAX"), default="0.12,0.97",
              help="Clamp cell probabilities to [PMIN, PMAX] so no cell ever locks (OctoMap).")
@click.option("--min-range", type=float, default=None, callback=non_negative_float,
              help="Drop readings below this range (m); default: the log's range_min.")
@click.option("--max-range", type=float, default=None, callback=positive_float,
              help="Readings at or beyond this range (m) are no-returns; default: the log's "
                   "range_max.")
@click.option("--clear-no-return", type=float, default=None, callback=positive_float,
              metavar="METRES",
              help="Clear free space along no-return beams (+inf, >= max range) up to this "
                   "distance. Off by default: dark and glass surfaces return nothing, and "
                   "clearing through them wipes walls.")
@click.option("--size", type=SizeType(), default=None,
              help="Fixed map size in cells (needs --origin); default: fitted to the data.")
@click.option("--origin", type=FloatPairType("X,Y"), default=None,
              help="World position (m) of the lower-left corner of a fixed-size map.")
@click.option("--margin", default=5, type=click.IntRange(min=0),
              help="Unknown cells kept around the observed area of a fitted map.")
@click.option("--mode", type=click.Choice(["trinary", "scale", "raw"]), default="trinary",
              help="Image mode, as Nav2's map_saver writes it.")
@click.option("--occupied-thresh", default=0.65, callback=probability_open,
              help="Saver threshold: probability at or above which a cell is drawn occupied.")
@click.option("--free-thresh", default=0.25, callback=probability_open,
              help="Saver threshold: probability at or below which a cell is drawn free.")
@click.option("--angle-unit", type=click.Choice(["rad", "deg"]), default="rad",
              help="Angle unit of CSV and JSON logs (theta and bearings).")
@click.option("--range-unit", type=click.Choice(["m", "mm"]), default="m",
              help="Range unit of CSV and JSON logs (distances).")
@click.option("--sensor-offset", type=PoseType(), default=None,
              help="Mount of the laser on the robot, X,Y,YAW, for logs whose poses are the "
                   "robot's (CSV, JSON, odometry without TF).")
@click.option("--scan-topic", "scan_topics", multiple=True, metavar="TOPIC[=ACCURACY]",
              help="Scan topic to use (repeat to fuse several, each with its own accuracy).")
@click.option("--odom-topic", default=None, help="Odometry or pose topic to take poses from.")
@click.option("--pose-source", type=click.Choice(POSE_SOURCES), default="auto",
              help="Where scan poses come from; auto: inline poses, else TF, else odometry.")
@click.option("--fixed-frame", default=None,
              help="TF frame the map is built in (default: map if present, else odom); "
                   "implies --pose-source tf.")
@click.option("--base-frame", default=None,
              help="TF frame of the robot base, the frame the trajectory records (default: the "
                   "top of the scan frame's static mounts, e.g. base_link).")
@click.option("--start", "start_s", type=float, default=None, metavar="SECONDS",
              help="Use scans from this many seconds after each log's first scan.")
@click.option("--end", "end_s", type=float, default=None, metavar="SECONDS",
              help="Use scans up to this many seconds after each log's first scan.")
@click.option("--trajectory", type=click.Path(path_type=Path, dir_okay=False), default=None,
              help="Trajectory file replacing the log's poses (TUM, or a build's "
                   "PREFIX.trajectory.csv).")
@click.option("--pose", "fixed_pose", type=PoseType(), default=None,
              help="One fixed pose for every scan (a scanner on a tripod).")
@click.option("--max-gap", default=0.5, callback=positive_float,
              help="Skip scans whose pose would be interpolated across a gap longer than "
                   "this (s).")
@click.option("--carmen-angles", type=click.Choice(["carmen", "ros"]), default="carmen",
              help="Beam angles of CARMEN FLASER lines: CARMEN's own (-90 deg, 1 or 0.5 deg "
                   "steps) or the bag converters' (-90..+90 inclusive).")
@click.option("--skip-bad", is_flag=True,
              help="Skip malformed records (counted in the summary) instead of stopping.")
@click.option("-q", "--quiet", is_flag=True, help="No progress and no summary on stderr.")
@click.option("--json", "as_json", is_flag=True, help="Print the summary as JSON on stdout.")
@parallel_options
def build(logs: tuple[Path, ...], prefix: Path, format_name: str | None, resolution: float,
          p_hit: float, p_miss: float, accuracy: float | None, clamp: tuple[float, float],
          min_range: float | None, max_range: float | None, clear_no_return: float | None,
          size: tuple[int, int] | None, origin: tuple[float, float] | None, margin: int,
          mode: str, occupied_thresh: float, free_thresh: float, angle_unit: str,
          range_unit: str, sensor_offset: object, scan_topics: tuple[str, ...],
          odom_topic: str | None, pose_source: str, fixed_frame: str | None,
          base_frame: str | None, start_s: float | None, end_s: float | None,
          trajectory: Path | None, fixed_pose: object, max_gap: float, carmen_angles: str,
          skip_bad: bool, quiet: bool, as_json: bool, parallel: Parallel) -> None:
    """Build an occupancy-grid map from one or more laser-scan logs.

    Reads CSV, JSON/JSON Lines, MCAP, ROS 1 bags, ROS 2 bags (directory, .db3) and
    CARMEN logs; several logs go into one map. Writes PREFIX.pgm/.png/.yaml (loaded by
    ROS map_server and Nav2 as they are), PREFIX.npy (int8 grid, row 0 = lowest y) and
    the trajectory used. Logs of 1 MiB and more are ray-cast in a helper process on
    another core (GRIDMAP_KERNEL=thread keeps it in this one; the map is the same).

    \b
    Examples:
      gridmap build sample_logs/building.csv -o /tmp/demo
      gridmap build robot.bag --scan-topic /scan -r 0.05 -o maps/floor1
      gridmap build run.mcap --trajectory slam_poses.tum -o clean
      gridmap build sample_logs/building.mcap sample_logs/building.bag --workers 2 -o /tmp/two
    """
    if free_thresh >= occupied_thresh:
        raise click.BadParameter(
            f"--free-thresh {free_thresh} must be below --occupied-thresh {occupied_thresh}",
            param_hint="--free-thresh",
        )
    if (size is None) != (origin is None):
        raise click.UsageError("--size and --origin go together (a fixed map needs both)")
    if min_range is not None and max_range is not None and min_range >= max_range:
        raise click.BadParameter(
            f"--min-range {min_range} must be below --max-range {max_range}",
            param_hint="--min-range",
        )
    if prefix.is_dir():
        raise click.BadParameter(
            f"{str(prefix)!r} is a folder; give a file prefix, e.g. {str(prefix / 'map')!r}",
            param_hint="-o/--output",
        )
    from gridmap_cli.build import kernel_process

    if not parallel.wanted and kernel_process.choose_kernel("auto", logs) == "process":
        # The helper loads numba and the kernel while the imports below run.
        kernel_process.prestart()
    from gridmap_cli.atomic import check_output_dir
    from gridmap_cli.build.pipeline import (
        Extents,
        ModelSettings,
        PoseSettings,
        TimeWindow,
        build_map,
    )
    from gridmap_cli.maps.outputs import output_prefix, write_map
    from gridmap_cli.readers.base import ReadOptions

    # Fail before a long build, not after it, when the output folder is wrong.
    check_output_dir(output_prefix(prefix).parent)
    pose_source = _pose_source_from_options(
        pose_source, fixed_pose=fixed_pose is not None, trajectory=trajectory is not None,
        fixed_frame=fixed_frame is not None, odom_topic=odom_topic is not None,
    )
    topics, topic_accuracy = _parse_scan_topics(scan_topics)

    read_options = ReadOptions(
        angle_unit=angle_unit, range_unit=range_unit, scan_topics=topics,
        odom_topic=odom_topic, pose_source=pose_source, carmen_angles=carmen_angles,
        skip_bad=skip_bad,
    )
    model = ModelSettings(
        accuracy=accuracy, hit=p_hit, miss=p_miss, topic_accuracy=topic_accuracy, clamp=clamp,
        min_range=min_range, max_range=max_range, clear_no_return=clear_no_return,
    )
    poses = PoseSettings(
        source=pose_source, fixed_frame=fixed_frame, base_frame=base_frame,
        trajectory=trajectory,
        fixed_pose=fixed_pose, sensor_offset=sensor_offset, max_gap_s=max_gap,  # type: ignore[arg-type]
    )
    extents = Extents(size=size, origin=origin, margin_cells=margin)
    for name, value in (("--start", start_s), ("--end", end_s)):
        if value is not None and not (math.isfinite(value) and value >= 0):
            raise click.BadParameter(f"must be a number of seconds >= 0, not {value}",
                                     param_hint=name)
    if start_s is not None and end_s is not None and start_s >= end_s:
        raise click.BadParameter(f"--start {start_s} must be before --end {end_s}",
                                 param_hint="--start")
    window = TimeWindow(
        start_ns=None if start_s is None else round(start_s * 1e9),
        end_ns=None if end_s is None else round(end_s * 1e9),
        relative=True,
    )
    progress = _Progress(enabled=not quiet and sys.stderr.isatty())
    try:
        result = run_build(
            build_map, list(logs), parallel, quiet, format_name=format_name,
            read_options=read_options, resolution=resolution, model=model, poses=poses,
            extents=extents, window=window, on_progress=progress,
        )
    finally:
        progress.close()
    written = write_map(
        result.map, prefix, mode=mode, occupied_thresh=occupied_thresh,
        free_thresh=free_thresh, trajectory=result.trajectory,
        evidence=getattr(result, "evidence", None),
    )
    if as_json:
        click.echo(json.dumps(result.summary(written), indent=2))
    if not quiet:
        for warning in result.stats.warnings:
            click.echo(f"gridmap: warning: {warning}", err=True)
        click.echo(result.summary_line(output_prefix(prefix)), err=True)


class _Progress:
    """A one-line progress display on stderr (only when stderr is a terminal)."""

    def __init__(self, enabled: bool) -> None:
        self.enabled = enabled
        self.start = time.monotonic()
        self.last = 0.0
        self.shown = False

    def __call__(self, stats: object) -> None:
        """Redraw at most 10 times a second."""
        if not self.enabled:
            return
        now = time.monotonic()
        if now - self.last < 0.1:
            return
        self.last = now
        self.shown = True
        used = getattr(stats, "scans_used", 0)
        read = getattr(stats, "scans_read", 0)
        click.echo(f"\r  scans {used}/{read}  {now - self.start:5.1f} s", err=True, nl=False)

    def close(self) -> None:
        """Clear the progress line."""
        if self.shown:
            click.echo("\r\033[K", err=True, nl=False)

