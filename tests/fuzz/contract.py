"""The contract every case must meet, and the cause of each breach.

A command either succeeds (exit 0, valid outputs, stderr only ``gridmap: ...`` lines) or
fails cleanly (exit 1 or 2, stderr ``gridmap: warning:`` lines at most and one last
``gridmap: error:`` line). Always: no traceback, no hang, no kill, no error line echoing
unbounded input, no file of the case folder changed by a failure and no stray file left
by a success. Each breach is a :class:`Problem` whose ``cause`` deduplicates it: the
exception type and last frame of a traceback, or the symptom and the command.
"""

from __future__ import annotations

import hashlib
import io
import json
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from PIL import Image

from tests.fuzz.cases import Case

MAX_MESSAGE = 400
"""Longest error line, not counting the command's own arguments it quotes."""

Snapshot = dict[str, str]
"""Relative path -> sha1 of the content (``"<dir>"`` for a folder)."""


@dataclass(frozen=True)
class Outcome:
    """What running a case produced (``returncode`` None: killed at the timeout)."""

    returncode: int | None
    stdout: bytes
    stderr: bytes
    seconds: float
    before: Snapshot
    after: Snapshot


@dataclass(frozen=True)
class Problem:
    """One breach of the contract: ``cause`` groups equal breaches, ``detail`` tells this one."""

    cause: str
    detail: str


def snapshot(folder: Path) -> Snapshot:
    """Every file and folder under ``folder`` with a digest of its content."""
    found: Snapshot = {}
    for path in sorted(folder.rglob("*")):
        name = path.relative_to(folder).as_posix()
        is_file = path.is_file() and not path.is_symlink()
        found[name] = hashlib.sha1(path.read_bytes()).hexdigest() if is_file else "<dir>"
    return found


def check(case: Case, outcome: Outcome, folder: Path) -> list[Problem]:
    """Every breach of the contract by ``outcome`` (empty: the case passed)."""
    command = case.command
    if outcome.returncode is None:
        return [Problem(f"hang: no exit within the timeout [{command}]",
                        f"killed after {outcome.seconds:.0f} s")]
    stderr = outcome.stderr.decode(errors="replace")
    problems = _stderr_problems(case, outcome.returncode, stderr)
    if outcome.returncode == 0:
        problems += _file_problems(case, outcome, success=True)
        if not problems:
            problems += _output_problems(case, outcome, folder)
    elif outcome.returncode in (1, 2):
        problems += _file_problems(case, outcome, success=False)
    return problems


_FRAME = re.compile(r'^\s*File "(?P<file>[^"]+)", line (?P<line>\d+), in (?P<func>\S+)')
_WARNING = re.compile(r"^(?P<file>\S+):\d+: (?P<kind>\w*Warning): (?P<text>.*)$")


def traceback_cause(stderr: str) -> str | None:
    """``ExceptionType at file:function (gridmap_cli/...:function)`` of the last traceback."""
    start = stderr.rfind("Traceback (most recent call last):")
    if start < 0:
        return None
    lines = stderr[start:].splitlines()
    frames = [m for m in map(_FRAME.match, lines) if m]
    error = next((line for line in reversed(lines) if line and not line[0].isspace()), "?")
    kind = error.split(":", 1)[0].strip()
    if not frames:
        return kind
    last = frames[-1]
    cause = f"{kind} at {_short(last['file'])}:{last['func']}"
    own = [m for m in frames if "gridmap_cli" in m["file"]]
    if own and own[-1] is not last:
        cause += f" (from {_short(own[-1]['file'])}:{own[-1]['func']})"
    return cause


def _short(file: str) -> str:
    """A frame's file from the package root: ``gridmap_cli/maps/images.py``, ``PIL/Image.py``."""
    if "gridmap_cli/" in file:
        return "gridmap_cli/" + file.rsplit("gridmap_cli/", 1)[1]
    for pattern in (r"site-packages/(?P<tail>.+)$", r"python3\.\d+/(?P<tail>.+)$"):
        match = re.search(pattern, file)
        if match:
            return match["tail"]
    return Path(file).name


def _stderr_problems(case: Case, returncode: int, stderr: str) -> list[Problem]:
    command = case.command
    cause = traceback_cause(stderr)
    if cause:
        last = stderr.strip().splitlines()[-1][:300]
        return [Problem(f"traceback: {cause} [{command}]", last)]
    if returncode < 0:
        return [Problem(f"killed by signal {-returncode} [{command}]", stderr[-300:])]
    if returncode not in (0, 1, 2):
        return [Problem(f"exit {returncode} [{command}]", stderr[-300:])]
    problems = []
    lines = stderr.splitlines()
    for line in lines:
        if not line.startswith("gridmap: "):
            match = _WARNING.match(line.strip())
            shown = f"{match['kind']}: {match['text']} ({_short(match['file'])})" if match \
                else line.strip()[:80]
            problems.append(Problem(f"stray stderr line: {shown} [{command}]", line[:300]))
            break
    errors = [line for line in lines if line.startswith("gridmap: error:")]
    if returncode == 0 and errors:
        problems.append(Problem(f"exit 0 with an error line [{command}]", errors[0][:300]))
    if returncode in (1, 2) and (len(errors) != 1 or lines[-1] != errors[0]):
        problems.append(Problem(f"exit {returncode} without one last error line [{command}]",
                                stderr[-300:]))
    for line in errors:
        quoted = line
        for argument in sorted(case.argv, key=len, reverse=True):
            if len(argument) > 2:
                quoted = quoted.replace(argument, "")
        if len(quoted) > MAX_MESSAGE:
            problems.append(Problem(f"error line over {MAX_MESSAGE} characters [{command}]",
                                    f"{len(line)} characters: {line[:200]} ..."))
    return problems


