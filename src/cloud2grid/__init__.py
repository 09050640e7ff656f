"""cloud2grid: 3D point clouds → 2D occupancy grids and Nav2 map files."""

from __future__ import annotations

from cloud2grid.core.cloud import PointCloud
from cloud2grid.core.errors import Cloud2GridError
from cloud2grid.core.grid import FREE, OCCUPIED, UNKNOWN, GridSpec, OccupancyGrid
from cloud2grid.core.labels import PointLabel

__version__ = "0.1.0"

__all__ = [
    "FREE",
    "OCCUPIED",
    "UNKNOWN",
    "Cloud2GridError",
    "GridSpec",
    "OccupancyGrid",
    "PointCloud",
    "PointLabel",
    "__version__",
]
