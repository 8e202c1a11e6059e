r"""The trajectory CSV: one robot (base) pose per inserted scan.

Format::

    stamp_ns,x,y,yaw
    1700000000000000000,0.0,0.0,0.0
    1700000000100000000,0.0125,-3.5,1.5707963267948966

``stamp_ns`` is an integer in nanoseconds; ``x``, ``y`` (metres, map frame) and ``yaw``
(radians, counter-clockwise) are written shortest-round-trip (``repr``), so reading the
file back gives the very same floats. Lines end with ``\n``; no index column, no quoting.

:func:`read_trajectory_csv` reads it back (and tolerates a UTF-8 BOM, ``\r\n``, blank
lines and spaces around fields). ``render`` draws it; the trajectory pose loader reads it.
"""

from __future__ import annotations

import math
import operator
from collections.abc import Iterable, Iterator
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from gridmap_cli.core.records import Pose2D
from gridmap_cli.errors import InputError, OutputError
from gridmap_cli.writers.atomic import write_file_atomic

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
                f"trajectory pose #{index}: expected (integer stamp_ns, Pose2D), got {item!r}"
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
    source = Path(path)
    try:
        handle = open(source, encoding="utf-8-sig", newline="")  # noqa: SIM115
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
                            f"{source}: line {number}: {name} must be a finite number, got {text!r}"
                        )
                    values.append(value)
                yield stamp_ns, Pose2D(values[0], values[1], values[2])
            if not header_seen:
                raise InputError(f"{source}: empty trajectory file (no {HEADER!r} header)")
        except UnicodeDecodeError as err:
            raise InputError(f"{source}: not a UTF-8 text file: {err}") from err
