r"""Trajectory files, the robot base pose over time: read, write and detect.

Two formats, told apart by content (not by name):

* **gridmap CSV**, the ``PREFIX.trajectory.csv`` that ``gridmap build`` writes, one robot
  (base) pose per inserted scan::

      stamp_ns,x,y,yaw
      1700000000000000000,0.0,0.0,0.0
      1700000000100000000,0.0125,-3.5,1.5707963267948966

  ``stamp_ns`` is an integer in nanoseconds; ``x``, ``y`` (metres, map frame) and ``yaw``
  (radians, counter-clockwise) are written shortest-round-trip (``repr``), so reading the
  file back gives the very same floats. Lines end with ``\n``; no index column, no quoting.
  :func:`read_trajectory_csv` reads it back (and tolerates a UTF-8 BOM, ``\r\n``, blank
  lines and spaces around fields). Yields :class:`Pose2D`.
* **TUM** (the TUM RGB-D benchmark format, also written by ORB-SLAM, evo, Cartographer
  exporters...): one pose per line, ``t x y z qx qy qz qw``, separated by spaces or tabs;
  ``t`` in seconds, converted to integer nanoseconds exactly from its decimal text
  (``1305031102.175304`` is ``1305031102175304000`` ns; digits beyond the nanosecond are
  rounded half-even); ``#`` starts a comment line. Yields :class:`Transform3D` (unit
  quaternion).

Both describe the *base* (robot) pose in the map frame; the pose resolver applies the
laser mount after it. Stamps must not decrease (equal stamps: the later line wins); the
resolver reads the file lazily as the log's scans advance. Every problem is an
:class:`~gridmap_cli.errors.InputError` naming the file and the line. ``render`` draws a
trajectory, ``build --trajectory`` replays one.
"""

from __future__ import annotations

import math
import operator
from collections.abc import Iterable, Iterator
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from gridmap_cli.atomic import write_file_atomic
from gridmap_cli.core.pose_resolver import TrajectorySample
from gridmap_cli.core.records import Pose2D, Transform3D
from gridmap_cli.core.timestamps import parse_seconds_ns
from gridmap_cli.core.transform3d import normalize
from gridmap_cli.errors import InputError, OutputError, PoseError, quoted
from gridmap_cli.text_lines import BoundedLines

HEADER = "stamp_ns,x,y,yaw"
COLUMNS: tuple[str, ...] = ("stamp_ns", "x", "y", "yaw")


def format_trajectory_csv(poses: Iterable[tuple[int, Pose2D]]) -> str:
    """Return the CSV text for ``(stamp_ns, pose)`` pairs, header included.

    A build's trajectory (anything with ``arrays()`` returning an ``(N,)`` int64 stamp and
    an ``(N, 3)`` x, y, yaw array) is formatted from its columns, much faster.

    Raises:
        OutputError: a stamp is not an integer or a pose value is not finite (the file
            could not be read back).
    """
    arrays = getattr(poses, "arrays", None)
    if callable(arrays):
        return _format_arrays(*arrays())
    lines = [HEADER]
    for index, item in enumerate(poses):
        try:
            stamp, pose = item
            stamp_ns = operator.index(stamp)
            values = (float(pose.x), float(pose.y), float(pose.yaw))
        except (TypeError, ValueError, AttributeError) as err:
            raise OutputError(
                f"trajectory pose #{index}: expected (integer stamp_ns, Pose2D), got {quoted(item)}"
            ) from err
        if isinstance(stamp, bool):
            raise OutputError(f"trajectory pose #{index}: stamp_ns must be an integer")
        if not all(math.isfinite(v) for v in values):
            raise OutputError(f"trajectory pose #{index} at {stamp_ns} ns is not finite: {pose}")
        lines.append(f"{stamp_ns},{values[0]!r},{values[1]!r},{values[2]!r}")
    return "\n".join(lines) + "\n"


def _format_arrays(stamps: NDArray[np.int64], poses: NDArray[np.float64]) -> str:
    """The CSV text of a build's trajectory given as arrays (``Trajectory.arrays()``).

    Formatted from whole columns: a long build's trajectory has one line per scan.
    """
    finite = np.isfinite(poses).all(axis=1)
    if not finite.all():
        index = int(np.argmin(finite))
        raise OutputError(
            f"trajectory pose #{index} at {int(stamps[index])} ns is not finite: "
            f"{tuple(poses[index].tolist())}"
        )
    rows = map("{},{!r},{!r},{!r}".format, stamps.tolist(), *poses.T.tolist())
    return "\n".join([HEADER, *rows]) + "\n"


def format_trajectory_arrays(stamps: NDArray[np.int64], poses: NDArray[np.float64]) -> str:
    """The CSV text of ``(N,)`` stamps and ``(N, 3)`` x, y, yaw poses, header included.

    Raises:
        OutputError: a pose is not finite.
    """
    return _format_arrays(stamps, poses)


