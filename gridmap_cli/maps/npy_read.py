"""Reading a map ``.npy`` safely: its header is checked before its data is read.

A ``.npy`` header claims a shape and a dtype in a few bytes; ``np.load`` allocates what it
claims (``(1e6, 1e6)``: "Unable to allocate 931 GiB"). :func:`read_npy_header` reads only
the header; :func:`load_npy` checks it (2-D, sides within
:func:`~gridmap_cli.maps.limits.check_map_size`, the expected shape and dtype kind, the
file long enough to hold the data, the memory available) and only then reads the array.
Use :func:`load_npy` for every map array gridmap reads: the grid and its sidecars.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from gridmap_cli.errors import InputError
from gridmap_cli.maps.limits import check_map_size, ensure_memory, memory_error

_HEADER_READERS = {
    (1, 0): np.lib.format.read_array_header_1_0,
    (2, 0): np.lib.format.read_array_header_2_0,
}


@dataclass(frozen=True)
class NpyHeader:
    """What a ``.npy`` header claims.

    Attributes:
        shape: the array's shape.
        dtype: its element type.
        fortran_order: column-major data.
        data_offset: where the data starts in the file.
        file_size: the file's length in bytes.
    """

    shape: tuple[int, ...]
    dtype: np.dtype
    fortran_order: bool
    data_offset: int
    file_size: int

    @property
    def nbytes(self) -> int:
        """Bytes the data needs (and the array, once read)."""
        return math.prod(self.shape) * self.dtype.itemsize


def read_npy_header(path: Path) -> NpyHeader:
    """Read the header of a ``.npy`` file, not its data.

    Raises:
        InputError: the file is missing, unreadable, or not a ``.npy`` of version 1 or 2.
    """
    try:
        with open(path, "rb") as handle:
            version = np.lib.format.read_magic(handle)
            reader = _HEADER_READERS.get(version)
            if reader is None:
                raise InputError(f"{path}: .npy format version {version} is not supported")
            shape, fortran_order, dtype = reader(handle)
            offset = handle.tell()
            size = handle.seek(0, 2)
    except FileNotFoundError:
        raise InputError(f"{path}: file does not exist") from None
    except InputError:
        raise
    except (OSError, ValueError, EOFError, SyntaxError) as err:
        raise InputError(f"{path}: not a readable .npy file: {err}") from err
    return NpyHeader(tuple(int(n) for n in shape), dtype, bool(fortran_order), offset, size)


def load_npy(
    path: Path, *, kinds: str, what: str, shape: tuple[int, int] | None = None
) -> NDArray[np.generic]:
    """Read a 2-D map array from ``path`` once its header passes every check.

    Args:
        path: the ``.npy`` file.
        kinds: numpy dtype kinds accepted (``"iu"`` integers, ``"f"`` floats).
        what: what the array should be, for messages (``"an int8 occupancy grid"``).
        shape: the ``(height, width)`` it must have, when another file says so (the
            grid for a sidecar, the YAML's image for the grid).

    Raises:
        InputError: a malformed header, another dtype or shape than expected, a side over
            the map limit, a file shorter than its data, or not enough memory.
    """
    header = read_npy_header(path)
    dtype = header.dtype
    if dtype.hasobject or dtype.kind not in kinds or dtype.subdtype is not None:
        raise InputError(f"{path}: expected {what}, got {dtype} data")
    if len(header.shape) != 2:
        raise InputError(f"{path}: expected {what} (2-D), got shape {header.shape}")
    height, width = header.shape
    check_map_size(width, height, f"{path}: the grid")
    if shape is not None and header.shape != tuple(shape):
        raise InputError(
            f"{path}: expected {what} of {shape[1]} x {shape[0]} cells, "
            f"got {width} x {height}"
        )
    if header.file_size < header.data_offset + header.nbytes:
        raise InputError(
            f"{path}: truncated: the header claims {header.nbytes} bytes of data, the file "
            f"holds {max(0, header.file_size - header.data_offset)}"
        )
    description = f"{path}: a {width} x {height} {dtype} array"
    ensure_memory(header.nbytes, description)
    try:
        with open(path, "rb") as handle:
            return np.lib.format.read_array(handle, allow_pickle=False)
    except MemoryError:
        raise memory_error(description, header.nbytes) from None
    except (OSError, ValueError, EOFError) as err:
        raise InputError(f"{path}: not a readable .npy file: {err}") from err
