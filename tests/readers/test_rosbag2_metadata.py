"""A rosbag2 directory's metadata.yaml, checked before rosbags reads it."""

from __future__ import annotations

import re
import resource
import time
from pathlib import Path

import pytest

from gridmap_cli import safe_yaml
from gridmap_cli.errors import InputError
from gridmap_cli.readers.base import ReadOptions
from gridmap_cli.readers.rosbag_log import Rosbag2Reader
from tests.cli.helpers import fails, run
from tests.readers.test_rosbag_log import write_bag2
from tests.test_safe_yaml import alias_bomb

TOPICS = "rosbag2_bagfile_information.topics_with_message_count"


def edited(tmp_path: Path, pattern: str, replacement: str, count: int = 1) -> Path:
    bag = write_bag2(tmp_path / "run")
    meta = bag / "metadata.yaml"
    text, n = re.subn(pattern, replacement, meta.read_text(), count=count, flags=re.M)
    assert n == count, "the metadata.yaml this test edits has changed"
    meta.write_text(text)
    return bag


def first_topic_index(bag: Path, name: str) -> int:
    names = re.findall(r"^\s+name: (\S+)", (bag / "metadata.yaml").read_text(), flags=re.M)
    return names.index(name)


@pytest.mark.parametrize(
    ("pattern", "replacement", "message"),
    [
        (r"^(  )message_count: \d+", r"\1message_count: [12", r"line \d+: not valid YAML"),
        (r"^(  )message_count: \d+", r"\1message_count: abc",
         r"rosbag2_bagfile_information\.message_count: expected a whole number >= 0, got 'abc'"),
        (r"^(  - )message_count: \d+", r"\1message_count: abc",
         re.escape(f"{TOPICS}[0].message_count") + ": expected a whole number >= 0, got 'abc'"),
        (r"^(  - )message_count: \d+", r"\1message_count: null",
         re.escape(f"{TOPICS}[0].message_count") + ": expected a whole number >= 0, got nothing"),
        (r"^(  - )message_count: \d+", r"\1message_count: -3",
         re.escape(f"{TOPICS}[0].message_count") + ": expected a whole number >= 0, got -3"),
        (r"^(\s+)name: /odom", r"\1name: null",
         r"topic_metadata\.name: expected a name, got nothing"),
        (r"^(\s+)type: nav_msgs/msg/Odometry", r"\1type: 12",
         r"topic_metadata\.type: expected a name, got 12"),
        (r"^(\s+)nanoseconds_since_epoch: \d+\n(\s+storage)", r"\1nanoseconds_since_epoch: x\n\2",
         r"starting_time\.nanoseconds_since_epoch: expected a whole number, got 'x'"),
        (r"^  storage_identifier: .*", "", r"storage_identifier: missing"),
        (r"^(  relative_file_paths:\n  - ).*", r"\1gone.db3",
         r"relative_file_paths\[0\]: names gone\.db3, which is missing"),
        (r"^(\s+)offered_qos_profiles: \[\]", r'\1offered_qos_profiles: "[1, 2"',
         re.escape(f"{TOPICS}[0].topic_metadata.offered_qos_profiles") + r": line 1: not valid"),
    ],
)
def test_bad_metadata_is_one_line_naming_the_file_and_key(
    tmp_path: Path, pattern: str, replacement: str, message: str
) -> None:
    bag = edited(tmp_path, pattern, replacement)
    with pytest.raises(InputError) as err:
        Rosbag2Reader(bag, ReadOptions())
    text = str(err.value)
    assert text.startswith(f"{bag / 'metadata.yaml'}: ") and "\n" not in text
    assert re.search(message, text), text


def test_a_topic_named_null_is_located(tmp_path: Path) -> None:
    bag = write_bag2(tmp_path / "run")
    index = first_topic_index(bag, "/odom")
    meta = bag / "metadata.yaml"
    meta.write_text(meta.read_text().replace("name: /odom", "name: null"))
    with pytest.raises(InputError, match=re.escape(f"{TOPICS}[{index}].topic_metadata.name")):
        Rosbag2Reader(bag, ReadOptions())


def test_not_a_mapping(tmp_path: Path) -> None:
    bag = write_bag2(tmp_path / "run")
    (bag / "metadata.yaml").write_text("- 1\n- 2\n")
    with pytest.raises(InputError, match="the document: expected a mapping of keys, got"):
        Rosbag2Reader(bag, ReadOptions())


@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
@pytest.mark.parametrize("command", ["build", "info"])
def test_an_alias_bomb_is_refused_at_once_by_build_and_info(
    tmp_path: Path, storage: str, command: str
) -> None:
    """1 KB of nine levels of nine aliases, as a topic's count: refused before anything walks it.

    Before gridmap counted aliases, the checker's message (a ``repr`` of 387 million values)
    took some 90 s and 3.8 GB and ended as "MemoryError inside the library".
    """
    bag = write_bag2(tmp_path / "run", storage)
    meta = bag / "metadata.yaml"
    text = meta.read_text()
    text = text.replace("rosbag2_bagfile_information:\n",
                        "rosbag2_bagfile_information:\n  laughs:\n" + alias_bomb(indent="    "), 1)
    text, n = re.subn(r"^(  - )message_count: \d+", r"\1message_count: *a8", text, count=1,
                      flags=re.M)
    assert n == 1
    meta.write_text(text)
    target = meta if command == "info" else bag
    args = [command, target] + (["-o", tmp_path / "map", "-q"] if command == "build" else [])
    peak_before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss  # KiB on Linux
    started = time.monotonic()
    result = run(*args)
    seconds = time.monotonic() - started
    grown_mib = (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - peak_before) / 1024
    line = fails(result, 1, f"{meta}: line ", "aliases expand the document by")
    assert "MemoryError" not in line
    assert seconds < 5, seconds  # generous: it takes well under a second
    assert grown_mib < 300, grown_mib
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


@pytest.mark.parametrize("command", ["build", "info"])
def test_metadata_past_the_size_limit_is_refused(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, command: str
) -> None:
    """A ``metadata.yaml`` larger than gridmap reads of a YAML: one line, exit 1, no map."""
    bag = write_bag2(tmp_path / "run", "sqlite3")
    meta = bag / "metadata.yaml"
    monkeypatch.setattr(safe_yaml, "MAX_YAML_BYTES", meta.stat().st_size - 1)
    target = meta if command == "info" else bag
    args = [command, target] + (["-o", tmp_path / "map", "-q"] if command == "build" else [])
    fails(run(*args), 1, f"{meta}: refused: larger than the 0 MiB gridmap reads")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]
