"""Damaged text logs: every reader either reads them or raises one short InputError.

Hypothesis edits small valid CSV, JSON, JSON Lines and CARMEN logs (cuts, flipped and
inserted bytes, tokens that once escaped as tracebacks: huge numbers, deep nesting, long
digit strings). Whatever comes out must be scans whose values are within the documented
bounds (docs/formats.md), or an InputError of one line that names the file and quotes
little; ``--skip-bad`` never lets more through.
"""

from __future__ import annotations

import gzip
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gridmap_cli.core.records import Scan
from gridmap_cli.errors import InputError
from gridmap_cli.readers.base import ReadOptions, ReadPlan
from gridmap_cli.readers.registry import open_log
from gridmap_cli.readers.text_values import COORDINATE_LIMIT_M, STAMP_LIMIT_NS

CSV = "timestamp,x,y,theta,angle,distance\n" + "".join(
    f"{t}.25,{t},-1.5,0.1,{a / 10},{1 + a}\n" for t in range(3) for a in range(3)
)
JSON_RECORDS = [
    f'{{"timestamp": {t}.5, "pose": [{t}, 0.5, 0.1], "scan": [{{"inertial_angle": 0.1, '
    '"base_distance": 2.5}, {"inertial_angle": 0.2, "base_distance": null}]}'
    for t in range(3)
]
CSM = ('{"nrays": 2, "min_theta": -1, "max_theta": 1, "theta": [-1, 1], "readings": [1, null], '
       '"valid": [1, 0], "odometry": [1, 2, 0.5], "timestamp": [10, 5]}')
CARMEN = "".join(
    f"FLASER 3 1.0 2.0 {t}.5 {t} 0 0.1 0 0 0 {t}.25 host 0\nODOM {t} 0 0 0 0 0 {t}.1 h 0\n"
    for t in range(3)
) + "ROBOTLASER1 0 -1.5 0.5 0.1 30 0.01 0 2 1 2 0 3 4 1 2.9 4 1 0.1 0 0.5 0.5 0.3 9 b 0\n"

SAMPLES = {
    "run.csv": CSV,
    "run.json": "[" + ",\n".join(JSON_RECORDS) + "]\n",
    "run.jsonl": "\n".join([*JSON_RECORDS, CSM]) + "\n",
    "values.json": "\n".join([CSM, CSM.replace("[10, 5]", "[11, 5]")]) + "\n",
    "run.clf": CARMEN,
}
TOKENS = ["1.797e308", "-1e300", "1e19", "4611686019", "nan", "inf", "-0", "null", "1" * 5000,
          "[" * 3000, "{" * 3000, '"', ",", "\n", " ", "#", "x" * 300, "e", "\x00", "\u00e9"]

edit = st.one_of(
    st.tuples(st.just("cut"), st.floats(0, 1), st.just("")),
    st.tuples(st.just("flip"), st.floats(0, 1), st.characters(max_codepoint=0x7F)),
    st.tuples(st.just("insert"), st.floats(0, 1), st.sampled_from(TOKENS)),
    st.tuples(st.just("replace"), st.floats(0, 1), st.sampled_from(TOKENS)),
)


def apply(text: str, edits: list[tuple[str, float, str]]) -> str:
    for kind, where, token in edits:
        at = int(where * len(text))
        if kind == "cut":
            text = text[:at]
        elif kind == "flip":
            text = text[:at] + token + text[at + 1 :]
        elif kind == "insert":
            text = text[:at] + token + text[at:]
        else:  # replace the field (or word) around ``at``
            start = max(text.rfind(c, 0, at) for c in ", \n[:") + 1
            ends = [i for i in (text.find(c, at) for c in ", \n]}") if i >= 0]
            text = text[:start] + token + text[min(ends, default=len(text)) :]
    return text


def check(path: Path, skip_bad: bool, pose_source: str) -> None:
    options = ReadOptions(skip_bad=skip_bad)
    try:
        with open_log(path, options) as reader:
            for event in reader.events(ReadPlan(pose_source=pose_source)):
                assert -STAMP_LIMIT_NS <= event.stamp_ns <= STAMP_LIMIT_NS
                if not isinstance(event, Scan):
                    continue
                assert event.pose is not None
                assert abs(event.pose.x) <= COORDINATE_LIMIT_M
                assert abs(event.pose.y) <= COORDINATE_LIMIT_M
                assert math.isfinite(event.pose.yaw)
                assert np.all(np.isfinite(event.angles))
                finite = event.ranges[np.isfinite(event.ranges)]
                assert np.all(np.abs(finite) <= COORDINATE_LIMIT_M)
                assert len(event.angles) == len(event.ranges)
            reader.describe()
            progress = reader.progress()
            assert progress is not None and progress.unit == "bytes"
    except InputError as err:
        message = str(err)
        assert "\n" not in message
        assert message.startswith(str(path)), message
        assert len(message) <= len(str(path)) + 400, message


@settings(max_examples=300, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(
    name=st.sampled_from(sorted(SAMPLES)),
    edits=st.lists(edit, min_size=1, max_size=4),
    skip_bad=st.booleans(),
    pose_source=st.sampled_from(["auto", "odom"]),
)
def test_damaged_text_logs_never_escape(
    tmp_path: Path, name: str, edits: list[tuple[str, float, str]], skip_bad: bool,
    pose_source: str,
) -> None:
    path = tmp_path / name
    path.write_text(apply(SAMPLES[name], edits), encoding="utf-8", errors="surrogatepass")
    check(path, skip_bad, pose_source)


@settings(max_examples=60, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(cut=st.floats(0.05, 0.95), flip=st.integers(0, 255), at=st.floats(0, 1))
def test_damaged_gzip_carmen_never_escapes(
    tmp_path: Path, cut: float, flip: int, at: float
) -> None:
    data = bytearray(gzip.compress((CARMEN * 50).encode()))
    data[int(at * (len(data) - 1))] = flip
    path = tmp_path / "run.log.gz"
    path.write_bytes(bytes(data[: max(2, int(cut * len(data)))]))
    check(path, skip_bad=True, pose_source="auto")


@pytest.mark.parametrize("name", sorted(SAMPLES))
def test_the_undamaged_samples_read(tmp_path: Path, name: str) -> None:
    path = tmp_path / name
    path.write_text(SAMPLES[name])
    with open_log(path, ReadOptions()) as reader:
        scans = [e for e in reader.events() if isinstance(e, Scan)]
    assert len(scans) >= 2 and reader.read_stats.skipped_bad == 0
