"""``gridmap build``: logs in, a map_server/Nav2 map out.

The command chooses where ray casting runs (starting the helper process first, so that it
loads the kernel while the rest is imported), turns its options into the library's typed
settings (:mod:`gridmap_cli.mapping.settings`: reading, sensor model, poses, extents, time
window; they check the values), builds with :func:`~gridmap_cli.mapping.pipeline.build_map`
(or in parts, :mod:`gridmap_cli.cli.parallel_options`), writes with
:meth:`~gridmap_cli.mapping.pipeline.BuildResult.write` (the image options go there) and
prints the summary.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

import click

from gridmap_cli.cli.options import (
    POSE_SOURCE_CHOICE,
    FloatPairType,
    PoseType,
    SizeType,
    format_option,
    json_option,
    mode_option,
    non_negative_float,
    option_group,
    output_prefix_option,
    positive_float,
    quiet_option,
    resolution_value,
    saver_threshold_options,
    scan_topic_option,
)
from gridmap_cli.cli.parallel_options import Parallel, parallel_options, run_build

if TYPE_CHECKING:
    from gridmap_cli.core.records import Pose2D
    from gridmap_cli.mapping.kernel_process import KernelProcess
    from gridmap_cli.slam import CorrectionSettings


def _scan_topics(ctx: click.Context, param: click.Parameter,
                 values: tuple[str, ...]) -> tuple[tuple[str, float | None], ...]:
    """Callback: ``--scan-topic TOPIC[=ACCURACY]`` values as ``(topic, accuracy)`` pairs."""
    pairs = []
    for value in values:
        topic, sep, acc = value.partition("=")
        if not topic:
            raise click.BadParameter(f"{value!r}: empty topic name")
        try:
            pairs.append((topic, float(acc) if sep else None))
        except ValueError:
            raise click.BadParameter(f"{value!r}: accuracy {acc!r} is not a number") from None
    return tuple(pairs)


_model_options = option_group(
    click.option("--hit", "p_hit", default=0.7,
                 help="Probability one hit gives an unknown cell (OctoMap's 0.7), in "
                      "(0.5, 1)."),
    click.option("--miss", "p_miss", default=0.4,
                 help="Probability one miss gives an unknown cell (OctoMap's 0.4), in "
                      "(0, 0.5)."),
    click.option("--accuracy", type=float, default=None,
                 help="Use the seed module's symmetric Bayes rule instead of "
                      "--hit/--miss: a hit multiplies the odds by a/(1-a), a miss divides "
                      "them; a in (0.5, 1)."),
    click.option("--clamp", type=FloatPairType("PMIN,PMAX"), default="0.12,0.97",
                 help="Clamp cell probabilities to [PMIN, PMAX] so no cell ever locks "
                      "(OctoMap)."),
    click.option("--min-range", type=float, default=None, callback=non_negative_float,
                 help="Drop readings below this range (m); default: the log's range_min."),
    click.option("--max-range", type=float, default=None, callback=positive_float,
                 help="Readings at or beyond this range (m) are no-returns; default: the "
                      "log's range_max."),
    click.option("--clear-no-return", type=float, default=None, callback=positive_float,
                 metavar="METRES",
                 help="Clear free space along no-return beams (+inf, >= max range) up to "
                      "this distance. Off by default: dark and glass surfaces return "
                      "nothing, and clearing through them wipes walls."),
)
"""The sensor model: --hit/--miss or --accuracy, --clamp, the range limits."""


_map_options = option_group(
    click.option("--size", type=SizeType(), default=None,
                 help="Fixed map size in cells (needs --origin); default: fitted to the "
                      "data."),
    click.option("--origin", type=FloatPairType("X,Y"), default=None,
                 help="World position (m) of the lower-left corner of a fixed-size map."),
    click.option("--margin", default=5, type=click.IntRange(min=0),
                 help="Unknown cells kept around the observed area of a fitted map."),
    mode_option,
    saver_threshold_options,
)
"""Extents and the image: --size/--origin, --margin, --mode, the saver's thresholds."""


