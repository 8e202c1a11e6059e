"""JSON scan records: the seed module's scan objects and beams, and the JSON values in them.

:class:`ScanRecords` turns one decoded record (a scan object, or a bare beam) into a
:class:`~gridmap_cli.core.records.Scan`; the helpers below check single JSON values
(numbers, readings, timestamps) and are shared with the CSM records (``json_csm``).
Failures are :class:`~gridmap_cli.errors.RecordError` with the JSON path inside the record.
The layouts are specified in ``docs/formats.md`` (JSON).
"""

from __future__ import annotations

import math
import reprlib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from gridmap_cli.core.records import IDENTITY_POSE, Pose2D, Scan
from gridmap_cli.core.timestamps import parse_seconds_ns
from gridmap_cli.errors import EXCERPT_CHARS, RecordError, excerpt
from gridmap_cli.readers.json_scanner import JsonNumber
from gridmap_cli.readers.text_values import (
    COORDINATE_LIMIT_M,
    check_coordinate,
    check_reading,
    check_stamp_ns,
)

_REPR = reprlib.Repr()
_REPR.maxstring = _REPR.maxother = EXCERPT_CHARS
_REPR.maxlist = _REPR.maxdict = 6


# -- JSON values (raise RecordError with a JSON path) -----------------------------------


