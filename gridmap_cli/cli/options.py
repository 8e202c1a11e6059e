"""Option types and option groups shared by several commands."""

from __future__ import annotations

import math
from typing import Any

import click

FORMAT_NAMES = ["csv", "json", "mcap", "rosbag1", "rosbag2", "carmen"]
"""Log formats ``--format`` accepts (build and info)."""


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

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> Any:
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

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> Any:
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

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> Any:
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


def positive_float(ctx: click.Context, param: click.Parameter, value: float | None) -> Any:
    """Callback: the value, if given, must be a finite number > 0."""
    if value is not None and not (math.isfinite(value) and value > 0):
        raise click.BadParameter(f"must be a number > 0, not {value}")
    return value


def non_negative_float(ctx: click.Context, param: click.Parameter, value: float | None) -> Any:
    """Callback: the value, if given, must be a finite number >= 0."""
    if value is not None and not (math.isfinite(value) and value >= 0):
        raise click.BadParameter(f"must be a number >= 0, not {value}")
    return value


def probability_open(ctx: click.Context, param: click.Parameter, value: float | None) -> Any:
    """Callback: a threshold in [0, 1]."""
    if value is not None and not (0.0 <= value <= 1.0):
        raise click.BadParameter(f"must lie in [0, 1], not {value}")
    return value