def _file_problems(case: Case, outcome: Outcome, success: bool) -> list[Problem]:
    """Files a failure touched, or a success touched outside its outputs."""
    before, after = outcome.before, outcome.after
    touched = sorted(name for name in before.keys() | after.keys()
                     if before.get(name) != after.get(name))
    if success:
        touched = [name for name in touched if not _is_output(case, name)]
    problems = []
    for name in touched:
        kind = "removed" if name not in after else "changed" if name in before else "new"
        if kind == "new" and (Path(name).name.startswith(".") or name.endswith(".tmp")):
            kind = "temporary"
        when = "success" if success else "failure"
        problems.append(Problem(f"{kind} file after a {when} [{case.command}]", name[-200:]))
    return problems[:1] + [p for p in problems[1:] if p.cause != problems[0].cause]


def _is_output(case: Case, name: str) -> bool:
    """Whether ``name`` (relative) is a file the command may write, or a folder on its way."""
    if case.writes is None:
        return False
    target = Path(case.writes)
    path = Path(name)
    if path in target.parents:
        return True  # a folder created for the outputs (-o missing/folder/map)
    if case.command == "render":
        return path == target
    return path.parent == target.parent and path.name.startswith(target.name + ".") \
        and not path.name.endswith(".tmp")


def _output_problems(case: Case, outcome: Outcome, folder: Path) -> list[Problem]:
    """Whether a successful command's outputs are valid."""
    try:
        if case.command == "build":
            _check_map(folder / str(case.writes))
        elif case.command == "render":
            _decode(folder / str(case.writes))
        _check_stdout(case, outcome.stdout)
    except Exception as err:  # any failure to read an output is the finding
        return [Problem(f"exit 0 with invalid output [{case.command}]: {type(err).__name__}",
                        str(err)[:300])]
    return []


def _check_map(prefix: Path) -> None:
    """The YAML loads, its image decodes to the ``.npy``'s size, the sidecars match."""
    descriptor = yaml.safe_load(prefix.with_name(prefix.name + ".yaml").read_text())
    resolution, origin = float(descriptor["resolution"]), [float(v) for v in descriptor["origin"]]
    if not (np.isfinite(resolution) and resolution > 0 and len(origin) == 3
            and np.all(np.isfinite(origin))):
        raise ValueError(f"resolution {resolution}, origin {origin}")
    grid = np.load(prefix.with_name(prefix.name + ".npy"), allow_pickle=False)
    if grid.dtype != np.int8 or grid.ndim != 2 or grid.min() < -1 or grid.max() > 100:
        raise ValueError(f".npy: {grid.dtype} {grid.shape} in [{grid.min()}, {grid.max()}]")
    height, width = grid.shape
    images = [prefix.parent / descriptor["image"]] + [
        prefix.with_name(prefix.name + suffix) for suffix in (".pgm", ".png")]
    for image in images:
        if _decode(image) != (width, height):
            raise ValueError(f"{image.name} is {_decode(image)}, the .npy {width}x{height}")
    sidecar = prefix.with_name(prefix.name + ".logodds.npz")
    if sidecar.exists():
        with np.load(sidecar, allow_pickle=False) as members:
            for name in members.files:
                if name != "version" and members[name].shape != grid.shape:
                    raise ValueError(f"logodds.npz {name} {members[name].shape}, the .npy "
                                     f"{grid.shape}")


def _decode(path: Path) -> tuple[int, int]:
    """Decode a picture fully; return its size."""
    with Image.open(io.BytesIO(path.read_bytes())) as image:
        image.load()
        return image.size


def _check_stdout(case: Case, stdout: bytes) -> None:
    """``--json`` output is strict JSON; ``query`` answers each point once."""
    text = stdout.decode()
    if "--json" in case.argv:
        documents = text.splitlines() if case.command == "query" else [text]
        for document in documents:
            json.loads(document, parse_constant=_no_constant)
    if case.points is not None and len(text.splitlines()) != case.points:
        raise ValueError(f"{len(text.splitlines())} answers to {case.points} points")


def _no_constant(name: str) -> Any:
    raise ValueError(f"--json printed {name}, which is not JSON")
