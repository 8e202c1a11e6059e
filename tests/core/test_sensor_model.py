"""SensorModel: increments, clamps and validation."""

from __future__ import annotations

import dataclasses
import math

import pytest

from gridmap_cli.core.sensor_model import SensorModel, logit, probability
from gridmap_cli.errors import GridmapError, ParameterError


def test_defaults_are_octomap():
    m = SensorModel()
    assert m.p_hit == pytest.approx(0.7)
    assert m.p_miss == pytest.approx(0.4)
    assert m.p_min == pytest.approx(0.12)
    assert m.p_max == pytest.approx(0.97)
    assert m.hit == pytest.approx(math.log(0.7 / 0.3))
    assert m.clear_no_return is None


def test_from_accuracy_is_the_seed_bayes_rule():
    # odds x a/(1-a) per hit, / a/(1-a) per miss: 0.9 -> x9 -> log-odds +/- ln 9
    m = SensorModel.from_accuracy(0.9)
    assert m.hit == pytest.approx(math.log(9.0))
    assert m.miss == pytest.approx(-math.log(9.0))
    assert m.p_min == pytest.approx(0.12) and m.p_max == pytest.approx(0.97)
    m = SensorModel.from_accuracy(0.75, clamp_min=0.01, clamp_max=0.99, clear_no_return=4.0)
    assert m.hit == pytest.approx(math.log(3.0))
    assert m.clamp_max == pytest.approx(math.log(99.0))
    assert m.clear_no_return == 4.0


@pytest.mark.parametrize("bad", [0.5, 1.0, 0.3, 0.0, 1.2, -0.9, math.nan, math.inf, True, "0.9"])
def test_from_accuracy_refuses_outside_open_interval(bad):
    with pytest.raises(ParameterError, match=r"\(0\.5, 1\)"):
        SensorModel.from_accuracy(bad)


def test_parameter_error_is_usage_error():
    with pytest.raises(ValueError) as info:
        SensorModel.from_accuracy(1.2)
    assert isinstance(info.value, GridmapError)
    assert info.value.exit_code == 2
    assert "1.2" in str(info.value)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"hit": 0.0},
        {"hit": -1.0},
        {"hit": math.inf},
        {"miss": 0.0},
        {"miss": 0.4},
        {"miss": math.nan},
        {"clamp_min": 0.0},
        {"clamp_min": 1.0},
        {"clamp_min": -math.inf},
        {"clamp_max": 0.0},
        {"clamp_max": -2.0},
        {"clamp_max": math.inf},
        {"clear_no_return": 0.0},
        {"clear_no_return": -1.0},
        {"clear_no_return": math.inf},
        {"clear_no_return": math.nan},
    ],
)
def test_validation(kwargs):
    with pytest.raises(ParameterError):
        SensorModel(**kwargs)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"hit": 0.5},
        {"hit": 1.0},
        {"miss": 0.5},
        {"miss": 0.0},
        {"clamp_min": 0.5},
        {"clamp_max": 0.5},
        {"clamp_max": 1.0},
    ],
)
def test_from_probabilities_validation(kwargs):
    with pytest.raises(ParameterError):
        SensorModel.from_probabilities(**kwargs)


def test_from_probabilities_cartographer():
    m = SensorModel.from_probabilities(0.55, 0.49, 0.1, 0.9)
    assert m.p_hit == pytest.approx(0.55) and m.p_miss == pytest.approx(0.49)
    assert m.clamp_min == pytest.approx(-math.log(9.0))


def test_frozen_and_clear_distance():
    m = SensorModel(clear_no_return=5.0)
    assert m.clear_no_return == 5.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        m.hit = 2.0  # type: ignore[misc]


def test_logit_probability_inverse():
    for p in (0.01, 0.12, 0.5, 0.9, 0.97):
        assert probability(logit(p)) == pytest.approx(p)
