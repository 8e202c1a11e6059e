"""Shared fixtures: where the bundled samples and the shared real recordings are."""

from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SAMPLE_LOGS = ROOT / "sample_logs"
REAL_LOGS = ROOT.parent / "shared" / "real_logs"


@pytest.fixture
def sample_logs() -> Path:
    """The bundled sample logs folder."""
    return SAMPLE_LOGS


@pytest.fixture
def real_logs() -> Path:
    """The shared real recordings; skips the test when they are absent (a user's clone)."""
    if not REAL_LOGS.is_dir():
        pytest.skip("../shared/real_logs is absent")
    return REAL_LOGS


@pytest.fixture(autouse=True)
def raw_decoding_checked(monkeypatch: pytest.MonkeyPatch):
    """Every message a ROS 1 raw converter decodes in any test, checked against rosbags'.

    Each is also deserialised by rosbags and converted as the library path does; a test
    fails when any record differs in any field (see :mod:`tests.raw_records`).
    """
    from gridmap_cli.readers.rosbag_log import RosbagsContainer
    from tests.raw_records import RawCheck

    check = RawCheck(RosbagsContainer._raw_converter)
    monkeypatch.setattr(RosbagsContainer, "_raw_converter", staticmethod(check))
    yield check
    assert not check.problems, "raw ROS 1 decoding differs from rosbags':\n" + "\n".join(
        check.problems[:20])