def kind(value: Any) -> str:
    """What a JSON value is, for a message (``"the number 3"``, ``"a list of 2"``)."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "a boolean"
    if isinstance(value, (int, float, JsonNumber)):
        text = str(value)
        return f"the number {excerpt(text)}"
    if isinstance(value, str):
        return f"the string {short(value)}"
    if isinstance(value, list):
        return f"a list of {len(value)}"
    return "an object"


def short(value: Any) -> str:
    """A repr of a JSON value cut to about 80 characters (never the whole record)."""
    text = repr(str(value)) if isinstance(value, JsonNumber) else _REPR.repr(value)
    return excerpt(text)


def to_float(value: Any) -> float | None:
    """The float of a JSON number (``None`` for anything else, booleans included)."""
    if isinstance(value, bool):
        return None
    if isinstance(value, (float, JsonNumber)):
        return float(value)
    if isinstance(value, int):
        try:
            return float(value)
        except OverflowError:
            return None
    return None


def finite_number(value: Any, what: str) -> float:
    """The float of a JSON number that must be finite (angles)."""
    number = to_float(value)
    if number is None or not math.isfinite(number):
        raise RecordError(f"{what}: expected a finite number, got {short(value)}")
    return number


def finite(obj: dict[str, Any], key: str, path: str) -> float:
    """The finite number at ``obj[key]``; ``path`` leads to ``obj`` in the record."""
    if key not in obj:
        raise RecordError(f"{path}{key}: missing")
    number = to_float(obj[key])  # finite_number(), inlined: called for every beam
    if number is None or not math.isfinite(number):
        raise RecordError(f"{path}{key}: expected a finite number, got {short(obj[key])}")
    return number


def coordinate(value: Any, what: str) -> float:
    """A finite number of metres within the bound of ``text_values`` (pose x, y)."""
    return check_coordinate(finite_number(value, what), what)


def reading(obj: dict[str, Any], key: str, path: str, divisor: float) -> float:
    """The range reading at ``obj[key]`` in units of ``1/divisor`` m; null is NaN."""
    if key not in obj:
        raise RecordError(f"{path}{key}: missing")
    value = obj[key]
    if value is None:
        return math.nan
    number = to_float(value)
    if number is None:
        raise RecordError(f"{path}{key}: expected a number or null, got {short(value)}")
    if -COORDINATE_LIMIT_M * divisor <= number <= COORDINATE_LIMIT_M * divisor:
        return number  # the common case, without a call
    return check_reading(number, f"{path}{key}", divisor)


def range_limit(value: dict[str, Any], key: str, default: float, divisor: float) -> float:
    """A range limit (``range_min``...) in metres: ``default`` when absent, not NaN."""
    if value.get(key) is None:
        return default
    number = to_float(value[key])
    if number is None or math.isnan(number):
        raise RecordError(f"{key}: expected a number, got {short(value[key])}")
    return number / divisor


def stamp_ns(value: Any) -> int:
    """A ``timestamp`` in seconds (a number or a numeric string) as exact integer ns."""
    if isinstance(value, bool):
        raise RecordError(f"timestamp: expected a number of seconds, got {short(value)}")
    if isinstance(value, int):
        return check_stamp_ns(value * 1_000_000_000, "timestamp")
    if isinstance(value, str):  # JsonNumber, or a numeric string
        try:
            ns = parse_seconds_ns(value)
        except ValueError:
            pass
        else:
            return check_stamp_ns(ns, "timestamp")
    raise RecordError(f"timestamp: expected a finite number of seconds, got {short(value)}")


def pose_xyt(value: Any, angle_factor: float = 1.0, path: str = "pose") -> Pose2D:
    """``[x, y, theta]`` or ``{"x", "y", "theta"}``: metres, and theta times the factor."""
    if isinstance(value, dict):
        missing = [k for k in ("x", "y", "theta") if k not in value]
        if missing:
            raise RecordError(f"{path}: missing {', '.join(repr(k) for k in missing)}")
        x = coordinate(value["x"], f"{path}.x")
        y = coordinate(value["y"], f"{path}.y")
        theta = finite(value, "theta", f"{path}.")
    elif isinstance(value, list) and len(value) == 3:
        x = coordinate(value[0], f"{path}[0]")
        y = coordinate(value[1], f"{path}[1]")
        theta = finite_number(value[2], f"{path}[2]")
    else:
        raise RecordError(f"{path}: expected [x, y, theta], got {short(value)}")
    return Pose2D(x, y, theta * angle_factor)


# -- the seed module's scan objects and beams ---------------------------------------


class ScanRecords:
    """Scan objects and beam records of one file, in the units the options give.

    ``layout`` is the beam layout of the first scan made (``"seed"`` or ``"robot"``),
    for ``describe``; ``warn`` adds a warning once.
    """

    def __init__(
        self, path: Path, angle_factor: float, range_divisor: float, warn: Callable[[str], None]
    ) -> None:
        self.path = path
        self.angle_factor = angle_factor
        self.range_divisor = range_divisor
        self.warn = warn
        self.layout = ""

    def scan_object(self, value: dict[str, Any], index: int, line: int) -> Scan:
        """A ``{"timestamp", "pose", "scan": [beams]}`` record as a Scan."""
        if "scan" in value and "scan_results" in value:
            raise RecordError("both 'scan' and 'scan_results'; give one list of beams")
        key = "scan" if "scan" in value else "scan_results"
        beams = value.get(key)
        if beams is None and ("nrays" in value or "readings" in value):
            missing = "readings" if "nrays" in value else "nrays"
            raise RecordError(
                f"{missing}: missing (a CSM laser_data record needs both 'nrays' and 'readings')"
            )
        if beams is None:
            raise RecordError(
                "expected a scan object with a 'scan' (or 'scan_results') list of beams, "
                f"got keys {short(sorted(value)[:6])}"
            )
        if not isinstance(beams, list):
            raise RecordError(f"{key}: expected a list of beams, got {kind(beams)}")

        stamp = value.get("timestamp")
        ns = self.index_time(index) if stamp is None else stamp_ns(stamp)

        pose_value = value.get("pose")
        if pose_value is None:
            pose = IDENTITY_POSE
            self.warn(
                f"{self.path}: records without 'pose': the pose is (0, 0, 0), as the "
                "seed robot hard-codes it"
            )
        else:
            pose = pose_xyt(pose_value, self.angle_factor)

        range_min = range_limit(value, "range_min", 0.0, self.range_divisor)
        range_max = range_limit(value, "range_max", math.inf, self.range_divisor)

        angles: list[float] = []
        ranges: list[float] = []
        beam_kind = ""
        for j, beam in enumerate(beams):
            path = f"{key}[{j}]"
            if not isinstance(beam, dict):
                raise RecordError(f"{path}: expected a beam object, got {kind(beam)}")
            this_kind = "robot" if "position" in beam else "seed"
            if beam_kind and this_kind != beam_kind:
                raise RecordError(f"{path}: a different beam layout than {key}[0]'s")
            beam_kind = this_kind
            angle, distance = self.beam(beam, this_kind, path + ".")
            angles.append(angle)
            ranges.append(distance)
        return self.make_scan(
            ns, pose, angles, ranges, beam_kind or "seed", range_min, range_max,
            f"{self.path}: record {index + 1} (line {line})",
        )

    def index_time(self, index: int) -> int:
        """The time of a record without a timestamp: its index in seconds (one warning)."""
        self.warn(
            f"{self.path}: records without 'timestamp': the record index is used as "
            "the time in seconds"
        )
        return index * 1_000_000_000

    def beam(self, beam: dict[str, Any], beam_kind: str, path: str) -> tuple[float, float]:
        """Return the raw (angle, distance) of a beam, in its layout's units."""
        if beam_kind == "robot":
            position = beam["position"]
            if not isinstance(position, dict):
                raise RecordError(f"{path}position: expected an object, got {kind(position)}")
            return (
                finite(position, "angle", f"{path}position."),
                reading(position, "distance", f"{path}position.", 1000.0),
            )
        if "base_distance" not in beam:
            raise RecordError(f"{path}base_distance: missing (a beam needs 'inertial_angle' too)")
        return (
            finite(beam, "inertial_angle", path),
            reading(beam, "base_distance", path, self.range_divisor),
        )

    def make_scan(
        self,
        ns: int,
        pose: Pose2D,
        angles: list[float],
        ranges: list[float],
        beam_kind: str,
        range_min: float,
        range_max: float,
        where: str,
    ) -> Scan:
        """A Scan of raw beams (the seed robot's: degrees and mm; others: the options')."""
        angle_array = np.array(angles, dtype=np.float64)
        range_array = np.array(ranges, dtype=np.float64)
        if beam_kind == "robot":
            angle_array = np.deg2rad(angle_array)
            range_array /= 1000.0
        else:
            if self.angle_factor != 1.0:
                angle_array *= self.angle_factor
            if self.range_divisor != 1.0:
                range_array /= self.range_divisor
        if not self.layout:
            self.layout = beam_kind
        return Scan(
            stamp_ns=ns,
            angles=angle_array,
            ranges=range_array,
            range_min=range_min,
            range_max=range_max,
            pose=pose,
            where=where,
        )
