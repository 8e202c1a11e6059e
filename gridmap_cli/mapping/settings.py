"""What a build is asked to do, checked once, and the statistics it reports.

Pose, sensor-model, extent and time-window settings: plain values shared by the pipeline
modules (:mod:`~gridmap_cli.mapping.pipeline`, ``planning``, ``insertion``). Each settings
class checks its values when it is made (the one place where a build's parameters are
validated, for the command line and for library callers alike), so a build that cannot
work is refused before a log is opened.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from functools import partial
from pathlib import Path

from gridmap_cli.core.geometry import check_resolution as check_resolution  # the one check
from gridmap_cli.core.pose_resolver import SOURCES
from gridmap_cli.core.records import Pose2D
from gridmap_cli.core.sensor_model import SensorModel
from gridmap_cli.errors import ParameterError, named_by
from gridmap_cli.readers.base import ReadProgress

LARGEST_METRES = 1e9
"""Largest distance or coordinate a setting may have (a million km): beyond it, cell
arithmetic in float64 loses the centimetres and, far enough out, overflows."""
LARGEST_SECONDS = 9e9
"""Largest duration or time offset a setting may have: nanosecond stamps are int64."""

POSE_SOURCE_CHOICES = ("auto", *SOURCES)
"""``PoseSettings.source`` values: ``auto`` (the log's best) or a pose resolver source."""

# The pose source each option implies, and the option's name in messages.
_IMPLIED_SOURCES = (
    ("fixed_pose", "fixed", "--pose"),
    ("trajectory", "trajectory", "--trajectory"),
    ("fixed_frame", "tf", "--fixed-frame"),
    ("odom_topic", "odom", "--odom-topic"),
)


def check_number(name: str, value: float | None, *, low: float = 0.0, high: float,
                 low_open: bool = False) -> None:
    """Refuse a value that is not a finite number in ``[low, high]`` (``(low, high]``)."""
    if value is None:
        return
    inside = math.isfinite(value) and (value > low if low_open else value >= low)
    if not (inside and value <= high):
        bound = ">" if low_open else ">="
        raise ParameterError(f"{name} must be a number {bound} {low:g} and <= {high:g}, "
                             f"not {value:g}")


def _check_point(name: str, *values: float) -> None:
    """Refuse a point (x, y[, yaw]) with a non-finite value or far beyond any map."""
    shown = ", ".join(f"{v:g}" for v in values)
    if not all(math.isfinite(v) for v in values):
        raise ParameterError(f"{name} ({shown}) has non-finite values")
    if max(abs(values[0]), abs(values[1])) > LARGEST_METRES:
        raise ParameterError(f"{name} ({shown}) lies beyond {LARGEST_METRES:g} m from (0, 0)")


@dataclass(frozen=True)
class PoseSettings:
    """Where the poses of the scans come from (see ``docs/poses.md``).

    ``fixed_pose``, ``trajectory``, ``fixed_frame`` and ``odom_topic`` each imply a source
    (``fixed``, ``trajectory``, ``tf``, ``odom``): with ``source="auto"`` that source is
    taken, and an explicit ``source`` they contradict is refused, never silently replaced.

    ``trajectory`` is one file for every log of a build (one robot's run, its stamps
    increasing across the logs); ``trajectories`` is one file per log, in the order of the
    logs (several robots recorded at the same time: a corrected build's
    ``PREFIX.<log stem>.trajectory.csv`` files). :meth:`for_log` gives one log's settings.

    Raises:
        ParameterError: an unknown source, options that choose different sources, both
            ``trajectory`` and ``trajectories``, a pose far beyond any map, or a gap that
            is not a positive number of seconds.
    """

    source: str = "auto"
    fixed_frame: str | None = None
    base_frame: str | None = None
    trajectory: Path | None = None
    fixed_pose: Pose2D | None = None
    sensor_offset: Pose2D | None = None
    max_gap_s: float = 0.5
    odom_topic: str | None = None
    trajectories: tuple[Path, ...] = ()

    def __post_init__(self) -> None:
        if self.trajectory is not None:
            object.__setattr__(self, "trajectory", Path(self.trajectory))
        object.__setattr__(self, "trajectories", tuple(Path(p) for p in self.trajectories))
        if self.trajectories and self.trajectory is not None:
            raise ParameterError("give one trajectory for every log or one per log, not both")
        if self.source not in POSE_SOURCE_CHOICES:
            raise ParameterError(f"unknown pose source {self.source!r}; known sources: "
                                 f"{', '.join(POSE_SOURCE_CHOICES)}")
        implied = [(source, flag) for name, source, flag in _IMPLIED_SOURCES
                   if getattr(self, name) is not None
                   or (name == "trajectory" and self.trajectories)]
        if len(implied) > 1:
            shown = " and ".join(sorted(flag for _source, flag in implied))
            raise ParameterError(f"{shown} choose different pose sources; give one")
        if implied:
            (wanted, flag), = implied
            if self.source not in ("auto", wanted):
                raise ParameterError(f"{flag} does not go with --pose-source {self.source}")
            object.__setattr__(self, "source", wanted)
        for name, pose in (("the fixed pose (--pose)", self.fixed_pose),
                           ("the sensor offset (--sensor-offset)", self.sensor_offset)):
            if pose is not None:
                _check_point(name, pose.x, pose.y, pose.yaw)
        check_number("the longest pose gap (--max-gap)", self.max_gap_s, high=LARGEST_SECONDS,
                     low_open=True)

    def for_log(self, index: int) -> PoseSettings:
        """The settings of the build's log number ``index`` (from 0): its own trajectory."""
        if not self.trajectories:
            return self
        return replace(self, trajectory=self.trajectories[index], trajectories=())

    def check_log_count(self, count: int) -> None:
        """Refuse per-log trajectories that are not one for each of ``count`` logs.

        Raises:
            ParameterError: as many trajectories as logs, or one, are needed.
        """
        if self.trajectories and len(self.trajectories) != count:
            raise ParameterError(
                f"{len(self.trajectories)} trajectories (--trajectory) for {count} "
                f"log{'' if count == 1 else 's'}: give one for every log or one per log, "
                "in the order of the logs")


@dataclass(frozen=True)
class ModelSettings:
    """The sensor model and the range limits that override the log's own.

    ``accuracy`` (the seed module's symmetric Bayes rule, hit = -miss = logit(a)) wins
    over the ``hit``/``miss`` probabilities when given. The default is OctoMap's 0.7/0.4: a
    hit counts about twice a miss, so the thin walls of a building survive the rays that
    graze them (with a symmetric 0.9 one grazing miss erases a wall cell's hit). The
    probabilities themselves are checked by :class:`~gridmap_cli.core.sensor_model.SensorModel`.

    Raises:
        ParameterError: a probability out of its interval (named by its option), a range
            limit that is not a number of metres, or limits out of order.
    """

    accuracy: float | None = None
    hit: float = 0.7
    miss: float = 0.4
    topic_accuracy: dict[str, float] = field(default_factory=dict)
    clamp: tuple[float, float] = (0.12, 0.97)
    min_range: float | None = None
    max_range: float | None = None
    clear_no_return: float | None = None

    def __post_init__(self) -> None:
        self._check_probabilities()
        check_number("the minimum range (--min-range)", self.min_range, high=LARGEST_METRES)
        check_number("the maximum range (--max-range)", self.max_range, high=LARGEST_METRES,
                     low_open=True)
        check_number("the no-return clearing distance (--clear-no-return)",
                     self.clear_no_return, high=LARGEST_METRES, low_open=True)
        if (self.min_range is not None and self.max_range is not None
                and self.min_range >= self.max_range):
            raise ParameterError(f"--min-range {self.min_range:g} must be below --max-range "
                                 f"{self.max_range:g}")

    def _check_probabilities(self) -> None:
        """The sensor model's own checks, one option at a time, so the message names it."""
        checks: list[tuple[str, Callable[[], object]]] = []
        if self.accuracy is None:
            checks += [("--hit", partial(SensorModel.from_probabilities, hit=self.hit)),
                       ("--miss", partial(SensorModel.from_probabilities, miss=self.miss))]
        else:
            checks.append(("--accuracy", partial(SensorModel.from_accuracy, self.accuracy)))
        checks.append(("--clamp", partial(SensorModel.from_probabilities,
                                          clamp_min=self.clamp[0], clamp_max=self.clamp[1])))
        checks += [(f"--scan-topic {topic}={accuracy!r}",
                    partial(SensorModel.from_accuracy, accuracy))
                   for topic, accuracy in self.topic_accuracy.items()]
        for option, check in checks:
            named_by(option, check)


@dataclass(frozen=True)
class Extents:
    """Map extents: fitted to the data (``size`` None) or fixed (size in cells + origin).

    Raises:
        ParameterError: a size without an origin or the reverse, or an origin far beyond any
            map.
    """

    size: tuple[int, int] | None = None
    origin: tuple[float, float] | None = None
    margin_cells: int = 5

    def __post_init__(self) -> None:
        if (self.size is None) != (self.origin is None):
            raise ParameterError("--size and --origin go together (a fixed map needs both)")
        if self.origin is not None:
            _check_point("the map origin (--origin)", *self.origin)
        if self.margin_cells < 0:
            raise ParameterError(f"the margin must be >= 0 cells, not {self.margin_cells}")


@dataclass(frozen=True)
class TimeWindow:
    """Scans to use by stamp: ``start_ns <= stamp < end_ns`` (None: no bound).

    Bounds are either absolute (ns since the epoch) or, with ``relative``, counted from the
    first scan of each log.

    Raises:
        ParameterError: the start is not before the end.
    """

    start_ns: int | None = None
    end_ns: int | None = None
    relative: bool = False

    def __post_init__(self) -> None:
        if self.start_ns is not None and self.end_ns is not None and self.start_ns >= self.end_ns:
            raise ParameterError(f"--start {self.start_ns / 1e9:g} must be before --end "
                                 f"{self.end_ns / 1e9:g}")

    @classmethod
    def from_seconds(cls, start_s: float | None = None, end_s: float | None = None,
                     relative: bool = True) -> TimeWindow:
        """The window from ``start_s`` to ``end_s`` seconds (after each log's first scan).

        Raises:
            ParameterError: a bound that is not a number of seconds in ``[0, 9e9]``, or a
                start not before the end.
        """
        check_number("--start", start_s, high=LARGEST_SECONDS)
        check_number("--end", end_s, high=LARGEST_SECONDS)
        return cls(
            start_ns=None if start_s is None else round(start_s * 1e9),
            end_ns=None if end_s is None else round(end_s * 1e9),
            relative=relative,
        )


@dataclass
class BuildStats:
    """What a build did, for the one-line summary and ``--json``, and where it is now.

    ``stage``, ``phase``, ``log_name``, ``log_number``, ``log_count`` and ``read`` say where
    a running build is, for a progress display; the summary does not include them.
    ``phase`` names the pass over the current log when there are several (pose
    correction's stages, then ``map``); '' otherwise.
    """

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
    scan_spans: dict[str, tuple[int, int]] = field(default_factory=dict)
    stage: str = "reading"
    phase: str = ""
    log_name: str = ""
    log_number: int = 0
    log_count: int = 0
    read: ReadProgress | None = None

    def skip(self, reason: str, count: int = 1) -> None:
        """Count ``count`` scans skipped for ``reason``."""
        if count:
            self.skipped[reason] = self.skipped.get(reason, 0) + count

    @property
    def scans_skipped(self) -> int:
        """All scans skipped, whatever the reason."""
        return sum(self.skipped.values())


ProgressCallback = Callable[[BuildStats], None]
