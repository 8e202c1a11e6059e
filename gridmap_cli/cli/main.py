"""The ``gridmap`` command group and the one place where errors become exit codes.

Every subcommand is a thin layer: it parses options, calls the library, and prints. A
:class:`~gridmap_cli.errors.GridmapError` raised anywhere below becomes one line on
stderr and its exit status (1 bad data, 2 bad usage); anything else is a bug and keeps
its traceback. Heavy modules (numba, rosbags, mcap) are imported inside the commands,
so ``gridmap --help`` and ``gridmap query`` start fast.
"""

from __future__ import annotations

import atexit
import contextlib
import os
import sys
import threading
from typing import Any, NoReturn

import click

from gridmap_cli import __version__
from gridmap_cli.errors import GridmapError


class GridmapGroup(click.Group):
    """A click group that turns gridmap's own errors into a one-line message and exit code."""

    def invoke(self, ctx: click.Context) -> Any:
        """Run the subcommand; report errors and Ctrl-C as one line, without a traceback.

        :class:`GridmapError` (raised by the library) and click's own usage errors (a bad
        option value, a missing argument) both become ``gridmap: error: MESSAGE`` on
        stderr; usage errors add where to find help. Exit status: the error's own (1 bad
        data, 2 bad usage), 130 for Ctrl-C.
        """
        try:
            return super().invoke(ctx)
        except GridmapError as err:
            click.echo(f"gridmap: error: {_one_line(str(err))}", err=True)
            ctx.exit(err.exit_code)
        except click.UsageError as err:
            command = err.ctx.command_path if err.ctx is not None else ctx.command_path
            click.echo(
                f"gridmap: error: {_one_line(err.format_message())} "
                f"(see '{command} --help')",
                err=True,
            )
            ctx.exit(err.exit_code)
        except click.ClickException as err:
            click.echo(f"gridmap: error: {_one_line(err.format_message())}", err=True)
            ctx.exit(err.exit_code)
        except MemoryError:
            # The last resort: builds estimate their memory before they allocate.
            click.echo("gridmap: error: out of memory: the map or the log needs more memory "
                       "than this machine has available", err=True)
            ctx.exit(1)
        except KeyboardInterrupt:
            # Map and picture files are replaced only once complete, so none is half-written.
            from gridmap_cli.cli.interruption import interrupted_message

            click.echo(interrupted_message(ctx), err=True)
            ctx.exit(130)


def _one_line(message: str) -> str:
    """Join a message's lines, so every error is exactly one line on stderr."""
    return " ".join(part.strip() for part in message.splitlines() if part.strip())


@click.group(
    cls=GridmapGroup,
    context_settings={"help_option_names": ["-h", "--help"], "max_content_width": 100},
)
@click.version_option(__version__, prog_name="gridmap")
def cli() -> None:
    """Build ROS/Nav2 occupancy-grid maps offline from laser-scan logs.

    \b
    Examples:
      gridmap build sample_logs/building.csv -o /tmp/demo
      gridmap query 1.0 0.5 --map /tmp/demo.yaml
      gridmap render /tmp/demo.npy -o /tmp/demo_big.png --scale 4 --trajectory
      gridmap info sample_logs/building.mcap
    """


def _register() -> None:
    from gridmap_cli.cli.build import build
    from gridmap_cli.cli.diff import diff
    from gridmap_cli.cli.export import export
    from gridmap_cli.cli.info import info
    from gridmap_cli.cli.merge import merge
    from gridmap_cli.cli.query import query
    from gridmap_cli.cli.render import render

    for command in (build, query, render, info, merge, diff, export):
        cli.add_command(command)


_register()


def main() -> None:
    """Run the command line as the ``gridmap`` script and ``python -m gridmap_cli`` do.

    When the command has finished, the process ends at once (:func:`exit_now`) instead of
    tearing the interpreter down: with numba's LLVM loaded that tear-down is 0.1-0.4 s of
    a build of a small log, after its last output. A command that fails with a bug (not a
    :class:`GridmapError`) keeps its traceback and the ordinary exit.
    """
    try:
        cli.main(prog_name="gridmap")
    except SystemExit as done:
        exit_now(done.code)
    exit_now(0)  # pragma: no cover - click's standalone mode always raises SystemExit


def exit_now(code: object) -> NoReturn:
    """End the process with ``sys.exit``'s status for ``code``, skipping the tear-down.

    What a normal exit does that matters is done first: ``atexit`` handlers run (temporary
    files, helper processes, shared files) and stdout/stderr are flushed; a failed flush
    of stdout (a closed pipe) gives status 120, as Python's own exit does. Skipped: freeing
    memory and modules, which the operating system does anyway, and so the finalizers of
    objects still alive (a file left open would not be flushed: every file gridmap writes
    is closed, or renamed into place, before its command returns). The ordinary exit
    is taken while another thread still runs (the interpreter waits for it) and under a
    profiler or tracer (``python -m cProfile``, a debugger: they report at the end).
    """
    if code is None:
        status = 0
    elif isinstance(code, int):
        status = code
    else:  # sys.exit("message"): the message on stderr, status 1
        print(code, file=sys.stderr)
        status = 1
    if sys.getprofile() is not None or sys.gettrace() is not None or any(
            t.is_alive() and not t.daemon for t in threading.enumerate()
            if t is not threading.main_thread()):
        sys.exit(status)
    atexit._run_exitfuncs()
    try:
        sys.stdout.flush()
    except (OSError, ValueError):
        status = status or 120
    with contextlib.suppress(OSError, ValueError):
        sys.stderr.flush()
    os._exit(status)
