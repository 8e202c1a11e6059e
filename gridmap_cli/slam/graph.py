"""The pose graph, optimised by GTSAM: the one module of gridmap that imports it.

Nodes are keyframe base poses (``Pose2``); edges are ``BetweenFactorPose2``: local-SLAM
increments between consecutive keyframes (Gaussian) and loop closures (Gaussian inside a
robust Huber kernel, so one wrong closure pulls with a bounded force). The first node is
held by a tight prior (the graph has a gauge freedom otherwise); a graph of several chains
that are not all joined holds the first node of each part (``anchors``). Levenberg-Marquardt
solves it; the factors are kept here as plain values so a rejected closure is left out of
the next solve by rebuilding the graph (cheap: a few thousand factors).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from gridmap_cli.errors import ParameterError
from gridmap_cli.slam.poses import Pose, PoseArray

gtsam: Any
try:
    import gtsam
except ImportError:  # pragma: no cover - exercised only without the extra
    gtsam = None

INSTALL_HINT = "pose correction needs GTSAM: pip install 'gridmap-cli[correct]'"


def require_gtsam() -> None:
    """Raise :class:`~gridmap_cli.errors.ParameterError` (exit 2) when GTSAM is missing.

    Asking for correction without it is a usage error; the message has the install hint.
    """
    if gtsam is None:
        raise ParameterError(INSTALL_HINT)


@dataclass(frozen=True)
class Edge:
    """A relative-pose measurement ``a^-1 ∘ b`` with its standard deviations."""

    a: int
    b: int
    measured: Pose
    sigma: float
    angle_sigma: float
    robust: float = 0.0  # Huber threshold in sigmas; 0 = plain Gaussian


def optimise(initial: PoseArray, edges: list[Edge], iterations: int = 100,
             anchors: Sequence[int] = (0,)) -> tuple[PoseArray, float]:
    """Optimise the graph from ``initial`` poses: ``(poses, final error)``.

    ``anchors``: the nodes held at their initial poses by a tight prior (one per part of
    the graph that no edge joins to another).
    """
    require_gtsam()
    graph = gtsam.NonlinearFactorGraph()
    values = gtsam.Values()
    for i, (x, y, yaw) in enumerate(initial):
        values.insert(i, gtsam.Pose2(float(x), float(y), float(yaw)))
    prior = gtsam.noiseModel.Diagonal.Sigmas(np.array([1e-4, 1e-4, 1e-5]))
    for node in anchors:
        x0, y0, a0 = initial[node]
        graph.add(gtsam.PriorFactorPose2(int(node), gtsam.Pose2(float(x0), float(y0),
                                                                float(a0)), prior))
    models: dict[tuple[float, float, float], Any] = {}
    for e in edges:
        key = (e.sigma, e.angle_sigma, e.robust)
        model = models.get(key)
        if model is None:
            model = gtsam.noiseModel.Diagonal.Sigmas(np.array([e.sigma, e.sigma, e.angle_sigma]))
            if e.robust > 0:
                model = gtsam.noiseModel.Robust.Create(
                    gtsam.noiseModel.mEstimator.Huber.Create(e.robust), model)
            models[key] = model
        graph.add(gtsam.BetweenFactorPose2(e.a, e.b, gtsam.Pose2(*e.measured), model))
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(iterations)
    params.setRelativeErrorTol(1e-6)
    params.setAbsoluteErrorTol(1e-6)
    result = gtsam.LevenbergMarquardtOptimizer(graph, values, params).optimize()
    out = np.empty_like(initial)
    for i in range(len(initial)):
        p = result.atPose2(i)
        out[i] = (p.x(), p.y(), p.theta())
    return out, float(graph.error(result))
