"""What the ray-casting kernel shares with the rest of gridmap, importable without numba.

:mod:`gridmap_cli.core.raycast` imports numba, which takes a few tenths of a second; the
grid's storage, a build's statistics and a process that only receives a kernel's results
(see :mod:`gridmap_cli.mapping.kernel_process`) need only these names.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

__all__ = [
    "KIND_CLEAR",
    "KIND_DROPPED",
    "KIND_HIT",
    "KIND_NO_RETURN",
    "MARK_DTYPE",
    "InsertStats",
]

# How the kernel classifies a beam (see :mod:`gridmap_cli.core.raycast`).
KIND_DROPPED = 0
KIND_HIT = 1
KIND_CLEAR = 2
KIND_NO_RETURN = 3

#: dtype of the per-cell "updated by scan id" scratch array.
MARK_DTYPE = np.uint16


@dataclass(frozen=True, slots=True)
class InsertStats:
    """What an insertion did: beam counts by kind and cell updates applied.

    Attributes:
        scans: scans inserted.
        beams: beams seen.
        hit_beams: beams with a valid return (``range_min <= r < range_max``).
        no_return_beams: beams with ``r >= range_max`` (``+inf`` included).
        cleared_beams: no-return beams that cleared free space (``clear_no_return`` set).
        dropped_beams: NaN, ``-inf``, ``<= 0``, ``< range_min`` readings, NaN bearings and
            beams of scans with a non-finite pose.
        hit_updates: cells that received a hit (at most one per cell per scan, in-grid).
        miss_updates: cells that received a miss.
    """

    scans: int = 0
    beams: int = 0
    hit_beams: int = 0
    no_return_beams: int = 0
    cleared_beams: int = 0
    dropped_beams: int = 0
    hit_updates: int = 0
    miss_updates: int = 0

    def __add__(self, other: InsertStats) -> InsertStats:
        """Sum two stats field by field."""
        return InsertStats(
            *(getattr(self, f.name) + getattr(other, f.name) for f in fields(InsertStats))
        )

    @property
    def cell_updates(self) -> int:
        """Hit plus miss updates."""
        return self.hit_updates + self.miss_updates
