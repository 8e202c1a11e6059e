"""The loop closures a corrected build accepted: ``PREFIX.loops.csv``, written and read.

One line per accepted closure, so a user (and ``gridmap render --loop-closures``) can see
which places the correction tied together::

    stamp_a_ns,stamp_b_ns,score,x_a,y_a,x_b,y_b
    1700000000000000000,1700000090000000000,0.71,0.5,-1.25,0.52,-1.3

``stamp_a_ns`` is the submap's first keyframe, ``stamp_b_ns`` the keyframe matched into
it, ``score`` the match's mean likelihood (0..1), and ``x``/``y`` the corrected base
positions (metres, map frame) of the two scans, as in ``PREFIX.trajectory.csv``.

A build of several logs adds two columns, ``log_a,log_b``: the stem of the log each scan
belongs to (as in its ``PREFIX.<stem>.trajectory.csv``); a closure between two logs is one
whose two names differ.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

from gridmap_cli.errors import InputError
from gridmap_cli.text_lines import BoundedLines

HEADER = "stamp_a_ns,stamp_b_ns,score,x_a,y_a,x_b,y_b"
LOGS_HEADER = HEADER + ",log_a,log_b"


@dataclass(frozen=True)
class LoopLine:
    """One accepted loop closure between two scans, at their corrected positions."""

    stamp_a_ns: int
    stamp_b_ns: int
    score: float
    a: tuple[float, float]
    b: tuple[float, float]
    log_a: str = ""
    log_b: str = ""


def format_loops_csv(loops: Iterable[LoopLine]) -> str:
    """The CSV text of ``loops``, header included (floats shortest round-trip).

    With the logs' names (a build of several logs) when any line has them.
    """
    loops = list(loops)
    named = any(c.log_a or c.log_b for c in loops)
    lines = [LOGS_HEADER if named else HEADER]
    lines.extend(f"{c.stamp_a_ns},{c.stamp_b_ns},{c.score!r},{c.a[0]!r},{c.a[1]!r},"
                 f"{c.b[0]!r},{c.b[1]!r}" + (f",{c.log_a},{c.log_b}" if named else "")
                 for c in loops)
    return "\n".join(lines) + "\n"


def read_loops_csv(path: str | Path) -> list[LoopLine]:
    """The loop closures of a ``PREFIX.loops.csv``, read line by line.

    Raises:
        InputError: unreadable file, another header, a line longer than
            :data:`~gridmap_cli.text_lines.MAX_LINE_CHARS` (``/dev/zero``, say), or a line
            without its 7 values (naming the file and line).
    """
    source = Path(path)
    try:
        with source.open(encoding="utf-8-sig", newline="") as stream:
            return _parse_loops(source, BoundedLines(stream, source, "loop-closures file"))
    except (OSError, UnicodeDecodeError) as err:
        raise InputError(f"{source}: cannot read loop closures: {err}") from err


def _parse_loops(source: Path, stream: Iterable[str]) -> list[LoopLine]:
    """The closures of the lines of ``source`` (see :func:`read_loops_csv`)."""
    lines = (line.rstrip("\r\n") for line in stream)
    header = next(lines, "").replace(" ", "")
    if header not in (HEADER, LOGS_HEADER):
        raise InputError(f"{source}: line 1: expected the header {HEADER!r}")
    width = 9 if header == LOGS_HEADER else 7
    loops = []
    for number, raw in enumerate(lines, start=2):
        if not raw.strip():
            continue
        fields = [f.strip() for f in raw.split(",")]
        try:
            if len(fields) != width:
                raise ValueError
            values = [float(f) for f in fields[2:7]]
            loop = LoopLine(int(fields[0]), int(fields[1]), values[0], (values[1], values[2]),
                            (values[3], values[4]), *fields[7:])
        except ValueError:
            raise InputError(f"{source}: line {number}: expected {header}, got "
                             f"{raw[:80]!r}") from None
        if not all(math.isfinite(v) for v in values):
            raise InputError(f"{source}: line {number}: non-finite value in {raw[:80]!r}")
        loops.append(loop)
    return loops
