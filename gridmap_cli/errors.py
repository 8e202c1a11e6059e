"""The one error root of gridmap, and its few branches.

Every error a user can cause (a malformed log, an impossible option, an unreadable map)
is a :class:`GridmapError`. The command-line layer catches only this root and prints its
message as one line; anything else is a bug and keeps its traceback.

The message must stand on its own: name the file, the line or record, and what was
expected. ``exit_code`` follows the Unix habit that click also uses: 1 for bad data,
2 for bad usage. Subclasses also inherit the matching builtin, so library callers can
catch ``ValueError`` or ``OSError`` as they are used to. This module imports nothing
(``typing`` aside).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from collections.abc import Callable


class GridmapError(Exception):
    """Root of every error gridmap raises on purpose."""

    exit_code: int = 1


class ParameterError(GridmapError, ValueError):
    """An option or argument value that cannot work (resolution <= 0, accuracy 1.2, ...)."""

    exit_code = 2


class InputError(GridmapError, ValueError):
    """A log or map file whose content is malformed, truncated or inconsistent."""


class RecordError(InputError):
    """One record of a log (a line, a JSON value, a message) is malformed; the rest may be good.

    Value parsers raise it with what is wrong (``"column 'x': expected a number, got
    'a'"``); the reader puts the file and record in front with :meth:`at`. ``--skip-bad``
    skips what a reader hands to ``ReaderBase.skip_or_raise``: these, and the
    :class:`InputError` of a container message that does not decode or convert to a
    record. Every other error stops the build, with or without ``--skip-bad``.
    """

    def at(self, where: str) -> RecordError:
        """The same error with ``where`` (``"run.csv: line 12"``) in front of the message."""
        located = RecordError(f"{where}: {self}")
        located.__cause__ = self.__cause__
        return located


def named_by(option: str, check: Callable[[], object]) -> None:
    """Run ``check``; a :class:`ParameterError` it raises gets ``option`` in front.

    For a library check that knows what a value means but not which option gave it:
    ``--hit: hit probability must be ... got 0.3``.
    """
    try:
        check()
    except ParameterError as err:
        raise ParameterError(f"{option}: {err}") from None


class FormatError(InputError):
    """A file whose format is unknown or unsupported (or a format name nobody knows)."""


class PoseError(InputError):
    """Poses for the scans are missing or cannot be resolved (no odometry, broken TF chain)."""


class OutputError(GridmapError, OSError):
    """An output file could not be written."""


EXCERPT_CHARS = 80
"""Longest quote of a user's input, or of a library's message, in an error message."""


def excerpt(text: str, limit: int = EXCERPT_CHARS) -> str:
    """``text`` on one line, cut to ``limit`` characters (``...`` marks the cut), for messages.

    Messages quote what they found, but never an unbounded piece of input (a whole
    300 KB line, a file name of 300 characters, a library's multi-line message): runs of
    white space (newlines included) become one space, and a longer text keeps its start
    and its end around ``...``. The one way gridmap shortens text; :func:`quoted` applies
    it to a value's ``repr``.
    """
    if len(text) <= limit and "\n" not in text and "\r" not in text:
        return text
    text = " ".join(text.split())
    if len(text) <= limit:
        return text
    keep = max(limit - 3, 2)
    return f"{text[: keep - keep // 3]}...{text[len(text) - keep // 3 :]}"


def quoted(value: object, limit: int = EXCERPT_CHARS) -> str:
    """``repr(value)`` cut like :func:`excerpt`: what a message says it found."""
    return excerpt(repr(value), limit)
