"""What a build gives back: library pages it is done with, and the allocator's free memory."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from gridmap_cli.mapping.memory import _clean_mappings, release_library_pages

ROOT = Path(__file__).resolve().parents[2]
LINUX = pytest.mark.skipif(not Path("/proc/self/smaps").exists(), reason="Linux /proc only")

SMAPS = """\
7f0000000000-7f0000003000 r--p 00000000 08:01 11 /venv/llvmlite/binding/libllvmlite.so
Rss:                  12 kB
Anonymous:             0 kB
VmFlags: rd mr mw me
7f0000003000-7f0000010000 r-xp 00003000 08:01 11 /venv/llvmlite/binding/libllvmlite.so
Size:                 52 kB
Rss:                  40 kB
Anonymous:             0 kB
VmFlags: rd ex mr mw me
7f0000010000-7f0000012000 r--p 00010000 08:01 11 /venv/llvmlite/binding/libllvmlite.so
Rss:                   8 kB
Anonymous:             8 kB
VmFlags: rd mr mw me
7f0000012000-7f0000013000 rw-p 00012000 08:01 11 /venv/llvmlite/binding/libllvmlite.so
Rss:                   4 kB
Anonymous:             0 kB
7f0000020000-7f0000021000 r-xp 00000000 08:01 12 /usr/lib/libc.so.6
Rss:                   4 kB
Anonymous:             0 kB
7f0000030000-7f0000031000 rw-p 00000000 00:00 0
Rss:                   4 kB
Anonymous:             4 kB
"""


def test_only_the_library_s_read_only_unmodified_mappings_are_released():
    # the relocated read-only part (Anonymous 8 kB), the writable one and libc are kept
    assert _clean_mappings(SMAPS.splitlines(), "libllvmlite") == [
        (0x7F0000000000, 0x7F0000003000, 12 * 1024),
        (0x7F0000003000, 0x7F0000010000, 40 * 1024),
    ]


def _resident_kib(name: str) -> int:
    total, current = 0, False
    for line in Path("/proc/self/smaps").read_text().splitlines():
        fields = line.split()
        if fields and not fields[0].endswith(":"):
            current = len(fields) > 5 and Path(fields[5]).name.startswith(name)
        elif current and fields[0] == "Rss:":
            total += int(fields[1])
    return total


@LINUX
def test_llvm_s_pages_are_released_and_the_kernels_still_run():
    from gridmap_cli.core.grid import OccupancyGrid

    def built() -> np.ndarray:
        grid = OccupancyGrid.from_origin(40, 40, 0.1, (-2.0, -2.0))
        grid.insert_scan((0.0, 0.0, 0.2), np.linspace(-1.5, 1.5, 31), np.full(31, 1.5),
                         range_min=0.0, range_max=4.0)
        return grid.log_odds.copy()

    before = built()  # numba loaded, its kernels compiled or read from the cache
    assert np.isfinite(before).sum() > 20
    if _resident_kib("libllvmlite") < 1024:
        pytest.skip("libllvmlite is not resident here")
    resident = _resident_kib("libllvmlite")
    released = release_library_pages("libllvmlite")
    assert released > 1 << 20
    assert _resident_kib("libllvmlite") <= resident - released // 1024
    assert np.array_equal(built(), before, equal_nan=True)


_HEAP = """
import ctypes, sys
from pathlib import Path
import numpy as np
def rss_kib():
    return int(Path("/proc/self/statm").read_text().split()[1]) * 4
blocks = [np.ones(8000) for _ in range(8000)]  # 64 KB each: the C heap, not mmap
last = np.ones(8000)  # keeps the heap's top in use: free blocks below it stay
del blocks
held = rss_kib()
if sys.argv[1] == "trim":
    from gridmap_cli.mapping.memory import release_free_heap
    release_free_heap()
print(held, rss_kib())
"""


@LINUX
def test_the_allocator_s_free_memory_goes_back_to_the_system():
    def run(mode: str) -> tuple[int, int]:
        out = subprocess.run([sys.executable, "-c", _HEAP, mode], capture_output=True,
                             text=True, timeout=60, cwd=ROOT, check=True)
        held, after = out.stdout.split()
        return int(held), int(after)

    held, after = run("keep")
    assert after > held - 10_000  # without: 500 MB freed, most of it still resident
    held, after = run("trim")
    assert held > 400_000 and after < held - 400_000
