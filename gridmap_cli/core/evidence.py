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
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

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
        return ~(np.isneginf(self.low) & np.isposinf(self.high) & (self.shift == 0))

    def then(self, later: Evidence) -> Evidence:
        """The composed update of ``self`` followed by ``later`` (same window).

        ``clamp(clamp(x + s1, l1, h1) + s2, l2, h2) = clamp(x + s1 + s2, l, h)`` with
        ``l = clamp(l1 + s2, l2, h2)`` and ``h = clamp(h1 + s2, l2, h2)``.
        """
        if later.shape != self.shape:
            raise ParameterError(f"cannot compose evidence of shapes {self.shape}, {later.shape}")
        s2, l2, h2 = later.shift, later.low, later.high
        with np.errstate(invalid="ignore"):  # inf + finite only; never inf - inf
            low = np.minimum(h2, np.maximum(l2, self.low + s2))
            high = np.minimum(h2, np.maximum(l2, self.high + s2))
        return Evidence((self.shift + s2).astype(np.float32), low.astype(np.float32),
                        high.astype(np.float32))

    def log_odds(self) -> FloatArray:
        """The cells' log-odds from the 0.5 prior (the update applied to 0); NaN if unseen."""
        value = np.minimum(self.high, np.maximum(self.low, self.shift))
        return np.where(self.observed(), value, np.float32(np.nan)).astype(np.float32)
