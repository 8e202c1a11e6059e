"""YAML documents beyond the parser's limits are one InputError naming the file."""

from __future__ import annotations

from pathlib import Path

import pytest

from gridmap_cli.errors import InputError
from gridmap_cli.safe_yaml import load_yaml


@pytest.mark.parametrize(("text", "why"), [
    ("a: [1, 2\n", r"m\.yaml: line 2: not valid YAML"),
    ("a: " + "[" * 5000 + "]" * 5000, "nested too deeply"),
    ("a: " + "7" * 5000, "digits"),
    ("a: !!python/object/apply:os.system ['true']", "not valid YAML"),
])
def test_bad_documents(text: str, why: str) -> None:
    with pytest.raises(InputError, match=why) as info:
        load_yaml(Path("m.yaml"), text)
    assert len(str(info.value)) < 200 and "\n" not in str(info.value)


def test_a_good_document() -> None:
    assert load_yaml(Path("m.yaml"), "a: [1, 2]\nb: x\n") == {"a": [1, 2], "b": "x"}
