"""JSON scan logs: the seed module's ``scan_data``, its robot's records, CSM laser_data.

:class:`JsonReader` tells the container (an array, JSON Lines, concatenated values) from
the first character and the suffix, streams its values (``json_scanner``) and turns each
record into a scan (``json_layouts``, ``json_csm``). The layouts, units, value ranges and
``--skip-bad`` rules are in ``docs/formats.md`` (JSON).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import IO, Any, ClassVar, TypeVar

from gridmap_cli.core.records import IDENTITY_POSE, LogEvent, Scan
from gridmap_cli.errors import InputError, RecordError
from gridmap_cli.readers.base import LogInfo, ReadOptions, ReadPlan, ReadStats
from gridmap_cli.readers.json_csm import CsmRecords, is_csm
from gridmap_cli.readers.json_layouts import ScanRecords, kind, short
from gridmap_cli.readers.json_scanner import (
    ChunkScanner,
    array_values,
    concatenated_values,
    line_values,
)
from gridmap_cli.readers.text_base import TextReaderBase
from gridmap_cli.readers.text_values import check_units

_LINES_SUFFIXES = (".jsonl", ".ndjson")
_EXPECTED = (
    "expected a JSON array of scans, JSON Lines, the seed robot's position records, "
    "or CSM laser_data records"
)

T = TypeVar("T")


def _open_text(path: Path) -> IO[str]:
    """Open ``path`` for reading as UTF-8 text (a BOM is skipped); tests spy on this."""
    return open(path, encoding="utf-8-sig")


class JsonReader(TextReaderBase):
    """Reader of JSON / JSON Lines scan logs; see ``docs/formats.md`` for the layouts."""

    format_name: ClassVar[str] = "json"
    #: Characters read at a time (records larger than this are read in several chunks).
    chunk_size: ClassVar[int] = 1 << 16

    def __init__(self, path: Path, options: ReadOptions) -> None:
        self.path = Path(path)
        self.options = options
        self.read_stats = ReadStats()
        angle_factor, range_divisor = check_units(options)
        super().__init__(lambda path: _open_text(path))  # looked up per call: tests spy on it
        self._container = self._sniff()
        self._records = ScanRecords(self.path, angle_factor, range_divisor, self._warn)
        self._csm = CsmRecords(self.path, self._records, self._warn)

    # -- helpers -----------------------------------------------------------------------

    def _sniff(self) -> str:
        """Return ``"array"``, ``"lines"`` or ``"values"`` from the first character."""
        stream = self._open()
        try:
            scanner = ChunkScanner(stream, 4096)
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

    def _guard(self, call: Callable[[], T]) -> T:
        try:
            return call()
        except UnicodeDecodeError as err:
            raise InputError(f"{self.path}: not UTF-8 text ({err.reason})") from err
        except OSError as err:
            raise InputError(f"{self.path}: cannot read: {err.strerror or err}") from err

    def _warn(self, message: str) -> None:
        if message not in self.read_stats.warnings:
            self.read_stats.warnings.append(message)

    # -- reading -----------------------------------------------------------------------

    def events(self, plan: ReadPlan | None = None) -> Iterator[LogEvent]:
        """Yield the log's scans in file order (poses inline: ``plan`` changes nothing)."""
        self._csm.reset()
        with self._pass() as stream:
            if self._container == "lines":
                values = line_values(self.path, stream, self.skip_or_raise)
            else:
                scanner = ChunkScanner(stream, self.chunk_size)
                if self._container == "array":
                    values = array_values(self.path, scanner)
                else:
                    values = concatenated_values(self.path, scanner)
            for scan in self._scans(values):
                self.read_stats.records += 1
                yield scan

    def _scans(self, values: Iterator[tuple[int, int, Any]]) -> Iterator[Scan]:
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
                    raise RecordError(
                        f"expected an object (a scan or a beam record), got {kind(value)}"
                    )
                is_beam = "position" in value or "inertial_angle" in value
                if not mode:
                    mode = "beams" if is_beam else "scans"
                if mode == "beams":
                    if not is_beam:
                        raise RecordError(
                            "expected a beam record like the first one "
                            "({'inertial_angle', 'base_distance'} or {'position': ...}), "
                            f"got keys {short(sorted(value)[:6])}"
                        )
                    this_kind = "robot" if "position" in value else "seed"
                    if beam_kind and this_kind != beam_kind:
                        raise RecordError("a different beam layout than the first record's")
                    angle, distance = self._records.beam(value, this_kind, "")
                    if not beam_kind:
                        beam_kind, first_line = this_kind, line
                    beam_angles.append(angle)
                    beam_ranges.append(distance)
                    continue
                if is_beam:
                    raise RecordError("a bare beam record among scan objects")
                if is_csm(value):
                    scan = self._csm.scan(value, index, line)
                else:
                    scan = self._records.scan_object(value, index, line)
            except RecordError as bad:
                self.skip_or_raise(bad.at(f"{self.path}: record {index + 1} (line {line})"))
                continue
            yielded += 1
            yield scan
        if beam_kind:
            self._warn(
                f"{self.path}: a bare list of beam records: one scan at time 0 and "
                "pose (0, 0, 0), as the seed robot hard-codes it"
            )
            yield self._records.make_scan(
                0, IDENTITY_POSE, beam_angles, beam_ranges, beam_kind, 0.0, math.inf,
                f"{self.path}: record 1 (line {first_line})",
            )
            return
        if yielded:
            return
        if self.read_stats.skipped_bad:
            raise InputError(
                f"{self.path}: no valid records ({self.read_stats.skipped_bad} bad records skipped)"
            )
        raise InputError(f"{self.path}: no records (an empty array or list); {_EXPECTED}")

    def describe(self) -> LogInfo:
        """Return the time span and scan count (one streaming pass over the file)."""
        # the pass detects the container and beam layout that the note names
        info = self._describe_by_reading([], "records")
        container = {
            "array": "a JSON array",
            "lines": "JSON Lines",
            "values": "concatenated JSON values",
        }[self._container]
        layout = {
            "robot": "the seed robot's position records (angle deg, distance mm)",
            "csm": "CSM laser_data records (rad, m; poses from "
            f"{self._csm.pose_key or 'nowhere: (0, 0, 0)'})",
            "seed": "the seed module's scan_data beams (inertial_angle "
            f"{self.options.angle_unit}, base_distance {self.options.range_unit})",
            "": "no beams",
        }[self._records.layout]
        info.notes.insert(1, f"{container} of {layout}")
        return info
