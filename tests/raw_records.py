"""Field-by-field comparison of records, for gridmap's raw decoders against the library's.

:func:`record_difference` says where two lists of records differ (type, field, array dtype,
shape and values, floats with their sign and NaN), or None. :class:`RawCheck` wraps every
ROS 1 raw converter a test opens (``tests/conftest.py`` installs it for every test) so
that each message a raw converter decodes is also decoded by rosbags' deserialiser and
converted by :func:`gridmap_cli.readers.ros_messages.convert`: any difference fails the test.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import Any

import numpy as np


def _same_float(a: float, b: float) -> bool:
    if math.isnan(a) or math.isnan(b):
        return math.isnan(a) and math.isnan(b)
    return a == b and math.copysign(1.0, a) == math.copysign(1.0, b)


def value_difference(a: Any, b: Any, where: str) -> str | None:
    """Where two field values differ, or None."""
    if type(a) is not type(b):
        return f"{where}: {type(a).__name__} != {type(b).__name__}"
    if isinstance(a, np.ndarray):
        if a.dtype != b.dtype or a.shape != b.shape:
            return f"{where}: array {a.dtype}{a.shape} != {b.dtype}{b.shape}"
        if not np.array_equal(a, b, equal_nan=True) or not np.array_equal(
                np.signbit(a), np.signbit(b)):
            return f"{where}: array values differ"
        return None
    if isinstance(a, float):
        return None if _same_float(a, b) else f"{where}: {a!r} != {b!r}"
    if isinstance(a, tuple):
        if len(a) != len(b):
            return f"{where}: {len(a)} items != {len(b)}"
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            if (diff := value_difference(x, y, f"{where}[{i}]")) is not None:
                return diff
        return None
    if dataclasses.is_dataclass(a):
        for field in dataclasses.fields(a):
            diff = value_difference(getattr(a, field.name), getattr(b, field.name),
                                    f"{where}.{field.name}")
            if diff is not None:
                return diff
        return None
    return None if a == b else f"{where}: {a!r} != {b!r}"


def record_difference(mine: list[Any], theirs: list[Any]) -> str | None:
    """Where two lists of records differ, field by field, or None when they are the same."""
    if len(mine) != len(theirs):
        return f"{len(mine)} records != {len(theirs)}"
    for i, (a, b) in enumerate(zip(mine, theirs, strict=True)):
        if (diff := value_difference(a, b, f"record {i}")) is not None:
            return diff
    return None


def outcome(convert_it: Callable[[], list[Any]]) -> tuple[list[Any] | None, str | None]:
    """The records a conversion gives, or the text of the error it raises."""
    try:
        return convert_it(), None
    except Exception as err:
        return None, f"{type(err).__name__}: {err}"


class RawCheck:
    """Wraps ``RosbagsContainer._raw_converter``: every raw decoding checked against rosbags'.

    A message the raw converter reads must give, through ``convert``, the library's records
    field for field, or the library's very error; a message it refuses (the read then
    decodes it with the library) must be one the library cannot convert either.
    """

    def __init__(self, original: Callable[[Any, Any], Any]) -> None:
        self.original = original
        self.checked = 0
        self.problems: list[str] = []

    def __call__(self, conn: Any, store: Any) -> Any:
        from gridmap_cli.readers.message_types import normalize_msgtype
        from gridmap_cli.readers.ros_messages import Converted, convert

        raw = self.original(conn, store)
        if raw is None:
            return None
        msgtype = normalize_msgtype(conn.msgtype)

        def checked(data: bytes, topic: str, where: str) -> Any:
            try:
                mine = raw(data, topic, where)
            except Exception as err:
                mine, refused = None, err
            theirs, error = outcome(lambda: convert(
                msgtype, store.deserialize_ros1(data, conn.msgtype), topic, where))
            self.checked += 1
            if mine is None:
                if theirs is not None:
                    self.problems.append(f"{where}: raw refused {refused!r}, the library reads it")
                raise refused
            got, got_error = outcome(lambda: convert(msgtype, Converted(mine), topic, where))
            if theirs is None:
                if got_error != error:
                    self.problems.append(f"{where}: raw gives {got_error}, the library {error}")
            elif got is None:
                self.problems.append(f"{where}: raw gives {got_error}, the library records")
            elif (diff := record_difference(got, theirs)) is not None:
                self.problems.append(f"{where}: {diff}")
            return mine

        return checked
