"""Every example in the ``--help`` of query, render and info runs as written.

The examples read the map ``gridmap build sample_logs/building.csv -o /tmp/demo`` writes;
here that map is built in a temporary folder, which stands in for ``/tmp/demo``.
"""

from __future__ import annotations

import os
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from .helpers import ROOT, ok, run


def help_examples(command: str) -> list[str]:
    text = ok(run(command, "--help")).stdout
    lines = text.split("Examples:", 1)[1].splitlines()
    examples = []
    for line in lines[1:]:
        if not line.startswith("  ") or not line.strip():
            break
        examples.append(line.strip())
    return examples


@pytest.fixture(scope="module")
def demo(tmp_path_factory: pytest.TempPathFactory) -> Path:
    prefix = tmp_path_factory.mktemp("help") / "demo"
    ok(run("build", ROOT / "sample_logs" / "building.csv", "-o", prefix, "-q"))
    return prefix


@pytest.mark.parametrize("command", ["query", "render", "info"])
def test_every_help_example_runs(command: str, demo: Path) -> None:
    examples = help_examples(command)
    assert len(examples) >= 2
    gridmap = f"{shlex.quote(sys.executable)} -m gridmap_cli"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    for example in examples:
        assert example.startswith("gridmap ") or " | gridmap " in example, example
        line = example.replace("/tmp/demo", str(demo)).replace("gridmap ", f"{gridmap} ")
        proc = subprocess.run(line, shell=True, cwd=ROOT, env=env, capture_output=True,
                              text=True, timeout=300)
        assert proc.returncode == 0, (example, proc.stderr)
        assert proc.stdout, example
        assert "error" not in proc.stderr, (example, proc.stderr)
