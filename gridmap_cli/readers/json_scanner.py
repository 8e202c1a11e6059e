"""Streaming JSON: values pulled one at a time from a text stream read in chunks.

The three containers of a JSON scan log (an array, concatenated values, JSON Lines) as
iterators of ``(index, line, value)``: the record's 0-based index, the line it starts on,
and the decoded value. A JSON array is never loaded whole. Numbers with a fraction or an
exponent stay text (:class:`JsonNumber`) so that timestamps convert exactly. The limits of
Python's parser (nesting depth, integers over 4300 digits) become one-line errors.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import IO, Any

from gridmap_cli.errors import InputError, RecordError

_WHITESPACE = " \t\n\r"


class JsonNumber(str):
    """The text of a JSON number with a fraction or exponent (kept exact for timestamps)."""

    __slots__ = ()


_DECODER = json.JSONDecoder(parse_float=JsonNumber)
#: Why Python's decoder gave up on a value that JSON allows (RecursionError, ValueError).
_TOO_DEEP = "invalid JSON: nested deeper than the JSON parser allows"
_TOO_LONG = "invalid JSON: an integer with more than 4300 digits"


class JsonSyntaxError(Exception):
    """Invalid JSON at a given line (message without the file prefix)."""

    def __init__(self, message: str, line: int) -> None:
        super().__init__(message)
        self.line = line


class ChunkScanner:
    """Pull JSON values one at a time out of a text stream read in chunks."""

    def __init__(self, stream: IO[str], chunk_size: int) -> None:
        self.stream = stream
        self.chunk_size = chunk_size
        self.buf = ""
        self.pos = 0
        self.base_line = 1  # line number of buf[0]
        self.eof = False

    def line_at(self, pos: int) -> int:
        """The line number of ``buf[pos]``."""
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
                raise JsonSyntaxError(f"invalid JSON: {err.msg}", self.line_at(err.pos)) from None
            except RecursionError:
                raise JsonSyntaxError(_TOO_DEEP, self.line_at(self.pos)) from None
            except ValueError:  # int(): "Exceeds the limit (4300 digits)"
                raise JsonSyntaxError(_TOO_LONG, self.line_at(self.pos)) from None
            if end == len(self.buf) and not isinstance(obj, (dict, list)) and self._more():
                continue  # a number or literal may go on in the next chunk
            self.pos = end
            return obj


def _prefix(path: Path, number: int, line: int) -> str:
    return f"{path}: record {number} (line {line})"


def _value(path: Path, scanner: ChunkScanner, index: int, line: int) -> Any:
    """The next value of a container that cannot resynchronise: invalid JSON ends the read."""
    try:
        return scanner.value()
    except JsonSyntaxError as err:
        raise InputError(f"{_prefix(path, index + 1, line)}: {err}") from None


def array_values(path: Path, scanner: ChunkScanner) -> Iterator[tuple[int, int, Any]]:
    """The values of a JSON array (the scanner stands before its ``[``)."""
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
                    f"{_prefix(path, index + 1, line)}: unexpected end of file; "
                    "expected a value (the array is not closed with ']')"
                )
            if c == "]":
                raise InputError(
                    f"{_prefix(path, index + 1, line)}: expected a value, got ']' "
                    "(a comma before the closing bracket)"
                )
            yield index, line, _value(path, scanner, index, line)
            index += 1
            c = scanner.peek()
            if c == ",":
                scanner.pos += 1
                continue
            if c == "]":
                scanner.pos += 1
                break
            where = f"{path}: line {scanner.line_at(scanner.pos)}: after record {index}"
            if c == "":
                raise InputError(f"{where}: unexpected end of file; expected ',' or ']'")
            raise InputError(f"{where}: expected ',' or ']', got {c!r}")
    c = scanner.peek()
    if c != "":
        line = scanner.line_at(scanner.pos)
        raise InputError(f"{path}: line {line}: unexpected {c!r} after the array's closing ']'")


def concatenated_values(path: Path, scanner: ChunkScanner) -> Iterator[tuple[int, int, Any]]:
    """JSON values one after another, separated by whitespace."""
    index = 0
    while scanner.peek() != "":
        line = scanner.line_at(scanner.pos)
        yield index, line, _value(path, scanner, index, line)
        index += 1


def line_values(
    path: Path, stream: IO[str], skip_or_raise: Callable[[RecordError], None]
) -> Iterator[tuple[int, int, Any]]:
    """The values of JSON Lines; a line that is not JSON goes to ``skip_or_raise``."""
    index = 0
    for line_number, text in enumerate(stream, 1):
        if not text.strip():
            continue
        try:
            value = _DECODER.decode(text)
        except json.JSONDecodeError as err:
            message = f"invalid JSON: {err.msg} (column {err.colno})"
        except RecursionError:
            message = _TOO_DEEP
        except ValueError:
            message = _TOO_LONG
        else:
            yield index, line_number, value
            index += 1
            continue
        skip_or_raise(RecordError(f"{_prefix(path, index + 1, line_number)}: {message}"))
        index += 1
