"""The numbers of text logs (CSV, JSON, CARMEN): parsed, range-checked, quoted briefly.

Every value enters here, so every text reader refuses the same things with the same words:
a field that is not a number, a coordinate or a reading that is not finite or lies beyond
:data:`COORDINATE_LIMIT_M`, a time that does not fit :data:`STAMP_LIMIT_NS`. The failures
are :class:`~gridmap_cli.errors.RecordError` (``--skip-bad`` skips them) whose message says
what was expected and quotes at most
:data:`~gridmap_cli.errors.EXCERPT_CHARS` characters of the input. The
bounds are documented in ``docs/formats.md``.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from gridmap_cli.core.timestamps import parse_seconds_ns
from gridmap_cli.errors import ParameterError, RecordError, quoted
from gridmap_cli.readers.base import ReadOptions

#: Largest |x|, |y| of a pose and |r| of a finite range reading, in metres: 10,000 km,
#: beyond any robot's map, small enough that world-to-cell arithmetic never overflows.
COORDINATE_LIMIT_M = 1e7
#: Largest |t| of a timestamp in nanoseconds (2^62 ns, about 146 years either side of
#: 1970): the difference of any two stamps fits a signed 64-bit integer, and every ROS
#: time (uint32 seconds) is inside.
STAMP_LIMIT_NS = 1 << 62

_SECONDS_LIMIT = f"{STAMP_LIMIT_NS // 1_000_000_000} s"


def parse_number(text: str, what: str) -> float:
    """The float of ``text`` (``inf`` and ``nan`` included), else a RecordError."""
    try:
        return float(text)
    except ValueError:
        raise RecordError(f"{what}: expected a number, got {quoted(text)}") from None


def parse_finite(text: str, what: str) -> float:
    """The float of ``text``, which must be finite (angles, headings)."""
    value = parse_number(text, what)
    if not math.isfinite(value):
        raise RecordError(f"{what}: expected a finite number, got {quoted(text)}")
    return value


def parse_count(text: str, what: str) -> int:
    """The non-negative integer of ``text`` (beam counts)."""
    try:
        value = int(text)
    except ValueError:
        raise RecordError(f"{what}: expected a count, got {quoted(text)}") from None
    if value < 0:
        raise RecordError(f"{what}: expected a count >= 0, got {value}")
    return value


def check_finite(value: float, what: str) -> float:
    """``value``, which must be finite."""
    if not math.isfinite(value):
        raise RecordError(f"{what}: expected a finite number, got {value}")
    return value


def check_coordinate(value: float, what: str) -> float:
    """``value`` (metres), which must be finite and within :data:`COORDINATE_LIMIT_M`."""
    if -COORDINATE_LIMIT_M <= value <= COORDINATE_LIMIT_M:  # False for NaN too
        return value
    if not math.isfinite(value):
        raise RecordError(f"{what}: expected a finite number, got {value}")
    raise RecordError(f"{what}: {value:g} m is beyond the {COORDINATE_LIMIT_M:g} m gridmap accepts")


def parse_coordinate(text: str, what: str) -> float:
    """The float of ``text`` as :func:`check_coordinate` accepts it (x, y in metres)."""
    value = parse_number(text, what)
    if -COORDINATE_LIMIT_M <= value <= COORDINATE_LIMIT_M:
        return value
    if not math.isfinite(value):
        raise RecordError(f"{what}: expected a finite number, got {quoted(text)}")
    return check_coordinate(value, what)


def check_reading(value: float, what: str, divisor: float = 1.0) -> float:
    """``value``, a range reading in units of ``1/divisor`` m.

    NaN and +-inf pass (the sensor model decides); finite readings must lie within
    :data:`COORDINATE_LIMIT_M` metres.
    """
    if -COORDINATE_LIMIT_M * divisor <= value <= COORDINATE_LIMIT_M * divisor:
        return value
    if not math.isfinite(value):
        return value
    raise RecordError(
        f"{what}: a reading of {value / divisor:g} m is beyond the {COORDINATE_LIMIT_M:g} m "
        "gridmap accepts (inf and nan are taken as no return)"
    )


def parse_reading(text: str, what: str, divisor: float = 1.0) -> float:
    """The float of ``text`` as :func:`check_reading` accepts it (one call per CSV row)."""
    try:
        value = float(text)
    except ValueError:
        raise RecordError(f"{what}: expected a number, got {quoted(text)}") from None
    if -COORDINATE_LIMIT_M * divisor <= value <= COORDINATE_LIMIT_M * divisor:
        return value
    return check_reading(value, what, divisor)


def check_reading_array(values: NDArray[np.float64], what: str) -> None:
    """:func:`check_reading` of each of an array of readings in metres (one pass when good).

    The message names the first bad one, 1-based (``"reading 5: ..."``).
    """
    if values.size == 0:
        return
    with np.errstate(invalid="ignore"):
        peak = float(np.abs(values).max())  # NaN or inf when any is: then look closer
    if peak <= COORDINATE_LIMIT_M:
        return
    for i, value in enumerate(values.tolist()):
        check_reading(value, f"{what} {i + 1}")


def check_stamp_ns(ns: int, what: str) -> int:
    """``ns``, which must be within :data:`STAMP_LIMIT_NS` of 0."""
    if -STAMP_LIMIT_NS <= ns <= STAMP_LIMIT_NS:
        return ns
    if abs(ns) < 10**30:
        given = f"{ns / 1e9:.6g} s"
    else:  # too long for a float (or for str() beyond 4300 digits)
        exponent = math.floor(math.log10(abs(ns))) - 9  # log10 takes ints of any size
        given = f"about {'-' if ns < 0 else ''}1e{exponent} s"
    raise RecordError(
        f"{what}: {given} is out of range; gridmap takes times within "
        f"+-{_SECONDS_LIMIT} (2^62 ns)"
    )


def parse_stamp_ns(text: str, what: str) -> int:
    """Exact integer nanoseconds of a decimal number of seconds, range-checked."""
    try:
        ns = parse_seconds_ns(text)
    except ValueError:
        raise RecordError(
            f"{what}: expected a decimal number of seconds, got {quoted(text)}"
        ) from None
    return check_stamp_ns(ns, what)


def check_units(options: ReadOptions) -> tuple[float, float]:
    """Return ``(angle_factor, range_divisor)``: radians = value * factor, m = value / divisor.

    Raises:
        ParameterError: an unknown unit name.
    """
    if options.angle_unit not in ("rad", "deg"):
        raise ParameterError(f"unknown angle unit {options.angle_unit!r}; use 'rad' or 'deg'")
    if options.range_unit not in ("m", "mm"):
        raise ParameterError(f"unknown range unit {options.range_unit!r}; use 'm' or 'mm'")
    return (
        math.pi / 180.0 if options.angle_unit == "deg" else 1.0,
        1000.0 if options.range_unit == "mm" else 1.0,
    )
