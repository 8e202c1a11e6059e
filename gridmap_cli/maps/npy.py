"""The grid as NumPy ``.npy`` files, for later processing and merging.

* ``PREFIX.npy``: the int8 occupancy grid exactly as :class:`~gridmap_cli.core.records.GridMap`
  holds it: shape ``(height, width)``, values -1 (unknown) or 0..100, row 0 = lowest y
  (``nav_msgs/OccupancyGrid`` order, **not** flipped like the image).
* ``PREFIX.logodds.npz``: the sidecar, a zip of ``.npy`` members (``np.load`` reads it):
  the float32 log-odds behind the grid (NaN = never observed), or the composed updates
  ``shift``/``low``/``high`` that make merges exact (docs/sidecar.md). Older builds wrote
  a plain float32 ``PREFIX.logodds.npy``; it is still read.

Resolution and origin are not in the ``.npy``; they are in ``PREFIX.yaml`` beside it, which
:func:`gridmap_cli.maps.loading.load_map` reads.
"""

from __future__ import annotations

import io
import zipfile
import zlib
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import IO

import numpy as np
from numpy.typing import NDArray

from gridmap_cli.core.evidence import Evidence
from gridmap_cli.errors import InputError, ParameterError
from gridmap_cli.maps.conventions import LEGACY_LOGODDS_SUFFIX, LOGODDS_SUFFIX

__all__ = ["LEGACY_LOGODDS_SUFFIX", "LOGODDS_SUFFIX", "Sidecar", "npy_chunks", "read_sidecar"]

ROW_BLOCK_BYTES = 1 << 24  # bytes of array rows per chunk when streaming a .npy
SIDECAR_VERSION = 2
_VALUES = ("log_odds",)
_EVIDENCE = ("shift", "low", "high")
_DEFLATE_LEVEL = 1  # 4x faster than the default 6, and a few per cent larger


def encode_sidecar(log_odds: NDArray[np.floating] | None, shape: tuple[int, int],
                   evidence: Evidence | None = None) -> bytes:
    """Return the bytes of a ``.logodds.npz`` sidecar: the evidence if given, else values."""
    if evidence is not None:
        if evidence.shape != tuple(shape):
            raise ParameterError(f"evidence shape {evidence.shape} differs from the grid's {shape}")
        members = dict(zip(_EVIDENCE, evidence.channels(), strict=True))
    elif log_odds is not None:
        if np.shape(log_odds) != tuple(shape):
            raise ParameterError(f"log-odds shape {np.shape(log_odds)} differs from the grid's "
                                 f"{shape}")
        members = {"log_odds": np.asarray(log_odds, dtype=np.float32)}
    else:
        raise ParameterError("a sidecar needs log-odds or evidence")
    members["version"] = np.array(SIDECAR_VERSION, dtype=np.int64)
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED, compresslevel=_DEFLATE_LEVEL) as zf:
        for name, array in members.items():
            with zf.open(f"{name}.npy", "w", force_zip64=True) as member:
                # a view is written in buffered chunks by numpy, never copied whole
                np.lib.format.write_array(member, array, allow_pickle=False)
    return buffer.getvalue()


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


@dataclass(frozen=True)
class Sidecar:
    """A log-odds sidecar as read: the values, and the composed updates when it kept them."""

    log_odds: NDArray[np.float32]
    evidence: Evidence | None = None


def read_sidecar(path: Path, shape: tuple[int, ...]) -> Sidecar:
    """Read a ``.logodds.npz`` (or an older plain ``.logodds.npy``) of the given shape.

    Headers are checked against ``shape`` before any array is read, so a file claiming a
    huge array costs nothing.

    Raises:
        InputError: not a sidecar, or one of another shape or dtype.
    """
    try:
        if zipfile.is_zipfile(path):
            with zipfile.ZipFile(path) as zf:
                names = {n.removesuffix(".npy") for n in zf.namelist()}
                wanted = _EVIDENCE if set(_EVIDENCE) <= names else _VALUES
                if not set(wanted) <= names:
                    raise InputError(f"{path}: a log-odds sidecar holds log_odds or "
                                     f"shift/low/high, found {sorted(names)[:8]}")
                arrays = []
                for name in wanted:
                    with zf.open(f"{name}.npy") as member:
                        arrays.append(_read_float_array(member, path, name, shape))
            if wanted == _VALUES:
                return Sidecar(arrays[0])
            evidence = Evidence(*arrays)
            return Sidecar(evidence.log_odds(), evidence)
        with path.open("rb") as stream:
            return Sidecar(_read_float_array(stream, path, "log-odds", shape))
    except FileNotFoundError:
        raise InputError(f"{path}: file does not exist") from None
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, zlib.error) as err:
        raise InputError(f"{path}: not a readable log-odds sidecar: {err}") from None


def _read_float_array(
    stream: IO[bytes], path: Path, name: str, shape: tuple[int, ...]
) -> NDArray[np.float32]:
    version = np.lib.format.read_magic(stream)
    header = (np.lib.format.read_array_header_1_0 if version == (1, 0)
              else np.lib.format.read_array_header_2_0)
    got, fortran, dtype = header(stream)
    if tuple(got) != tuple(shape) or fortran or not np.issubdtype(dtype, np.floating) or (
            dtype.itemsize > 8):
        raise InputError(f"{path}: {name}: float log-odds of shape {tuple(shape)} expected, "
                         f"got {dtype} {tuple(got)}{' (Fortran order)' if fortran else ''}")
    count = int(np.prod(shape))
    data = stream.read(count * dtype.itemsize)
    if len(data) != count * dtype.itemsize:
        raise InputError(f"{path}: {name}: truncated ({len(data)} of "
                         f"{count * dtype.itemsize} bytes)")
    return np.frombuffer(data, dtype=dtype).reshape(shape).astype(np.float32)
