"""Whether the memory a map needs can be had, asked before the grid is allocated.

A build's peak is the grid while ray casting runs (float32 log-odds and uint16 scan stamps)
or the export (the log-odds, int8 percentages and the files written in row blocks). A map
that grows as the build goes costs the same: the grid grows within a reservation whose
pages are used only once written, and moves its cells to a larger one without holding
both (:mod:`gridmap_cli.core.grid`). Measured with the process tree's PSS
(``benchmarks/README.md``, "Memory of a large map"): 1.58 times the log-odds array with
fixed extents, and 1.66 (helper) to 1.79 (one process) on a 160 M-cell map that grows,
both with the process's own 150-250 MiB of code and libraries. What can be had is the smaller
of the memory the system has available (``MemAvailable`` plus free swap, Linux) and what
the address-space limit (``RLIMIT_AS``, ``ulimit -v``) leaves; where neither can be read,
nothing is refused here, and running out is still reported in one line.
"""

from __future__ import annotations

import resource
from pathlib import Path

from gridmap_cli.errors import ParameterError

BUILD_BYTES_PER_CELL = 7
"""Peak memory of a build per map cell: 1.62 x 4 bytes of log-odds, rounded up."""


def _meminfo_kib(*keys: str) -> int | None:
    """The sum of ``/proc/meminfo`` entries in KiB (None where the file cannot be read)."""
    try:
        lines = Path("/proc/meminfo").read_text().splitlines()
    except OSError:
        return None
    values = {}
    for line in lines:
        name, _, rest = line.partition(":")
        if name in keys and rest.split():
            values[name] = int(rest.split()[0])
    return sum(values.values()) if len(values) == len(keys) else None


def _address_space_left() -> int | None:
    """Bytes the address-space limit still allows this process (None: no limit)."""
    soft, _hard = resource.getrlimit(resource.RLIMIT_AS)
    if soft == resource.RLIM_INFINITY:
        return None
    try:
        status = Path("/proc/self/status").read_text()
    except OSError:
        return soft
    for line in status.splitlines():
        if line.startswith("VmSize:"):
            return max(0, soft - int(line.split()[1]) * 1024)
    return soft


def available_bytes() -> int | None:
    """Memory a build could still have, in bytes (None when it cannot be told)."""
    limits = [_address_space_left()]
    kib = _meminfo_kib("MemAvailable", "SwapFree")
    if kib is not None:
        limits.append(kib * 1024)
    known = [limit for limit in limits if limit is not None]
    return min(known) if known else None


def check_map_memory(width: int, height: int, resolution: float) -> None:
    """Refuse a map of ``width`` x ``height`` cells whose build cannot have its memory.

    Raises:
        ParameterError: the estimate exceeds what is available; the message gives both.
    """
    need = width * height * BUILD_BYTES_PER_CELL
    have = available_bytes()
    if have is not None and need > have:
        raise ParameterError(
            f"a map of {width} x {height} cells ({width * resolution:g} x "
            f"{height * resolution:g} m at {resolution:g} m) needs about {need / 2**30:.1f} GiB "
            f"of memory to build, and {have / 2**30:.1f} GiB are available; use a coarser "
            "--resolution or a smaller --size"
        )


def growth_budget() -> int:
    """Most cells a fitted map may grow to: the grid's default cap, or less memory allows."""
    from gridmap_cli.core.grid import DEFAULT_MAX_CELLS

    have = available_bytes()
    if have is None:
        return DEFAULT_MAX_CELLS
    return max(1, min(DEFAULT_MAX_CELLS, have // BUILD_BYTES_PER_CELL))


MADV_DONTNEED = 4
"""Linux's ``madvise`` advice: drop the pages of a range from this process's page tables."""


def release_library_pages(name: str) -> int:
    """Unmap the pages of shared library ``name`` this process holds read-only and clean.

    A parallel build's process loads numba's kernels before it forks its workers (they
    inherit them), which touches 60-70 MiB of LLVM's code (``libllvmlite``); the workers
    run the compiled kernels and never touch LLVM again, nor does the build's process. The
    pages stay in the page cache (and in every other process that maps them), and come
    back on a page fault if used again: only mappings that cannot be written and hold no
    page of their own (``Anonymous: 0``: nothing relocated or copied on write) are
    dropped, so their content is the file's. Linux only; elsewhere, or when
    ``/proc/self/smaps`` cannot be read, nothing is done.

    Returns:
        the bytes of resident pages released (0 when nothing was done).
    """
    try:
        lines = Path("/proc/self/smaps").read_text().splitlines()
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        madvise = libc.madvise
    except (OSError, AttributeError):
        return 0
    madvise.argtypes = [ctypes.c_void_p, ctypes.c_size_t, ctypes.c_int]
    released = 0
    for start, end, resident in _clean_mappings(lines, name):
        if resident and madvise(start, end - start, MADV_DONTNEED) == 0:
            released += resident
    return released


def _clean_mappings(lines: list[str], name: str) -> list[tuple[int, int, int]]:
    """``(start, end, resident bytes)`` of the read-only, unmodified mappings of ``name``.

    ``lines`` are those of ``/proc/self/smaps``: a header line a mapping (``start-end
    perms offset device inode path``), then its ``Key: value kB`` lines.
    """
    found: list[tuple[int, int, int]] = []
    mapping: dict[str, int] | None = None

    def close() -> None:
        if mapping is not None and mapping.get("Anonymous", 1) == 0:
            found.append((mapping["start"], mapping["end"], mapping.get("Rss", 0) * 1024))

    for line in lines:
        fields = line.split(maxsplit=5)
        if fields and not fields[0].endswith(":"):  # a mapping's header
            close()
            mapping = None
            path = fields[5].strip() if len(fields) > 5 else ""
            if "w" not in fields[1] and Path(path).name.startswith(name):
                start, end = (int(v, 16) for v in fields[0].split("-"))
                mapping = {"start": start, "end": end}
        elif mapping is not None and len(fields) >= 2 and fields[1].isdigit():
            mapping[fields[0].rstrip(":")] = int(fields[1])
    close()
    return found


def release_free_heap() -> None:
    """Give the allocator's free memory back to the system (glibc's ``malloc_trim(0)``).

    A part frees its grid (tens of MiB) when it returns its evidence, but the C
    allocator keeps freed memory for reuse: in the arenas of the worker's threads, and in
    the main heap below what is still in use. Trimmed, a worker between two parts holds
    what it holds at rest, not its last part's peak, so that the workers' peaks and the
    build's need not add up. Only with glibc; elsewhere nothing is done.
    """
    import ctypes

    try:
        trim = ctypes.CDLL(None).malloc_trim
    except (OSError, AttributeError):
        return
    trim.argtypes = [ctypes.c_size_t]
    trim(0)