_reading_options = option_group(
    click.option("--angle-unit", type=click.Choice(["rad", "deg"]), default="rad",
                 help="Angle unit of CSV and JSON logs (theta and bearings)."),
    click.option("--range-unit", type=click.Choice(["m", "mm"]), default="m",
                 help="Range unit of CSV and JSON logs (distances)."),
    scan_topic_option(
        metavar="TOPIC[=ACCURACY]", callback=_scan_topics,
        help="Scan topic to use (repeat to fuse several, each with its own accuracy).",
    ),
    click.option("--carmen-angles", type=click.Choice(["carmen", "ros"]), default="carmen",
                 help="Beam angles of CARMEN FLASER lines: CARMEN's own (-90 deg, 1 or "
                      "0.5 deg steps) or the bag converters' (-90..+90 inclusive)."),
    click.option("--skip-bad", is_flag=True,
                 help="Skip malformed records (counted in the summary) instead of "
                      "stopping."),
)
"""How to read the logs: units of text logs, scan topics, CARMEN angles, bad records."""


_pose_options = option_group(
    click.option("--sensor-offset", type=PoseType(), default=None,
                 help="Mount of the laser on the robot, X,Y,YAW, for logs whose poses are "
                      "the robot's (CSV, JSON, odometry without TF)."),
    click.option("--odom-topic", default=None,
                 help="Odometry or pose topic to take poses from."),
    click.option("--pose-source", type=POSE_SOURCE_CHOICE, default="auto",
                 help="Where scan poses come from; auto: inline poses, else TF, else "
                      "odometry."),
    click.option("--fixed-frame", default=None,
                 help="TF frame the map is built in (default: map if present, else odom, "
                      "else the root of a scanner's all-static tree); implies "
                      "--pose-source tf."),
    click.option("--base-frame", default=None,
                 help="TF frame of the robot base, the frame the trajectory records "
                      "(default: the top of the scan frame's static mounts, e.g. "
                      "base_link)."),
    click.option("--start", "start_s", type=float, default=None, metavar="SECONDS",
                 help="Use scans from this many seconds after each log's first scan."),
    click.option("--end", "end_s", type=float, default=None, metavar="SECONDS",
                 help="Use scans up to this many seconds after each log's first scan."),
    click.option("--trajectory", type=click.Path(path_type=Path, dir_okay=False),
                 multiple=True, metavar="FILE",
                 help="Trajectory file replacing the logs' poses (TUM, or a build's "
                      "PREFIX.trajectory.csv): once for all logs (one run; its stamps "
                      "must not go back), or once per log, in the order of the logs "
                      "(robots recorded at the same time: a corrected build's "
                      "PREFIX.<log stem>.trajectory.csv files)."),
    click.option("--pose", "fixed_pose", type=PoseType(), default=None,
                 help="One fixed pose for every scan (a scanner on a tripod)."),
    click.option("--max-gap", default=0.5, type=float,
                 help="Skip scans whose pose would be interpolated across a gap longer "
                      "than this (s)."),
)
"""Where the poses come from, and the time window of scans to use."""

_correct_option = click.option(
    "--correct", is_flag=True,
    help="Correct the log's poses first (scan matching, loop closure, pose-graph "
         "optimisation; needs gridmap-cli[correct]), then build the map at the corrected "
         "poses. Also writes PREFIX.trajectory.tum and PREFIX.loops.csv; a scan-only log "
         "is posed by scan matching alone. Several logs: each is a chain of its own, "
         "joined into the first log's frame by loop closures where they overlap (a log "
         "that cannot be joined keeps its own poses, with a warning); each log's "
         "trajectory in PREFIX.<log stem>.trajectory.csv/.tum. Not with --trajectory, "
         "--pose or --workers/--scheduler: rebuild from the trajectories for those (one "
         "--trajectory PREFIX.<log stem>.trajectory.csv per log).")
"""--correct: pose correction before the map (build only; export replays the log's poses)."""


@click.command(context_settings={"show_default": True})
@click.argument("logs", nargs=-1, required=True, type=click.Path(path_type=Path))
@output_prefix_option(
    help="Output prefix: writes PREFIX.pgm, .png, .yaml, .npy, .logodds.npz and "
         ".trajectory.csv; a missing folder is made. Existing files are replaced only when "
         "the whole build succeeds (each is written to a temporary file, then renamed); a "
         "failed or interrupted build leaves them untouched.")
@format_option
@click.option("-r", "--resolution", default=0.05, callback=resolution_value,
              help="Metres per cell.")
