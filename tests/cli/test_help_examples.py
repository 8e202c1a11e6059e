"""Every example in every ``--help`` runs as written.

The examples are the lines starting with ``gridmap`` (or ``printf ... | gridmap``) below
an ``Examples:`` line of the group's and of every registered command's help, so commands
added later are covered too. They run in a folder that holds what examples may name:

* ``sample_logs/``: the bundled samples;
* ``floor.*``: a map built from ``sample_logs/building.bag`` (``floor.yaml``,
  ``floor.npy``, ``floor.trajectory.csv``, ...);
* ``/tmp/demo.*``: a map built from ``sample_logs/building.csv``, as the README's first
  command makes it (``/tmp/`` stands for a temporary folder).

An example that needs something the samples cannot give says so at its end,
``  # needs: WHAT``, and is not run (prefer examples that run).
"""

from __future__ import annotations

import shlex
import subprocess
from pathlib import Path

import click
import pytest
from click.testing import CliRunner

from gridmap_cli.cli.main import cli

from .helpers import SAMPLES, ok, run

NEEDS = "# needs:"

KNOWN_BROKEN: dict[str, str] = {}
"""Examples that fail today, each with why; strict: one that runs must leave this list."""


def _help(command: click.Command, name: str) -> str:
    # the contexts as ``gridmap NAME --help`` makes them (click keeps the help option made
    # for the first context it sees, so they must carry the group's settings)
    parent = click.Context(cli, info_name="gridmap", **cli.context_settings)
    if not name:
        return cli.get_help(parent)
    ctx = click.Context(command, info_name=name, parent=parent, **command.context_settings)
    return command.get_help(ctx)


def help_examples() -> list[tuple[str, str]]:
    """``(command, example line)`` for every example of every help text."""
    found = []
    commands: list[tuple[str, click.Command]] = [("", cli), *sorted(cli.commands.items())]
    for name, command in commands:
        lines = _help(command, name).splitlines()
        starts = [i for i, line in enumerate(lines) if line.strip() == "Examples:"]
        assert starts, f"gridmap {name} --help has no Examples"
        for line in lines[starts[0] + 1:]:
            text = line.strip()
            if not text:
                break
            found.append((name or "gridmap", text))
    return found


EXAMPLES = help_examples()
CASES = [
    pytest.param(command, example, id=example, marks=[pytest.mark.xfail(
        strict=True, reason=KNOWN_BROKEN[example])] if example in KNOWN_BROKEN else [])
    for command, example in EXAMPLES
]


@pytest.fixture(scope="module")
def workspace(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A folder with the samples, ``floor.*`` and ``demo.*`` (for ``/tmp/demo``)."""
    folder = tmp_path_factory.mktemp("examples")
    (folder / "sample_logs").symlink_to(SAMPLES, target_is_directory=True)
    ok(run("build", SAMPLES / "building.bag", "-o", folder / "floor", "-q"))
    ok(run("build", SAMPLES / "building.csv", "-o", folder / "demo", "-q"))
    return folder


def as_run(example: str, folder: Path) -> tuple[list[str], str | None]:
    """The ``gridmap`` arguments of an example and the text piped into it (if any)."""
    text = example.replace("/tmp/", f"{folder}/")
    feed = None
    if " | gridmap " in text:
        producer, text = text.split(" | ", 1)
        feed = subprocess.run(producer, shell=True, capture_output=True, text=True,
                              check=True, cwd=folder).stdout
    words = shlex.split(text, comments=True)
    assert words[0] == "gridmap", example
    return words[1:], feed


@pytest.mark.parametrize(("command", "example"), CASES)
def test_help_example_runs(workspace: Path, monkeypatch: pytest.MonkeyPatch, command: str,
                           example: str) -> None:
    if NEEDS in example:
        reason = example.split(NEEDS, 1)[1].strip()
        assert reason, f"{example!r}: say what it needs"
        pytest.skip(f"needs {reason}")
    assert example.startswith(("gridmap ", "printf ")), example
    # an example may run another command first (diff's build the maps it compares): the
    # examples run in their help's order, in one workspace
    args, feed = as_run(example, workspace)
    monkeypatch.chdir(workspace)
    result = CliRunner().invoke(cli, args, input=feed, prog_name="gridmap")
    assert result.exception is None or (
        isinstance(result.exception, SystemExit) and result.exit_code == 0
    ), (example, result.output, result.exception)
    assert result.exit_code == 0, (example, result.output)


def test_every_command_has_examples() -> None:
    assert {command for command, _example in EXAMPLES} == {"gridmap", *cli.commands}
