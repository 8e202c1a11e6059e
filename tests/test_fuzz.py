"""The fuzzer's brief run (issue 7, section 8), and tests that the fuzzer itself can fail.

``GRIDMAP_FUZZ_CASES`` (default 60) and ``GRIDMAP_FUZZ_SEED`` (default 0) choose the
cases, ``GRIDMAP_FUZZ_JOBS`` (1 or 2, default 2) how many run at once. A failure lists
every broken case with the command that reruns it; ``python -m tests.fuzz`` runs long.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from tests.fuzz.cases import Case, make_case
from tests.fuzz.contract import Outcome, check, snapshot
from tests.fuzz.corpus import Corpus, copy_map, prepare_corpus
from tests.fuzz.runner import Limits, report, run_cases

CASES = int(os.environ.get("GRIDMAP_FUZZ_CASES", "60"))
SEED = int(os.environ.get("GRIDMAP_FUZZ_SEED", "0"))
JOBS = int(os.environ.get("GRIDMAP_FUZZ_JOBS", "2"))

TRACEBACK = b"""Traceback (most recent call last):
  File "/src/gridmap_cli/readers/json_log.py", line 40, in _line_values
    return json.loads(line)
  File "/usr/lib/python3.11/json/decoder.py", line 353, in raw_decode
    obj, end = self.scan_once(s, idx)
RecursionError: maximum recursion depth exceeded while decoding a JSON array
"""


@pytest.fixture(scope="module")
def corpus(tmp_path_factory: pytest.TempPathFactory) -> Corpus:
    return prepare_corpus(tmp_path_factory.mktemp("fuzz-corpus"))


def _case(*argv: str, writes: str | None = None) -> Case:
    return Case(seed=0, index=0, label="test", argv=list(argv), writes=writes)


def _outcome(returncode: int, stderr: bytes, before: dict[str, str] | None = None,
             after: dict[str, str] | None = None, stdout: bytes = b"") -> Outcome:
    before = {"out/map.yaml": "a"} if before is None else before
    return Outcome(returncode, stdout, stderr, 0.1, before, before if after is None else after)


def test_a_case_is_rebuilt_from_its_seed_and_index(corpus: Corpus, tmp_path: Path) -> None:
    for index in range(12):
        first = make_case(SEED, index, corpus, tmp_path / f"a{index}")
        again = make_case(SEED, index, corpus, tmp_path / f"b{index}")
        assert (first.argv, first.label) == (again.argv, again.label)
        assert snapshot(tmp_path / f"a{index}") == snapshot(tmp_path / f"b{index}")
        # the previous outputs are in place before the command runs
        assert (tmp_path / f"a{index}" / "out" / "map.yaml").is_file()


def test_a_clean_failure_passes(tmp_path: Path) -> None:
    stderr = b"gridmap: warning: odd\ngridmap: error: in/x.csv: line 3: expected a number\n"
    assert check(_case("build", "in/x.csv"), _outcome(1, stderr), tmp_path) == []


def test_a_traceback_is_named_by_its_last_frame(tmp_path: Path) -> None:
    problems = check(_case("info", "in/x.jsonl"), _outcome(1, TRACEBACK), tmp_path)
    assert [p.cause for p in problems] == [
        "traceback: RecursionError at json/decoder.py:raw_decode "
        "(from gridmap_cli/readers/json_log.py:_line_values) [info]"
    ]


def test_stray_lines_extra_errors_and_odd_exits_are_breaches(tmp_path: Path) -> None:
    case = _case("build", "in/x.bag")
    leaked = b"/np/core.py:3: RuntimeWarning: invalid value encountered in cast\n  x = y\n" \
             b"gridmap: error: in/x.bag: bad\n"
    causes = [p.cause for p in check(case, _outcome(1, leaked), tmp_path)]
    assert causes == [
        "stray stderr line: RuntimeWarning: invalid value encountered in cast (core.py) [build]"
    ]
    two = b"gridmap: error: one\ngridmap: error: two\n"
    assert [p.cause for p in check(case, _outcome(2, two), tmp_path)] == [
        "exit 2 without one last error line [build]"]
    assert [p.cause for p in check(case, _outcome(-9, b""), tmp_path)] == [
        "killed by signal 9 [build]"]
    assert [p.cause for p in check(case, _outcome(None, b""), tmp_path)] == [  # type: ignore[arg-type]
        "hang: no exit within the timeout [build]"]


def test_an_error_line_may_quote_arguments_but_not_unbounded_input(tmp_path: Path) -> None:
    name = "in/" + "x" * 500
    quoted = f"gridmap: error: {name}: cannot read it\n".encode()
    assert check(_case("info", name), _outcome(1, quoted), tmp_path) == []
    echoed = b"gridmap: error: <stdin>: line 1: got '" + b"9" * 5000 + b"'\n"
    problems = check(_case("query"), _outcome(1, echoed), tmp_path)
    assert [p.cause for p in problems] == ["error line over 400 characters [query]"]
    assert problems[0].detail.startswith("5039 characters: ")


def test_a_failure_must_leave_every_file_as_it_was(tmp_path: Path) -> None:
    after = {"out/map.yaml": "b", "out/.map.yaml.k3j.tmp": "c"}
    problems = check(_case("build", "in/x.csv", writes="out/map"),
                     _outcome(1, b"gridmap: error: bad\n", after=after), tmp_path)
    assert sorted(p.cause for p in problems) == [
        "changed file after a failure [build]", "temporary file after a failure [build]"]


def test_a_success_may_write_only_its_outputs(corpus: Corpus, tmp_path: Path) -> None:
    (tmp_path / "out").mkdir()
    copy_map(corpus, tmp_path / "out")
    case = _case("build", "in/x.csv", writes="out/map")
    before = {"in/x.csv": "a"}
    after = {**before, **snapshot(tmp_path), "out/PWNED": "d"}
    problems = check(case, _outcome(0, b"gridmap: out/map.*: done\n", before, after), tmp_path)
    assert [p.cause for p in problems] == ["new file after a success [build]"]
    assert check(case, _outcome(0, b"", before, {**before, **snapshot(tmp_path)}),
                 tmp_path) == []


def test_a_success_with_outputs_that_disagree_is_a_breach(corpus: Corpus,
                                                          tmp_path: Path) -> None:
    (tmp_path / "out").mkdir()
    copy_map(corpus, tmp_path / "out")
    Image.new("L", (3, 2)).save(tmp_path / "out" / "map.png")  # not the .npy's size
    grid = np.load(tmp_path / "out" / "map.npy")
    case = _case("build", "in/x.csv", writes="out/map")
    problems = check(case, _outcome(0, b"", {}, snapshot(tmp_path)), tmp_path)
    assert [p.cause for p in problems] == ["exit 0 with invalid output [build]: ValueError"]
    assert f"{grid.shape[1]}x{grid.shape[0]}" in problems[0].detail
    shutil.rmtree(tmp_path / "out")


def test_json_output_must_be_strict_json(tmp_path: Path) -> None:
    case = _case("info", "in/map.yaml", "--json")
    problems = check(case, _outcome(0, b"", stdout=b'{"area": NaN}\n'), tmp_path)
    assert [p.cause for p in problems] == ["exit 0 with invalid output [info]: ValueError"]


def test_brief_fuzz_run(corpus: Corpus, tmp_path: Path) -> None:
    """The contract holds for every case of the brief run (issue 7, section 8)."""
    results = run_cases(SEED, range(CASES), corpus, tmp_path, jobs=JOBS)
    assert len(results) == CASES
    assert not any(result.problems for result in results), report(results, Limits())
