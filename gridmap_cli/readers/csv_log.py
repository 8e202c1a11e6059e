"""CSV long-form scan logs, one beam per row (``timestamp,x,y,theta,angle,distance``).

Consecutive rows with the same timestamp form one scan, streamed line by line through
:mod:`csv` (only the current scan's rows are held). The layout, units, value ranges and
``--skip-bad`` rules are in ``docs/formats.md`` (CSV).
"""

from __future__ import annotations

import csv
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import IO, ClassVar, TypeVar

import numpy as np

from gridmap_cli.core.records import LogEvent, Pose2D, Scan
from gridmap_cli.errors import InputError, RecordError, quoted
from gridmap_cli.readers.base import LogInfo, ReadOptions, ReadPlan, ReadStats
from gridmap_cli.readers.text_base import TextReaderBase
from gridmap_cli.readers.text_values import (
    check_units,
    parse_coordinate,
    parse_finite,
    parse_reading,
    parse_stamp_ns,
)

COLUMNS: tuple[str, ...] = ("timestamp", "x", "y", "theta", "angle", "distance")
HEADER = ",".join(COLUMNS)

T = TypeVar("T")


def _open_text(path: Path) -> IO[str]:
    """Open ``path`` for reading as UTF-8 text (a BOM is skipped); tests spy on this."""
    return open(path, encoding="utf-8-sig", newline="")


def _names(text: str) -> list[str]:
    return [name.strip().lower() for name in next(csv.reader([text]), [])]


class _Lines:
    """The lines of a stream that carry a header or a row, counting physical lines.

    Blank lines and ``#`` comments are dropped, except a commented header
    (``#timestamp,x,...``) before any row, which is passed on without its ``#``.
    """

    def __init__(self, stream: IO[str]) -> None:
        self.stream = stream
        self.lineno = 0
        self._started = False

    def __iter__(self) -> Iterator[str]:
        for line in self.stream:
            self.lineno += 1
            stripped = line.strip()
            if not stripped:
                continue
            if stripped.startswith("#"):
                if not self._started and sorted(_names(stripped[1:])) == sorted(COLUMNS):
                    self._started = True
                    yield stripped[1:]
                continue
            self._started = True
            yield line