def format_tum(stamps: NDArray[np.int64], poses: NDArray[np.float64]) -> str:
    """The TUM text (``t x y z qx qy qz qw``) of planar base poses, for evo and friends.

    ``t`` is the stamp in seconds written exactly to the nanosecond (``1.000000001``);
    ``z`` is 0 and the quaternion is the yaw's rotation about z:
    ``(0, 0, sin(yaw/2), cos(yaw/2))``. :func:`read_tum` reads it back.
    """
    seconds, nanos = np.divmod(np.asarray(stamps, dtype=np.int64), 1_000_000_000)
    half = 0.5 * poses[:, 2]
    rows = map("{}.{:09d} {!r} {!r} 0.0 0.0 0.0 {!r} {!r}".format, seconds.tolist(),
               nanos.tolist(), poses[:, 0].tolist(), poses[:, 1].tolist(),
               np.sin(half).tolist(), np.cos(half).tolist())
    return "".join(f"{row}\n" for row in rows)


def write_trajectory_csv(path: str | Path, poses: Iterable[tuple[int, Pose2D]]) -> Path:
    """Write the trajectory CSV to ``path`` atomically; return the path."""
    return write_file_atomic(path, format_trajectory_csv(poses).encode("utf-8"))


def _parse_stamp(text: str) -> int:
    body = text[1:] if text[:1] in "+-" else text
    if not body.isdigit() or not body.isascii():
        raise ValueError(text)
    return int(text)


def read_trajectory_csv(path: str | Path) -> Iterator[tuple[int, Pose2D]]:
    """Yield ``(stamp_ns, Pose2D)`` from a trajectory CSV, in file order.

    Stamps are not required to increase; callers that interpolate sort or check them.

    Raises:
        InputError: the file cannot be read, the header is not ``stamp_ns,x,y,yaw``, or a
            line does not hold an integer stamp and three finite numbers; the message
            names the file and the line.
    """
    for _number, stamp_ns, pose in _csv_rows(Path(path)):
        yield stamp_ns, pose


def _csv_rows(source: Path) -> Iterator[tuple[int, int, Pose2D]]:
    """:func:`read_trajectory_csv`'s samples with their line numbers in the file."""
    try:
        handle = BoundedLines(open(source, encoding="utf-8-sig", newline=""),  # noqa: SIM115
                              source, "trajectory file")
    except OSError as err:
        raise InputError(f"{source}: cannot read trajectory: {err.strerror or err}") from err
    with handle:
        try:
            header_seen = False
            for number, raw in enumerate(handle, start=1):
                line = raw.strip()
                if not line:
                    continue
                fields = [field.strip() for field in line.split(",")]
                if not header_seen:
                    if tuple(fields) != COLUMNS:
                        raise InputError(
                            f"{source}: line {number}: expected the header {HEADER!r}, "
                            f"got {line[:80]!r}"
                        )
                    header_seen = True
                    continue
                if len(fields) != len(COLUMNS):
                    raise InputError(
                        f"{source}: line {number}: expected 4 fields ({HEADER}), got {len(fields)}"
                    )
                try:
                    stamp_ns = _parse_stamp(fields[0])
                except ValueError:
                    raise InputError(
                        f"{source}: line {number}: stamp_ns must be an integer (nanoseconds), "
                        f"got {fields[0]!r}"
                    ) from None
                values = []
                for name, text in zip(COLUMNS[1:], fields[1:], strict=True):
                    try:
                        value = float(text)
                    except ValueError:
                        value = math.nan
                    if not math.isfinite(value):
                        raise InputError(
                            f"{source}: line {number}: {name} must be a finite number, "
                            f"got {quoted(text)}"
                        )
                    values.append(value)
                yield number, stamp_ns, Pose2D(values[0], values[1], values[2])
            if not header_seen:
                raise InputError(f"{source}: empty trajectory file (no {HEADER!r} header)")
        except UnicodeDecodeError as err:
            raise InputError(f"{source}: not a UTF-8 text file: {err}") from err


def _first_content_line(path: Path) -> str | None:
    try:
        with BoundedLines(open(path, encoding="utf-8-sig", errors="replace"),
                          path, "trajectory file") as handle:
            for raw in handle:
                line = raw.strip()
                if line and not line.startswith("#"):
                    return line
    except OSError as err:
        raise InputError(f"{path}: cannot read trajectory: {err.strerror or err}") from err
    return None


