"""The seed inputs the fuzzer mutates: every sample log, and one map gridmap built.

:func:`prepare_corpus` builds the base map once per run (``building.json`` at 0.1 m, with
the checkout's own ``gridmap build``), writes a TUM copy of its trajectory and a PNG
decompression bomb; cases copy from here and from ``sample_logs/``.
"""

from __future__ import annotations

import math
import os
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

from tests.fuzz.mutators import png_bomb

REPO = Path(__file__).resolve().parents[2]
SAMPLES = REPO / "sample_logs"


@dataclass(frozen=True)
class LogSample:
    """A sample log: what to copy into a case, and how each of its files may be edited.

    Attributes:
        source: file or folder under ``sample_logs/``.
        editable: path inside the copy (``""`` = the copy itself) -> kind of editor.
    """

    source: str
    editable: dict[str, str]

    @property
    def name(self) -> str:
        """The copy's name in the case's ``in/`` folder."""
        return Path(self.source).name


LOGS: dict[str, LogSample] = {
    "csv": LogSample("building.csv", {"": "csv"}),
    "json": LogSample("building.json", {"": "json"}),
    "jsonl": LogSample("building.jsonl", {"": "json"}),
    "seed_robot": LogSample("seed_robot.json", {"": "json"}),
    "carmen": LogSample("building.clf", {"": "clf"}),
    "mcap": LogSample("building.mcap", {"": "binary"}),
    "rosbag1": LogSample("building.bag", {"": "binary"}),
    "rosbag2": LogSample("building_ros2", {"metadata.yaml": "yaml",
                                           "building_ros2.db3": "binary"}),
    "db3": LogSample("building_ros2/building_ros2.db3", {"": "binary"}),
}
"""Every sample format, by a short name used in case labels."""

MAP_FILES: dict[str, str] = {
    "map.yaml": "yaml", "map.pgm": "pgm", "map.png": "png", "map.npy": "npy",
    "map.logodds.npz": "binary", "map.trajectory.csv": "csv",
}
"""The base map's files (a build's output set) -> kind of editor."""

BOMB_SIDE = 16384
"""Side of the bomb PNG: 268 M pixels, 268 MB as uint8 and 2.1 GB as float64."""


@dataclass(frozen=True)
class Corpus:
    """Where one run's shared seed inputs are."""

    root: Path

    @property
    def map_dir(self) -> Path:
        """The base map's files (``map.yaml``, ``map.pgm``, ...)."""
        return self.root / "map"

    @property
    def tum(self) -> Path:
        """The base map's trajectory as a TUM file."""
        return self.root / "trajectory.tum"

    @property
    def bomb(self) -> Path:
        """A small PNG that decodes to ``BOMB_SIDE`` squared pixels."""
        return self.root / "bomb.png"


def gridmap_env() -> dict[str, str]:
    """The environment a case runs in: this checkout first, no gridmap tuning variables."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("GRIDMAP_")}
    env["PYTHONPATH"] = str(REPO)
    return env


def prepare_corpus(root: Path, timeout: float = 300.0) -> Corpus:
    """Build the base map into ``root`` (once; reused when already there) and the extras."""
    corpus = Corpus(root)
    if not (corpus.map_dir / "map.yaml").is_file():
        corpus.map_dir.mkdir(parents=True, exist_ok=True)
        command = [sys.executable, "-m", "gridmap_cli", "build", str(SAMPLES / "building.json"),
                   "-r", "0.1", "-o", str(corpus.map_dir / "map"), "-q"]
        done = subprocess.run(command, env=gridmap_env(), capture_output=True, timeout=timeout,
                              check=False)
        if done.returncode != 0:
            raise RuntimeError(f"the base map did not build: {done.stderr.decode()[-2000:]}")
    if not corpus.tum.is_file():
        corpus.tum.write_text(_tum_from_trajectory(corpus.map_dir / "map.trajectory.csv"))
    if not corpus.bomb.is_file():
        corpus.bomb.write_bytes(png_bomb(BOMB_SIDE, BOMB_SIDE))
    return corpus


def _tum_from_trajectory(path: Path) -> str:
    """``t x y z qx qy qz qw`` lines from a gridmap trajectory CSV (``stamp_ns,x,y,yaw``)."""
    lines = []
    for row in path.read_text().splitlines()[1:]:
        stamp, x, y, yaw = row.split(",")
        half = float(yaw) / 2
        seconds = f"{int(stamp) // 10**9}.{int(stamp) % 10**9:09d}"
        lines.append(f"{seconds} {x} {y} 0 0 0 {math.sin(half):.9f} {math.cos(half):.9f}")
    return "\n".join(lines) + "\n"


def copy_log(sample: LogSample, into: Path) -> Path:
    """Copy a sample log into the folder ``into``; return the copy's path.

    A sample copied there already (a case with several logs) goes into a numbered subfolder.
    """
    source, target = SAMPLES / sample.source, into / sample.name
    copies = 1
    while target.exists():
        copies += 1
        target = into / str(copies) / sample.name
    target.parent.mkdir(parents=True, exist_ok=True)
    if source.is_dir():
        shutil.copytree(source, target)
    else:
        shutil.copyfile(source, target)
    return target


def copy_map(corpus: Corpus, into: Path) -> None:
    """Copy the base map's files into the folder ``into`` (as ``map.*``)."""
    for name in MAP_FILES:
        shutil.copyfile(corpus.map_dir / name, into / name)