class CsvReader(TextReaderBase):
    """Reader of CSV long-form scan logs; the format is in docs/formats.md (CSV)."""

    format_name: ClassVar[str] = "csv"

    def __init__(self, path: Path, options: ReadOptions) -> None:
        self.path = Path(path)
        self.options = options
        self.read_stats = ReadStats()
        self._angle_factor, self._range_divisor = check_units(options)
        super().__init__(lambda path: _open_text(path))  # looked up per call: tests spy on it
        # Fail early on a missing or broken header.
        stream = self._open()
        try:
            lines = _Lines(stream)
            self._wrap_io(lambda: self._read_header(lines, csv.reader(lines)), lines)
        finally:
            stream.close()

    # -- helpers -----------------------------------------------------------------------

    def _err(self, line: int, message: str) -> InputError:
        return InputError(f"{self.path}: line {line}: {message}")

    def _wrap_io(self, call: Callable[[], T], lines: _Lines) -> T:
        try:
            return call()
        except csv.Error as err:
            raise self._err(lines.lineno, f"malformed CSV: {err}") from err
        except UnicodeDecodeError as err:
            raise self._err(lines.lineno + 1, "not UTF-8 text") from err
        except OSError as err:
            raise InputError(f"{self.path}: cannot read: {err.strerror or err}") from err

    def _read_header(self, lines: _Lines, rows: Iterator[list[str]]) -> dict[str, int]:
        """Read the header row and return the column index of each name."""
        expected = f"expected the header {HEADER!r}"
        row = next(rows, None)
        if row is None:
            raise self._err(max(lines.lineno, 1), f"empty file: no header and no rows; {expected}")
        names = [cell.strip().lower() for cell in row]
        if all(_is_number(cell) for cell in row):
            raise self._err(lines.lineno, f"{expected} first, got a data row")
        dupes = sorted({name for name in names if names.count(name) > 1})
        missing = [name for name in COLUMNS if name not in names]
        unknown = [name for name in names if name not in COLUMNS]
        problems = []
        if missing:
            problems.append("missing " + ", ".join(repr(n) for n in missing))
        if unknown:
            problems.append("unknown " + ", ".join(repr(n) for n in unknown))
        if dupes:
            problems.append("repeated " + ", ".join(repr(n) for n in dupes))
        if problems:
            raise self._err(
                lines.lineno,
                f"bad header {quoted(','.join(names))}: {quoted('; '.join(problems))}; "
                f"{expected} (columns in any order)",
            )
        return {name: i for i, name in enumerate(names)}

    # -- reading -----------------------------------------------------------------------

    def events(self, plan: ReadPlan | None = None) -> Iterator[LogEvent]:
        """Yield the log's scans in file order (poses inline: ``plan`` changes nothing)."""
        with self._pass() as stream:
            lines = _Lines(stream)
            rows = csv.reader(lines)
            scans = self._scans(lines, rows)
            while True:
                scan = self._wrap_io(lambda: next(scans, None), lines)
                if scan is None:
                    return
                self.read_stats.records += 1
                yield scan

    def _scans(self, lines: _Lines, rows: Iterator[list[str]]) -> Iterator[Scan]:
        index = self._read_header(lines, rows)
        header_line = lines.lineno
        header_text = ",".join(sorted(index, key=index.__getitem__))
        i_t, i_x, i_y, i_th, i_a, i_d = (index[name] for name in COLUMNS)
        n_columns = len(COLUMNS)
        divisor = self._range_divisor

        cur_ns: int | None = None
        cur_text = ""
        cur_pose = (0.0, 0.0, 0.0)
        first_line = 0
        angles: list[float] = []
        ranges: list[float] = []
        n_rows = 0
        warned_backwards = False
        # the pose text last parsed, and its values
        parsed_pose_text: tuple[str, str, str] | None = None
        parsed_pose = cur_pose

        for row in rows:
            line = lines.lineno
            try:
                if len(row) != n_columns:
                    raise RecordError(
                        f"expected {n_columns} columns ({header_text}), got {len(row)}"
                    )
                t_text = row[i_t]
                if t_text == cur_text and cur_ns is not None:
                    ns = cur_ns
                else:
                    ns = parse_stamp_ns(t_text, "column 'timestamp'")
                pose_text = (row[i_x], row[i_y], row[i_th])
                if pose_text != parsed_pose_text:  # the rows of a scan repeat their pose
                    parsed_pose = (
                        parse_coordinate(row[i_x], "column 'x'"),
                        parse_coordinate(row[i_y], "column 'y'"),
                        parse_finite(row[i_th], "column 'theta'"),
                    )
                    parsed_pose_text = pose_text
                pose = parsed_pose
                angle = parse_finite(row[i_a], "column 'angle'")
                distance = parse_reading(row[i_d], "column 'distance'", divisor)
                if ns == cur_ns and pose != cur_pose:
                    raise RecordError(
                        f"pose (x, y, theta) = {_fmt(pose)} differs from {_fmt(cur_pose)} of "
                        f"the scan with the same timestamp that starts at line {first_line}; "
                        "the rows of one scan must share one pose"
                    )
            except RecordError as bad:
                self.skip_or_raise(bad.at(f"{self.path}: line {line}"))
                continue
            n_rows += 1
            if ns != cur_ns:
                if angles:
                    yield self._scan(cur_ns, cur_pose, angles, ranges, first_line)
                if cur_ns is not None and ns < cur_ns and not warned_backwards:
                    warned_backwards = True
                    self.read_stats.warnings.append(
                        f"{self.path}: line {line}: timestamps go backwards "
                        "(scans are kept in file order)"
                    )
                cur_ns, cur_pose, first_line = ns, pose, line
                angles, ranges = [angle], [distance]
            else:
                angles.append(angle)
                ranges.append(distance)
            cur_text = t_text
        if angles:
            yield self._scan(cur_ns, cur_pose, angles, ranges, first_line)
        if n_rows == 0:
            if self.read_stats.skipped_bad:
                raise self._err(
                    lines.lineno,
                    f"no valid data rows ({self.read_stats.skipped_bad} bad rows skipped)",
                )
            raise self._err(header_line, "header only: no data rows follow")

    def _scan(
        self,
        stamp_ns: int | None,
        pose: tuple[float, float, float],
        angles: list[float],
        ranges: list[float],
        first_line: int,
    ) -> Scan:
        assert stamp_ns is not None
        angle_array = np.array(angles, dtype=np.float64)
        range_array = np.array(ranges, dtype=np.float64)
        theta = pose[2]
        if self._angle_factor != 1.0:
            angle_array *= self._angle_factor
            theta *= self._angle_factor
        if self._range_divisor != 1.0:
            range_array /= self._range_divisor
        return Scan(
            stamp_ns=stamp_ns,
            angles=angle_array,
            ranges=range_array,
            pose=Pose2D(pose[0], pose[1], theta),
            where=f"{self.path}: line {first_line}",
        )

    def describe(self) -> LogInfo:
        """Return the time span and scan count (one streaming pass over the file)."""
        units = (
            f"units: theta/angle in {self.options.angle_unit}, distance in "
            f"{self.options.range_unit}, x/y in m"
        )
        return self._describe_by_reading(["one beam per row", units], "rows")


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _fmt(pose: tuple[float, float, float]) -> str:
    return "(" + ", ".join(f"{v:g}" for v in pose) + ")"
