"""The numbers of gridmap's JSON output, each the value meant at its shortest exact form.

Binary floating point shows its noise in JSON: ``332 * 0.05`` is ``16.6`` to a reader
but ``16.600000000000001`` to ``json.dumps``, and a probability held as float32 (the
log-odds sidecar) widens to ``0.11999999520329757``. Every command's ``--json`` goes
through :func:`dumps`, and the numbers are made here:

* **metres and square metres** (:func:`along`, :func:`area`) are computed in decimal from
  the resolution and origin as written (their shortest ``repr``), so they come out as
  exactly what the resolution resolves: 332 cells of 0.05 m are 16.6 m, 36198 cells of
  0.0025 m² are 90.495 m²;
* **float32 values** (:func:`single`, and any float :func:`tidy` finds that is exactly a
  float32) are shown as the shortest decimal that is the same float32: ``0.12``.

Other floats are kept: Python's ``repr`` is already the shortest that reads back exactly.
This module imports only the standard library.
"""

from __future__ import annotations

import json
import math
import struct
from decimal import Decimal
from typing import Any


def _exact(value: float) -> Decimal:
    """The decimal a float was written as (its shortest ``repr``), not its binary value."""
    return Decimal(repr(float(value)))


def along(origin: float, cells: int, resolution: float) -> float:
    """``origin + cells * resolution`` metres, in decimal: ``along(-7.3, 332, 0.05)`` is 9.3."""
    return float(_exact(origin) + _exact(resolution) * int(cells))


def area(cells: int, resolution: float) -> float:
    """The area of ``cells`` cells of ``resolution`` metres, in decimal (m²)."""
    side = _exact(resolution)
    return float(side * side * int(cells))


def _as_float32(value: float) -> float | None:
    try:
        return float(struct.unpack("f", struct.pack("f", value))[0])
    except OverflowError:
        return None


def shortest_float(value: float) -> float:
    """``value``, or the shortest decimal that is the same float32 when ``value`` is one.

    A float32 field (a LaserScan's range limits, a float32 pose) widened to a double shows
    as ``0.11999999731779099``; what was recorded is ``0.12``. Other floats are kept (their
    ``repr`` is already the shortest that reads back exactly).
    """
    if not math.isfinite(value) or _as_float32(value) != value:
        return value
    for digits in range(1, 10):
        candidate = float(f"{value:.{digits}g}")
        if _as_float32(candidate) == value:
            return candidate
    return value


def single(value: float) -> float:
    """``value`` rounded to float32, at its shortest: a probability from float32 log-odds.

    ``single(0.11999999520329757)`` is ``0.12``: the sigmoid of the float32 log-odds of the
    0.12 clamp, computed in double, carries digits the stored value never had.
    """
    number = float(value)
    narrowed = _as_float32(number) if math.isfinite(number) else None
    return number if narrowed is None else shortest_float(narrowed)


def tidy(value: Any) -> Any:
    """``value`` with every float at its shortest exact form (:func:`shortest_float`)."""
    if isinstance(value, float):
        return shortest_float(value)
    if isinstance(value, dict):
        return {key: tidy(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [tidy(item) for item in value]
    return value


def dumps(value: Any, indent: int | None = None) -> str:
    """The JSON text of a command's output (:func:`tidy` first; paths as strings)."""
    return json.dumps(tidy(value), indent=indent, default=str)
