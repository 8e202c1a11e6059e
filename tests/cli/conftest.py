"""Fixtures of the command-line tests: one map built once from the CSV sample."""

from __future__ import annotations

from pathlib import Path

import pytest

from .helpers import SAMPLES, ok, run


@pytest.fixture(scope="session")
def csv_map(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """PREFIX of a map built from building.csv at 0.05 m (read-only: copy before changing)."""
    prefix = tmp_path_factory.mktemp("csv_map") / "building"
    ok(run("build", SAMPLES / "building.csv", "-o", prefix, "-q"))
    return prefix
