"""rosbags typestores for a log's message types (readers.typestore)."""

from __future__ import annotations

import pytest

from gridmap_cli.errors import InputError
from gridmap_cli.readers import message_types as mt
from gridmap_cli.readers.typestore import build_typestore


def test_build_typestore_builtin_and_embedded() -> None:
    store = build_typestore("x.db3", [], [mt.LASER_SCAN])
    assert mt.LASER_SCAN in store.fielddefs
    with pytest.raises(InputError, match="no message definition for my_msgs/msg/Thing"):
        build_typestore("x.db3", [], ["my_msgs/msg/Thing"])
    with pytest.raises(InputError, match="cannot be parsed"):
        build_typestore("x.mcap", [("my_msgs/msg/Thing", "msg", "int32 [[[ x")],
                           ["my_msgs/msg/Thing"])