@_model_options
@_map_options
@_reading_options
@_pose_options
@_correct_option
@quiet_option
@json_option(help="Print the summary as JSON on stdout.")
@parallel_options
def build(
    logs: tuple[Path, ...], prefix: Path, format_name: str | None, resolution: float,
    # the sensor model
    p_hit: float, p_miss: float, accuracy: float | None, clamp: tuple[float, float],
    min_range: float | None, max_range: float | None, clear_no_return: float | None,
    # extents and the image
    size: tuple[int, int] | None, origin: tuple[float, float] | None, margin: int,
    mode: str, occupied_thresh: float, free_thresh: float,
    # reading
    angle_unit: str, range_unit: str, scan_topics: tuple[tuple[str, float | None], ...],
    carmen_angles: str, skip_bad: bool,
    # poses and the time window
    sensor_offset: Pose2D | None, odom_topic: str | None, pose_source: str,
    fixed_frame: str | None, base_frame: str | None, start_s: float | None,
    end_s: float | None, trajectory: tuple[Path, ...], fixed_pose: Pose2D | None,
    max_gap: float, correct: bool, quiet: bool, as_json: bool, parallel: Parallel,
) -> None:
    """Build an occupancy-grid map from one or more laser-scan logs.

    Reads CSV, JSON/JSON Lines, MCAP, ROS 1 bags, ROS 2 bags (directory, .db3) and
    CARMEN logs; several logs go into one map (a folder is a log only when it is a rosbag2
    bag; pass a folder of logs with a shell glob, logs/*.bag). Writes PREFIX.pgm/.png/.yaml
    (loaded by ROS map_server and Nav2 as they are), PREFIX.npy (int8 grid, row 0 =
    lowest y) and the trajectory used. Logs of 1 MiB and more are ray-cast in a helper process on
    another core (GRIDMAP_KERNEL=thread keeps it in this one; the map is the same).

    \b
    Examples:
      gridmap build sample_logs/building.csv -o /tmp/demo
      gridmap build sample_logs/building.bag --scan-topic /scan -r 0.05 -o maps/floor1
      gridmap build sample_logs/building.mcap --trajectory floor.trajectory.csv -o clean
      gridmap build sample_logs/building.bag --start 2 --end 8 -r 0.1 -o part
      gridmap build sample_logs/building.mcap sample_logs/building.bag --workers 2 -o /tmp/two
      gridmap build sample_logs/building.bag --correct -o /tmp/corrected
      gridmap build sample_logs/building.bag sample_logs/building.mcap --correct -o /tmp/j
      gridmap build sample_logs/building.bag sample_logs/building.csv -o /tmp/both --trajectory floor.trajectory.csv --trajectory /tmp/demo.trajectory.csv
    """  # noqa: E501 (examples run as written, one a line)
    settings = _correction(correct, parallel)
    kernel = _kernel(logs, parallel)  # first: a helper loads the kernel during the imports
    try:
        from gridmap_cli.cli.progress import ProgressLine
        from gridmap_cli.mapping.pipeline import build_map
        from gridmap_cli.mapping.settings import Extents, ModelSettings
        from gridmap_cli.maps.outputs import output_prefix

        reading = log_settings(
            format_name=format_name, angle_unit=angle_unit, range_unit=range_unit,
            scan_topics=scan_topics, carmen_angles=carmen_angles, skip_bad=skip_bad,
            sensor_offset=sensor_offset, odom_topic=odom_topic, pose_source=pose_source,
            fixed_frame=fixed_frame, base_frame=base_frame, start_s=start_s, end_s=end_s,
            trajectory=trajectory, fixed_pose=fixed_pose, max_gap=max_gap,
            log_count=len(logs),
        )
        model = ModelSettings(
            accuracy=accuracy, hit=p_hit, miss=p_miss, clamp=clamp,
            topic_accuracy={topic: acc for topic, acc in scan_topics if acc is not None},
            min_range=min_range, max_range=max_range, clear_no_return=clear_no_return,
        )
        extents = Extents(size=size, origin=origin, margin_cells=margin)
        with ProgressLine(enabled=not quiet and sys.stderr.isatty()) as progress:
            more = {"correct": settings} if settings is not None else {}
            result = run_build(build_map, list(logs), parallel, progress, kernel=kernel,
                               resolution=resolution, model=model, extents=extents, **reading,
                               **more)
            progress.stage(f"writing {output_prefix(prefix)}.* "
                           f"({result.map.width} x {result.map.height} cells)")
            written = result.write(prefix, mode=mode, occupied_thresh=occupied_thresh,
                                   free_thresh=free_thresh)
    finally:
        if not isinstance(kernel, str):
            kernel.close()  # the build closed it already unless it failed before using it
    if as_json:
        from gridmap_cli.json_numbers import dumps

        click.echo(dumps(result.summary(written), indent=2))
    if not quiet:
        for warning in result.stats.warnings:
            click.echo(f"gridmap: warning: {warning}", err=True)
        click.echo(result.summary_line(output_prefix(prefix)), err=True)


