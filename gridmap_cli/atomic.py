"""Writing a *set* of output files safely: all of them, or none.

::

    with OutputSet(directory) as out:
        out.write_bytes("map.yaml", text.encode())
        tmp = out.stage("map.png")       # a temporary file beside map.png
        image.save(tmp, format="PNG")    # write it however you like
    # here map.yaml and map.png are in place

Every file goes to a temporary file in its destination folder (``.NAME.XXXX.tmp``). When
the ``with`` block ends without an exception, every temporary is fsync'ed, and only then
are they renamed over their targets with :func:`os.replace` (atomic per file on POSIX and
Windows), followed by an fsync of the folder. If the block raises anything, including
``KeyboardInterrupt``, the temporaries are removed and the existing files are untouched.

Limit: the renames are atomic one by one, not as a group. If the operating system fails
a rename after earlier ones succeeded (it practically cannot, once the temporaries sit in
the same folder as their targets), the files already renamed stay new; the error says
which. Folders are checked up front (exist, are folders, writable) with a clear
:class:`~gridmap_cli.errors.OutputError`.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
import threading
from collections.abc import Callable, Iterable, Iterator, Sequence
from pathlib import Path
from types import TracebackType

from gridmap_cli.errors import OutputError, excerpt


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def check_output_dir(directory: Path, *, missing_ok: bool = False) -> None:
    """Raise :class:`OutputError` unless ``directory`` exists, is a folder and is writable.

    With ``missing_ok``, a folder that does not exist yet passes when it can be made: the
    nearest existing folder above it is writable and no file stands in the way.
    """
    directory = Path(directory)
    try:
        exists = directory.exists()
    except OSError as err:  # e.g. a path too long for the file system
        raise OutputError(f"{excerpt(str(directory))}: cannot write: {err.strerror}") from err
    if missing_ok and not exists:
        existing = directory
        while not existing.exists() and existing != existing.parent:
            existing = existing.parent
        if not existing.is_dir():
            raise OutputError(f"{directory}: cannot make the output folder: {existing} "
                              "is a file")
        if not os.access(existing, os.W_OK | os.X_OK):
            raise OutputError(f"{directory}: cannot make the output folder: {existing} "
                              "is not writable")
        return
    if not exists:
        raise OutputError(f"{directory}: output folder does not exist")
    if not directory.is_dir():
        raise OutputError(f"{directory}: output folder is not a folder")
    if not os.access(directory, os.W_OK | os.X_OK):
        raise OutputError(f"{directory}: output folder is not writable")


@contextlib.contextmanager
def output_dir(directory: Path) -> Iterator[Path]:
    """Make ``directory`` and its missing parents (as ``mkdir -p``) for the ``with`` block.

    The folders made here are removed again when the block raises, so a failed write
    leaves nothing behind.

    Raises:
        OutputError: a folder cannot be made.
    """
    directory = Path(directory)
    made: list[Path] = []
    missing = directory
    while not missing.exists() and missing != missing.parent:
        made.append(missing)
        missing = missing.parent
    for folder in reversed(made):
        try:
            folder.mkdir()
        except FileExistsError:
            continue
        except OSError as err:
            _remove_folders(made)
            raise OutputError(f"{folder}: cannot make the output folder: "
                              f"{err.strerror or err}") from err
    try:
        yield directory
    except BaseException:
        _remove_folders(made)
        raise


def _remove_folders(folders: list[Path]) -> None:
    """Remove the empty folders of ``folders`` (deepest first), ignoring the rest."""
    for folder in folders:
        with contextlib.suppress(OSError):
            folder.rmdir()


class OutputSet:
    """A set of output files written all together or not at all (a context manager).

    Args:
        directory: folder that relative target names are resolved against (default: the
            current folder). Absolute targets may sit anywhere.
    """

    def __init__(self, directory: str | Path | None = None) -> None:
        self.directory = Path(directory) if directory is not None else Path()
        self._staged: list[tuple[Path, Path]] = []  # (temporary, target)
        self._checked: set[Path] = set()
        self._done = False

    @property
    def targets(self) -> list[Path]:
        """The target paths staged so far, in staging order."""
        return [target for _, target in self._staged]

    def _target(self, name: str | Path) -> Path:
        target = Path(name)
        if not target.is_absolute():
            target = self.directory / target
        return target

    def stage(self, name: str | Path) -> Path:
        """Reserve ``name`` and return the temporary path to write its content to.

        Raises:
            OutputError: the folder is missing or not writable, the target is a folder,
                or the temporary file cannot be created.
            ValueError: ``name`` was already staged, or the set is already finished.
        """
        if self._done:
            raise ValueError("this OutputSet is already committed or discarded")
        target = self._target(name)
        if any(target == t for _, t in self._staged):
            raise ValueError(f"{target} is staged twice")
        parent = target.parent
        if parent not in self._checked:
            check_output_dir(parent)
            self._checked.add(parent)
        try:
            is_folder = target.is_dir()
        except OSError as err:  # e.g. a name too long for the file system
            raise OutputError(f"{excerpt(str(target))}: cannot write: {err.strerror}") from err
        if is_folder:
            raise OutputError(f"{target}: is a folder, cannot write a file there")
        try:
            fd, tmp_name = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=parent)
        except OSError as err:
            raise OutputError(f"{target}: cannot create a temporary file: {err}") from err
        os.close(fd)
        tmp = Path(tmp_name)
        self._staged.append((tmp, target))
        try:
            mode = target.stat().st_mode & 0o7777 if target.exists() else 0o666 & ~_umask()
            os.chmod(tmp, mode)
        except OSError:
            pass  # permissions are a nicety; the content is what matters
        return tmp

    def write_bytes(self, name: str | Path, data: bytes) -> Path:
        """Stage ``name`` with ``data`` as content; return the final target path."""
        return self.write_chunks(name, (data,))

    def write_chunks(self, name: str | Path, chunks: Iterable[bytes]) -> Path:
        """Stage ``name`` with the concatenated ``chunks``; return the final target path.

        The chunks are written as they come, so a large file is never held whole.
        """
        tmp = self.stage(name)
        try:
            with open(tmp, "wb") as handle:
                for chunk in chunks:
                    handle.write(chunk)
        except OSError as err:
            raise OutputError(f"{self._target(name)}: cannot write: {err}") from err
        return self._target(name)

    def write_together(self, names: Sequence[str | Path],
                       chunks: Iterable[Sequence[bytes]]) -> list[Path]:
        """Stage several files written side by side from one stream; return their targets.

        Each item of ``chunks`` holds the next chunk of every file, in the order of
        ``names`` (``b""`` for a file with nothing new): files made from the same source
        block by block (the PGM and the PNG of one map) share each block.
        """
        return self.stage_together(names)(chunks)

    def stage_together(self, names: Sequence[str | Path],
                       ) -> Callable[[Iterable[Sequence[bytes]]], list[Path]]:
        """Stage ``names`` now; return the function that writes them as :meth:`write_together`.

        The files take their place in the set (and in :attr:`targets`) at once, in this
        order; their content may then be written on another thread while this one stages
        and writes the others. That function must have returned before the set is
        committed or discarded (the ``with`` block ends).
        """
        temporaries = [self.stage(name) for name in names]

        def write(chunks: Iterable[Sequence[bytes]]) -> list[Path]:
            current = 0  # the file being opened or written, for the message
            try:
                with contextlib.ExitStack() as stack:
                    handles = []
                    for index, tmp in enumerate(temporaries):
                        current = index
                        handles.append(stack.enter_context(open(tmp, "wb")))
                    for parts in chunks:
                        for index, (handle, part) in enumerate(zip(handles, parts,
                                                                   strict=True)):
                            if part:
                                current = index
                                handle.write(part)
            except OSError as err:
                raise OutputError(f"{self._target(names[current])}: cannot write: {err}"
                                  ) from err
            return [self._target(name) for name in names]

        return write

    def write_text(self, name: str | Path, text: str) -> Path:
        """Stage ``name`` with ``text`` (UTF-8, newline line ends); return the target path."""
        return self.write_bytes(name, text.encode("utf-8"))

    def commit(self) -> list[Path]:
        """Fsync every temporary, then rename them all over their targets.

        Returns:
            The target paths, in staging order.

        Raises:
            OutputError: a temporary could not be synced (nothing was replaced), or a rename
                failed (the message lists what was already replaced).
        """
        if self._done:
            raise ValueError("this OutputSet is already committed or discarded")
        try:
            for (_tmp, target), err in zip(self._staged, _fsync_all(
                    [tmp for tmp, _target in self._staged]), strict=True):
                if err is not None:
                    raise OutputError(f"{target}: cannot write: {err}") from err
            replaced: list[Path] = []
            for tmp, target in self._staged:
                try:
                    os.replace(tmp, target)
                except OSError as err:
                    done = ", ".join(str(p) for p in replaced) or "none"
                    raise OutputError(
                        f"{target}: cannot replace with the new file: {err} "
                        f"(already replaced: {done})"
                    ) from err
                replaced.append(target)
        except BaseException:
            self.discard()
            raise
        for parent in {target.parent for _, target in self._staged}:
            _fsync_dir(parent)
        self._done = True
        return self.targets

    def discard(self) -> None:
        """Remove every temporary still present; targets are left as they were."""
        for tmp, _ in self._staged:
            with contextlib.suppress(FileNotFoundError, OSError):
                tmp.unlink()
        self._done = True

    def __enter__(self) -> OutputSet:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if exc_type is None:
            if not self._done:
                self.commit()
        else:
            self.discard()


def _fsync_all(paths: Sequence[Path]) -> list[OSError | None]:
    """Fsync every file of ``paths``, each on a thread of its own; the error of each, if any.

    The file system writes them out together: the seven files of a map take 20-40 ms
    at once where one after the other took 45-70 ms (this machine's ext4). No file is
    created here: one removed meanwhile (Ctrl-C discarding the set) is an error.
    """
    errors: list[OSError | None] = [None] * len(paths)

    def sync(index: int) -> None:
        try:
            with open(paths[index], "rb+") as handle:
                os.fsync(handle.fileno())
        except OSError as err:
            errors[index] = err

    if len(paths) == 1:
        sync(0)
        return errors
    threads = [threading.Thread(target=sync, args=(index,), name="gridmap-fsync")
               for index in range(len(paths))]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    return errors


def _fsync_dir(directory: Path) -> None:
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass  # some platforms and file systems cannot sync a folder
    finally:
        os.close(fd)


def write_file_atomic(path: str | Path, data: bytes) -> Path:
    """Write one file atomically (temporary + fsync + rename); return its path."""
    with OutputSet() as out:
        target = out.write_bytes(path, data)
    return target
