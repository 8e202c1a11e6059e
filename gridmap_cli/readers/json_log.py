"""JSON scan logs: the seed project's ``scan_data``, its robot's position records, CSM laser_data.

Containers, told apart by the content (the first non-blank character) and the suffix:

- **JSON array** (``[`` first): ``[record, record, ...]``.
- **JSON Lines** (``.jsonl`` / ``.ndjson``): one record per line, blank lines ignored.
- **concatenated values** (``{`` first, any other suffix): one or more records separated
  by whitespace; this covers a single (pretty-printed) object and JSON Lines content in a
  ``.json`` file.

Records:

- **scan object** (the seed's ``update_from_scan(robot_pose, scan_data)`` as one record)::

      {"timestamp": 1700000000.25, "pose": [x, y, theta],
       "scan": [{"inertial_angle": 0.785, "base_distance": 1.5}, ...]}

  ``scan_results`` (the seed robot's attribute name) may stand for ``scan``. Beams are
  either the seed's ``{"inertial_angle": rad, "base_distance": m}`` or the seed robot's
  ``{"position": {"angle": degrees, "distance": millimetres}}`` (one kind per scan).
  Optional ``range_min`` / ``range_max`` (in the range unit) are passed on.
- **bare beam records** (the seed's ``scan_data`` list itself, or the robot's
  ``scan_results`` list): when the FIRST record is a beam, the whole file is ONE scan at
  time 0 and pose (0, 0, 0), exactly as the seed's integration example hard-codes
  ``robot_pose = (0.0, 0.0, 0.0)``; a warning says so.
- **CSM laser_data** (Andrea Censi's scan matcher, ``ld_write_as_json``; recognised by
  ``nrays`` AND ``readings``)::

      {"nrays": 3, "min_theta": -1.57, "max_theta": 1.57, "theta": [-1.57, 0, 1.57],
       "readings": [1.2, null, 3.4], "valid": [1, 0, 1],
       "odometry": [x, y, theta], "estimate": [null, null, null], "true_pose": [...],
       "timestamp": [sec, usec]}

  ALWAYS radians and metres (CSM's contract), whatever ``ReadOptions`` say. Angles are
  ``theta[]`` when it is present and complete (``nrays`` finite numbers), else
  ``min_theta + i*(max_theta - min_theta)/(nrays - 1)`` (a warning says so when ``theta``
  is there but has nulls). ``readings`` must hold ``nrays`` numbers or nulls; a reading
  that is null or whose ``valid[i]`` is 0 becomes NaN (``valid`` absent: every reading
  counts). Optional ``min_reading`` / ``max_reading`` become ``range_min`` / ``range_max``.
  CSM writes NaN as null, so a pose ``[null, null, null]`` means "not set". Pose rule (no
  option): the first of ``true_pose`` (ground truth), ``estimate`` (the scan matcher's
  corrected pose), ``odometry`` that is set, chosen by the FIRST record that has one and
  kept for the whole file, because the three live in different frames and switching
  between them would tear the map; a later record that lacks the chosen source is a bad
  record, and one that has a better source than the chosen one gets a warning. A record
  with no pose at all is at (0, 0, 0) (a warning). ``timestamp`` ``[sec, usec]`` becomes
  ``sec*10^9 + usec*1000`` ns exactly (``usec`` in 0..999999); a plain number of seconds
  is also taken; missing, null, ``[null, null]`` or CSM's "unset" ``[-1, -1]`` makes the
  record index the time, as below. Other keys (``cluster``, ``alpha``, ``cov_readings``...)
  are ignored.

Units: ``inertial_angle``/``base_distance`` are radians and metres by the seed's contract,
which are also ``ReadOptions``' defaults; a user who overrides ``angle_unit`` /
``range_unit`` gets them applied (to ``inertial_angle`` and the pose's ``theta``; to
``base_distance``, ``range_min`` and ``range_max``). Seed-robot ``position`` records are
ALWAYS degrees and millimetres (as in the seed's conversion code) whatever the options
say. The pose is ``[x, y, theta]`` (or ``{"x", "y", "theta"}``), x and y ALWAYS metres,
``theta`` in ``angle_unit`` (radians by default), in every layout. Bearings are relative
to the pose heading, counter-clockwise (``world = x + d*cos(theta + angle)``).

Optional fields: a missing or null ``pose`` is (0, 0, 0); a missing ``timestamp`` makes
the record's 0-based index the time in seconds (record k at k s). Both add one warning.
(CSM records: see above for their pose and timestamp fields.)
``timestamp`` (seconds, a number or a numeric string) is converted to integer ns exactly
from its decimal text, never through a float. Ranges may be numbers, ``NaN``,
``Infinity``, ``-Infinity`` (Python's JSON extensions) or ``null`` (read as NaN); they are
kept raw. Bearings must be finite numbers. Unknown keys are ignored.

Errors name the file, the record (1-based: ``record 4`` is the fourth) and the line it
starts on, then the JSON path inside the record (0-based): ``"run.json: record 4
(line 5): scan[17].base_distance: expected a number or null, got 'x'"``.

With ``ReadOptions.skip_bad``, a record that is valid JSON but not a valid scan (or beam)
is skipped and counted in ``stats.skipped_bad``; so is a JSON Lines line that is not valid
JSON. A syntax error in an array or in concatenated values cannot be resynchronised and
always fails.

Streaming: the file is read in chunks of :attr:`JsonReader.chunk_size` characters and
parsed one record at a time with :meth:`json.JSONDecoder.raw_decode`; a JSON array is
never loaded whole (only the bare-beam layout, which is a single scan, is accumulated).
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any, ClassVar

import numpy as np

from gridmap_cli.core.records import IDENTITY_POSE, LogEvent, Pose2D, Scan
from gridmap_cli.core.timestamps import parse_seconds_ns
from gridmap_cli.errors import InputError
from gridmap_cli.readers.base import LogInfo, ReadOptions, ReadStats
from gridmap_cli.readers.text_values import TextReaderBase, check_units, describe_by_reading

_LINES_SUFFIXES = (".jsonl", ".ndjson")
_WHITESPACE = " \t\n\r"
_EXPECTED = (
    "expected a JSON array of scans, JSON Lines, the seed robot's position records, "
    "or CSM laser_data records"
)
#: CSM pose fields, best first: ground truth, scan-matcher estimate, raw odometry.
_CSM_POSES = ("true_pose", "estimate", "odometry")


class _JsonNumber(str):
    """The text of a JSON number with a fraction or exponent (kept exact for timestamps)."""

    __slots__ = ()


_DECODER = json.JSONDecoder(parse_float=_JsonNumber)


def _open_text(path: Path) -> IO[str]:
    """Open ``path`` for reading as UTF-8 text (a BOM is skipped); tests spy on this."""
    return open(path, encoding="utf-8-sig")


class _Bad(Exception):
    """A record that is valid JSON but not a valid scan (message without the prefix)."""


class _Syntax(Exception):
    """Invalid JSON at a given line (message without the prefix)."""

    def __init__(self, message: str, line: int) -> None:
        super().__init__(message)
        self.line = line


class _ChunkScanner:
    """Pull JSON values one at a time out of a text stream read in chunks."""

    def __init__(self, stream: IO[str], chunk_size: int) -> None:
        self.stream = stream
        self.chunk_size = chunk_size
        self.buf = ""
        self.pos = 0
        self.base_line = 1  # line number of buf[0]
        self.eof = False

    def line_at(self, pos: int) -> int:
        return self.base_line + self.buf.count("\n", 0, pos)

    def _more(self, at_least: int = 0) -> bool:
        """Drop the consumed prefix and append at least one more chunk; False at EOF."""
        if self.eof:
            return False
        if self.pos:
            self.base_line += self.buf.count("\n", 0, self.pos)
            self.buf = self.buf[self.pos :]
            self.pos = 0
        chunk = self.stream.read(max(self.chunk_size, at_least))
        if not chunk:
            self.eof = True
            return False
        self.buf += chunk
        return True

    def peek(self) -> str:
        """Skip whitespace and return the next character ('' at the end of the file)."""
        while True:
            buf, pos, end = self.buf, self.pos, len(self.buf)
            while pos < end and buf[pos] in _WHITESPACE:
                pos += 1
            self.pos = pos
            if pos < end:
                return buf[pos]
            if not self._more():
                return ""

    def value(self) -> Any:
        """Decode the value that starts at the current position (after :meth:`peek`)."""
        while True:
            try:
                obj, end = _DECODER.raw_decode(self.buf, self.pos)
            except json.JSONDecodeError as err:
                # Perhaps only cut by the chunk boundary (the error is then at the end of
                # the buffer, or an unterminated string): read as much again and retry.
                cut = err.pos >= len(self.buf) - 32 or err.msg.startswith("Unterminated")
                if cut and self._more(len(self.buf) - self.pos):
                    continue
                raise _Syntax(f"invalid JSON: {err.msg}", self.line_at(err.pos)) from None
            if end == len(self.buf) and not isinstance(obj, (dict, list)) and self._more():
                continue  # a number or literal may go on in the next chunk
            self.pos = end
            return obj


class JsonReader(TextReaderBase):
    """Reader of JSON / JSON Lines scan logs; see the module docstring for the layouts."""

    format_name: ClassVar[str] = "json"
    #: Characters read at a time (records larger than this are read in several chunks).
    chunk_size: ClassVar[int] = 1 << 16

    def __init__(self, path: Path, options: ReadOptions) -> None:
        self.path = Path(path)
        self.options = options
        self.stats = ReadStats()
        self._angle_factor, self._range_divisor = check_units(options)
        super().__init__(lambda path: _open_text(path))  # looked up per call: tests spy on it
        self._container = self._sniff()
        self._beam_layout = ""
        self._csm_pose_key = ""  # the CSM pose source chosen by the first posed record
        self._csm_pose_record = 0  # that record's 1-based number

    # -- context manager -------------------------------------------------------------

    # -- helpers -----------------------------------------------------------------------

    def _sniff(self) -> str:
        """Return ``"array"``, ``"lines"`` or ``"values"`` from the first character."""
        stream = self._open()
        try:
            scanner = _ChunkScanner(stream, 4096)
            first = self._guard(scanner.peek)
            line = scanner.line_at(scanner.pos)
        finally:
            stream.close()
        if first == "":
            raise InputError(f"{self.path}: line 1: empty file; {_EXPECTED}")
        if first == "[":
            return "array"
        if first == "{":
            suffix = self.path.name.lower()
            return "lines" if suffix.endswith(_LINES_SUFFIXES) else "values"
        raise InputError(f"{self.path}: line {line}: got {first!r}; {_EXPECTED}")

    def _guard(self, call: Any) -> Any:
        try:
            return call()
        except UnicodeDecodeError as err:
            raise InputError(f"{self.path}: not UTF-8 text ({err.reason})") from err
        except OSError as err:
            raise InputError(f"{self.path}: cannot read: {err.strerror or err}") from err

    def _prefix(self, number: int, line: int) -> str:
        return f"{self.path}: record {number} (line {line})"

    def _warn(self, message: str) -> None:
        if message not in self.stats.warnings:
            self.stats.warnings.append(message)

    # -- containers: yield (0-based index, line, value) --------------------------------

    def _array_values(self, scanner: _ChunkScanner) -> Iterator[tuple[int, int, Any]]:
        scanner.peek()
        scanner.pos += 1  # the '['
        index = 0
        if scanner.peek() == "]":
            scanner.pos += 1
        else:
            while True:
                c = scanner.peek()
                line = scanner.line_at(scanner.pos)
                if c == "":
                    raise InputError(
                        f"{self._prefix(index + 1, line)}: unexpected end of file; "
                        "expected a value (the array is not closed with ']')"
                    )
                if c == "]":
                    raise InputError(
                        f"{self._prefix(index + 1, line)}: expected a value, got ']' "
                        "(a comma before the closing bracket)"
                    )
                try:
                    value = scanner.value()
                except _Syntax as err:
                    raise InputError(f"{self._prefix(index + 1, line)}: {err}") from None
                yield index, line, value
                index += 1
                c = scanner.peek()
                if c == ",":
                    scanner.pos += 1
                    continue
                if c == "]":
                    scanner.pos += 1
                    break
                where = f"{self.path}: line {scanner.line_at(scanner.pos)}: after record {index}"
                if c == "":
                    raise InputError(f"{where}: unexpected end of file; expected ',' or ']'")
                raise InputError(f"{where}: expected ',' or ']', got {c!r}")
        c = scanner.peek()
        if c != "":
            line = scanner.line_at(scanner.pos)
            raise InputError(
                f"{self.path}: line {line}: unexpected {c!r} after the array's closing ']'"
            )

    def _concatenated_values(self, scanner: _ChunkScanner) -> Iterator[tuple[int, int, Any]]:
        index = 0
        while scanner.peek() != "":
            line = scanner.line_at(scanner.pos)
            try:
                value = scanner.value()
            except _Syntax as err:
                raise InputError(f"{self._prefix(index + 1, line)}: {err}") from None
            yield index, line, value
            index += 1

    def _line_values(self, stream: IO[str]) -> Iterator[tuple[int, int, Any]]:
        index = 0
        for line_number, text in enumerate(stream, 1):
            if not text.strip():
                continue
            try:
                value = _DECODER.decode(text)
            except json.JSONDecodeError as err:
                if self.options.skip_bad:
                    self.stats.skipped_bad += 1
                    index += 1
                    continue
                raise InputError(
                    f"{self._prefix(index + 1, line_number)}: invalid JSON: {err.msg} "
                    f"(column {err.colno})"
                ) from None
            yield index, line_number, value
            index += 1

    # -- reading -----------------------------------------------------------------------

    def events(self) -> Iterator[LogEvent]:
        """Yield the log's scans in file order (see the module docstring)."""
        self._csm_pose_key, self._csm_pose_record = "", 0
        with self._pass() as stream:
            if self._container == "lines":
                values = self._line_values(stream)
            else:
                scanner = _ChunkScanner(stream, self.chunk_size)
                if self._container == "array":
                    values = self._array_values(scanner)
                else:
                    values = self._concatenated_values(scanner)
            for scan in self._scans(values):
                self.stats.records += 1
                yield scan

    def _scans(self, values: Iterator[tuple[int, int, Any]]) -> Iterator[Scan]:
        skip_bad = self.options.skip_bad
        mode = ""  # "scans" or "beams", set by the first good record
        beam_angles: list[float] = []
        beam_ranges: list[float] = []
        beam_kind = ""
        first_line = 0
        yielded = 0
        while True:
            item = self._guard(lambda: next(values, None))
            if item is None:
                break
            index, line, value = item
            try:
                if not isinstance(value, dict):
                    raise _Bad(f"expected an object (a scan or a beam record), got {_kind(value)}")
                is_beam = "position" in value or "inertial_angle" in value
                if not mode:
                    mode = "beams" if is_beam else "scans"
                if mode == "beams":
                    if not is_beam:
                        raise _Bad(
                            "expected a beam record like the first one "
                            "({'inertial_angle', 'base_distance'} or {'position': ...}), "
                            f"got keys {sorted(value)[:6]}"
                        )
                    kind = "robot" if "position" in value else "seed"
                    if beam_kind and kind != beam_kind:
                        raise _Bad("a different beam layout than the first record's")
                    angle, distance = self._beam(value, kind, "")
                    if not beam_kind:
                        beam_kind, first_line = kind, line
                    beam_angles.append(angle)
                    beam_ranges.append(distance)
                    continue
                if is_beam:
                    raise _Bad("a bare beam record among scan objects")
                if "nrays" in value and "readings" in value:
                    scan = self._csm_record(value, index, line)
                else:
                    scan = self._scan_object(value, index, line)
            except _Bad as bad:
                if skip_bad:
                    self.stats.skipped_bad += 1
                    continue
                raise InputError(f"{self._prefix(index + 1, line)}: {bad}") from None
            yielded += 1
            yield scan
        if beam_kind:
            self._warn(
                f"{self.path}: a bare list of beam records: one scan at time 0 and "
                "pose (0, 0, 0), as the seed robot hard-codes it"
            )
            yield self._make_scan(
                0,
                IDENTITY_POSE,
                beam_angles,
                beam_ranges,
                beam_kind,
                0.0,
                math.inf,
                f"{self.path}: record 1 (line {first_line})",
            )
            return
        if yielded:
            return
        if self.stats.skipped_bad:
            raise InputError(
                f"{self.path}: no valid records ({self.stats.skipped_bad} bad records skipped)"
            )
        raise InputError(f"{self.path}: no records (an empty array or list); {_EXPECTED}")

    def _scan_object(self, value: dict[str, Any], index: int, line: int) -> Scan:
        if "scan" in value and "scan_results" in value:
            raise _Bad("both 'scan' and 'scan_results'; give one list of beams")
        key = "scan" if "scan" in value else "scan_results"
        beams = value.get(key)
        if beams is None and ("nrays" in value or "readings" in value):
            missing = "readings" if "nrays" in value else "nrays"
            raise _Bad(
                f"{missing}: missing (a CSM laser_data record needs both 'nrays' and 'readings')"
            )
        if beams is None:
            raise _Bad(
                "expected a scan object with a 'scan' (or 'scan_results') list of beams, "
                f"got keys {sorted(value)[:6]}"
            )
        if not isinstance(beams, list):
            raise _Bad(f"{key}: expected a list of beams, got {_kind(beams)}")

        stamp = value.get("timestamp")
        if stamp is None:
            stamp_ns = index * 1_000_000_000
            self._warn(
                f"{self.path}: records without 'timestamp': the record index is used as "
                "the time in seconds"
            )
        else:
            stamp_ns = _stamp_ns(stamp)

        pose_value = value.get("pose")
        if pose_value is None:
            pose = IDENTITY_POSE
            self._warn(
                f"{self.path}: records without 'pose': the pose is (0, 0, 0), as the seed "
                "robot hard-codes it"
            )
        else:
            pose = self._pose(pose_value)

        range_min = self._range_limit(value, "range_min", 0.0)
        range_max = self._range_limit(value, "range_max", math.inf)

        angles: list[float] = []
        ranges: list[float] = []
        kind = ""
        for j, beam in enumerate(beams):
            path = f"{key}[{j}]"
            if not isinstance(beam, dict):
                raise _Bad(f"{path}: expected a beam object, got {_kind(beam)}")
            beam_kind = "robot" if "position" in beam else "seed"
            if kind and beam_kind != kind:
                raise _Bad(f"{path}: a different beam layout than {key}[0]'s")
            kind = beam_kind
            angle, distance = self._beam(beam, beam_kind, path + ".")
            angles.append(angle)
            ranges.append(distance)
        return self._make_scan(
            stamp_ns,
            pose,
            angles,
            ranges,
            kind or "seed",
            range_min,
            range_max,
            f"{self.path}: record {index + 1} (line {line})",
        )

    def _csm_record(self, value: dict[str, Any], index: int, line: int) -> Scan:
        """A CSM ``laser_data`` record as a Scan (see the module docstring)."""
        nrays = value["nrays"]
        if isinstance(nrays, bool) or not isinstance(nrays, int) or nrays < 0:
            raise _Bad(f"nrays: expected a non-negative integer, got {_short(nrays)}")
        readings = _csm_list(value, "readings", nrays)
        assert readings is not None
        valid = _csm_list(value, "valid", nrays)
        ranges = np.empty(nrays, dtype=np.float64)
        for i, reading in enumerate(readings):
            if valid is not None:
                flag = valid[i]
                if flag not in (0, 1) or not isinstance(flag, (int, bool)):
                    raise _Bad(f"valid[{i}]: expected 0 or 1, got {_short(flag)}")
            if reading is None:
                ranges[i] = math.nan
                continue
            number = _to_float(reading)
            if number is None:
                raise _Bad(f"readings[{i}]: expected a number or null, got {_short(reading)}")
            ranges[i] = number if valid is None or valid[i] else math.nan

        angles = self._csm_angles(value, nrays)
        range_min = _csm_limit(value, "min_reading", 0.0)
        range_max = _csm_limit(value, "max_reading", math.inf)
        pose = self._csm_pose(value, index)

        stamp = value.get("timestamp")
        if stamp is None or stamp == [-1, -1] or stamp == [None, None]:
            stamp_ns = index * 1_000_000_000
            self._warn(
                f"{self.path}: records without 'timestamp': the record index is used as "
                "the time in seconds"
            )
        elif isinstance(stamp, list):
            stamp_ns = _csm_stamp_ns(stamp)
        else:
            stamp_ns = _stamp_ns(stamp)

        if not self._beam_layout:
            self._beam_layout = "csm"
        return Scan(
            stamp_ns=stamp_ns,
            angles=angles,
            ranges=ranges,
            range_min=range_min,
            range_max=range_max,
            pose=pose,
            where=f"{self.path}: record {index + 1} (line {line})",
        )

    def _csm_angles(self, value: dict[str, Any], nrays: int) -> np.ndarray:
        theta = _csm_list(value, "theta", nrays)
        if theta is not None:
            angles = np.empty(nrays, dtype=np.float64)
            complete = True
            for i, item in enumerate(theta):
                number = math.nan if item is None else _to_float(item)
                if number is None:
                    raise _Bad(f"theta[{i}]: expected a number or null, got {_short(item)}")
                complete = complete and math.isfinite(number)
                angles[i] = number
            if complete:
                return angles
            self._warn(
                f"{self.path}: CSM records whose 'theta' has nulls: beam angles are spread "
                "evenly from min_theta to max_theta instead"
            )
        if nrays == 0:
            return np.empty(0, dtype=np.float64)
        why = "(needed when 'theta' is absent or incomplete)"
        for key in ("min_theta", "max_theta"):
            if value.get(key) is None:
                raise _Bad(f"{key}: missing or null {why}")
        min_theta = _finite(value, "min_theta", "")
        max_theta = _finite(value, "max_theta", "")
        if nrays == 1:
            return np.array([min_theta], dtype=np.float64)
        step = (max_theta - min_theta) / (nrays - 1)
        return min_theta + np.arange(nrays, dtype=np.float64) * step

    def _csm_pose(self, value: dict[str, Any], index: int) -> Pose2D:
        """The pose by the file's CSM pose rule (see the module docstring)."""
        poses = {key: _csm_pose_value(value, key) for key in _CSM_POSES}
        available = [key for key in _CSM_POSES if poses[key] is not None]
        chosen = self._csm_pose_key
        if not chosen:
            if not available:
                self._warn(
                    f"{self.path}: CSM records without a pose (true_pose, estimate and "
                    "odometry all missing or null): the pose is (0, 0, 0)"
                )
                return IDENTITY_POSE
            chosen = available[0]
            self._csm_pose_key, self._csm_pose_record = chosen, index + 1
        elif chosen not in available:
            raise _Bad(
                f"{chosen}: missing or null, but record {self._csm_pose_record} took its "
                f"pose from '{chosen}' (poses from different fields are in different frames)"
            )
        elif available[0] != chosen:
            self._warn(
                f"{self.path}: some CSM records have '{available[0]}', but the poses come from "
                f"'{chosen}' as in record {self._csm_pose_record} (one frame for the whole file)"
            )
        pose = poses[chosen]
        assert pose is not None
        return pose

    def _beam(self, beam: dict[str, Any], kind: str, path: str) -> tuple[float, float]:
        """Return the raw (angle, distance) of a beam, in its layout's units."""
        if kind == "robot":
            position = beam["position"]
            if not isinstance(position, dict):
                raise _Bad(f"{path}position: expected an object, got {_kind(position)}")
            return (
                _finite(position, "angle", f"{path}position."),
                _range(position, "distance", f"{path}position."),
            )
        if "base_distance" not in beam:
            raise _Bad(f"{path}base_distance: missing (a beam needs 'inertial_angle' too)")
        return _finite(beam, "inertial_angle", path), _range(beam, "base_distance", path)

    def _pose(self, value: Any) -> Pose2D:
        if isinstance(value, dict):
            missing = [k for k in ("x", "y", "theta") if k not in value]
            if missing:
                raise _Bad(f"pose: missing {', '.join(repr(k) for k in missing)}")
            x, y, theta = (_finite(value, k, "pose.") for k in ("x", "y", "theta"))
        elif isinstance(value, list) and len(value) == 3:
            numbers = [_to_float(v) for v in value]
            for i, number in enumerate(numbers):
                if number is None or not math.isfinite(number):
                    raise _Bad(f"pose[{i}]: expected a finite number, got {_short(value[i])}")
            x, y, theta = (float(n) for n in numbers)  # type: ignore[arg-type]
        else:
            raise _Bad(f"pose: expected [x, y, theta], got {_short(value)}")
        return Pose2D(x, y, theta * self._angle_factor)

    def _range_limit(self, value: dict[str, Any], key: str, default: float) -> float:
        if value.get(key) is None:
            return default
        number = _to_float(value[key])
        if number is None or math.isnan(number):
            raise _Bad(f"{key}: expected a number, got {_short(value[key])}")
        return number / self._range_divisor

    def _make_scan(
        self,
        stamp_ns: int,
        pose: Pose2D,
        angles: list[float],
        ranges: list[float],
        kind: str,
        range_min: float,
        range_max: float,
        where: str,
    ) -> Scan:
        angle_array = np.array(angles, dtype=np.float64)
        range_array = np.array(ranges, dtype=np.float64)
        if kind == "robot":
            angle_array = np.deg2rad(angle_array)
            range_array /= 1000.0
        else:
            if self._angle_factor != 1.0:
                angle_array *= self._angle_factor
            if self._range_divisor != 1.0:
                range_array /= self._range_divisor
        if not self._beam_layout:
            self._beam_layout = kind
        return Scan(
            stamp_ns=stamp_ns,
            angles=angle_array,
            ranges=range_array,
            range_min=range_min,
            range_max=range_max,
            pose=pose,
            where=where,
        )

    def describe(self) -> LogInfo:
        """Return the time span and scan count (one streaming pass over the file)."""
        # the pass detects the container and beam layout that the note names
        info = describe_by_reading(self, [], "records")
        container = {
            "array": "a JSON array",
            "lines": "JSON Lines",
            "values": "concatenated JSON values",
        }[self._container]
        layout = {
            "robot": "seed-robot position records (angle deg, distance mm)",
            "csm": "CSM laser_data records (rad, m; poses from "
            f"{self._csm_pose_key or 'nowhere: (0, 0, 0)'})",
            "seed": "seed scan_data beams (inertial_angle "
            f"{self.options.angle_unit}, base_distance {self.options.range_unit})",
            "": "no beams",
        }[self._beam_layout]
        info.notes.insert(1, f"{container} of {layout}")
        return info


