"""YAML documents beyond the parser's limits are one InputError naming the file."""

from __future__ import annotations

from pathlib import Path

import pytest

from gridmap_cli import safe_yaml
from gridmap_cli.errors import InputError
from gridmap_cli.safe_yaml import load_yaml, read_yaml_text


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


def alias_bomb(levels: int = 9, fan: int = 9, indent: str = "") -> str:
    """``levels`` anchors, each a list of ``fan`` aliases of the one before: fan**levels values."""
    lines = [f"{indent}l0: &a0 [{', '.join(['lol'] * fan)}]"]
    for level in range(1, levels):
        lines.append(f"{indent}l{level}: &a{level} [{', '.join([f'*a{level - 1}'] * fan)}]")
    return "\n".join(lines) + "\n"


def test_an_alias_bomb_is_refused_naming_the_file_and_a_line() -> None:
    text = alias_bomb()
    assert len(text) < 1000  # 1 KB that is 9**9 = 387 million values when copied out
    with pytest.raises(InputError) as info:
        load_yaml(Path("m.yaml"), text)
    message = str(info.value)
    assert "alias" in message and "\n" not in message
    # Values copied out: l0's list is 1 + 9 scalars, each next list 1 + 9 copies of the one
    # before; the root adds itself and 9 keys. Written are 28 nodes (root, keys, l0's 10,
    # the 8 lists of aliases). l5 is the first list over 100,000 (l4 is 66,430).
    sizes = [10]
    for _ in range(8):
        sizes.append(1 + 9 * sizes[-1])
    assert sizes[4] == 66_430 and sizes[5] == 597_871
    added = 1 + 9 + sum(sizes) - 28
    assert message.startswith("m.yaml: line 6: ")
    assert f"{added:,} values" in message


def test_aliases_that_copy_little_are_read() -> None:
    # 9**4 = 6561 values: a document may share values, just not explode
    doc = load_yaml(Path("m.yaml"), alias_bomb(levels=4))
    assert len(doc["l3"]) == 9 and doc["l3"][0] is doc["l2"]
    merged = load_yaml(Path("m.yaml"), "b: &q {x: 1}\nc: {<<: *q, y: 2}\n")
    assert merged["c"] == {"x": 1, "y": 2}


def test_an_alias_inside_its_own_anchor_is_refused() -> None:
    with pytest.raises(InputError, match=r"m\.yaml: line 2: .*refers to the value that contains"):
        load_yaml(Path("m.yaml"), "a: 1\nb: &x [1, *x]\n")


def test_yaml_in_a_string_is_located_by_its_key() -> None:
    with pytest.raises(InputError, match=r"^m\.yaml: k\.q: line 1: not valid YAML"):
        load_yaml(Path("m.yaml"), "[1, 2", "k.q")


def test_a_yaml_file_is_read_only_up_to_the_limit(tmp_path: Path,
                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    """A file one byte past :data:`MAX_YAML_BYTES` is refused, one at the limit is read."""
    monkeypatch.setattr(safe_yaml, "MAX_YAML_BYTES", 100)
    at_limit = tmp_path / "ok.yaml"
    at_limit.write_bytes(b"a: " + b"x" * 96 + b"\n")
    assert len(at_limit.read_bytes()) == 100
    assert read_yaml_text(at_limit) == "a: " + "x" * 96 + "\n"
    over = tmp_path / "big.yaml"
    over.write_bytes(b"a: " + b"x" * 97 + b"\n")
    with pytest.raises(InputError, match=r"big\.yaml: refused: larger than the 0 MiB") as info:
        read_yaml_text(over)
    assert "\n" not in str(info.value)


def test_an_endless_device_is_refused_not_read(monkeypatch: pytest.MonkeyPatch) -> None:
    """``/dev/zero`` named as a YAML: ``Path.read_text`` would never return."""
    monkeypatch.setattr(safe_yaml, "MAX_YAML_BYTES", 2**20)
    with pytest.raises(InputError, match="/dev/zero: refused: larger than the 1 MiB"):
        read_yaml_text(Path("/dev/zero"))
