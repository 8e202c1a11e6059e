"""The grid as NumPy ``.npy`` files, for later processing and merging.

* ``PREFIX.npy``: the int8 occupancy grid exactly as :class:`~gridmap_cli.core.records.GridMap`
  holds it: shape ``(height, width)``, values -1 (unknown) or 0..100, row 0 = lowest y
  (``nav_msgs/OccupancyGrid`` order, **not** flipped like the image).
* ``PREFIX.logodds.npy``: the float32 log-odds behind it (NaN = never observed), when the
  map has them. Merging maps means adding these.

Resolution and origin are not in the ``.npy``; they are in ``PREFIX.yaml`` beside it, which
:func:`gridmap_cli.maps.loading.load_map` reads.
"""

from __future__ import annotations

import io
from collections.abc import Iterator

import numpy as np
from numpy.typing import NDArray

from gridmap_cli.core.records import GridMap
from gridmap_cli.errors import ParameterError
from gridmap_cli.maps.conventions import LOGODDS_SUFFIX

ROW_BLOCK_BYTES = 1 << 24  # bytes of array rows per chunk when streaming a .npy


def _encode(array: NDArray[np.generic]) -> bytes:
    buffer = io.BytesIO()
    np.save(buffer, np.ascontiguousarray(array), allow_pickle=False)
    return buffer.getvalue()


def encode_occupancy_npy(occupancy: NDArray[np.integer]) -> bytes:
    """Return the ``.npy`` bytes of an occupancy grid as int8 ``(height, width)``.

    Raises:
        ParameterError: the grid is not 2-D or holds values outside -1..100.
    """
    grid = np.asarray(occupancy)
    if grid.ndim != 2 or not np.issubdtype(grid.dtype, np.integer):
        raise ParameterError(f"occupancy must be a 2-D integer grid, got {grid.dtype} {grid.shape}")
    if grid.size and (int(grid.min()) < -1 or int(grid.max()) > 100):
        raise ParameterError(
            f"occupancy values must be -1 or 0..100, got {int(grid.min())}..{int(grid.max())}"
        )
    return _encode(grid.astype(np.int8))


def encode_logodds_npy(log_odds: NDArray[np.floating], shape: tuple[int, int]) -> bytes:
    """Return the ``.npy`` bytes of a float32 log-odds grid of the given ``shape``."""
    values = np.asarray(log_odds)
    if values.shape != tuple(shape):
        raise ParameterError(f"log-odds shape {values.shape} differs from the grid's {shape}")
    return _encode(values.astype(np.float32))


def npy_chunks(array: NDArray[np.generic]) -> Iterator[bytes]:
    """Yield the bytes of ``array`` as a ``.npy`` file (what :func:`numpy.save` writes).

    Row block by row block: a large array is neither copied nor held as bytes whole.
    """
    header = io.BytesIO()
    np.lib.format.write_array_header_1_0(header, np.lib.format.header_data_from_array_1_0(
        np.empty((0,), dtype=array.dtype)) | {"shape": array.shape})
    yield header.getvalue()
    if array.ndim == 0 or array.shape[0] == 0:
        return
    step = max(1, ROW_BLOCK_BYTES // max(1, array[0].nbytes))
    for start in range(0, array.shape[0], step):
        yield np.ascontiguousarray(array[start : start + step]).tobytes()


def check_occupancy_values(occupancy: NDArray[np.integer]) -> NDArray[np.int8]:
    """The grid as int8 (no copy when it is int8 already).

    Raises:
        ParameterError: the grid is not 2-D or holds values outside -1..100.
    """
    grid = np.asarray(occupancy)
    if grid.ndim != 2 or not np.issubdtype(grid.dtype, np.integer):
        raise ParameterError(f"occupancy must be a 2-D integer grid, got {grid.dtype} {grid.shape}")
    if grid.size and (int(grid.min()) < -1 or int(grid.max()) > 100):
        raise ParameterError(
            f"occupancy values must be -1 or 0..100, got {int(grid.min())}..{int(grid.max())}"
        )
    return np.asarray(grid, dtype=np.int8)


def npy_outputs(map_: GridMap) -> dict[str, bytes]:
    """Return ``{suffix: bytes}`` for ``.npy`` and, when known, ``.logodds.npy``."""
    out = {".npy": encode_occupancy_npy(map_.occupancy)}
    if map_.log_odds is not None:
        out[LOGODDS_SUFFIX] = encode_logodds_npy(map_.log_odds, map_.occupancy.shape)
    return out
