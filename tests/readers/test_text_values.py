"""Tests of the shared text-log values (gridmap_cli.readers.text_values): parsing and bounds."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from gridmap_cli.errors import InputError, RecordError
from gridmap_cli.readers.text_values import (
    COORDINATE_LIMIT_M,
    STAMP_LIMIT_NS,
    check_reading,
    check_reading_array,
    check_stamp_ns,
    parse_coordinate,
    parse_count,
    parse_finite,
    parse_number,
    parse_stamp_ns,
)


def test_bounds_are_the_documented_ones() -> None:
    assert COORDINATE_LIMIT_M == 10_000_000.0  # 10,000 km (docs/formats.md)
    assert STAMP_LIMIT_NS == 4_611_686_018_427_387_904  # 2^62 ns
    # any difference of two stamps within the bound fits a signed 64-bit integer
    assert np.iinfo(np.int64).max + 1 >= 2 * STAMP_LIMIT_NS
    # every ROS 1 time (uint32 seconds, uint32 nanoseconds) is inside
    assert STAMP_LIMIT_NS > (2**32 - 1) * 10**9 + 999_999_999


def test_record_error_is_an_input_error_located_once() -> None:
    err = RecordError("column 'x': expected a number, got 'a'")
    located = err.at("run.csv: line 3")
    assert isinstance(located, InputError) and isinstance(located, ValueError)
    assert str(located) == "run.csv: line 3: column 'x': expected a number, got 'a'"
    assert str(err) == "column 'x': expected a number, got 'a'"  # the original is unchanged


@pytest.mark.parametrize("text", ["1.5", "-0", "1e7", "-1e7", "  2.5 ", "nan", "inf"])
def test_parse_number_takes_what_float_takes(text: str) -> None:
    value = parse_number(text, "x")
    expected = float(text)
    assert value == expected or (math.isnan(value) and math.isnan(expected))


def test_parse_number_refuses_with_the_column() -> None:
    with pytest.raises(RecordError, match=r"^column 'x': expected a number, got 'abc'$"):
        parse_number("abc", "column 'x'")


@pytest.mark.parametrize("text", ["nan", "inf", "-Infinity"])
def test_parse_finite_refuses_non_finite(text: str) -> None:
    with pytest.raises(RecordError, match="expected a finite number"):
        parse_finite(text, "theta")


@pytest.mark.parametrize(("text", "value"), [("0", 0), ("361", 361)])
def test_parse_count(text: str, value: int) -> None:
    assert parse_count(text, "n") == value


@pytest.mark.parametrize(("text", "why"), [("-1", "count >= 0"), ("1.5", "expected a count")])
def test_parse_count_refuses(text: str, why: str) -> None:
    with pytest.raises(RecordError, match=why):
        parse_count(text, "n")


@given(st.floats(-COORDINATE_LIMIT_M, COORDINATE_LIMIT_M))
def test_coordinates_within_the_bound_pass_exactly(value: float) -> None:
    assert parse_coordinate(repr(value), "x") == value


@given(
    st.one_of(
        st.floats(min_value=COORDINATE_LIMIT_M, exclude_min=True, allow_infinity=False),
        st.floats(max_value=-COORDINATE_LIMIT_M, exclude_max=True, allow_infinity=False),
    )
)
def test_coordinates_beyond_the_bound_are_refused(value: float) -> None:
    with pytest.raises(RecordError, match=r"^x: .* m is beyond the 1e\+07 m gridmap accepts$"):
        parse_coordinate(repr(value), "x")


@pytest.mark.parametrize("text", ["nan", "inf", "-inf"])
def test_coordinates_must_be_finite(text: str) -> None:
    with pytest.raises(RecordError, match=f"^x: expected a finite number, got '{text}'$"):
        parse_coordinate(text, "x")


def test_readings_no_return_values_pass() -> None:
    for value in (math.inf, -math.inf, 0.0, -5.0, COORDINATE_LIMIT_M):
        assert check_reading(value, "distance") == value
    assert math.isnan(check_reading(math.nan, "distance"))


def test_readings_bound_applies_in_metres() -> None:
    # 2e9 mm = 2000 km: within the bound; the same number in metres is not
    assert check_reading(2e9, "distance", 1000.0) == 2e9
    with pytest.raises(RecordError, match=r"a reading of 2e\+09 m is beyond"):
        check_reading(2e9, "distance")
    with pytest.raises(RecordError, match=r"a reading of 1\.797e\+308 m is beyond"):
        check_reading(1.797e308, "distance")


@given(
    st.lists(st.one_of(st.floats(-COORDINATE_LIMIT_M, COORDINATE_LIMIT_M),
                       st.sampled_from([math.inf, -math.inf, math.nan])), max_size=20),
    st.integers(0, 20),
    st.floats(min_value=COORDINATE_LIMIT_M * 1.000001, max_value=1e308),
    st.booleans(),
)
def test_reading_arrays_name_the_first_bad_reading(
    good: list[float], at: int, bad: float, insert: bool
) -> None:
    check_reading_array(np.array(good, dtype=np.float64), "reading")  # all good: no error
    if not insert:
        return
    at = min(at, len(good))
    values = [*good[:at], bad, *good[at:]]
    with pytest.raises(RecordError, match=f"^reading {at + 1}: "):
        check_reading_array(np.array(values, dtype=np.float64), "reading")


@given(st.integers(-STAMP_LIMIT_NS, STAMP_LIMIT_NS))
def test_stamps_within_the_bound_pass(ns: int) -> None:
    assert check_stamp_ns(ns, "timestamp") == ns


@pytest.mark.parametrize(
    ("ns", "shown"),
    [(STAMP_LIMIT_NS + 1, "4.61169e+09 s"), (-(10**28), "-1e+19 s"), (10**5000, "about 1e4991 s"),
     (-(10**5000), "about -1e4991 s")],
    ids=["just-beyond", "-1e19-s", "5000-digits", "-5000-digits"],
)
def test_stamps_beyond_the_bound_are_refused_briefly(ns: int, shown: str) -> None:
    with pytest.raises(RecordError) as caught:
        check_stamp_ns(ns, "timestamp")
    message = str(caught.value)
    assert message == (
        f"timestamp: {shown} is out of range; gridmap takes times within "
        "+-4611686018 s (2^62 ns)"
    )


def test_parse_stamp() -> None:
    assert parse_stamp_ns("4611686018.427387904", "t") == STAMP_LIMIT_NS
    assert parse_stamp_ns("-1.5", "t") == -1_500_000_000
    with pytest.raises(RecordError, match="out of range"):
        parse_stamp_ns("4611686018.427387905", "t")
    with pytest.raises(RecordError, match="out of range"):
        parse_stamp_ns("1e19", "t")
    with pytest.raises(RecordError, match="expected a decimal number of seconds, got 'x'"):
        parse_stamp_ns("x", "t")
