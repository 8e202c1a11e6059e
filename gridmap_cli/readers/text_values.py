"""Values shared by the text-log readers: exact decimal timestamps and the unit options."""

from __future__ import annotations

import math
import re
from decimal import ROUND_HALF_EVEN, Decimal, localcontext

from gridmap_cli.errors import ParameterError
from gridmap_cli.readers.base import ReadOptions

_DECIMAL_RE = re.compile(r"[+-]?(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][+-]?\d{1,3})?")


def parse_seconds_ns(text: str) -> int:
    """Convert a decimal number of seconds, as text, to integer nanoseconds exactly.

    Digits below one nanosecond are rounded half to even. Accepts ``[+-]digits[.digits]``
    with an optional exponent (``1.7e9``); not ``inf``/``nan``, not underscores.

    Raises:
        ValueError: the text is not such a number.
    """
    text = text.strip()
    if len(text) > 80 or not _DECIMAL_RE.fullmatch(text):
        raise ValueError(f"not a decimal number of seconds: {text!r}")
    with localcontext() as ctx:
        ctx.prec = 200
        value = Decimal(text).scaleb(9)
        return int(value.to_integral_value(rounding=ROUND_HALF_EVEN))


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