# -- value helpers (raise _Bad with a JSON path) ---------------------------------------


def _kind(value: Any) -> str:
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "a boolean"
    if isinstance(value, (int, float, _JsonNumber)):
        return f"the number {value}"
    if isinstance(value, str):
        return f"the string {_short(value)}"
    if isinstance(value, list):
        return f"a list of {len(value)}"
    return "an object"


def _short(value: Any) -> str:
    text = repr(str(value)) if isinstance(value, _JsonNumber) else repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def _to_float(value: Any) -> float | None:
    """The float of a JSON number (``None`` for anything else, booleans included)."""
    if isinstance(value, bool):
        return None
    if isinstance(value, (float, _JsonNumber)):
        return float(value)
    if isinstance(value, int):
        try:
            return float(value)
        except OverflowError:
            return None
    return None


def _finite(obj: dict[str, Any], key: str, path: str) -> float:
    if key not in obj:
        raise _Bad(f"{path}{key}: missing")
    number = _to_float(obj[key])
    if number is None or not math.isfinite(number):
        raise _Bad(f"{path}{key}: expected a finite number, got {_short(obj[key])}")
    return number


def _range(obj: dict[str, Any], key: str, path: str) -> float:
    if key not in obj:
        raise _Bad(f"{path}{key}: missing")
    value = obj[key]
    if value is None:
        return math.nan
    number = _to_float(value)
    if number is None:
        raise _Bad(f"{path}{key}: expected a number or null, got {_short(value)}")
    return number


