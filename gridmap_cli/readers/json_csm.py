"""CSM ``laser_data`` records (Andrea Censi's scan matcher, ``ld_write_as_json``) as scans.

Always radians and metres. The pose comes from one of ``true_pose``, ``estimate``,
``odometry``: the first that is set in the first record that has one, kept for the whole
file (the three live in different frames). The rules are in ``docs/formats.md`` (JSON).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from gridmap_cli.core.records import IDENTITY_POSE, Pose2D, Scan
from gridmap_cli.errors import RecordError
from gridmap_cli.readers.json_layouts import (
    ScanRecords,
    finite,
    kind,
    pose_xyt,
    range_limit,
    short,
    stamp_ns,
    to_float,
)
from gridmap_cli.readers.text_values import check_reading, check_stamp_ns

#: CSM pose fields, best first: ground truth, scan-matcher estimate, raw odometry.
CSM_POSES = ("true_pose", "estimate", "odometry")


def is_csm(value: dict[str, Any]) -> bool:
    """Whether a record is CSM laser_data (it has both ``nrays`` and ``readings``)."""
    return "nrays" in value and "readings" in value


class CsmRecords:
    """The CSM records of one file; remembers which pose field the file's poses come from."""

    def __init__(self, path: Path, records: ScanRecords, warn: Callable[[str], None]) -> None:
        self.path = path
        self._records = records  # for the index time of records without a timestamp
        self.warn = warn
        self.pose_key = ""  # the pose source chosen by the first posed record
        self.pose_record = 0  # that record's 1-based number

    def reset(self) -> None:
        """Forget the chosen pose source (a new pass over the file)."""
        self.pose_key, self.pose_record = "", 0

    def scan(self, value: dict[str, Any], index: int, line: int) -> Scan:
        """A CSM ``laser_data`` record as a Scan."""
        nrays = value["nrays"]
        if isinstance(nrays, bool) or not isinstance(nrays, int) or nrays < 0:
            raise RecordError(f"nrays: expected a non-negative integer, got {short(nrays)}")
        readings = _list(value, "readings", nrays)
        assert readings is not None
        valid = _list(value, "valid", nrays)
        ranges = np.empty(nrays, dtype=np.float64)
        for i, item in enumerate(readings):
            if valid is not None:
                flag = valid[i]
                if flag not in (0, 1) or not isinstance(flag, (int, bool)):
                    raise RecordError(f"valid[{i}]: expected 0 or 1, got {short(flag)}")
            if item is None:
                ranges[i] = math.nan
                continue
            number = to_float(item)
            if number is None:
                raise RecordError(f"readings[{i}]: expected a number or null, got {short(item)}")
            check_reading(number, f"readings[{i}]")
            ranges[i] = number if valid is None or valid[i] else math.nan

        angles = self._angles(value, nrays)
        range_min = range_limit(value, "min_reading", 0.0, 1.0)
        range_max = range_limit(value, "max_reading", math.inf, 1.0)
        pose = self._pose(value, index)

        stamp = value.get("timestamp")
        if stamp is None or stamp == [-1, -1] or stamp == [None, None]:
            ns = self._records.index_time(index)
        elif isinstance(stamp, list):
            ns = _timeval_ns(stamp)
        else:
            ns = stamp_ns(stamp)

        if not self._records.layout:
            self._records.layout = "csm"
        return Scan(
            stamp_ns=ns,
            angles=angles,
            ranges=ranges,
            range_min=range_min,
            range_max=range_max,
            pose=pose,
            where=f"{self.path}: record {index + 1} (line {line})",
        )

    def _angles(self, value: dict[str, Any], nrays: int) -> np.ndarray:
        theta = _list(value, "theta", nrays)
        if theta is not None:
            angles = np.empty(nrays, dtype=np.float64)
            complete = True
            for i, item in enumerate(theta):
                number = math.nan if item is None else to_float(item)
                if number is None:
                    raise RecordError(f"theta[{i}]: expected a number or null, got {short(item)}")
                complete = complete and math.isfinite(number)
                angles[i] = number
            if complete:
                return angles
            self.warn(
                f"{self.path}: CSM records whose 'theta' has nulls: beam angles are spread "
                "evenly from min_theta to max_theta instead"
            )
        if nrays == 0:
            return np.empty(0, dtype=np.float64)
        why = "(needed when 'theta' is absent or incomplete)"
        for key in ("min_theta", "max_theta"):
            if value.get(key) is None:
                raise RecordError(f"{key}: missing or null {why}")
        min_theta = finite(value, "min_theta", "")
        max_theta = finite(value, "max_theta", "")
        if nrays == 1:
            return np.array([min_theta], dtype=np.float64)
        step = (max_theta - min_theta) / (nrays - 1)
        return min_theta + np.arange(nrays, dtype=np.float64) * step

    def _pose(self, value: dict[str, Any], index: int) -> Pose2D:
        """The pose by the file's CSM pose rule (the module docstring)."""
        poses = {key: _pose_value(value, key) for key in CSM_POSES}
        available = [key for key in CSM_POSES if poses[key] is not None]
        chosen = self.pose_key
        if not chosen:
            if not available:
                self.warn(
                    f"{self.path}: CSM records without a pose (true_pose, estimate and "
                    "odometry all missing or null): the pose is (0, 0, 0)"
                )
                return IDENTITY_POSE
            chosen = available[0]
            self.pose_key, self.pose_record = chosen, index + 1
        elif chosen not in available:
            raise RecordError(
                f"{chosen}: missing or null, but record {self.pose_record} took its "
                f"pose from '{chosen}' (poses from different fields are in different frames)"
            )
        elif available[0] != chosen:
            self.warn(
                f"{self.path}: some CSM records have '{available[0]}', but the poses come from "
                f"'{chosen}' as in record {self.pose_record} (one frame for the whole file)"
            )
        pose = poses[chosen]
        assert pose is not None
        return pose


def _list(value: dict[str, Any], key: str, nrays: int) -> list[Any] | None:
    """The per-ray list ``key`` (None when absent or null); its length must be ``nrays``."""
    items = value.get(key)
    if items is None:
        return None
    if not isinstance(items, list):
        raise RecordError(f"{key}: expected a list of {nrays} values (nrays), got {kind(items)}")
    if len(items) != nrays:
        raise RecordError(f"{key}: {len(items)} values, but nrays is {nrays}")
    return items


def _pose_value(value: dict[str, Any], key: str) -> Pose2D | None:
    """The ``[x, y, theta]`` at ``key`` (metres, radians); None when absent or all null."""
    items = value.get(key)
    if items is None:
        return None
    if not isinstance(items, list) or len(items) != 3:
        raise RecordError(f"{key}: expected [x, y, theta], got {short(items)}")
    if all(item is None for item in items):
        return None
    return pose_xyt(items, path=key)


def _timeval_ns(stamp: list[Any]) -> int:
    """CSM's ``[sec, usec]`` (a ``struct timeval``) as integer ns."""
    if len(stamp) != 2:
        raise RecordError(f"timestamp: expected [sec, usec], got {short(stamp)}")
    for i, item in enumerate(stamp):
        if isinstance(item, bool) or not isinstance(item, int):
            raise RecordError(f"timestamp[{i}]: expected an integer, got {short(item)}")
    sec, usec = stamp
    if not 0 <= usec < 1_000_000:
        raise RecordError(f"timestamp[1]: microseconds must be 0..999999, got {short(usec)}")
    return check_stamp_ns(sec * 1_000_000_000 + usec * 1_000, "timestamp")
