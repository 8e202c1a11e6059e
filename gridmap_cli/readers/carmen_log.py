"""CARMEN text logs (``.clf``, ``.log``, gzip-compressed or not), read line by line.

FLASER/RLASER and ROBOTLASER1/2 lines become scans with the laser's inline pose, ODOM lines
poses (when the read plan says ``odom``), PARAM lines set the range limits; everything else is
counted and ignored. The line layouts, beam-angle conventions, range_max and stamp rules
are in ``docs/formats.md`` (CARMEN).
"""

from __future__ import annotations

import gzip
import math
import zlib
from collections import Counter
from collections.abc import Iterator
from pathlib import Path
from typing import IO, ClassVar

import numpy as np

from gridmap_cli.core.records import LogEvent, Pose2D, PoseStamped, Scan
from gridmap_cli.core.timestamps import parse_seconds_ns
from gridmap_cli.core.transform3d import from_planar
from gridmap_cli.errors import InputError, ParameterError, RecordError
from gridmap_cli.readers.base import LogInfo, ReadOptions, ReadPlan, ReadStats, TopicInfo
from gridmap_cli.readers.text_base import TextReaderBase, skipped_notes
from gridmap_cli.readers.text_values import (
    STAMP_LIMIT_NS,
    check_reading_array,
    check_stamp_ns,
    parse_coordinate,
    parse_count,
    parse_finite,
    parse_number,
)

#: range_max of FLASER/RLASER scans when no PARAM gives the laser's maximum range.
DEFAULT_RANGE_MAX = 50.0
#: SICK mm-mode error codes 0x7FF7..0x7FFF mm (32.759..32.767 m).
MM16_ERROR_BAND = (32.759, 32.7675)
ANGLE_CONVENTIONS = ("carmen", "ros")
LASER_TYPES = ("FLASER", "RLASER", "ROBOTLASER1", "ROBOTLASER2")
_PARAM_MAX = {"FLASER": "robot_front_laser_max", "RLASER": "robot_rear_laser_max"}
_GZIP_MAGIC = b"\x1f\x8b"
#: Distinct line types ``describe`` counts by name; the rest are counted together.
_MAX_LINE_TYPES = 64
_OTHER_TYPES = "(other)"


def beam_angles(n: int, convention: str = "carmen") -> np.ndarray:
    """Return the bearings (rad) of an ``n``-beam FLASER line under a convention.

    The conventions are in docs/formats.md (CARMEN); the array is a copy.
    """
    if convention not in ANGLE_CONVENTIONS:
        raise ParameterError(
            f"unknown CARMEN angle convention {convention!r}; use one of "
            f"{', '.join(ANGLE_CONVENTIONS)}"
        )
    return _beam_angles(n, convention).copy()


_ANGLE_CACHE: dict[tuple[int, str], np.ndarray] = {}


def _beam_angles(n: int, convention: str) -> np.ndarray:
    key = (n, convention)
    cached = _ANGLE_CACHE.get(key)
    if cached is not None:
        return cached
    index = np.arange(n, dtype=np.float64)
    if convention == "carmen" and n in (180, 181):
        angles = np.deg2rad(-90.0 + index)
    elif convention == "carmen" and n in (360, 361):
        angles = np.deg2rad(-90.0 + 0.5 * index)
    elif n == 1:
        angles = np.zeros(1)
    else:
        angles = -math.pi / 2.0 + index * (math.pi / (n - 1))
    angles.setflags(write=False)
    _ANGLE_CACHE[key] = angles
    return angles


def _seconds_ns(text: str) -> int | None:
    """Exact ns of a CARMEN timestamp field, or None when it is not a usable time."""
    try:
        ns = parse_seconds_ns(text)
    except ValueError:
        return None
    return ns if -STAMP_LIMIT_NS <= ns <= STAMP_LIMIT_NS else None


