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
