"""A rosbag2 directory's ``metadata.yaml``, read and checked before any library relies on it.

rosbags trusts the file: a count of ``abc``, a topic named ``null`` or a YAML syntax error
surface as ``ValueError``/``TypeError`` deep inside it. Every key gridmap or rosbags uses is
checked here, and a bad one is refused in one line naming the file and the key. The file,
and the QoS profiles older bags keep as YAML in a string, pass gridmap's YAML limits
(:mod:`gridmap_cli.safe_yaml`: an alias bomb is refused at once) before rosbags parses them.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path, PurePath
from typing import Any

from gridmap_cli.errors import InputError, excerpt, quoted
from gridmap_cli.safe_yaml import load_yaml, read_yaml_text

METADATA_FILE = "metadata.yaml"
_ROOT = "rosbag2_bagfile_information"


@dataclass(frozen=True)
class Rosbag2Metadata:
    """What gridmap takes from ``metadata.yaml``: the storage, its files and the distro."""

    storage: str
    files: tuple[Path, ...]
    compression_mode: str
    ros_distro: str | None


def read_metadata(folder: Path) -> Rosbag2Metadata:
    """Read and check ``folder/metadata.yaml``.

    Raises:
        InputError: the file cannot be read, is not YAML, lacks a key, holds a value of the
            wrong kind, or names a storage file that is missing.
    """
    path = folder / METADATA_FILE
    try:
        text = read_yaml_text(path)
    except (OSError, UnicodeDecodeError) as err:
        raise InputError(f"{path}: cannot read: {getattr(err, 'strerror', None) or err}") from err
    document = load_yaml(path, text)
    check = _Checker(path)
    info = check.mapping(check.key(check.mapping(document, ""), _ROOT, ""), _ROOT)
    check.whole(check.key(info, "version", _ROOT), f"{_ROOT}.version")
    storage = check.text(check.key(info, "storage_identifier", _ROOT),
                         f"{_ROOT}.storage_identifier")
    names = check.sequence(check.key(info, "relative_file_paths", _ROOT),
                           f"{_ROOT}.relative_file_paths")
    files = []
    for index, name in enumerate(names):
        where = f"{_ROOT}.relative_file_paths[{index}]"
        file = folder / PurePath(check.text(name, where)).name
        if not file.exists():
            raise InputError(f"{path}: {where}: names {excerpt(str(name))}, which is missing")
        files.append(file)
    if not files:
        raise InputError(f"{path}: {_ROOT}.relative_file_paths: names no storage file")
    check.whole(check.key(info, "message_count", _ROOT), f"{_ROOT}.message_count")
    for key, inner in (("starting_time", "nanoseconds_since_epoch"), ("duration", "nanoseconds")):
        where = f"{_ROOT}.{key}"
        check.whole(check.key(check.mapping(check.key(info, key, _ROOT), where), inner, where),
                    f"{where}.{inner}", signed=True)
    topics = f"{_ROOT}.topics_with_message_count"
    for index, entry in enumerate(check.sequence(check.key(info, "topics_with_message_count",
                                                           _ROOT), topics)):
        where = f"{topics}[{index}]"
        check.mapping(entry, where)
        check.whole(check.key(entry, "message_count", where), f"{where}.message_count")
        meta = check.mapping(check.key(entry, "topic_metadata", where), f"{where}.topic_metadata")
        for key in ("name", "type", "serialization_format"):
            check.text(check.key(meta, key, f"{where}.topic_metadata"),
                       f"{where}.topic_metadata.{key}")
        qos = meta.get("offered_qos_profiles")
        if isinstance(qos, str):  # older bags: YAML in a string, which rosbags parses again
            load_yaml(path, qos, f"{where}.topic_metadata.offered_qos_profiles")
    mode = info.get("compression_mode") or ""
    distro = info.get("ros_distro")
    return Rosbag2Metadata(
        storage=storage,
        files=tuple(files),
        compression_mode=check.text(mode, f"{_ROOT}.compression_mode", empty=True).lower(),
        ros_distro=distro if isinstance(distro, str) else None,
    )


class _Checker:
    """Checks of one metadata file's values; each raises naming the file and the key."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def fail(self, where: str, expected: str, value: Any) -> InputError:
        got = "nothing" if value is None else quoted(value, 60)
        return InputError(f"{self.path}: {where or 'the document'}: expected {expected}, got {got}")

    def key(self, mapping: dict[str, Any], key: str, where: str) -> Any:
        if key not in mapping:
            raise InputError(f"{self.path}: {where + '.' if where else ''}{key}: missing")
        return mapping[key]

    def mapping(self, value: Any, where: str) -> dict[str, Any]:
        if not isinstance(value, dict):
            raise self.fail(where, "a mapping of keys", value)
        return value

    def sequence(self, value: Any, where: str) -> list[Any]:
        if not isinstance(value, list):
            raise self.fail(where, "a list", value)
        return value

    def text(self, value: Any, where: str, empty: bool = False) -> str:
        if not isinstance(value, str) or not (empty or value.strip()):
            raise self.fail(where, "a name" if not empty else "a string", value)
        return value

    def whole(self, value: Any, where: str, signed: bool = False) -> int:
        if isinstance(value, bool) or not isinstance(value, int) or (value < 0 and not signed):
            raise self.fail(where, "a whole number" + ("" if signed else " >= 0"), value)
        return value
