"""``PREFIX.loops.csv`` read line by line: good files, and files that are not one."""

from __future__ import annotations

from pathlib import Path

import pytest

from gridmap_cli.errors import InputError
from gridmap_cli.loop_closures import HEADER, LoopLine, format_loops_csv, read_loops_csv
from gridmap_cli.text_lines import MAX_LINE_CHARS

LOOPS = [LoopLine(1, 2, 0.5, (0.25, -1.0), (0.5, 3.0)),
         LoopLine(10, 20, 0.75, (1.5, 2.5), (-0.125, 4.0))]


def test_written_and_read_back_with_either_line_end(tmp_path: Path) -> None:
    for name, end in (("unix.csv", "\n"), ("dos.csv", "\r\n")):
        path = tmp_path / name
        path.write_bytes(format_loops_csv(LOOPS).replace("\n", end).encode())
        assert read_loops_csv(path) == LOOPS


def test_a_device_without_line_ends_is_refused_at_its_first_line() -> None:
    zero = Path("/dev/zero")
    if not zero.exists():
        pytest.skip("no /dev/zero")
    with pytest.raises(InputError, match=r"^/dev/zero: line 1: longer than 1,048,576 characters"):
        read_loops_csv(zero)  # before, read_text() read it until memory ran out


def test_a_line_longer_than_the_limit_names_its_number(tmp_path: Path) -> None:
    path = tmp_path / "long.csv"
    good = "1,2,0.5,0,0,1,1"
    path.write_text(f"{HEADER}\n{good}\n{good}{' ' * MAX_LINE_CHARS}\n")
    with pytest.raises(InputError, match=r"long.csv: line 3: longer than 1,048,576"):
        read_loops_csv(path)
    path.write_text(f"{HEADER}\n{good}{' ' * (MAX_LINE_CHARS - len(good))}\n")  # at the limit
    assert read_loops_csv(path) == [LoopLine(1, 2, 0.5, (0.0, 0.0), (1.0, 1.0))]


def test_an_empty_file_or_another_header_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "empty.csv"
    path.write_text("")
    with pytest.raises(InputError, match="line 1: expected the header"):
        read_loops_csv(path)
    path.write_text("stamp,x,y\n1,2,3\n")
    with pytest.raises(InputError, match="line 1: expected the header"):
        read_loops_csv(path)
