"""Lines of a text file, each of bounded length, so that a file that is not text is refused.

Trajectory files and ``PREFIX.loops.csv`` are read a line at a time; a plain ``for line
in stream`` reads a "line" until its newline, so a file without one (``/dev/zero`` named
by mistake) was read into memory whole before any check could refuse it.
:class:`BoundedLines` reads at most :data:`MAX_LINE_CHARS` characters a line and refuses a
longer line in one message naming the file and the line. (Not used for the CSV and CARMEN
scan logs: at 0.27 us a line it costs their read 18 %.)
"""

from __future__ import annotations

from pathlib import Path
from typing import IO, Any

from gridmap_cli.errors import InputError

MAX_LINE_CHARS = 2**20
"""Longest line read (1 MiB): a trajectory's line is under 300 characters, a closure's 200."""


class BoundedLines:
    """``stream``'s lines (line ends kept), each of at most :data:`MAX_LINE_CHARS` characters.

    Iterating it gives the lines as iterating ``stream`` does; any other attribute
    (``close``, ``buffer``, ...) is the stream's, so it stands where the stream did.

    Raises:
        InputError: on iteration, a line longer than the limit (``what`` names the kind
            of file expected).
    """

    def __init__(self, stream: IO[str], source: Path, what: str,
                 limit: int = MAX_LINE_CHARS) -> None:
        self.stream, self.source, self.what, self.limit = stream, source, what, limit
        self._readline = stream.readline
        self._number = 0

    def __iter__(self) -> BoundedLines:
        return self

    def __next__(self) -> str:
        line = self._readline(self.limit + 2)  # room for "\r\n"
        if not line:
            raise StopIteration
        self._number += 1
        if len(line) > self.limit and len(line.rstrip("\r\n")) > self.limit:
            raise InputError(f"{self.source}: line {self._number}: longer than "
                             f"{self.limit:,} characters: not a {self.what}")
        return line

    def __enter__(self) -> BoundedLines:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stream.close()

    def __getattr__(self, name: str) -> Any:
        return getattr(self.stream, name)