def _ranges(fields: list[str], start: int, n: int) -> np.ndarray:
    try:
        ranges = np.array(fields[start : start + n], dtype=np.float64)
    except ValueError:
        for i, text in enumerate(fields[start : start + n]):
            parse_number(text, f"reading {i + 1}")
        raise  # pragma: no cover - parse_number raised above
    check_reading_array(ranges, "reading")
    return ranges


def _open_text(path: Path, compressed: bool) -> IO[str]:
    """Open a CARMEN log as Latin-1 text, through gzip when ``compressed``."""
    if compressed:
        return gzip.open(path, "rt", encoding="latin-1", newline=None)
    return open(path, encoding="latin-1", newline=None)


def _line_type(kind: str) -> str:
    """A line type as ``describe`` names it (cut: the first word may be any text)."""
    return kind if len(kind) <= 40 else kind[:37] + "..."


class CarmenReader(TextReaderBase):
    """Reader of CARMEN logs; line types and conventions in docs/formats.md (CARMEN)."""

    format_name: ClassVar[str] = "carmen"

    def __init__(self, path: Path, options: ReadOptions, *, head: bytes | None = None) -> None:
        self.path = Path(path)
        self.options = options
        self.read_stats = ReadStats()
        if options.carmen_angles not in ANGLE_CONVENTIONS:
            raise ParameterError(
                f"unknown CARMEN angle convention {options.carmen_angles!r}; use one of "
                f"{', '.join(ANGLE_CONVENTIONS)} (see gridmap_cli.readers.carmen_log)"
            )
        if head is None:  # else the first bytes the format's detection read
            try:
                with self.path.open("rb") as stream:
                    head = stream.read(len(_GZIP_MAGIC))
            except OSError as err:
                raise InputError(f"{self.path}: cannot read: {err.strerror or err}") from err
        self._gzip = head[: len(_GZIP_MAGIC)] == _GZIP_MAGIC
        super().__init__(lambda path: _open_text(path, self._gzip))
        self._wanted = {t.upper() for t in options.scan_topics}
        self.params: dict[str, str] = {}

    # -- reading ----------------------------------------------------------------------------

    def _lines(self) -> Iterator[tuple[int, str]]:
        number = 0
        with self._pass() as stream:
            try:
                for number, line in enumerate(stream, start=1):
                    yield number, line
            except (OSError, EOFError, zlib.error) as err:
                raise InputError(
                    f"{self.path}: line {number + 1}: corrupt or truncated "
                    f"{'gzip ' if self._gzip else ''}data: {err}"
                ) from err

    def events(self, plan: ReadPlan | None = None) -> Iterator[LogEvent]:
        """Yield the scans (and ODOM poses when ``plan`` says ``odom``) in file order."""
        want_odom = plan is not None and plan.pose_source == "odom"
        yield from self._events(all_lasers=False, counts=None, want_odom=want_odom)

    def _events(
        self, all_lasers: bool, counts: Counter[str] | None, comments: list[int] | None = None,
        want_odom: bool = False,
    ) -> Iterator[LogEvent]:
        self.params = {}
        last_stamp: dict[str, int] = {}  # scans and ODOM lines count separately
        chosen: str | None = None
        skipped_other = Counter[str]()
        for number, line in self._lines():
            fields = line.split()
            if not fields:
                continue
            kind = fields[0]
            if kind.startswith("#"):
                if comments is not None:
                    comments[0] += 1
                continue
            if counts is not None:
                name = _line_type(kind)
                if name not in counts and len(counts) >= _MAX_LINE_TYPES:
                    name = _OTHER_TYPES
                counts[name] += 1
            try:
                if kind == "PARAM":
                    if len(fields) >= 3:
                        self.params[fields[1]] = fields[2]
                    continue
                if kind in LASER_TYPES or kind == "ODOM":
                    stamp_at = self._stamp_index(kind, fields)
                    recorded = (
                        _seconds_ns(fields[stamp_at])
                        if stamp_at is not None and stamp_at < len(fields)
                        else None
                    )
                    group = "ODOM" if kind == "ODOM" else "LASER"
                    last = last_stamp.get(group)
                    if recorded is not None and (last is None or recorded > last):
                        stamp = recorded
                    else:
                        stamp = 0 if last is None else check_stamp_ns(last + 1, "timestamp")
                    last_stamp[group] = stamp
                    where = f"{self.path.name}: line {number}"
                    if kind == "ODOM":
                        if want_odom:
                            yield self._odom(fields, stamp, where)
                        continue
                    if self._wanted:
                        if kind not in self._wanted:
                            continue
                    elif not all_lasers:
                        if chosen is None:
                            chosen = kind
                        elif kind != chosen:
                            skipped_other[kind] += 1
                            continue
                    scan = self._laser(kind, fields, stamp, where)
                    self.read_stats.records += 1
                    yield scan
            except RecordError as bad:
                self.skip_or_raise(bad.at(f"{self.path}: line {number}: {kind}"))
        for kind, n in sorted(skipped_other.items()):
            self.read_stats.warnings.append(
                f"{self.path}: {n} {kind} lines skipped: reading only {chosen} "
                f"(pass --scan-topic {kind} to read those)"
            )

    @staticmethod
    def _stamp_index(kind: str, fields: list[str]) -> int | None:
        """Index of the ipc timestamp field, or None when the line is too short to tell."""
        try:
            if kind in ("FLASER", "RLASER"):
                return 2 + int(fields[1]) + 6
            if kind == "ODOM":
                return 7
            n = int(fields[8])
            m = int(fields[9 + n])
            return 9 + n + 1 + m + 11
        except (ValueError, IndexError):
            return None  # the parser reports the malformed line

    def _range_max(self, kind: str, ranges: np.ndarray) -> float:
        value = DEFAULT_RANGE_MAX
        param = self.params.get(_PARAM_MAX.get(kind, ""))
        if param is not None:
            try:
                given = float(param)
            except ValueError:
                given = math.nan
            if math.isfinite(given) and given > 0.0:
                value = given
        return self._error_band(value, ranges)

    @staticmethod
    def _error_band(value: float, ranges: np.ndarray) -> float:
        low, high = MM16_ERROR_BAND
        if value <= low or not bool(np.any((ranges >= low) & (ranges < high))):
            return value
        finite = ranges[np.isfinite(ranges)]
        if finite.size and float(finite.max()) >= high:
            return value  # readings beyond the band: not mm mode, the band values are real
        return low

    def _laser(self, kind: str, fields: list[str], stamp: int, where: str) -> Scan:
        if kind in ("FLASER", "RLASER"):
            if len(fields) < 2:
                raise RecordError("missing the reading count")
            n = parse_count(fields[1], "reading count")
            need = 2 + n + 6
            if len(fields) < need:
                raise RecordError(
                    f"expected {n} readings and 6 pose values ({need} fields), "
                    f"got {len(fields)} fields"
                )
            ranges = _ranges(fields, 2, n)
            return self._make(
                kind, stamp, where, _beam_angles(n, self.options.carmen_angles), ranges,
                self._range_max(kind, ranges), fields, 2 + n,
            )
        # ROBOTLASER1 / ROBOTLASER2
        if len(fields) < 10:
            raise RecordError(f"expected at least 10 fields, got {len(fields)}")
        start = parse_finite(fields[2], "start_angle")
        resolution = parse_finite(fields[4], "resolution")
        max_range = parse_number(fields[5], "max_range")
        n = parse_count(fields[8], "reading count")
        if len(fields) < 9 + n + 1:
            raise RecordError(f"expected {n} readings, got {len(fields) - 9}")
        ranges = _ranges(fields, 9, n)
        m = parse_count(fields[9 + n], "remission count")
        pose_at = 9 + n + 1 + m
        if len(fields) < pose_at + 11:
            raise RecordError(
                f"expected {n} readings, {m} remissions, 6 pose values and 5 more fields "
                f"({pose_at + 11} fields), got {len(fields)} fields"
            )
        angles = start + np.arange(n, dtype=np.float64) * resolution
        if math.isfinite(max_range) and max_range > 0.0:
            range_max = self._error_band(max_range, ranges)
        else:
            range_max = self._range_max(kind, ranges)
        return self._make(kind, stamp, where, angles, ranges, range_max, fields, pose_at)

    @staticmethod
    def _make(
        kind: str, stamp: int, where: str, angles: np.ndarray, ranges: np.ndarray,
        range_max: float, fields: list[str], pose_at: int,
    ) -> Scan:
        x = parse_coordinate(fields[pose_at], "laser x")
        y = parse_coordinate(fields[pose_at + 1], "laser y")
        theta = parse_finite(fields[pose_at + 2], "laser theta")
        return Scan(
            stamp_ns=stamp,
            angles=angles,
            ranges=ranges,
            range_min=0.0,
            range_max=range_max,
            frame_id="",
            pose=Pose2D(x, y, theta),
            topic=kind,
            where=where,
        )

    @staticmethod
    def _odom(fields: list[str], stamp: int, where: str) -> PoseStamped:
        if len(fields) < 4:
            raise RecordError(f"expected x y theta, got {len(fields) - 1} fields")
        pose = Pose2D(
            parse_coordinate(fields[1], "x"),
            parse_coordinate(fields[2], "y"),
            parse_finite(fields[3], "theta"),
        )
        return PoseStamped(stamp, "odom", "base_link", from_planar(pose), "ODOM", where)

    # -- describe --------------------------------------------------------------------------

    def describe(self) -> LogInfo:
        """Line types with counts, beam counts, time span and the conventions used.

        One streaming pass over the file (all laser line types are parsed).
        """
        counts: Counter[str] = Counter()
        comments = [0]
        beams: dict[str, Counter[int]] = {}
        range_max: dict[str, set[float]] = {}
        start: int | None = None
        end: int | None = None
        with self._own_stats() as stats:
            for event in self._events(all_lasers=True, counts=counts, comments=comments):
                if isinstance(event, Scan):
                    beams.setdefault(event.topic, Counter())[len(event.ranges)] += 1
                    range_max.setdefault(event.topic, set()).add(event.range_max)
                    start = event.stamp_ns if start is None else start
                    end = event.stamp_ns
        lasers = [k for k in counts if k in LASER_TYPES]
        topics = [TopicInfo(name=k, msgtype=f"carmen/{k}", count=c) for k, c in counts.items()]
        line_types = ", ".join(f"{k} {c}" for k, c in sorted(counts.items())) or "none"
        notes = [f"line types: {line_types}"]
        if comments[0]:
            notes[0] += f"; {comments[0]} comment lines"
        for kind in lasers:
            shape = ", ".join(f"{c}x{n}" for n, c in sorted(beams.get(kind, Counter()).items()))
            rmax = ", ".join(f"{v:g}" for v in sorted(range_max.get(kind, ())))
            notes.append(f"{kind}: scans x beams {shape}; range_max {rmax} m")
        if any(k in ("FLASER", "RLASER") for k in lasers):
            notes.append(
                f"FLASER beam angles: {self.options.carmen_angles!r} convention "
                "(--carmen-angles carmen|ros)"
            )
        for name in ("robot_frontlaser_offset", "robot_rearlaser_offset",
                     "robot_front_laser_max", "robot_rear_laser_max"):
            if name in self.params:
                notes.append(f"PARAM {name} = {self.params[name]}")
        if len(lasers) > 1 and not self._wanted:
            notes.append(f"several laser line types; a build reads {lasers[0]} unless told")
        notes.append("stamps: the lines' ipc_ts, forced strictly increasing in file order")
        notes.extend(skipped_notes(stats, "lines"))
        return LogInfo(
            path=self.path,
            format=self.format_name,
            topics=topics,
            start_ns=start,
            end_ns=end,
            frames=[],
            scan_topics=lasers,
            pose_sources_available="inline",
            notes=notes,
        )
