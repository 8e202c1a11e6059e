"""Grid storage shared between the ray-casting helper process and its caller.

The helper's grid keeps its log-odds array in a file of a memory file system (``/dev/shm``)
mapped into the helper. When the caller asks for the grid, the array travels as the file's
name: the caller maps the same pages and unlinks the file, and the helper exits. The map is
never copied through the pipe, so a 165 M-cell grid (660 MB) is in memory once, not three
times (the helper's array, the pickle, the caller's array).

Where no such file system has room for an array, it is allocated in the helper's own
memory and pickled as before.
"""

from __future__ import annotations

import atexit
import contextlib
import mmap
import os
import tempfile
import weakref
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from gridmap_cli.core.grid import LogOddsStorage

SHARED_DIRECTORY = Path("/dev/shm")
#: Room left free in the shared file system, beyond the array itself.
HEADROOM_BYTES = 256 << 20


def attach_shared(path: str, shape: tuple[int, int]) -> NDArray[np.float32]:
    """Map the array the helper left in ``path`` and unlink the file (the caller's side)."""
    nbytes = shape[0] * shape[1] * 4
    fd = os.open(path, os.O_RDWR)
    try:
        pages = mmap.mmap(fd, nbytes)
    finally:
        os.close(fd)
        with contextlib.suppress(OSError):
            os.unlink(path)
    return np.frombuffer(pages, dtype=np.float32).reshape(shape)


class _SharedArray:
    """A log-odds array left in a shared file, pickled as the file's name."""

    def __init__(self, path: str, shape: tuple[int, int]) -> None:
        self.path, self.shape = path, shape

    def __reduce__(self) -> tuple[object, tuple[object, ...]]:
        return attach_shared, (self.path, self.shape)


class SharedFileStorage(LogOddsStorage):
    """The helper's storage: arrays in files of ``directory``, handed over by name."""

    def __init__(self, directory: Path = SHARED_DIRECTORY) -> None:
        self.directory = directory
        self._files: dict[int, tuple[weakref.ref[NDArray[np.float32]], str,
                                     weakref.finalize]] = {}  # fmt: skip
        atexit.register(self.close)

    def allocate(self, shape: tuple[int, int]) -> NDArray[np.float32]:
        """A NaN-filled array in a shared file, or in private memory when there is no room."""
        nbytes = shape[0] * shape[1] * 4
        if nbytes == 0 or not self._has_room(nbytes):
            return super().allocate(shape)
        fd, path = tempfile.mkstemp(prefix=file_prefix(os.getpid()), suffix=".f32",
                                    dir=self.directory)
        try:
            os.ftruncate(fd, nbytes)
            pages = mmap.mmap(fd, nbytes)
        except OSError:
            os.unlink(path)
            return super().allocate(shape)
        finally:
            os.close(fd)
        array = np.frombuffer(pages, dtype=np.float32).reshape(shape)
        array.fill(np.nan)
        # the file goes with the array, unless it is handed to the caller first
        self._files[id(array)] = (weakref.ref(array), path,
                                  weakref.finalize(array, _unlink, path))
        return array

    def export(self, log_odds: NDArray[np.float32]) -> object:
        """A shared array travels as its file's name; the caller unlinks the file."""
        entry = self._files.get(id(log_odds))
        if entry is None or entry[0]() is not log_odds:
            return super().export(log_odds)
        _ref, path, finalizer = self._files.pop(id(log_odds))
        finalizer.detach()
        return _SharedArray(path, log_odds.shape)

    def _has_room(self, nbytes: int) -> bool:
        try:
            stat = os.statvfs(self.directory)
        except OSError:
            return False
        return stat.f_bavail * stat.f_frsize >= nbytes + HEADROOM_BYTES

    def close(self) -> None:
        """Remove the files not handed to the caller (the helper's exit runs no finalizers)."""
        for _ref, path, finalizer in self._files.values():
            finalizer.detach()
            _unlink(path)
        self._files.clear()


def file_prefix(pid: int) -> str:
    """The name every shared file of helper ``pid`` starts with."""
    return f"gridmap-grid-{pid}-"


def remove_leftovers(pid: int) -> None:
    """Remove shared files of a helper that ended without cleaning up (killed, crashed)."""
    for path in SHARED_DIRECTORY.glob(file_prefix(pid) + "*"):
        _unlink(str(path))


def _unlink(path: str) -> None:
    with contextlib.suppress(OSError):
        os.unlink(path)