def _stamp_ns(value: Any) -> int:
    if isinstance(value, bool):
        raise _Bad(f"timestamp: expected a number of seconds, got {_short(value)}")
    if isinstance(value, int):
        return value * 1_000_000_000
    if isinstance(value, str):  # _JsonNumber, or a numeric string
        try:
            return parse_seconds_ns(value)
        except ValueError:
            pass
    raise _Bad(f"timestamp: expected a finite number of seconds, got {_short(value)}")


# -- CSM laser_data helpers ------------------------------------------------------------


def _csm_list(value: dict[str, Any], key: str, nrays: int) -> list[Any] | None:
    """The per-ray list ``key`` (None when absent or null); its length must be ``nrays``."""
    items = value.get(key)
    if items is None:
        return None
    if not isinstance(items, list):
        raise _Bad(f"{key}: expected a list of {nrays} values (nrays), got {_kind(items)}")
    if len(items) != nrays:
        raise _Bad(f"{key}: {len(items)} values, but nrays is {nrays}")
    return items


def _csm_limit(value: dict[str, Any], key: str, default: float) -> float:
    if value.get(key) is None:
        return default
    number = _to_float(value[key])
    if number is None or math.isnan(number):
        raise _Bad(f"{key}: expected a number, got {_short(value[key])}")
    return number


