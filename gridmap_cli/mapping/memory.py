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
