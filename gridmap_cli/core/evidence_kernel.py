"""The ray-casting kernel specialised for evidence: one walk, three planes, little waste.

:class:`~gridmap_cli.core.evidence.EvidenceGrid` keeps three planes that a cell update
changes together (see :mod:`gridmap_cli.core.evidence`): the shift (NaN where never
observed, no clamp) and the low and high bounds (starting at -inf and +inf, clamped to the
model's bounds). The generic stacked kernel
(:func:`~gridmap_cli.core.raycast.insert_beams_stacked`) treats every plane alike: it tests
each value for NaN and clamps it. Here (``raycast._update_evidence``) the shift is not
clamped (a clamp to ``(-inf, inf)`` changes no finite sum), the bounds are not tested for
NaN (they never hold one as a value), and a cell whose low and high have become equal,
whose composed update is a constant (and stays one: the same operations on the same value
keep them equal, and the shift no longer matters), has high set to NaN, "as low", and
only low updated from then on. On a fleet log 97 % of the observed cells end constant,
and the kernel costs 1.2x the one-plane kernel instead of 1.6x (benchmarks/README.md).
Every value is the generic kernel's bit for bit: low everywhere, high where it is not NaN
(else it equals low), the shift up to the update that made its cell constant.

The walk is the serial kernel's own code: :func:`_specialise` compiles copies of
:mod:`~gridmap_cli.core.raycast`'s ``_insert``, ``_walk`` and ``_walk_checked`` whose only
difference is that the cell update they inline is ``raycast._update_evidence``; the
serial kernel itself is untouched. That update lives in ``raycast.py`` with the code it
is inlined into, because numba's cache of a compiled function is invalidated only by a
change of the file the function's code comes from. Importing this module imports numba.
"""

from __future__ import annotations

import types
from collections.abc import Callable
from typing import Any

import numba
import numpy as np
from numpy.typing import NDArray

from gridmap_cli.core import raycast
from gridmap_cli.core.geometry import GridGeometry


def _specialise(function: Any, name: str, namespace: dict[str, Any]) -> Any:
    """A compiled copy of raycast's ``function`` that resolves its globals in ``namespace``.

    Named ``name`` (numba's cache files are named after the function's qualified name and
    first line, so the copy never loads the original's compiled code).
    """
    source = function.py_func
    copy = types.FunctionType(source.__code__, namespace, name, source.__defaults__,
                              source.__closure__)
    copy.__qualname__ = name
    copy.__module__ = __name__
    copy.__doc__ = source.__doc__
    namespace[name] = numba.njit(cache=True, nogil=True, error_model="numpy")(copy)
    return namespace[name]


_NAMESPACE: dict[str, Any] = dict(vars(raycast))
_NAMESPACE["_update"] = raycast._update_evidence
_NAMESPACE["_walk"] = _specialise(raycast._walk, "_walk_evidence", _NAMESPACE)
_NAMESPACE["_walk_checked"] = _specialise(raycast._walk_checked, "_walk_checked_evidence",
                                          _NAMESPACE)
_insert_evidence: Callable[..., tuple[int, int, int]] = _specialise(
    raycast._insert, "_insert_evidence", _NAMESPACE)


def insert_beams_evidence(
    planes: NDArray[np.float32],
    mark: NDArray[np.uint16],
    scan_id: int,
    sensors: NDArray[np.float64],
    offsets: NDArray[np.int64],
    ex: NDArray[np.float64],
    ey: NDArray[np.float64],
    kind: NDArray[np.uint8],
    lattice: GridGeometry,
    increments: tuple[float, float],
    clamp: tuple[float, float],
) -> tuple[int, int, int]:
    """Insert classified beams into the ``(3, H, W)`` evidence ``planes`` in one walk.

    The updates of :func:`~gridmap_cli.core.raycast.insert_beams_stacked` with the clamps
    ``((-inf, inf), clamp, clamp)`` (plane 0 the shift, NaN where never observed; planes
    1 and 2 the low and high bounds), except that high is NaN where the cell's update has
    become a constant (high equal to low) and the shift is no longer updated there (see
    the module). The arguments are those of ``insert_beams_stacked``, with the model's one
    ``clamp``.
    """
    if planes.ndim != 3 or planes.shape[0] != 3 or not planes.flags.c_contiguous:
        raise ValueError(f"evidence planes must be C-contiguous (3, H, W), got {planes.shape}")
    if planes.shape[1:] != lattice.shape:
        raise ValueError(f"a lattice of shape {lattice.shape} for planes of shape {planes.shape}")
    ax, ay = lattice.anchor
    kx, ky = lattice.anchor_cell
    hit, miss = increments
    low, high = float(clamp[0]), float(clamp[1])
    return _insert_evidence(
        planes, mark, int(scan_id), sensors, offsets, ex, ey, kind,
        float(ax), float(ay), float(lattice.resolution), int(kx), int(ky), float(hit),
        float(miss), ((-np.inf, np.inf), (low, high), (low, high)),
    )  # fmt: skip


def warm_up() -> None:
    """Load (or compile) the evidence kernel now, on a 4 x 4 grid (see ``raycast.warm_up``)."""
    stack = np.full((3, 4, 4), np.nan, dtype=np.float32)
    stack[1], stack[2] = -np.inf, np.inf
    mark = np.zeros((4, 4), dtype=raycast.MARK_DTYPE)
    poses = np.array([[0.5, 0.5, 0.0]])
    offsets = np.array([0, 1], dtype=np.int64)
    ex, ey, kind, _counts, _bbox = raycast.classify_beams(
        poses, offsets, np.zeros(1), np.array([2.0]), np.zeros(1), np.full(1, np.inf), None
    )
    insert_beams_evidence(stack, mark, 0, np.ascontiguousarray(poses[:, :2]), offsets, ex, ey,
                          kind, GridGeometry(1.0, 4, 4), (0.85, -0.4), (-2.0, 3.5))