def _csm_pose_value(value: dict[str, Any], key: str) -> Pose2D | None:
    """The ``[x, y, theta]`` at ``key`` (metres, radians); None when absent or all null."""
    items = value.get(key)
    if items is None:
        return None
    if not isinstance(items, list) or len(items) != 3:
        raise _Bad(f"{key}: expected [x, y, theta], got {_short(items)}")
    if all(item is None for item in items):
        return None
    numbers = []
    for i, item in enumerate(items):
        number = _to_float(item)
        if number is None or not math.isfinite(number):
            raise _Bad(f"{key}[{i}]: expected a finite number, got {_short(item)}")
        numbers.append(number)
    return Pose2D(numbers[0], numbers[1], numbers[2])


def _csm_stamp_ns(stamp: list[Any]) -> int:
    """CSM's ``[sec, usec]`` (a ``struct timeval``) as integer ns."""
    if len(stamp) != 2:
        raise _Bad(f"timestamp: expected [sec, usec], got {_short(stamp)}")
    for i, item in enumerate(stamp):
        if isinstance(item, bool) or not isinstance(item, int):
            raise _Bad(f"timestamp[{i}]: expected an integer, got {_short(item)}")
    sec, usec = stamp
    if not 0 <= usec < 1_000_000:
        raise _Bad(f"timestamp[1]: microseconds must be 0..999999, got {usec}")
    return sec * 1_000_000_000 + usec * 1_000
