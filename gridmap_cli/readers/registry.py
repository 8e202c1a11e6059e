"""Which reader reads a log: the format table, detection, and lazy opening.

Precedence (as rasterio and imageio do it, without imageio's try-everything): an explicit
format name first; then a directory (or its ``metadata.yaml``) is a rosbag2; then the file's
first bytes (magic numbers are more reliable than names); then the lower-cased suffix.
Anything else fails with the list of known formats and a hint to pass ``--format``.

A folder is one log only when it is a rosbag2 bag (it holds ``metadata.yaml``). Any other
folder is refused, with the logs it holds and the shell glob that passes them: building
every log of a folder unasked would put unrelated runs (other robots, other buildings)
into one map frame, in an order nobody chose.

The table stores module paths, not classes, so that ``gridmap --help`` imports neither
rosbags nor mcap.
"""

from __future__ import annotations

import importlib
import shlex
from dataclasses import dataclass
from pathlib import Path

from gridmap_cli.errors import FormatError, GridmapError, InputError, ParameterError
from gridmap_cli.maps.conventions import TRAJECTORY_SUFFIX
from gridmap_cli.readers.base import LogReader, ReadOptions
from gridmap_cli.readers.rosbag2_metadata import METADATA_FILE as ROSBAG2_METADATA


@dataclass(frozen=True)
class FormatSpec:
    """One log format: its name, the reader class (as ``module:Class``) and how to spot it."""

    name: str
    reader: str
    suffixes: tuple[str, ...]
    description: str
    inline_poses: bool = False  # every scan carries the robot's pose (no TF or odometry)
    #: The reader takes the file's first bytes (``head=``) when detection read them, so
    #: that they are read and checked once (MCAP's magic, CARMEN's gzip).
    takes_head: bool = False


FORMATS: dict[str, FormatSpec] = {
    spec.name: spec
    for spec in (
        FormatSpec("csv", "gridmap_cli.readers.csv_log:CsvReader", (".csv",),
                   "one beam per row: timestamp,x,y,theta,angle,distance", inline_poses=True),
        FormatSpec("json", "gridmap_cli.readers.json_log:JsonReader",
                   (".json", ".jsonl", ".ndjson"),
                   "scans as a list or JSON Lines, the seed robot's records, CSM laser_data",
                   inline_poses=True),
        FormatSpec("mcap", "gridmap_cli.readers.mcap_log:McapReader", (".mcap",),
                   "MCAP: ROS 2 CDR (ros2msg/ros2idl schemas) and Foxglove JSON",
                   takes_head=True),
        FormatSpec("rosbag1", "gridmap_cli.readers.rosbag_log:Rosbag1Reader", (".bag",),
                   "ROS 1 bag v2.0 (uncompressed, bz2, lz4)"),
        FormatSpec("rosbag2", "gridmap_cli.readers.rosbag_log:Rosbag2Reader", (".db3",),
                   "ROS 2 bag: a rosbag2 directory (sqlite3 or mcap storage) or a bare .db3"),
        FormatSpec("carmen", "gridmap_cli.readers.carmen_log:CarmenReader",
                   (".clf", ".log", ".clf.gz", ".log.gz"),
                   "CARMEN log: FLASER/RLASER, ROBOTLASER1, ODOM, PARAM lines (gzip too)",
                   inline_poses=True, takes_head=True),
    )
}

_MAGIC: tuple[tuple[bytes, str], ...] = (
    (b"\x89MCAP", "mcap"),
    (b"#ROSBAG V2.0", "rosbag1"),
    (b"#ROSRECORD", "rosbag1"),  # legacy 1.2: the reader refuses it with a clear message
    (b"SQLite format 3\x00", "rosbag2"),
)


HEAD_BYTES = 32
"""The first bytes of a file that detection reads (every magic number above fits)."""


def detect_format(path: Path) -> str:
    """Return the format name of the log at ``path``.

    Raises:
        InputError: the path does not exist or cannot be read.
        FormatError: nothing identifies the format.
    """
    return _detect(path)[0]


