"""Compare generated text by its content: words exactly, numbers within their printed precision.

Regenerated samples are computed with numpy's and the platform's sin/cos, whose last bits
differ between versions and CPUs; a value printed with a few decimals can then flip its last
digit, and a shortest-repr float its last bits. Neither changes what the sample says.
"""

from __future__ import annotations

import re

_NUMBER = re.compile(r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?")


def _tolerance(token: str) -> float:
    """One unit of the last printed decimal of ``token`` (its printed precision)."""
    mantissa, _, exponent = token.lower().partition("e")
    decimals = len(mantissa.partition(".")[2])
    return 10.0 ** (int(exponent or 0) - decimals)


def assert_same_text(fresh: str, committed: str, name: str = "") -> None:
    """Assert the two texts differ at most in the last printed digit of some numbers."""
    fresh_lines, committed_lines = fresh.splitlines(), committed.splitlines()
    assert len(fresh_lines) == len(committed_lines), f"{name}: line count"
    for number, (a, b) in enumerate(zip(fresh_lines, committed_lines, strict=True), start=1):
        if a == b:
            continue
        where = f"{name} line {number}: {a!r} vs {b!r}"
        assert _NUMBER.split(a) == _NUMBER.split(b), where
        for x, y in zip(_NUMBER.findall(a), _NUMBER.findall(b), strict=True):
            slack = 1.01 * max(_tolerance(x), _tolerance(y)) + 1e-12 * abs(float(y))
            assert abs(float(x) - float(y)) <= slack, where
