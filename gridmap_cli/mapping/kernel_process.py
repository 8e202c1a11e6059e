"""Ray casting in a helper process: the kernel runs on the other core and shares no GIL.

A build in a fresh process would otherwise import numba and load the compiled kernel
(0.3-0.5 s) before the first scan, and its decoding thread would share one GIL with the
ray-casting thread. :class:`KernelProcess` starts ``python`` on this module instead: the
helper loads the kernel while the caller opens the log, receives the (empty) grid, inserts
batches of scans into it and finally hands it back. The caller never imports numba. The
``gridmap`` script starts a build's helper even before click parses the options
(:func:`start_early`).

Requests and replies are pickles over the helper's stdin and stdout: a private pipe
between two copies of this package, never data read from a file. The helper exits when its
stdin closes, so it cannot outlive the caller. Errors the grid raises on purpose (a
:class:`~gridmap_cli.errors.GridmapError`) come back as the same class and message; any
other failure in the helper is a bug and comes back as a :class:`RuntimeError` with the
helper's traceback.
"""

from __future__ import annotations

import atexit
import contextlib
import json
import os
import pickle
import subprocess
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

from gridmap_cli import errors
from gridmap_cli.errors import GridmapError, ParameterError

if TYPE_CHECKING:
    from gridmap_cli.core.grid import OccupancyGrid
    from gridmap_cli.core.kernel_types import InsertStats

__all__ = ["HELPER_MIN_BYTES", "KernelProcess", "can_start", "choose_kernel", "discard_early",
           "start_early", "start_helper", "take_early"]

#: Logs of at least this many bytes in all are ray-cast by a helper process (``"auto"``):
#: its start-up (0.4-0.5 s on the other core) then hides behind decoding.
HELPER_MIN_BYTES = 1 << 20

# The helper imports what the caller imported: its sys.path is the caller's (numba,
# numpy found where the caller found them), and this package is the caller's own copy,
# wherever that was found (an installed package, a source tree).
_BOOT = """\
import importlib.util, json, sys
sys.path[:] = json.loads(sys.argv[3])
spec = importlib.util.spec_from_file_location(
    "gridmap_cli", sys.argv[1], submodule_search_locations=[sys.argv[2]])
module = importlib.util.module_from_spec(spec)
sys.modules["gridmap_cli"] = module
spec.loader.exec_module(module)
from gridmap_cli.mapping.kernel_process import serve_stdio
serve_stdio()
"""

# Import finders that ``site`` may install (from .pth files) and the helper does without:
# Python's own, setuptools' distutils shim, and an editable install of this package (the
# helper loads its package from the file). Any other (an editable install of numba, say)
# may be needed to import what the caller imports, and keeps ``site`` in the helper.
_KNOWN_FINDERS = ("_frozen_importlib", "_frozen_importlib_external", "_distutils_hack")

_PACKAGE_DIR = Path(__file__).resolve().parents[1]  # gridmap_cli/, not mapping/


def can_start() -> bool:
    """Whether this interpreter can start a helper (not in a frozen or embedded app)."""
    return bool(sys.executable) and not getattr(sys, "frozen", False)


def choose_kernel(kernel: str, logs: Sequence[str | Path]) -> str:
    """Resolve ``build_map(kernel=...)`` to ``"thread"`` or ``"process"``.

    ``"auto"`` takes ``GRIDMAP_KERNEL`` when set; else the helper when this process has
    not loaded the kernel (nothing to gain otherwise), may run on two CPUs or more, and
    the logs hold at least :data:`HELPER_MIN_BYTES`.

    Raises:
        ParameterError: neither ``auto``, ``thread`` nor ``process``.
    """
    if kernel == "auto":
        kernel = os.environ.get("GRIDMAP_KERNEL", "").strip() or "auto"
    if kernel not in ("auto", "thread", "process"):
        raise ParameterError(
            f"the kernel must be 'auto', 'thread' or 'process' (argument or GRIDMAP_KERNEL), "
            f"got {kernel!r}"
        )
    if kernel != "auto":
        return kernel
    if "gridmap_cli.core.raycast" in sys.modules or not can_start() or usable_cpus() < 2:
        return "thread"
    return "process" if _total_bytes(logs) >= HELPER_MIN_BYTES else "thread"