def _correction(correct: bool, parallel: Parallel) -> CorrectionSettings | None:
    """The correction's settings for ``--correct`` (None without it), checked before reading.

    Raises:
        click.UsageError: with --workers/--scheduler (the correction is one serial pass;
            rebuild in parts from its trajectory).
        ParameterError: GTSAM is not installed (the message says how to install it).
    """
    if not correct:
        return None
    if parallel.wanted:
        raise click.UsageError(
            "--correct runs serially and does not go with --workers/--scheduler/"
            "--keep-evidence; correct first, then rebuild in parts with --trajectory "
            "PREFIX.trajectory.csv")
    from gridmap_cli.slam import CorrectionSettings
    from gridmap_cli.slam.graph import require_gtsam

    require_gtsam()
    return CorrectionSettings()


def _kernel(logs: tuple[Path, ...], parallel: Parallel) -> str | KernelProcess:
    """Where the serial build ray-casts, chosen once: a helper, or ``thread``.

    The helper is the one the ``gridmap`` script started before the options were parsed
    (:func:`~gridmap_cli.mapping.kernel_process.start_early`), else one started now; an
    early helper this build does not want is killed here. A build in parts chooses for its
    parts itself (``auto``).
    """
    from gridmap_cli.mapping import kernel_process

    kernel = "auto" if parallel.wanted else kernel_process.choose_kernel("auto", logs)
    if kernel == "process":  # the one the script started before parsing, else a new one
        return kernel_process.take_early() or kernel_process.start_helper() or "thread"
    kernel_process.discard_early()
    return kernel


def log_settings(
    *, format_name: str | None, angle_unit: str, range_unit: str,
    scan_topics: tuple[tuple[str, float | None], ...], carmen_angles: str, skip_bad: bool,
    sensor_offset: Pose2D | None, odom_topic: str | None, pose_source: str,
    fixed_frame: str | None, base_frame: str | None, start_s: float | None,
    end_s: float | None, trajectory: tuple[Path, ...], fixed_pose: Pose2D | None,
    max_gap: float, log_count: int,
) -> dict[str, Any]:
    """How to read the logs and pose their scans: the reading and pose options as settings.

    ``build_map``'s ``format_name``, ``read_options``, ``poses`` and ``window``; ``export``
    reads its logs with the same options. The settings check the values. ``--trajectory``
    given once is one file for all ``log_count`` logs, given several times one per log.

    Raises:
        ParameterError: a bad value, or several ``--trajectory`` not one per log.
    """
    from gridmap_cli.mapping.settings import PoseSettings, TimeWindow
    from gridmap_cli.readers.base import ReadOptions

    poses = PoseSettings(
        source=pose_source, fixed_frame=fixed_frame, base_frame=base_frame,
        trajectory=trajectory[0] if len(trajectory) == 1 else None,
        trajectories=trajectory if len(trajectory) > 1 else (), fixed_pose=fixed_pose,
        sensor_offset=sensor_offset, max_gap_s=max_gap, odom_topic=odom_topic,
    )
    poses.check_log_count(log_count)
    return {
        "format_name": format_name,
        "read_options": ReadOptions(
            angle_unit=angle_unit, range_unit=range_unit,
            scan_topics=tuple(topic for topic, _accuracy in scan_topics),
            carmen_angles=carmen_angles, skip_bad=skip_bad,
        ),
        "poses": poses,
        "window": TimeWindow.from_seconds(start_s, end_s, relative=True),
    }
