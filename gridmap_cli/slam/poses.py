"""Planar pose arithmetic on ``(x, y, yaw)`` triples, for the correction's inner loops.

:class:`~gridmap_cli.core.records.Pose2D` is the record type; here poses are plain tuples
or ``(n, 3)`` float64 arrays, so a trajectory of thousands of keyframes is one array and
composing costs no object per pose. ``compose(a, b)`` is ``a ∘ b`` (``b`` expressed in
``a``'s frame, moved to the world), ``between(a, b)`` is ``a^-1 ∘ b``.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

Pose = tuple[float, float, float]
PoseArray = NDArray[np.float64]


def wrap(angle: float) -> float:
    """Wrap an angle to ``[-pi, pi)``."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def compose(a: Pose, b: Pose) -> Pose:
    """``a ∘ b``."""
    c, s = math.cos(a[2]), math.sin(a[2])
    return (a[0] + c * b[0] - s * b[1], a[1] + s * b[0] + c * b[1], wrap(a[2] + b[2]))


def inverse(a: Pose) -> Pose:
    """The pose that undoes ``a``: composed with ``a``, the identity."""
    c, s = math.cos(a[2]), math.sin(a[2])
    return (-(c * a[0] + s * a[1]), s * a[0] - c * a[1], wrap(-a[2]))


def between(a: Pose, b: Pose) -> Pose:
    """``a^-1 ∘ b``: ``b`` seen from ``a``."""
    return compose(inverse(a), b)


def compose_many(a: PoseArray, b: PoseArray) -> PoseArray:
    """Row-wise ``a[i] ∘ b[i]`` of two ``(n, 3)`` arrays (either may be one row)."""
    a = np.atleast_2d(a)
    b = np.atleast_2d(b)
    c, s = np.cos(a[:, 2]), np.sin(a[:, 2])
    out = np.empty((max(len(a), len(b)), 3))
    out[:, 0] = a[:, 0] + c * b[:, 0] - s * b[:, 1]
    out[:, 1] = a[:, 1] + s * b[:, 0] + c * b[:, 1]
    out[:, 2] = np.mod(a[:, 2] + b[:, 2] + np.pi, 2.0 * np.pi) - np.pi
    return out


def distance(a: Pose, b: Pose) -> float:
    """Euclidean distance between the positions of two poses."""
    return math.hypot(a[0] - b[0], a[1] - b[1])
