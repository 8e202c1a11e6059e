"""gridmap: build ROS/Nav2 occupancy-grid maps offline from laser-scan logs.

The library API keeps the contract of the seed module::

    from gridmap_cli import OccupancyGrid
    grid = OccupancyGrid(width=100, height=100, resolution=0.5)
    grid.update_from_scan((0.0, 0.0, 0.0), [{"inertial_angle": 0.0, "base_distance": 2.0}])
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

__version__ = "0.1.0"
__all__ = ["GridmapError", "OccupancyGrid", "__version__"]

if TYPE_CHECKING:
    from gridmap_cli.core.grid import OccupancyGrid
    from gridmap_cli.errors import GridmapError


def __getattr__(name: str) -> Any:
    """Import the grid only when it is first used (the kernel compiler loads later still)."""
    if name == "OccupancyGrid":
        from gridmap_cli.core.grid import OccupancyGrid

        return OccupancyGrid
    if name == "GridmapError":
        from gridmap_cli.errors import GridmapError

        return GridmapError
    raise AttributeError(f"module 'gridmap_cli' has no attribute {name!r}")