def _detect(path: Path) -> tuple[str, bytes | None]:
    """The format of the log at ``path``, and the first bytes read to tell (None: none)."""
    if path.is_dir() or path.name == ROSBAG2_METADATA:
        return "rosbag2", None
    try:
        with path.open("rb") as stream:
            head = stream.read(HEAD_BYTES)
    except OSError as err:
        raise InputError(f"{path}: cannot read: {err.strerror or err}") from err
    for magic, name in _MAGIC:
        if head.startswith(magic):
            return name, head
    name_lower = path.name.lower()
    for spec in FORMATS.values():
        if any(name_lower.endswith(suffix) for suffix in spec.suffixes):
            return spec.name, head
    if head.startswith(b"\x1f\x8b"):
        return "carmen", head
    stripped = head.lstrip()
    if stripped[:1] in (b"[", b"{"):
        return "json", head
    known = ", ".join(sorted(FORMATS))
    raise FormatError(
        f"{path}: cannot tell the log format from its name or content; "
        f"pass --format ({known})"
    )


def reader_class(format_name: str) -> type[LogReader]:
    """Import and return the reader class of a format (imports happen only here)."""
    try:
        spec = FORMATS[format_name]
    except KeyError:
        known = ", ".join(sorted(FORMATS))
        raise ParameterError(f"unknown format {format_name!r}; known formats: {known}") from None
    module_name, class_name = spec.reader.split(":")
    module = importlib.import_module(module_name)
    cls: type[LogReader] = getattr(module, class_name)
    return cls


def open_log(path: Path, options: ReadOptions, format_name: str | None = None) -> LogReader:
    """Open the log at ``path`` with the reader of its format (detected when not given).

    The returned reader is a context manager; use ``with open_log(...) as reader:``.
    """
    if not path.exists():
        raise InputError(f"{path}: no such file or directory")
    if path.is_dir() and not (path / ROSBAG2_METADATA).is_file():
        raise folder_error(path)
    name, head = (format_name, None) if format_name else _detect(path)
    cls = reader_class(name)
    if head is not None and FORMATS[name].takes_head:
        return cls(path, options, head=head)  # type: ignore[call-arg]
    return cls(path, options)  # type: ignore[call-arg]



FOLDER_NAMES_SHOWN = 3
"""How many of a folder's logs the error names."""


def folder_error(folder: Path) -> GridmapError:
    """The error for a folder given as a log that is not a rosbag2 bag.

    It names the logs the folder holds (by suffix, and the rosbag2 bags in it), and the
    shell glob that passes them: a usage error (exit 2). A folder without logs is bad
    input (exit 1).
    """
    try:
        entries = sorted(folder.iterdir())
    except OSError as err:
        return InputError(f"{folder}: cannot list the folder: {err.strerror or err}")
    base = shlex.quote(str(folder))
    globs: dict[str, None] = {}  # in order of the names, without repeats
    names = []
    for entry in entries:
        if entry.is_dir():
            if (entry / ROSBAG2_METADATA).is_file():
                globs[f"{base}/*/{ROSBAG2_METADATA}"] = None
                names.append(f"{entry.name}/")
            continue
        suffix = _log_suffix(entry.name)
        if suffix:
            globs[f"{base}/*{entry.name[-len(suffix):]}"] = None
            names.append(entry.name)
    not_a_bag = f"{folder}: a folder, but not a rosbag2 bag (no {ROSBAG2_METADATA} in it)"
    if not names:
        known = ", ".join(s for spec in FORMATS.values() for s in spec.suffixes)
        return InputError(f"{not_a_bag}, and it holds no log ({known} files or rosbag2 bags)")
    shown = ", ".join(names[:FOLDER_NAMES_SHOWN])
    if len(names) > FOLDER_NAMES_SHOWN:
        shown += ", ..."
    if len(names) == 1:
        return ParameterError(f"{not_a_bag}; it holds 1 log: pass it as the argument, "
                              f"{base}/{shlex.quote(names[0].rstrip('/'))}")
    return ParameterError(
        f"{not_a_bag}; it holds {len(names)} logs ({shown}): pass them as arguments, "
        f"e.g. {' '.join(globs)}"
    )


def _log_suffix(name: str) -> str:
    """The suffix by which a file name is a log of a known format ('' if none).

    A build's own trajectory (``PREFIX.trajectory.csv``) is not a log.
    """
    lower = name.lower()
    if lower.endswith(TRAJECTORY_SUFFIX):
        return ""
    suffixes = [s for spec in FORMATS.values() for s in spec.suffixes if lower.endswith(s)]
    return max(suffixes, key=len, default="")
