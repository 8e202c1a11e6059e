"""Pose correction: scan matching, loop closure and pose-graph optimisation (issue 13).

Pure: numpy, numba and GTSAM; no files, no click. The build calls::

    from gridmap_cli.slam import CorrectionSettings, correct_trajectory
    result = correct_trajectory(posed_scans, settings=CorrectionSettings(), on_progress=None)

``result.poses`` holds the corrected base pose of every input scan (in input order),
``result.stats`` what was done, ``result.loop_closures`` the accepted closures. Modules:
:mod:`.points` (scan -> points), :mod:`.likelihood` (grids and their max pyramid),
:mod:`.matching` (the numba kernels), :mod:`.submaps` and :mod:`.local_slam` (local SLAM),
:mod:`.loops` (branch-and-bound loop search), :mod:`.graph` (GTSAM, its only importer),
:mod:`.correction` (the pipeline), :mod:`.chains` (several logs, each a chain, joined by
loop closures) and :mod:`.global_search` (the whole-submap search with no prior, and the
consistency check before chains are joined).
"""

from __future__ import annotations

from gridmap_cli.slam.correction import correct_trajectory
from gridmap_cli.slam.settings import (
    CorrectedPoses,
    CorrectionResult,
    CorrectionSettings,
    CorrectionStats,
    LoopClosure,
)

__all__ = [
    "CorrectedPoses",
    "CorrectionResult",
    "CorrectionSettings",
    "CorrectionStats",
    "LoopClosure",
    "correct_trajectory",
]
