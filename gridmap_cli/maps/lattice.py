"""Whether two maps share one cell lattice, and where one lies on the other's cells.

``gridmap merge`` and ``gridmap diff`` both take maps of any extents, but only on one
lattice: the same resolution, and origins a whole number of cells apart (within
:data:`LATTICE_TOLERANCE` of a cell), measured on the maps'
:class:`~gridmap_cli.core.geometry.GridGeometry`.
"""

from __future__ import annotations

import math

from gridmap_cli.core.records import GridMap
from gridmap_cli.errors import InputError

LATTICE_TOLERANCE = 1e-6
"""How far (in cells) two origins may be off a whole number of cells and still align."""
RESOLUTION_TOLERANCE = 1e-9
"""Relative difference up to which two resolutions are the same."""


def lattice_offset(old: GridMap, new: GridMap, names: tuple[str, str]) -> tuple[int, int]:
    """Return ``(col, row)`` of ``old``'s cell (0, 0) in ``new``, checking they align.

    ``names`` name the two maps in the messages (their paths), ``old``'s first.

    Raises:
        InputError: different resolutions, or origins off the shared lattice.
    """
    old_cells, new_cells = old.geometry, new.geometry
    res_old, res_new = float(old_cells.resolution), float(new_cells.resolution)
    if abs(res_old - res_new) > RESOLUTION_TOLERANCE * max(res_old, res_new):
        raise InputError(
            f"{names[0]}, {names[1]}: the resolutions differ ({res_old:g} and {res_new:g} m "
            "per cell); the maps must share one resolution"
        )
    offsets = []
    for axis, cells in enumerate(new_cells.cells_from(old_cells)):
        whole = round(cells)
        if not math.isfinite(cells) or abs(cells - whole) > LATTICE_TOLERANCE:
            raise InputError(
                f"{names[0]}, {names[1]}: the origins are {cells:.6f} cells apart along "
                f"{'xy'[axis]}, not a whole number: the maps' cells do not line up"
            )
        offsets.append(int(whole))
    return offsets[0], offsets[1]
