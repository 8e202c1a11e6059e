"""The ``gridmap`` script (and ``python -m gridmap_cli``): a build's helper first, then click.

A build of a large log ray-casts in a helper process whose start (interpreter, numpy,
numba, the cached kernel: 0.7 s of CPU on the other core) is the longest chain of the
build's start. So before click and the commands are imported (0.1 s) and the options
parsed (0.3 s more: numpy), ``gridmap build`` starts that helper
(:func:`~gridmap_cli.mapping.kernel_process.start_early`, stdlib only); the build takes it
once its options are parsed. Every other command goes straight to
:func:`gridmap_cli.cli.main.main`, importing nothing more.
"""

from __future__ import annotations

import sys


def main() -> None:
    """Run the command line; for ``gridmap build``, start its ray-casting helper first."""
    if sys.argv[1:2] == ["build"]:
        from gridmap_cli.mapping.kernel_process import start_early

        start_early(sys.argv[2:])
    from gridmap_cli.cli.main import main as run_command_line

    run_command_line()
