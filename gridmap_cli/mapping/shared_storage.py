"""Grid storage shared between the ray-casting helper process and its caller.

The helper's grid keeps its log-odds array in a file of a memory file system (``/dev/shm``)
mapped into the helper. When the caller asks for the grid, the array travels as the file's
name: the caller maps the same pages and unlinks the file, and the helper exits. The map is
never copied through the pipe, so a 165 M-cell grid (660 MB) is in memory once, not three
times (the helper's array, the pickle, the caller's array).

A growing grid reserves room around its cells (:meth:`SharedFileStorage.reserve`: a file
whose pages take memory only once written) and keeps its cells in a window of it; the
window travels as the file's name and where the window lies, and when the grid outgrows
the room, the rows already moved out of the old file are punched out of it as it goes
(:meth:`SharedFileStorage.release`), so the old and the new room are never both full.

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
from gridmap_cli.core.grid_storage import advise_rows

SHARED_DIRECTORY = Path("/dev/shm")
#: Room left free in the shared file system, beyond the array itself.
HEADROOM_BYTES = 256 << 20


Window = tuple[int, int, int, int]
"""``(row, col, height, width)`` of a grid's cells inside its reserved array."""


def attach_shared(path: str, shape: tuple[int, int],
                  window: Window | None = None) -> NDArray[np.float32]:
    """Map the array the helper left in ``path`` and unlink the file (the caller's side).

    ``window``: return that window of the array (a view), not all of it.
    """
    nbytes = shape[0] * shape[1] * 4
    fd = os.open(path, os.O_RDWR)
    try:
        pages = mmap.mmap(fd, nbytes)
    finally:
        os.close(fd)
        with contextlib.suppress(OSError):
            os.unlink(path)
    array = np.frombuffer(pages, dtype=np.float32).reshape(shape)
    if window is None:
        return array
    row, col, height, width = window
    return array[row : row + height, col : col + width]


class _SharedArray:
    """A log-odds array (or a window of one) left in a shared file, pickled as the file's name."""

    def __init__(self, path: str, shape: tuple[int, int], window: Window | None = None) -> None:
        self.path, self.shape, self.window = path, shape, window

    def __reduce__(self) -> tuple[object, tuple[object, ...]]:
        return attach_shared, (self.path, self.shape, self.window)


class SharedFileStorage(LogOddsStorage):
    """The helper's storage: arrays in files of ``directory``, handed over by name."""

    def __init__(self, directory: Path = SHARED_DIRECTORY) -> None:
        self.directory = directory
        self._files: dict[int, tuple[weakref.ref[NDArray[np.float32]], str,
                                     weakref.finalize]] = {}  # fmt: skip
        atexit.register(self.close)

    def allocate(self, shape: tuple[int, int]) -> NDArray[np.float32]:
        """A NaN-filled array in a shared file, or in private memory when there is no room."""
        array = self.reserve(shape)
        array.fill(np.nan)
        return array

    def reserve(self, shape: tuple[int, int]) -> NDArray[np.float32]:
        """An array in a shared file (pages used once written), or in private memory."""
        nbytes = shape[0] * shape[1] * 4
        if nbytes == 0 or not self._has_room(nbytes):
            return super().reserve(shape)
        fd, path = tempfile.mkstemp(prefix=file_prefix(os.getpid()), suffix=".f32",
                                    dir=self.directory)
        try:
            os.ftruncate(fd, nbytes)
            pages = mmap.mmap(fd, nbytes)
        except OSError:
            os.unlink(path)
            return super().reserve(shape)
        finally:
            os.close(fd)
        array = np.frombuffer(pages, dtype=np.float32).reshape(shape)
        # the file goes with the array, unless it is handed to the caller first
        self._files[id(array)] = (weakref.ref(array), path,
                                  weakref.finalize(array, _unlink, path))
        return array

    def release(self, array: NDArray[np.float32], stop_row: int) -> None:
        """Punch rows ``[0, stop_row)`` out of the shared file (or give back private pages)."""
        if id(array) in self._files:
            advise_rows(array, stop_row, getattr(mmap, "MADV_REMOVE", None))
        else:
            super().release(array, stop_row)

    def export(self, log_odds: NDArray[np.float32],
               within: NDArray[np.float32] | None = None) -> object:
        """A shared array (or a window of one) travels as its file's name and the window.

        The caller unlinks the file.
        """
        owner = log_odds if within is None else within
        entry = self._files.get(id(owner))
        if entry is None or entry[0]() is not owner:
            return super().export(log_odds, within)
        _ref, path, finalizer = self._files.pop(id(owner))
        finalizer.detach()
        if owner is log_odds:
            return _SharedArray(path, log_odds.shape)
        offset = (log_odds.ctypes.data - owner.ctypes.data) // owner.itemsize
        row, col = divmod(offset, owner.shape[1])
        return _SharedArray(path, owner.shape, (row, col, *log_odds.shape))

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
