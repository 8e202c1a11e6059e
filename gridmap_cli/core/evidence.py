"""Composed cell updates: a chain of clamped log-odds additions as one function per cell.

A cell of the grid sees, scan after scan, ``x -> min(H, max(L, x + d))`` (add the hit or
miss increment ``d``, clamp to the sensor model's bounds). Such functions compose into one
of the same form, ``x -> min(high, max(low, x + shift))``, so a part of a build (one log,
or a time window of one) can hand back, per cell, the *composed update* of all its scans
instead of a value. Composing the parts in time order reproduces the serial build's
clamping exactly, up to float rounding; summing the parts' clamped values does not (a
wall that saturated in one part and was seen free in the next comes out wrong).

Composition is associative, so parts may be combined by a tree reduction, but it is not
commutative: the order is the order of the logs, then time. A never-observed cell holds the
identity (``shift`` 0, ``low`` -inf, ``high`` +inf).

:class:`EvidenceGrid` collects a part's evidence in three channels: the chain of updates
applied to NaN with the clamp disabled (the shift: the plain sum), and to -inf and +inf
with the model's clamp (``low`` and ``high``): three planes that one walk of the
ray-casting kernel updates together.
Because every clamped float32 update is monotone, the serial value is exactly
``min(high, max(low, shift))`` (see docs/parallel.md), so a one-part build equals the
serial map bit for bit.
:class:`PlacedEvidence` is evidence at its place on the map's cell lattice, so parts of
different extents compose over the union of their windows.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from numpy.typing import NDArray

from gridmap_cli.core.geometry import GridGeometry
from gridmap_cli.core.grid import OccupancyGrid
from gridmap_cli.core.kernel_types import (
    KIND_CLEAR,
    KIND_DROPPED,
    KIND_HIT,
    KIND_NO_RETURN,
    MARK_DTYPE,
    InsertStats,
)
from gridmap_cli.core.sensor_model import SensorModel
from gridmap_cli.errors import ParameterError

FloatArray = NDArray[np.float32]


@dataclass(frozen=True, eq=False)
class Evidence:
    """Per-cell composed updates ``x -> min(high, max(low, x + shift))`` over one window.

    Attributes:
        shift: the sum of the increments (float32, shape ``(height, width)``).
        low: the lower clamp of the composition (-inf where never observed).
        high: the upper clamp of the composition (+inf where never observed).
    """

    shift: FloatArray
    low: FloatArray
    high: FloatArray

    def __post_init__(self) -> None:
        """Refuse channels of different shapes."""
        if not (self.shift.shape == self.low.shape == self.high.shape) or self.shift.ndim != 2:
            raise ParameterError(
                f"evidence channels must be 2-D and of one shape, got {self.shift.shape}, "
                f"{self.low.shape}, {self.high.shape}"
            )

    @classmethod
    def identity(cls, shape: tuple[int, int]) -> Evidence:
        """No evidence at all: every cell unobserved."""
        return cls(
            np.zeros(shape, dtype=np.float32),
            np.full(shape, -np.inf, dtype=np.float32),
            np.full(shape, np.inf, dtype=np.float32),
        )

    @classmethod
    def from_log_odds(cls, log_odds: FloatArray, clamp_min: float, clamp_max: float) -> Evidence:
        """Evidence of a map that kept only its values (a plain log-odds sidecar).

        Its composed updates are lost; the best stand-in is one clamped addition of the
        value (exact for the first map of a merge, the naive sum for the later ones).
        """
        values = np.asarray(log_odds, dtype=np.float32)
        seen = ~np.isnan(values)
        return cls(
            np.where(seen, values, np.float32(0.0)).astype(np.float32),
            np.where(seen, np.float32(clamp_min), np.float32(-np.inf)).astype(np.float32),
            np.where(seen, np.float32(clamp_max), np.float32(np.inf)).astype(np.float32),
        )

    @property
    def shape(self) -> tuple[int, int]:
        """``(height, width)`` of the window."""
        return (int(self.shift.shape[0]), int(self.shift.shape[1]))

    def observed(self) -> NDArray[np.bool_]:
        """Cells whose update is not the identity (seen by at least one beam)."""
        seen: NDArray[np.bool_] = ~(
            np.isneginf(self.low) & np.isposinf(self.high) & (self.shift == 0)
        )
        return seen

    def then(self, later: Evidence) -> Evidence:
        """The composed update of ``self`` followed by ``later`` (same window).

        ``clamp(clamp(x + s1, l1, h1) + s2, l2, h2) = clamp(x + s1 + s2, l, h)`` with
        ``l = clamp(l1 + s2, l2, h2)`` and ``h = clamp(h1 + s2, l2, h2)``.
        """
        out = Evidence(self.shift.copy(), self.low.copy(), self.high.copy())
        out.absorb(later)
        return out

    def absorb(self, later: Evidence) -> None:
        """Become ``self.then(later)``, in place.

        No new array: a part's window is megabytes a channel, and a build composes its
        running total while it holds the parts that came.
        """
        if later.shape != self.shape:
            raise ParameterError(f"cannot compose evidence of shapes {self.shape}, {later.shape}")
        s2, l2, h2 = later.shift, later.low, later.high
        with np.errstate(invalid="ignore"):  # inf + finite only; never inf - inf
            for bound in (self.low, self.high):
                np.add(bound, s2, out=bound)
                np.maximum(l2, bound, out=bound)
                np.minimum(h2, bound, out=bound)
        np.add(self.shift, s2, out=self.shift)

    def writeable(self) -> bool:
        """Whether the channels can be composed into in place (not read-only buffers)."""
        return all(channel.flags.writeable for channel in self.channels())

    def log_odds(self) -> FloatArray:
        """The cells' log-odds from the 0.5 prior (the update applied to 0); NaN if unseen."""
        value = np.minimum(self.high, np.maximum(self.low, self.shift))
        return np.where(self.observed(), value, np.float32(np.nan)).astype(np.float32)

    def window(self, col: int, row: int, width: int, height: int) -> Evidence:
        """The evidence of the cells ``[row:row+height, col:col+width]`` (identity outside)."""
        out = Evidence.identity((height, width))
        h, w = self.shape
        c0, r0 = max(col, 0), max(row, 0)
        c1, r1 = min(col + width, w), min(row + height, h)
        if c0 < c1 and r0 < r1:
            dst = (slice(r0 - row, r1 - row), slice(c0 - col, c1 - col))
            src = (slice(r0, r1), slice(c0, c1))
            for mine, theirs in zip(out.channels(), self.channels(), strict=True):
                mine[dst] = theirs[src]
        return out

    def channels(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        """``(shift, low, high)``."""
        return (self.shift, self.low, self.high)


@dataclass(frozen=True, eq=False)
class PlacedEvidence:
    """Evidence over a window of the map's cell lattice.

    Attributes:
        evidence: the window's composed updates.
        col: lattice column of the window's cell ``[0, 0]`` (lattice cell 0 has its
            lower-left corner at the grid's anchor).
        row: lattice row of that cell.
    """

    evidence: Evidence
    col: int
    row: int

    def then(self, later: PlacedEvidence, *, in_place: bool = False) -> PlacedEvidence:
        """``self`` followed by ``later``, over the union of both windows.

        ``in_place``: compose into ``self``'s own arrays and return ``self`` when its
        window holds ``later``'s and its arrays are writeable (a build's running total);
        else, and by default, ``self`` is left as it was.
        """
        (h1, w1), (h2, w2) = self.evidence.shape, later.evidence.shape
        col, row = min(self.col, later.col), min(self.row, later.row)
        width = max(self.col + w1, later.col + w2) - col
        height = max(self.row + h1, later.row + h2) - row
        if in_place and (col, row, width, height) == (self.col, self.row, w1, h1) \
                and self.evidence.writeable():
            out = self
        else:
            out = PlacedEvidence(self.evidence.window(col - self.col, row - self.row, width,
                                                      height), col, row)
        cells = (slice(later.row - row, later.row - row + h2),
                 slice(later.col - col, later.col - col + w2))
        Evidence(*(channel[cells] for channel in out.evidence.channels())).absorb(
            later.evidence)
        return out


class EvidenceGrid(OccupancyGrid):
    """An occupancy grid that keeps, per cell, the composed update of what it was given.

    Built like :class:`OccupancyGrid` (``growing``, ``from_origin``) and fed through
    ``insert_scans``, with the same cells and rules as a serial build, in three planes of
    one ``(3, H, W)`` stack that one walk of the kernel updates together
    (:func:`~gridmap_cli.core.evidence_kernel.insert_beams_evidence`, the stacked kernel
    specialised for these planes): the shift (the grid's own
    storage, NaN = never observed) with no clamp, and the low and high planes, which start
    at -inf and +inf, with the model's clamp (``x -> min(H, max(L, x + d))`` applied to
    -inf and +inf gives the composition's bounds). Once a cell's low and high are equal
    its update is a constant: the kernel then marks high NaN and updates low alone (see
    :mod:`~gridmap_cli.core.evidence_kernel`), and :meth:`placed` gives high as low.
    """

    kernel_planes: ClassVar[int] = 3
    grows_in_place: ClassVar[bool] = False  # three planes move together (ensure_contains)

    _stack: NDArray[np.float32]  # the (3, H, W) planes; the grid's storage is plane 0

    def _allocate(self, shape: tuple[int, int]) -> NDArray[np.float32]:
        """Plane 0 (the shift, NaN) of a new ``(3, H, W)`` stack, kept as ``_stack``.

        Planes 1 and 2 (low and high) start at -inf and +inf. Growing allocates the new
        stack once and moves the old one in, so it never holds more than both stacks.
        """
        stack = np.empty((3, *shape), dtype=np.float32)
        stack[0], stack[1], stack[2] = np.nan, -np.inf, np.inf
        self._stack = stack
        shift: NDArray[np.float32] = stack[0]
        return shift

    def _insert(
        self,
        poses: NDArray[np.float64],
        offsets: NDArray[np.int64],
        angles: NDArray[np.float64],
        ranges: NDArray[np.float64],
        rmin: NDArray[np.float64],
        rmax: NDArray[np.float64],
        model: SensorModel | None,
        sensor_accuracy: float | None,
    ) -> InsertStats:
        """Insert classified beams into the three planes (one walk of the kernel)."""
        from gridmap_cli.core import evidence_kernel, raycast

        m = self._model_for(model, sensor_accuracy)
        ex, ey, kind, counts, bbox = raycast.classify_beams(
            poses, offsets, angles, ranges, rmin, rmax, m.clear_no_return
        )
        if self.growable and bbox[0] <= bbox[2]:
            self.ensure_contains(*bbox)
        hits = misses = 0
        if int(counts[KIND_HIT] + counts[KIND_CLEAR]) and self._log_odds.size:
            if self._mark is None:
                self._mark = np.zeros(self._log_odds.shape, dtype=MARK_DTYPE)
            self._scan_id, hits, misses = evidence_kernel.insert_beams_evidence(
                self._stack, self._mark, self._scan_id, np.ascontiguousarray(poses[:, :2]),
                offsets, ex, ey, kind,
                self._geometry,
                (m.hit, m.miss), (m.clamp_min, m.clamp_max),
            )  # fmt: skip
            self._touch()
        return InsertStats(
            scans=int(poses.shape[0]), beams=int(ranges.size), hit_beams=int(counts[KIND_HIT]),
            no_return_beams=int(counts[KIND_CLEAR] + counts[KIND_NO_RETURN]),
            cleared_beams=int(counts[KIND_CLEAR]), dropped_beams=int(counts[KIND_DROPPED]),
            hit_updates=hits, miss_updates=misses,
        )

    def ensure_contains(self, xmin: float, ymin: float, xmax: float, ymax: float) -> bool:
        """Grow as :meth:`OccupancyGrid.ensure_contains`, the low and high planes too."""
        before = self._geometry.anchor_cell
        old = self._stack
        grew = super().ensure_contains(xmin, ymin, xmax, ymax)
        if grew:  # the shift moved into plane 0 of a new stack: move low and high alike
            kx, ky = self._geometry.anchor_cell
            ox, oy = kx - before[0], ky - before[1]
            h, w = old.shape[1:]
            self._stack[1:, oy : oy + h, ox : ox + w] = old[1:]
        return grew

    def placed(self) -> PlacedEvidence | None:
        """The evidence of the observed cells' bounding box, on the lattice; None if none."""
        bounds = self.observed_bounds()
        if bounds is None:
            return None
        c0, r0, c1, r1 = bounds
        cells = (slice(r0, r1 + 1), slice(c0, c1 + 1))
        shift = self._log_odds[cells]
        low, high = self._stack[1][cells], self._stack[2][cells]
        constant = np.isnan(high)  # the kernel's mark of a constant update: high as low
        evidence = Evidence(np.where(np.isnan(shift), np.float32(0), shift).astype(np.float32),
                            low.copy(), np.where(constant, low, high).astype(np.float32))
        kx, ky = self._geometry.anchor_cell
        return PlacedEvidence(evidence, c0 - kx, r0 - ky)

    @classmethod
    def values_grid(cls, placed: PlacedEvidence, resolution: float,
                    anchor: tuple[float, float], model: SensorModel | None = None,
                    ) -> OccupancyGrid:
        """A plain grid holding the log-odds of ``placed`` (its window, on the lattice)."""
        h, w = placed.evidence.shape
        # the window's cells keep their lattice indices, so corners come out as serially
        geometry = GridGeometry(resolution, w, h, anchor, (-placed.col, -placed.row))
        grid = OccupancyGrid.on_lattice(geometry, model=model, max_cells=max(w * h, 1))
        grid._adopt(placed.evidence.log_odds())
        return grid