def detect_trajectory_format(path: str | Path) -> str:
    """Return ``"csv"`` or ``"tum"`` from the file's first non-comment line.

    Raises:
        InputError: the file cannot be read, is empty, or is neither format.
    """
    source = Path(path)
    line = _first_content_line(source)
    if line is None:
        raise InputError(f"{source}: empty trajectory file")
    if [f.strip() for f in line.split(",")] == HEADER.split(","):
        return "csv"
    fields = line.split()
    if len(fields) == 8:
        try:
            [float(f) for f in fields]
        except ValueError:
            pass
        else:
            return "tum"
    raise InputError(
        f"{source}: not a trajectory file gridmap knows: expected a TUM file "
        f"('t x y z qx qy qz qw' per line) or a gridmap CSV (header {HEADER!r}); "
        f"first line: {line[:80]!r}"
    )


def read_tum(path: str | Path) -> Iterator[tuple[int, Transform3D]]:
    """Yield ``(stamp_ns, Transform3D)`` from a TUM trajectory, in file order.

    Raises:
        InputError: unreadable file, a line without 8 numbers, non-finite values, a zero
            quaternion, or a stamp earlier than the previous one (with file and line).
    """
    for _number, stamp, transform in _tum_rows(Path(path), ordered=True):
        yield stamp, transform


def _tum_rows(source: Path, *, ordered: bool) -> Iterator[tuple[int, int, Transform3D]]:
    """:func:`read_tum`'s samples with their line numbers; ``ordered``: refuse a step back."""
    try:
        handle = BoundedLines(open(source, encoding="utf-8-sig"),  # noqa: SIM115
                              source, "trajectory file")
    except OSError as err:
        raise InputError(f"{source}: cannot read trajectory: {err.strerror or err}") from err
    previous: int | None = None
    with handle:
        try:
            for number, raw in enumerate(handle, start=1):
                line = raw.strip()
                if not line or line.startswith("#"):
                    continue
                where = f"{source}: line {number}"
                fields = line.split()
                if len(fields) != 8:
                    raise InputError(
                        f"{where}: expected 8 fields (t x y z qx qy qz qw), got {len(fields)}"
                    )
                try:
                    stamp = parse_seconds_ns(fields[0])
                    x, y, z, qx, qy, qz, qw = values = [float(f) for f in fields[1:]]
                except ValueError:
                    raise InputError(
                        f"{where}: expected numbers (t x y z qx qy qz qw), got {line[:80]!r}"
                    ) from None
                if not all(math.isfinite(v) for v in values):
                    raise InputError(f"{where}: non-finite value in {line[:80]!r}")
                if ordered and previous is not None and stamp < previous:
                    raise InputError(
                        f"{where}: stamps must not decrease: {fields[0]} s comes after "
                        f"{previous / 1e9:.9f} s"
                    )
                previous = stamp
                try:
                    transform = normalize(
                        Transform3D((x, y, z), (qx, qy, qz, qw)),
                        where,
                    )
                except PoseError as err:
                    raise InputError(str(err)) from None
                yield number, stamp, transform
        except UnicodeDecodeError as err:
            raise InputError(f"{source}: not a UTF-8 text file: {err}") from err


def _checked_csv(path: Path) -> Iterator[tuple[int, Pose2D]]:
    previous: int | None = None
    for index, (stamp, pose) in enumerate(read_trajectory_csv(path)):
        if previous is not None and stamp < previous:
            raise InputError(
                f"{path}: pose #{index + 1} (data line {index + 1} after the header): stamps "
                f"must not decrease: {stamp} ns comes after {previous} ns"
            )
        previous = stamp
        yield stamp, pose


def first_step_back(path: str | Path) -> tuple[int, int, int] | None:
    """Where a trajectory's stamps first go back in time: ``(line, stamp_ns, previous_ns)``.

    None when they never decrease. Such a file is several runs one after the other (a
    corrected build's ``PREFIX.trajectory.csv`` of robots recorded at the same time): it
    can pose one of them, not several logs (each would be posed by the first run).

    Raises:
        InputError: as :func:`read_trajectory` (an unreadable or malformed file).
    """
    source = Path(path)
    rows: Iterator[tuple[int, int, object]]
    if detect_trajectory_format(source) == "csv":
        rows = _csv_rows(source)
    else:
        rows = _tum_rows(source, ordered=False)
    previous: int | None = None
    for number, stamp, _pose in rows:
        if previous is not None and stamp < previous:
            return number, stamp, previous
        previous = stamp
    return None


def read_trajectory(path: str | Path) -> Iterator[TrajectorySample]:
    """Yield ``(stamp_ns, pose)`` from a TUM or gridmap CSV trajectory (detected by content).

    The format is detected when this is called; the poses are read lazily. TUM yields
    :class:`Transform3D`, CSV yields :class:`Pose2D`; both are what
    :func:`~gridmap_cli.core.pose_sources.pose_resolver` takes as ``trajectory=``.

    Raises:
        InputError: see :func:`detect_trajectory_format`, :func:`read_tum` and
            :func:`read_trajectory_csv`.
    """
    source = Path(path)
    kind = detect_trajectory_format(source)
    if kind == "csv":
        return _checked_csv(source)
    return read_tum(source)
