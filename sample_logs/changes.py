"""The simulated building before and after a change, for ``gridmap diff``'s tests and README.

Two runs through :mod:`simulator`'s building with range noise (2 cm by default), built
straight into occupancy grids (numba kernel, no log files):

* **before**: the building with a 0.6 m pallet in room B at :data:`PALLET_BEFORE`;
* **after**: the pallet moved 1 m north to :data:`PALLET_AFTER`, and a new 5 cm thick
  wall in room A at :data:`NEW_WALL`; a different number of scans (so other viewpoints)
  and other noise.

Every face of the added boxes lies at a cell centre of the 5 cm lattice anchored at the
world origin, so a face's returns fall in one row or column of cells (noise spills some
into the neighbours); the boxes' cells are golden values for the tests.

    python sample_logs/changes.py DIR     # writes DIR/before.* and DIR/after.* (map files)

then ``gridmap diff DIR/before.yaml DIR/after.yaml -o docs/diff`` draws ``docs/diff.png``.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from gridmap_cli.core.records import GridMap  # noqa: E402
from sample_logs.simulator import BOUNDS, add_noise, cast, scan_angles, trajectory  # noqa: E402

Box = tuple[float, float, float, float]
"""An axis-aligned solid box ``(x_min, y_min, x_max, y_max)``, metres."""

RESOLUTION = 0.05
MAX_RANGE = 8.0
BEAMS = 540
NOISE_M = 0.02
PALLET_BEFORE: Box = (3.025, -1.975, 3.625, -1.375)
PALLET_AFTER: Box = (3.025, -0.975, 3.625, -0.375)
NEW_WALL: Box = (-2.025, -1.825, 0.025, -1.775)
BEFORE_BOXES: tuple[Box, ...] = (PALLET_BEFORE,)
AFTER_BOXES: tuple[Box, ...] = (PALLET_AFTER, NEW_WALL)
BEFORE_SCANS, AFTER_SCANS = 200, 233


def cast_boxes(
    x: float, y: float, yaw: float, angles: NDArray[np.float64], boxes: Sequence[Box]
) -> NDArray[np.float64]:
    """Distance along each beam from ``(x, y)`` (outside every box) to the nearest box, or inf.

    The slab method: a beam meets a box where its entry parameters along x and along y
    have both passed and neither exit has.
    """
    ang = np.asarray(angles, dtype=np.float64) + yaw
    dx, dy = np.cos(ang), np.sin(ang)
    out = np.full(ang.shape, np.inf)
    with np.errstate(divide="ignore", invalid="ignore"):
        for x0, y0, x1, y1 in boxes:
            tx0, tx1 = (x0 - x) / dx, (x1 - x) / dx
            ty0, ty1 = (y0 - y) / dy, (y1 - y) / dy
            enter = np.maximum(np.minimum(tx0, tx1), np.minimum(ty0, ty1))
            leave = np.minimum(np.maximum(tx0, tx1), np.maximum(ty0, ty1))
            hit = (enter > 0) & (enter <= leave)
            out = np.where(hit & (enter < out), enter, out)
    return out


def simulated_map(
    boxes: Sequence[Box] = (),
    *,
    n_scans: int = BEFORE_SCANS,
    noise: float = NOISE_M,
    pose_jitter: tuple[float, float] = (0.0, 0.0),
    seed: int = 0,
) -> GridMap:
    """Build the map of one noisy run through the building with ``boxes`` added.

    Beams are cast from the exact poses; each scan's ranges get Gaussian noise of ``noise``
    metres (seed ``seed + scan index``), and the scan is inserted at its pose plus Gaussian
    ``pose_jitter`` (sigma metres along x and y, sigma radians of yaw: localisation error).
    Cells of :data:`RESOLUTION` on the lattice of the world origin; the map is cropped to
    the observed cells plus one.
    """
    from gridmap_cli.core.grid import OccupancyGrid
    from gridmap_cli.core.sensor_model import SensorModel

    margin = MAX_RANGE + 1.0
    xmin, ymin, xmax, ymax = BOUNDS
    grid = OccupancyGrid.from_bounds(
        xmin - margin, ymin - margin, xmax + margin, ymax + margin, RESOLUTION,
        model=SensorModel.from_probabilities(),
    )  # fmt: skip
    angles = scan_angles(BEAMS)
    sigma_xy, sigma_yaw = pose_jitter
    jitter = np.random.default_rng(seed).normal(size=(n_scans, 3)) * (sigma_xy, sigma_xy, sigma_yaw)
    for i, (_t, x, y, yaw) in enumerate(trajectory(n_scans)):
        ranges = np.minimum(cast(x, y, yaw, angles, np.inf), cast_boxes(x, y, yaw, angles, boxes))
        ranges[ranges > MAX_RANGE] = np.inf
        if noise:
            ranges = add_noise(ranges, noise, seed + i)
        dx, dy, dyaw = jitter[i]
        grid.insert_scan((x + dx, y + dy, yaw + dyaw), angles, ranges, range_max=MAX_RANGE)
    return grid.to_map()


def before_map() -> GridMap:
    """The first run: the pallet at :data:`PALLET_BEFORE`."""
    return simulated_map(BEFORE_BOXES, n_scans=BEFORE_SCANS, seed=1_000)


def after_map() -> GridMap:
    """The second run: the pallet moved, the new wall built, other scans and noise."""
    return simulated_map(AFTER_BOXES, n_scans=AFTER_SCANS, seed=2_000)


def main(argv: Sequence[str] | None = None) -> None:
    """Write ``DIR/before.*`` and ``DIR/after.*`` as gridmap map files."""
    from gridmap_cli.maps.outputs import write_map

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", type=Path, help="folder for before.* and after.*")
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    for name, make in (("before", before_map), ("after", after_map)):
        write_map(make(), args.out / name)
        print(args.out / f"{name}.yaml")


if __name__ == "__main__":
    main()
