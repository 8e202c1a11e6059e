"""The one way messages shorten what they quote (gridmap_cli.errors.excerpt / quoted)."""

from __future__ import annotations

from hypothesis import given
from hypothesis import strategies as st

from gridmap_cli.errors import EXCERPT_CHARS, excerpt, quoted


@given(st.text(max_size=2000))
def test_excerpt_is_one_short_line_with_the_start_and_the_end(text: str) -> None:
    short = excerpt(text)
    assert "\n" not in short and "\r" not in short
    assert len(short) <= EXCERPT_CHARS
    one_line = " ".join(text.split())
    if len(text) <= EXCERPT_CHARS and "\n" not in text and "\r" not in text:
        assert short == text  # short texts are quoted as they are
    elif len(one_line) <= EXCERPT_CHARS:
        assert short == one_line
    else:
        head, tail = short.split("...", 1)[0], short.rsplit("...", 1)[1]
        assert one_line.startswith(head) and one_line.endswith(tail)
        assert len(head) + 3 + len(tail) == EXCERPT_CHARS


def test_excerpt_of_a_long_field_keeps_both_ends() -> None:
    short = excerpt("a" + "9" * 300_000 + "z")
    assert len(short) == EXCERPT_CHARS
    # 77 characters kept: 52 from the start, 25 from the end
    assert short == "a" + "9" * 51 + "..." + "9" * 24 + "z"


def test_excerpt_joins_lines() -> None:
    assert excerpt("no definition\n  for  std_msgs/Header") == "no definition for std_msgs/Header"


def test_quoted_is_the_excerpt_of_the_repr() -> None:
    assert quoted("a") == "'a'"
    assert quoted(3.5) == "3.5"
    long = quoted("9" * 300_000)
    assert len(long) == EXCERPT_CHARS
    assert long.startswith("'999") and long.endswith("999'")
    # 17 kept: 12 from the start (the quote and 11 x), 5 from the end (4 x and the quote)
    assert quoted("x" * 100, 20) == "'" + "x" * 11 + "..." + "x" * 4 + "'"
