"""Exact time conversions: decimal seconds as text to the integer nanoseconds used inside."""

from __future__ import annotations

import re
from decimal import ROUND_HALF_EVEN, Decimal, localcontext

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
