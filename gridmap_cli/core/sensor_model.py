"""The inverse sensor model: how much one beam changes the cells it touches.

Cells store log-odds ``L = log(p / (1 - p))``, starting at the 0.5 prior (``L = 0``). A hit
adds :attr:`SensorModel.hit`, a miss adds :attr:`SensorModel.miss` (negative), and the
result is clamped to ``[clamp_min, clamp_max]`` after every update, as OctoMap does, so a
cell never locks at certainty: after any number of hits, one miss still moves it.

The defaults are OctoMap's (hit 0.7, miss 0.4, clamp 0.12 / 0.97). The seed
module's rule, Bayes' rule with one "sensor accuracy" ``a`` (odds multiplied by
``a / (1 - a)`` per hit, divided by it per miss), is :meth:`SensorModel.from_accuracy`.

Beams with no return (``+inf``, or any reading at or beyond the sensor's ``range_max``)
never give a hit. By default they add nothing, as slam_toolbox, GMapping, Hector and
cartographer_ros do; with ``clear_no_return = d`` they clear the cells along the first
``min(d, range_max)`` metres of the beam (REP 117; slam_toolbox PR #871, Nav2
``inf_is_valid``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TypeGuard

from gridmap_cli.errors import ParameterError

__all__ = ["SensorModel", "logit", "probability"]


def logit(p: float) -> float:
    """Return the log-odds ``log(p / (1 - p))`` of a probability in ``(0, 1)``."""
    return math.log(p / (1.0 - p))


def probability(log_odds: float) -> float:
    """Return the probability ``1 / (1 + exp(-L))`` of a log-odds value."""
    return 1.0 / (1.0 + math.exp(-log_odds))


def _is_real(value: object) -> TypeGuard[int | float]:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _check_probability(name: str, p: object, low: float, high: float, why: str) -> float:
    if not _is_real(p) or not (low < float(p) < high):
        raise ParameterError(
            f"{name} must be a probability in the open interval ({low:g}, {high:g}), "
            f"got {p!r} ({why})"
        )
    return float(p)


_OCTOMAP_HIT = 0.7
_OCTOMAP_MISS = 0.4
_OCTOMAP_MIN = 0.12
_OCTOMAP_MAX = 0.97


@dataclass(frozen=True, slots=True)
class SensorModel:
    """Log-odds increments for hits and misses, their clamp, and the no-return policy.

    Attributes:
        hit: log-odds added to the cell holding a beam's endpoint (> 0).
        miss: log-odds added to each cell a beam passes through (< 0).
        clamp_min: lowest log-odds a cell may hold (< 0); default ``logit(0.12)``.
        clamp_max: highest log-odds a cell may hold (> 0); default ``logit(0.97)``.
        clear_no_return: metres of free space to clear along a beam with no return
            (``+inf`` or ``>= range_max``); the cleared length is
            ``min(clear_no_return, range_max)`` and such a beam never gives a hit.
            ``None`` (default): no-return beams add nothing.
    """

    hit: float = logit(_OCTOMAP_HIT)
    miss: float = logit(_OCTOMAP_MISS)
    clamp_min: float = logit(_OCTOMAP_MIN)
    clamp_max: float = logit(_OCTOMAP_MAX)
    clear_no_return: float | None = None

    def __post_init__(self) -> None:
        """Refuse increments and clamps that cannot work."""
        for name, value, sign in (
            ("hit", self.hit, 1),
            ("miss", self.miss, -1),
            ("clamp_min", self.clamp_min, -1),
            ("clamp_max", self.clamp_max, 1),
        ):
            if not _is_real(value) or not math.isfinite(value) or value * sign <= 0:
                word = "positive" if sign > 0 else "negative"
                raise ParameterError(
                    f"sensor model {name} must be a finite {word} log-odds value, got {value!r}"
                )
        d = self.clear_no_return
        if d is not None and (not _is_real(d) or not math.isfinite(d) or d <= 0):
            raise ParameterError(
                f"clear_no_return must be a positive finite distance in metres (or None to "
                f"leave no-return beams out), got {d!r}"
            )

    @classmethod
    def from_probabilities(
        cls,
        hit: float = _OCTOMAP_HIT,
        miss: float = _OCTOMAP_MISS,
        clamp_min: float = _OCTOMAP_MIN,
        clamp_max: float = _OCTOMAP_MAX,
        clear_no_return: float | None = None,
    ) -> SensorModel:
        """Build a model from OctoMap-style probabilities.

        Args:
            hit: probability a hit gives an unknown cell, in ``(0.5, 1)``.
            miss: probability a miss gives an unknown cell, in ``(0, 0.5)``.
            clamp_min: lowest probability a cell may hold, in ``(0, 0.5)``.
            clamp_max: highest probability a cell may hold, in ``(0.5, 1)``.
            clear_no_return: see the class attribute.

        Returns:
            The model with ``logit`` of each probability.

        Raises:
            ParameterError: a probability outside its interval.
        """
        return cls(
            hit=logit(_check_probability("hit probability", hit, 0.5, 1.0, "a hit must raise")),
            miss=logit(_check_probability("miss probability", miss, 0.0, 0.5, "a miss must lower")),
            clamp_min=logit(
                _check_probability("clamp_min", clamp_min, 0.0, 0.5, "below the 0.5 prior")
            ),
            clamp_max=logit(
                _check_probability("clamp_max", clamp_max, 0.5, 1.0, "above the 0.5 prior")
            ),
            clear_no_return=clear_no_return,
        )

    @classmethod
    def from_accuracy(
        cls,
        accuracy: float,
        *,
        clamp_min: float = _OCTOMAP_MIN,
        clamp_max: float = _OCTOMAP_MAX,
        clear_no_return: float | None = None,
    ) -> SensorModel:
        """Build the seed module's model: Bayes' rule with one sensor accuracy ``a``.

        ``P(detected | occupied) = a`` and ``P(detected | free) = 1 - a``, so a hit
        multiplies the cell's odds by ``a / (1 - a)`` and a miss divides them by it: in
        log-odds, ``hit = logit(a)`` and ``miss = -logit(a)``.

        Args:
            accuracy: the sensor accuracy ``a``, in the open interval ``(0.5, 1)``.
            clamp_min: lowest probability a cell may hold, in ``(0, 0.5)``.
            clamp_max: highest probability a cell may hold, in ``(0.5, 1)``.
            clear_no_return: see the class attribute.

        Returns:
            The model.

        Raises:
            ParameterError: ``accuracy`` outside ``(0.5, 1)`` (0.5 is no better than chance
                and never converges; 1 would mean infinite log-odds), or a bad clamp.
        """
        a = _check_probability(
            "sensor accuracy",
            accuracy,
            0.5,
            1.0,
            "0.5 is no better than chance and below it the sensor would be inverted; "
            "1 would mean infinite certainty",
        )
        inc = logit(a)
        return cls(
            hit=inc,
            miss=-inc,
            clamp_min=logit(
                _check_probability("clamp_min", clamp_min, 0.0, 0.5, "below the 0.5 prior")
            ),
            clamp_max=logit(
                _check_probability("clamp_max", clamp_max, 0.5, 1.0, "above the 0.5 prior")
            ),
            clear_no_return=clear_no_return,
        )

    @property
    def p_hit(self) -> float:
        """Probability a single hit gives an unknown cell (before clamping)."""
        return probability(self.hit)

    @property
    def p_miss(self) -> float:
        """Probability a single miss gives an unknown cell (before clamping)."""
        return probability(self.miss)

    @property
    def p_min(self) -> float:
        """Lowest probability a cell may hold."""
        return probability(self.clamp_min)

    @property
    def p_max(self) -> float:
        """Highest probability a cell may hold."""
        return probability(self.clamp_max)
