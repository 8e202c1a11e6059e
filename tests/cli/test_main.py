"""The command group: help, version, ``python -m``, start-up imports, the error boundary."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import click
import pytest
from click.testing import Result

from gridmap_cli import __version__
from gridmap_cli.cli import main as main_module
from gridmap_cli.errors import InputError, OutputError, ParameterError

from .helpers import SAMPLES, fails, map_files, ok, run

COMMANDS = ["build", "query", "render", "info", "merge", "diff"]


@pytest.mark.parametrize("command", [[], *([c] for c in COMMANDS)])
@pytest.mark.parametrize("flag", ["--help", "-h"])
def test_help_has_examples(command: list[str], flag: str) -> None:
    result = ok(run(*command, flag))
    assert result.stdout.startswith(f"Usage: gridmap {' '.join(command)}".rstrip())
    assert "Examples:" in result.stdout
    examples = result.stdout.split("Examples:", 1)[1]
    # each example is a command line of this very command
    assert f"gridmap {command[0] if command else ''}".rstrip() in examples
    assert result.stderr == ""


def test_group_help_lists_every_command() -> None:
    text = ok(run("--help")).stdout
    for command in COMMANDS:
        assert f"  {command} " in text


def test_version() -> None:
    result = ok(run("--version"))
    assert result.stdout == f"gridmap, version {__version__}\n"


def test_unknown_command() -> None:
    fails(run("frobnicate"), 2, "No such command 'frobnicate'", "gridmap --help")


def test_python_m_gridmap_cli() -> None:
    proc = subprocess.run([sys.executable, "-m", "gridmap_cli", "--help"],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith("Usage: gridmap ")
    assert "Examples:" in proc.stdout
    proc = subprocess.run([sys.executable, "-m", "gridmap_cli", "query", "1"],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert proc.stderr.startswith("gridmap: error: ") and len(proc.stderr.splitlines()) == 1


def test_console_script_exit_codes(tmp_path: Path, csv_map: Path) -> None:
    """The installed ``gridmap`` script: 0, 1 (bad data), 2 (bad usage), streams apart."""
    script = Path(sys.executable).with_name("gridmap")
    if not script.exists():
        pytest.skip("the gridmap console script is not installed beside this python")
    proc = subprocess.run([script, "query", "0.01", "1.01", "--json", "--map",
                           map_files(csv_map)[".yaml"]], capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 0 and proc.stderr == ""
    assert json.loads(proc.stdout)["state"] == "free"
    proc = subprocess.run([script, "query", "0", "0", "--map", tmp_path / "no.yaml"],
                          capture_output=True, text=True, timeout=60)
    assert (proc.returncode, proc.stdout) == (1, "")
    assert proc.stderr == f"gridmap: error: {tmp_path / 'no.yaml'}: map YAML does not exist\n"
    proc = subprocess.run([script, "build", "x.csv", "-r", "0"], capture_output=True,
                          text=True, timeout=60)
    assert (proc.returncode, proc.stdout) == (2, "")
    assert "Traceback" not in proc.stderr and len(proc.stderr.splitlines()) == 1


STARTUP_CHECK = """
import sys
import gridmap_cli.cli.main
heavy = [m for m in ("numba", "rosbags", "mcap", "mcap_ros2", "numpy") if m in sys.modules]
print(",".join(heavy))
"""


def test_startup_imports_no_heavy_modules() -> None:
    """``gridmap --help`` must not pay for numba, rosbags or mcap (nor numpy)."""
    proc = subprocess.run([sys.executable, "-c", STARTUP_CHECK], capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == ""


QUERY_CHECK = """
import sys
from click.testing import CliRunner
from gridmap_cli.cli.main import cli
result = CliRunner().invoke(cli, ["query", "0.01", "1.01", "--map", sys.argv[1]])
assert result.exit_code == 0, result.output
heavy = [m for m in ("numba", "rosbags", "mcap", "mcap_ros2") if m in sys.modules]
print(",".join(heavy))
"""


def test_query_does_not_import_the_kernel_or_log_readers(csv_map: Path) -> None:
    proc = subprocess.run([sys.executable, "-c", QUERY_CHECK, str(map_files(csv_map)[".yaml"])],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == ""


# -- the error boundary ----------------------------------------------------------------


def _command_raising(error: BaseException) -> click.Command:
    @click.command(name="boom")
    def boom() -> None:
        raise error

    return boom


@pytest.mark.parametrize(
    ("error", "code"),
    [
        (InputError("log.csv: line 3: bad\nsecond line"), 1),
        (OutputError("out: not writable"), 1),
        (ParameterError("resolution must be > 0"), 2),
        (click.UsageError("bad usage"), 2),
        (click.ClickException("click trouble"), 1),
        (KeyboardInterrupt(), 130),
    ],
)
def test_error_boundary(monkeypatch: pytest.MonkeyPatch, error: BaseException,
                        code: int) -> None:
    group = main_module.cli
    monkeypatch.setitem(group.commands, "boom", _command_raising(error))
    result = run("boom")
    assert result.exit_code == code
    assert isinstance(result.exception, SystemExit)
    assert result.stdout == ""
    assert len(result.stderr.splitlines()) == 1  # multi-line messages are joined
    assert result.stderr.startswith("gridmap: ")


def test_a_bug_keeps_its_traceback(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(main_module.cli.commands, "boom", _command_raising(ZeroDivisionError()))
    result = run("boom")
    assert isinstance(result.exception, ZeroDivisionError)


def _interrupted_build(monkeypatch: pytest.MonkeyPatch, prefix: Path) -> Result:
    """``gridmap build -o PREFIX`` interrupted while it reads the log (Ctrl-C)."""
    from gridmap_cli.mapping import pipeline

    def interrupted(*args: object, **kwargs: object) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(pipeline, "build_map", interrupted)
    monkeypatch.setenv("GRIDMAP_KERNEL", "thread")  # no helper process to start
    return run("build", SAMPLES / "building.csv", "-o", prefix)


def test_ctrl_c_on_a_new_prefix_says_nothing_was_written(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    result = _interrupted_build(monkeypatch, tmp_path / "new" / "map")
    assert result.exit_code == 130
    assert result.stderr == "gridmap: interrupted; nothing was written\n"
    assert list(tmp_path.iterdir()) == []


def test_ctrl_c_over_an_earlier_map_says_its_files_were_kept(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    (tmp_path / "map.yaml").write_text("the previous map\n")
    result = _interrupted_build(monkeypatch, tmp_path / "map")
    assert result.exit_code == 130
    assert result.stderr == "gridmap: interrupted; the existing output files were not replaced\n"
    assert (tmp_path / "map.yaml").read_text() == "the previous map\n"


def test_ctrl_c_in_a_command_that_writes_no_map(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(main_module.cli.commands, "boom", _command_raising(KeyboardInterrupt()))
    assert run("boom").stderr == "gridmap: interrupted; nothing was written\n"
