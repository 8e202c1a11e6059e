"""Option types, callbacks and option decorators shared by the commands.

Choice lists come from where the choices live (the reader registry, the build settings,
the map modes) and are read only when click needs them (help, parsing), so that
``import gridmap_cli.cli.main`` stays free of numpy. Single values are checked in
callbacks here; checks that join several options live in the library's settings.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

import click

if TYPE_CHECKING:
    from gridmap_cli.core.records import Pose2D

F = TypeVar("F", bound=Callable[..., Any])


class LazyChoice(click.Choice):
    """A :class:`click.Choice` whose choices are computed on first use."""

    def __init__(self, choices: Callable[[], Iterable[str]]) -> None:
        self._load = choices
        self._choices: tuple[str, ...] | None = None
        self.case_sensitive = True

    @property
    def choices(self) -> tuple[str, ...]:
        """The choices, from their home module (imported on first use)."""
        if self._choices is None:
            self._choices = tuple(self._load())
        return self._choices

    @choices.setter
    def choices(self, choices: Iterable[str]) -> None:
        self._choices = tuple(choices)


def _format_names() -> Iterable[str]:
    from gridmap_cli.readers.registry import FORMATS

    return FORMATS


def _map_modes() -> Iterable[str]:
    from gridmap_cli.maps.raster import MODES

    return MODES


def _pose_sources() -> Iterable[str]:
    from gridmap_cli.mapping.settings import POSE_SOURCE_CHOICES

    return POSE_SOURCE_CHOICES


FORMAT_CHOICE = LazyChoice(_format_names)
"""Log formats (``--format``), from the reader registry."""
MODE_CHOICE = LazyChoice(_map_modes)
"""Map image modes (``--mode``), from :mod:`gridmap_cli.maps.raster`."""
POSE_SOURCE_CHOICE = LazyChoice(_pose_sources)
"""Pose sources (``--pose-source``): ``auto`` and the pose resolver's sources."""


def parse_angle(text: str) -> float:
    """Parse an angle in radians, or in degrees with a ``deg`` suffix (``"90deg"``)."""
    text = text.strip().lower()
    if text.endswith("deg"):
        return math.radians(float(text[:-3]))
    if text.endswith("rad"):
        text = text[:-3]
    return float(text)


class PoseType(click.ParamType):
    """``X,Y,YAW``: metres, metres, radians (or degrees with a ``deg`` suffix: ``0.2,0,90deg``)."""

    name = "X,Y,YAW"

    def convert(
        self, value: Any, param: click.Parameter | None, ctx: click.Context | None
    ) -> Pose2D:
        """Turn ``"x,y,yaw"`` into a :class:`Pose2D`; a malformed value is a usage error."""
        # Imported here: the records module pulls in numpy, which ``gridmap --help`` and
        # the other commands' start-up do not need.
        from gridmap_cli.core.records import Pose2D

        if isinstance(value, Pose2D):
            return value
        parts = str(value).split(",")
        try:
            if len(parts) != 3:
                raise ValueError
            pose = Pose2D(float(parts[0]), float(parts[1]), parse_angle(parts[2]))
        except ValueError:
            self.fail(f"{value!r} is not X,Y,YAW (e.g. 0.2,0,90deg)", param, ctx)
        if not all(math.isfinite(v) for v in (pose.x, pose.y, pose.yaw)):
            self.fail(f"{value!r} has a non-finite number", param, ctx)
        return pose


class FloatPairType(click.ParamType):
    """``A,B``: two floats (an origin ``X,Y`` in metres, a clamp ``MIN,MAX``)."""

    def __init__(self, name: str = "A,B") -> None:
        self.name = name

    def convert(
        self, value: Any, param: click.Parameter | None, ctx: click.Context | None
    ) -> tuple[float, float]:
        """Turn ``"a,b"`` into a tuple of two finite floats."""
        if isinstance(value, tuple):
            return value
        try:
            first, second = (float(part) for part in str(value).split(","))
        except ValueError:
            self.fail(f"{value!r} is not {self.name}", param, ctx)
        if not (math.isfinite(first) and math.isfinite(second)):
            self.fail(f"{value!r} has a non-finite number", param, ctx)
        return (first, second)


class SizeType(click.ParamType):
    """``WxH``: a map size in cells (``800x600``)."""

    name = "WxH"

    def convert(
        self, value: Any, param: click.Parameter | None, ctx: click.Context | None
    ) -> tuple[int, int]:
        """Turn ``"WxH"`` into a tuple of two positive ints."""
        if isinstance(value, tuple):
            return value
        try:
            width, height = (int(part) for part in str(value).lower().split("x"))
        except ValueError:
            self.fail(f"{value!r} is not WxH in cells (e.g. 800x600)", param, ctx)
        if width <= 0 or height <= 0:
            self.fail(f"{value!r}: width and height must be positive", param, ctx)
        return (width, height)


# -- callbacks -------------------------------------------------------------------------


def positive_float(ctx: click.Context, param: click.Parameter, value: float | None) -> float | None:
    """Callback: the value, if given, must be a finite number > 0."""
    if value is not None and not (math.isfinite(value) and value > 0):
        raise click.BadParameter(f"must be a number > 0, not {value}")
    return value


def resolution_value(
    ctx: click.Context, param: click.Parameter, value: float | None
) -> float | None:
    """Callback of ``-r/--resolution``: the one resolution check of the grid and the build.

    (:func:`gridmap_cli.core.geometry.check_resolution`, imported here so that ``--help``
    never loads numpy.)
    """
    if value is None:
        return value
    from gridmap_cli.core.geometry import check_resolution
    from gridmap_cli.errors import ParameterError

    try:
        return check_resolution(value)
    except ParameterError as err:
        raise click.BadParameter(str(err)) from None


