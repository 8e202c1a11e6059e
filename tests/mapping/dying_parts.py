"""Parts that crash, for the tests of Dask's retries (imported by the workers).

``GRIDMAP_TEST_DEATHS`` names a folder and ``GRIDMAP_TEST_DEATHS_PER_PART`` how many times
a part crashes before it may run (a marker file per crash, so a restarted worker knows):
by killing its worker, or with ``GRIDMAP_TEST_CRASH=raise`` by raising an error;
``GRIDMAP_TEST_CRASH=hang`` makes the part wait a minute instead (a build to interrupt).
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import gridmap_cli.mapping.parts as parts

_REAL_RUN_PART = getattr(parts, "_real_run_part", parts.run_part)


def run_part_after_deaths(part: parts.Part, job: parts.BuildJob) -> parts.PartResult:
    """Crash until the part's crashes are used: kill this worker (no clean-up), or raise."""
    folder = Path(os.environ["GRIDMAP_TEST_DEATHS"])
    for death in range(int(os.environ["GRIDMAP_TEST_DEATHS_PER_PART"])):
        marker = folder / f"part{part.index}-death{death}"
        if not marker.exists():
            marker.touch()
            crash = os.environ.get("GRIDMAP_TEST_CRASH")
            if crash == "raise":
                raise RuntimeError(f"crash {death} of part {part.index}")
            if crash == "hang":
                time.sleep(60)
            os._exit(3)
    return _REAL_RUN_PART(part, job)
