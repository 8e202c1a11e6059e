"""Golden vectors from /work/shared/docs/map_conventions.md §1.6 (Nav2 and ROS 1 test suites)."""

from __future__ import annotations

import numpy as np

# nav2_map_server/test/test_constants.cpp g_valid_image_content: lower-left row first,
# i.e. row 0 here is map row 0 (lowest y), which is the image's LAST row.
NAV2_TESTMAP_ROWS = [
    [0, 0, 0, 0, 0, 0, 0, 0, 0, 0],
    [100, 100, 100, 100, 0, 0, 100, 100, 100, 0],
    [100, 100, 100, 100, 0, 0, 100, 100, 100, 0],
    [100, 0, 0, 0, 0, 0, 0, 0, 0, 0],
    [100, 0, 0, 0, 0, 0, 0, 0, 0, 0],
    [100, 0, 0, 0, 0, 0, 100, 100, 0, 0],
    [100, 0, 0, 0, 0, 0, 100, 100, 0, 0],
    [100, 0, 0, 0, 0, 0, 100, 100, 0, 0],
    [100, 0, 0, 0, 0, 0, 100, 100, 0, 0],
    [100, 0, 0, 0, 0, 0, 0, 0, 0, 0],
]
NAV2_TESTMAP = np.array(NAV2_TESTMAP_ROWS, dtype=np.int8)
NAV2_OCCUPIED_CELLS = 29  # counted by hand from the rows above: 7+7+1+1+3+3+3+3+1
NAV2_TESTMAP_YAML = (
    "image: testmap.pgm\n"
    "resolution: 0.1\n"
    "origin: [2.0, 3.0, 1.0]\n"
    "negate: 0\n"
    "occupied_thresh: 0.65\n"
    "free_thresh: 0.196\n"
)


def nav2_testmap_pgm() -> bytes:
    """testmap.pgm as Nav2 ships it: P5 10 10 255, bytes 0x00 (occupied) and 0xFE (free),
    top image row = last content row."""
    body = bytearray()
    for row in reversed(NAV2_TESTMAP_ROWS):
        body.extend(0x00 if v == 100 else 0xFE for v in row)
    return b"P5\n10 10\n255\n" + bytes(body)