def non_negative_float(
    ctx: click.Context, param: click.Parameter, value: float | None
) -> float | None:
    """Callback: the value, if given, must be a finite number >= 0."""
    if value is not None and not (math.isfinite(value) and value >= 0):
        raise click.BadParameter(f"must be a number >= 0, not {value}")
    return value


def _threshold(ctx: click.Context, param: click.Parameter, value: float | None) -> float | None:
    """Callback of ``--occupied-thresh``/``--free-thresh``: in [0, 1], free below occupied.

    Whichever of the two click processes second checks the pair with the map writer's own
    rule (:func:`gridmap_cli.maps.raster.validate_thresholds`).
    """
    if value is None:
        return value
    if not (0.0 <= value <= 1.0):
        raise click.BadParameter(f"must lie in [0, 1], not {value}")
    other = "free_thresh" if param.name == "occupied_thresh" else "occupied_thresh"
    if ctx.params.get(other) is not None:
        from gridmap_cli.errors import ParameterError
        from gridmap_cli.maps.raster import validate_thresholds

        pair = {param.name: value, other: ctx.params[other]}
        try:
            validate_thresholds(pair["occupied_thresh"], pair["free_thresh"])
        except ParameterError as err:
            raise click.BadParameter(
                str(err), param_hint="--occupied-thresh/--free-thresh"
            ) from None
    return value


# -- option decorators -----------------------------------------------------------------


def option_group(*options: Callable[[F], F]) -> Callable[[F], F]:
    """One decorator for several options, listed in the order ``--help`` shows them."""

    def decorate(f: F) -> F:
        for option in reversed(options):
            f = option(f)
        return f

    return decorate


def format_option(f: F) -> F:
    """``--format NAME``: force the log format (detected when omitted)."""
    return click.option(
        "--format", "format_name", type=FORMAT_CHOICE, default=None,
        help="Log format; detected from the file (magic bytes, suffix) when omitted.",
    )(f)


def json_option(help: str = "Print the result as JSON on stdout.") -> Callable[[F], F]:
    """``--json``: machine-readable output on stdout (parameter ``as_json``)."""
    return click.option("--json", "as_json", is_flag=True, help=help)


def quiet_option(f: F) -> F:
    """``-q/--quiet``: no progress and no summary on stderr."""
    return click.option("-q", "--quiet", is_flag=True,
                        help="No progress and no summary on stderr.")(f)


def scan_topic_option(help: str = "Scan topic to use (repeat for several).",
                      metavar: str = "TOPIC", callback: Callable[..., Any] | None = None,
                      ) -> Callable[[F], F]:
    """``--scan-topic TOPIC`` (repeatable; parameter ``scan_topics``)."""
    return click.option("--scan-topic", "scan_topics", multiple=True, metavar=metavar,
                        callback=callback, help=help)


def mode_option(f: F) -> F:
    """``--mode``: the map image mode, as Nav2's map_saver writes it."""
    return click.option("--mode", type=MODE_CHOICE, default="trinary",
                        help="Image mode, as Nav2's map_saver writes it.")(f)


def saver_threshold_options(f: F) -> F:
    """The thresholds an image is drawn with, defaulting to map_saver's own."""
    from gridmap_cli.maps.conventions import DEFAULT_FREE_THRESH, DEFAULT_OCCUPIED_THRESH

    return threshold_options(
        occupied=DEFAULT_OCCUPIED_THRESH, free=DEFAULT_FREE_THRESH,
        occupied_help="Saver threshold: probability at or above which a cell is drawn "
                      "occupied.",
        free_help="Saver threshold: probability at or below which a cell is drawn free.",
    )(f)


def threshold_options(occupied: float | None = None, free: float | None = None,
                      occupied_help: str = "Probability at or above which a cell is occupied.",
                      free_help: str = "Probability at or below which a cell is free.",
                      ) -> Callable[[F], F]:
    """``--occupied-thresh`` and ``--free-thresh`` (defaults None: the map's own)."""

    def decorate(f: F) -> F:
        f = click.option("--free-thresh", default=free, type=float, callback=_threshold,
                         help=free_help)(f)
        return click.option("--occupied-thresh", default=occupied, type=float,
                            callback=_threshold, help=occupied_help)(f)

    return decorate


def _output_prefix(ctx: click.Context, param: click.Parameter, value: str | None) -> Path | None:
    """Callback of ``-o PREFIX``: a file prefix (a Path) whose folder exists or can be made.

    It also tells Ctrl-C's message which files the command will replace
    (:mod:`~gridmap_cli.cli.interruption`).
    """
    if value is None:
        return value
    from gridmap_cli.atomic import check_output_dir

    prefix = Path(value)
    try:
        is_folder = prefix.is_dir()
    except OSError as err:  # e.g. a name too long for the file system
        from gridmap_cli.errors import excerpt

        raise click.BadParameter(f"{excerpt(value)}: {err.strerror}") from None
    if is_folder or value.endswith(("/", "\\")):
        raise click.BadParameter(
            f"{str(prefix)!r} is a folder; give a file prefix, e.g. {str(prefix / 'map')!r}"
        )
    # Fail now, not after a long run, when the folder cannot be written.
    check_output_dir(prefix.parent, missing_ok=True)
    from gridmap_cli.cli.interruption import will_write
    from gridmap_cli.maps.outputs import map_output_paths

    will_write(ctx, map_output_paths(prefix).values())
    return prefix


def output_prefix_option(default: str | None = "map", help: str = "Output prefix.",
                         ) -> Callable[[F], F]:
    """``-o/--output PREFIX`` (parameter ``prefix``): a missing folder is made at writing."""
    return click.option("-o", "--output", "prefix", default=default, type=click.Path(),
                        metavar="PREFIX", callback=_output_prefix, help=help)