def usable_cpus() -> int:
    """CPUs this process may run on (a helper gains nothing on one)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def _total_bytes(logs: Sequence[str | Path]) -> int:
    """Sizes of the log files (a directory counts its files); unreadable ones count 0."""
    total = 0
    for log in logs:
        path = Path(log)
        try:
            files = path.iterdir() if path.is_dir() else [path]
            total += sum(f.stat().st_size for f in files if f.is_file())
        except OSError:
            continue
    return total


def start_helper() -> KernelProcess | None:
    """A new helper process, or None when none can be started (ray casting stays here).

    ``gridmap build`` calls this once it has chosen the helper (:func:`choose_kernel`),
    before importing the build machinery, so the helper loads its kernel while the
    build's own imports run; it hands the helper to ``build_map(kernel=...)``.
    """
    try:
        return KernelProcess()
    except OSError:
        return None


#: Options of ``gridmap build`` after which no early helper is started: help, and a build
#: in parts (its parts choose their own kernels).
_NO_EARLY_HELPER = frozenset({"-h", "--help", "--workers", "--scheduler", "--keep-evidence"})
_early: list[KernelProcess] = []  # the helper start_early started, until taken or discarded


def start_early(args: Sequence[str]) -> None:
    """Start the helper for ``gridmap build ARGS`` before click is even imported.

    The helper's chain (interpreter, numpy, numba, the cached kernel: 0.7 s of CPU) is
    the longest of a build's start, so it begins first, before the command line is
    parsed (click, the commands, numpy: 0.4 s of the build's process). The command line
    is only guessed at here: the arguments naming existing files or folders count as the
    logs, except the output prefix (another option's value that names a file counts too:
    at worst a helper is started that the build does not take), and :func:`choose_kernel`
    decides on them. The build takes it with :func:`take_early` once it has parsed its
    options and chosen the helper for its logs; :func:`discard_early` kills one it did not
    take, and so does the end of the process (a usage error, ``--help``), so no helper
    outlives the command.
    """
    if _early or any(arg.partition("=")[0] in _NO_EARLY_HELPER for arg in args):
        return
    logs = [arg for before, arg in zip(["", *args], args, strict=False)
            if before not in ("-o", "--output") and not arg.startswith("-")
            and os.path.exists(arg)]
    try:
        wanted = bool(logs) and choose_kernel("auto", logs) == "process"
    except ParameterError:  # a bad GRIDMAP_KERNEL: the build itself reports it
        return
    helper = start_helper() if wanted else None
    if helper is not None:
        _early.append(helper)
        atexit.register(discard_early)


def take_early() -> KernelProcess | None:
    """The helper :func:`start_early` started (the caller now owns it), or None."""
    return _early.pop() if _early else None


def discard_early() -> None:
    """Kill the helper :func:`start_early` started, if no build took it."""
    while _early:
        _early.pop().kill()


def _site_flag() -> list[str]:
    """``["-S"]`` when the helper can skip ``site`` (0.01-0.04 s of its start), else ``[]``.

    The helper's ``sys.path`` is the caller's, so ``site``'s work is done but for import
    finders its .pth files install; only those the helper does without are allowed.
    """
    for finder in sys.meta_path:
        module = getattr(finder, "__module__", "") or ""
        if module not in _KNOWN_FINDERS and not module.startswith("__editable___gridmap_cli"):
            return []
    return ["-S"]


class KernelProcess:
    """The client side: one helper process, driven from one thread at a time.

    Call :meth:`start` with the grid, then :meth:`insert_scans` (the arguments of
    :meth:`OccupancyGrid.insert_scans <gridmap_cli.core.grid.OccupancyGrid.insert_scans>`)
    for each batch, :meth:`grid` for the result, and :meth:`close` at the end. Each call
    waits for the helper's reply, so callers run them on a worker thread.

    Raises:
        OSError: the helper cannot be started (the caller then ray-casts in-process).
    """

    def __init__(self) -> None:
        # Its own session: Ctrl-C at the terminal interrupts the caller only, which ends
        # the helper (an interrupted helper would print a traceback of the import it was
        # in); without ``site`` (``-S``) when the caller's path says everything.
        self._child = subprocess.Popen(
            [sys.executable, *_site_flag(), "-c", _BOOT, str(_PACKAGE_DIR / "__init__.py"),
             str(_PACKAGE_DIR), json.dumps([os.path.abspath(p) for p in sys.path])],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            start_new_session=True,
        )  # fmt: skip
        assert self._child.stdin is not None and self._child.stdout is not None
        self._requests: IO[bytes] = self._child.stdin
        self._replies: IO[bytes] = self._child.stdout

    def start(self, grid: OccupancyGrid | Callable[[], OccupancyGrid]) -> None:
        """Hand the helper the grid to insert into (waits until its kernel is loaded).

        ``grid`` may be a picklable function that makes the grid in the helper instead.
        """
        self._call("grid", grid)

    def insert_scans(self, *args: Any, **kwargs: Any) -> InsertStats:
        """``grid.insert_scans(*args, **kwargs)`` in the helper; returns its InsertStats."""
        return self._call("insert", args, kwargs)

    def grid(self) -> OccupancyGrid:
        """The helper's grid with everything inserted, handed over (call it last).

        The helper keeps no reference to it; its log-odds array arrives through a shared
        file where the helper could allocate one (no copy through the pipe).
        """
        return self._call("grid?")

    def close(self) -> None:
        """End the helper (it exits when its stdin closes; killed if it does not).

        Closing twice is harmless: the owner of a helper it handed to a build may close it
        again after the build.
        """
        for stream in (self._requests, self._replies):
            with contextlib.suppress(OSError):  # a helper that died leaves a broken pipe
                stream.close()
        try:
            self._child.wait(timeout=5)
        except subprocess.TimeoutExpired:
            self._child.kill()
            self._child.wait()
        from gridmap_cli.mapping.shared_storage import remove_leftovers

        remove_leftovers(self._child.pid)

    def kill(self) -> None:
        """End a helper that is not wanted at once, without waiting for its kernel."""
        with contextlib.suppress(OSError):
            self._child.kill()
        self.close()

    def _call(self, request: str, *args: Any) -> Any:
        try:
            pickle.dump((request, *args), self._requests, protocol=pickle.HIGHEST_PROTOCOL)
            self._requests.flush()
            status, value = pickle.load(self._replies)
        except (OSError, EOFError, pickle.UnpicklingError) as err:
            code = self._child.poll()
            raise GridmapError(
                "the ray-casting helper process ended unexpectedly"
                + (f" (exit status {code})" if code is not None else "")
                + f": {err or type(err).__name__}"
            ) from err
        if status == "ok":
            return value
        if status == "error":
            name, message = value
            cls = getattr(errors, name, GridmapError)
            if not (isinstance(cls, type) and issubclass(cls, GridmapError)):
                cls = GridmapError
            raise cls(message)
        raise RuntimeError(f"the ray-casting helper process failed:\n{value}")


def serve(requests: IO[bytes], replies: IO[bytes]) -> None:
    """The helper's loop: answer requests until ``requests`` ends.

    Grids the helper holds keep their log-odds in shared files
    (:mod:`~gridmap_cli.mapping.shared_storage`), so the reply to ``grid?`` carries a file
    name, not the array; the scan stamps are dropped first (no more scans come).
    """
    from gridmap_cli.core import grid as grid_module
    from gridmap_cli.core import raycast
    from gridmap_cli.mapping.shared_storage import SharedFileStorage

    storage = SharedFileStorage()
    grid_module.use_storage(storage)
    raycast.warm_up()  # load the compiled kernel while the caller opens its log
    try:
        _answer(requests, replies)
    finally:
        storage.close()


def _answer(requests: IO[bytes], replies: IO[bytes]) -> None:
    grid: Any = None
    while True:
        try:
            request, *args = pickle.load(requests)
        except EOFError:
            return
        try:
            if request == "grid":  # a grid, or a function that makes one here
                grid = args[0]() if callable(args[0]) else args[0]
                reply: tuple[str, Any] = ("ok", None)
            elif request == "insert":
                reply = ("ok", grid.insert_scans(*args[0], **args[1]))
            elif request == "grid?":  # handed over: the helper keeps no copy
                if hasattr(grid, "release_scratch"):
                    grid.release_scratch()
                reply, grid = ("ok", grid), None
            else:
                raise ValueError(f"unknown request {request!r}")
        except GridmapError as err:
            reply = ("error", (type(err).__name__, str(err)))
        except Exception:
            import traceback

            reply = ("crash", traceback.format_exc())
        pickle.dump(reply, replies, protocol=pickle.HIGHEST_PROTOCOL)
        replies.flush()


def serve_stdio() -> None:
    """Entry point of the helper: requests on stdin, replies on (the original) stdout.

    Anything else written to stdout (a stray print, a library's notice) goes to stderr, so
    it cannot corrupt the replies.
    """
    replies = os.fdopen(os.dup(1), "wb")
    os.dup2(2, 1)
    sys.stdout = sys.stderr
    try:
        serve(sys.stdin.buffer, replies)
    except (KeyboardInterrupt, BrokenPipeError):
        # Ctrl-C reaches the whole process group; the caller reports it, not the helper.
        os._exit(1)
    # Every reply is flushed and nothing else is held: skip the interpreter's tear-down
    # (0.1-0.2 s with LLVM loaded), which the caller would otherwise wait for.
    sys.stderr.flush()
    os._exit(0)
