"""Streaming readers of external trajectory files: the robot base pose over time.

Two formats, told apart by content (not by name):

* **TUM** (the TUM RGB-D benchmark format, also written by ORB-SLAM, evo, Cartographer
  exporters...): one pose per line, ``t x y z qx qy qz qw``, separated by spaces or tabs;
  ``t`` in seconds, converted to integer nanoseconds exactly from its decimal text
  (``1305031102.175304`` is ``1305031102175304000`` ns; digits beyond the nanosecond are
  rounded half-even); ``#`` starts a comment line. Yields :class:`Transform3D` (unit
  quaternion).
* **gridmap CSV** (the ``PREFIX.trajectory.csv`` that ``gridmap build`` writes; header
  ``stamp_ns,x,y,yaw``): read by :func:`gridmap_cli.writers.trajectory.read_trajectory_csv`.
  Yields :class:`Pose2D`.

Both describe the *base* (robot) pose in the map frame; the pose resolver applies the
laser mount after it. Stamps must not decrease (equal stamps: the later line wins); the
resolver reads the file lazily as the log's scans advance. Every problem is an
:class:`~gridmap_cli.errors.InputError` naming the file and the line.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from pathlib import Path

from gridmap_cli.core.records import Pose2D, Transform3D
from gridmap_cli.core.transform3d import normalize
from gridmap_cli.errors import InputError, PoseError
from gridmap_cli.readers.text_values import parse_seconds_ns
from gridmap_cli.writers.trajectory import HEADER as CSV_HEADER
from gridmap_cli.writers.trajectory import read_trajectory_csv

TrajectorySample = tuple[int, Pose2D | Transform3D]

seconds_to_ns = parse_seconds_ns  # the one exact conversion of the text readers


def _first_content_line(path: Path) -> str | None:
    try:
        with open(path, encoding="utf-8-sig", errors="replace") as handle:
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
    if [f.strip() for f in line.split(",")] == CSV_HEADER.split(","):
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
        f"('t x y z qx qy qz qw' per line) or a gridmap CSV (header {CSV_HEADER!r}); "
        f"first line: {line[:80]!r}"
    )


def read_tum(path: str | Path) -> Iterator[tuple[int, Transform3D]]:
    """Yield ``(stamp_ns, Transform3D)`` from a TUM trajectory, in file order.

    Raises:
        InputError: unreadable file, a line without 8 numbers, non-finite values, a zero
            quaternion, or a stamp earlier than the previous one (with file and line).
    """
    source = Path(path)
    try:
        handle = open(source, encoding="utf-8-sig")  # noqa: SIM115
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
                    stamp = seconds_to_ns(fields[0])
                    values = [float(f) for f in fields[1:]]
                except ValueError:
                    raise InputError(
                        f"{where}: expected numbers (t x y z qx qy qz qw), got {line[:80]!r}"
                    ) from None
                if not all(math.isfinite(v) for v in values):
                    raise InputError(f"{where}: non-finite value in {line[:80]!r}")
                if previous is not None and stamp < previous:
                    raise InputError(
                        f"{where}: stamps must not decrease: {fields[0]} s comes after "
                        f"{previous / 1e9:.9f} s"
                    )
                previous = stamp
                try:
                    transform = normalize(
                        Transform3D((values[0], values[1], values[2]), tuple(values[3:])),  # type: ignore[arg-type]
                        where,
                    )
                except PoseError as err:
                    raise InputError(str(err)) from None
                yield stamp, transform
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


def read_trajectory(path: str | Path) -> Iterator[TrajectorySample]:
    """Yield ``(stamp_ns, pose)`` from a TUM or gridmap CSV trajectory (detected by content).

    The format is detected when this is called; the poses are read lazily. TUM yields
    :class:`Transform3D`, CSV yields :class:`Pose2D`; both are what
    :class:`~gridmap_cli.core.pose_resolver.PoseResolver` takes as ``trajectory=``.

    Raises:
        InputError: see :func:`detect_trajectory_format`, :func:`read_tum` and
            :func:`~gridmap_cli.writers.trajectory.read_trajectory_csv`.
    """
    source = Path(path)
    kind = detect_trajectory_format(source)
    if kind == "csv":
        return _checked_csv(source)
    return read_tum(source)
