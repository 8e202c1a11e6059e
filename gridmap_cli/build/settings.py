"""What a build is asked to do, and the statistics it reports.

Pose, sensor-model, extent and time-window settings: plain values shared by the
pipeline modules (:mod:`~gridmap_cli.build.pipeline`, ``planning``, ``insertion``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from gridmap_cli.core.records import Pose2D


@dataclass(frozen=True)
class PoseSettings:
    """Where the poses of the scans come from (see :mod:`gridmap_cli.core.pose_resolver`)."""

    source: str = "auto"
    fixed_frame: str | None = None
    base_frame: str | None = None
    trajectory: Path | None = None
    fixed_pose: Pose2D | None = None
    sensor_offset: Pose2D | None = None
    max_gap_s: float = 0.5


@dataclass(frozen=True)
class ModelSettings:
    """The sensor model and the range limits that override the log's own.

    ``accuracy`` (the seed's symmetric Bayes rule, hit = -miss = logit(a)) wins over the
    ``hit``/``miss`` probabilities when given. The default is OctoMap's 0.7/0.4: a hit
    counts about twice a miss, so the thin walls of a building survive the rays that graze
    them (with a symmetric 0.9 one grazing miss erases a wall cell's hit).
    """

    accuracy: float | None = None
    hit: float = 0.7
    miss: float = 0.4
    topic_accuracy: dict[str, float] = field(default_factory=dict)
    clamp: tuple[float, float] = (0.12, 0.97)
    min_range: float | None = None
    max_range: float | None = None
    clear_no_return: float | None = None


@dataclass(frozen=True)
class Extents:
    """Map extents: fitted to the data (``size`` None) or fixed (size in cells + origin)."""

    size: tuple[int, int] | None = None
    origin: tuple[float, float] | None = None
    margin_cells: int = 5


@dataclass(frozen=True)
class TimeWindow:
    """Scans to use by stamp: ``start_ns <= stamp < end_ns`` (None: no bound).

    Bounds are either absolute (ns since the epoch) or, with ``relative``, counted from the
    first scan of each log.
    """

    start_ns: int | None = None
    end_ns: int | None = None
    relative: bool = False


@dataclass
class BuildStats:
    """What a build did, for the one-line summary and ``--json``."""

    logs: int = 0
    scans_read: int = 0
    scans_used: int = 0
    skipped: dict[str, int] = field(default_factory=dict)
    beams: int = 0
    beams_dropped: int = 0
    bad_records: int = 0
    warnings: list[str] = field(default_factory=list)
    pose_sources: list[str] = field(default_factory=list)
    seconds: float = 0.0

    def skip(self, reason: str, count: int = 1) -> None:
        """Count ``count`` scans skipped for ``reason``."""
        if count:
            self.skipped[reason] = self.skipped.get(reason, 0) + count

    @property
    def scans_skipped(self) -> int:
        """All scans skipped, whatever the reason."""
        return sum(self.skipped.values())


ProgressCallback = Callable[[BuildStats], None]
