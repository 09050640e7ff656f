"""cloud2grid: 3D point clouds → 2D occupancy grids and Nav2 map files.

The short verbs::

    import cloud2grid as c2g
    cloud = c2g.read("scan.pcd")                         # PointCloud
    grid = c2g.convert(cloud, "height", ground_z=-1.9)   # OccupancyGrid
    c2g.write_map(grid, "scan.yaml")                     # Nav2 map: yaml + pgm, atomically
    c2g.read_map("scan.yaml")                            # back, with Nav2's map_io semantics
    fuser = c2g.Fuser({"resolution": 0.05})              # many posed frames → one log-odds map
    fuser.insert(cloud, pose); grid = fuser.grid()       # (pose: the sensor in the map, 4 x 4)

Importing the package loads nothing heavy: each name is imported on first use.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

__version__ = "0.2.0"

#: public name → module that defines it (imported on first access, PEP 562)
_LAZY = {
    "PointCloud": "cloud2grid.core.cloud",
    "GridSpec": "cloud2grid.core.grid",
    "OccupancyGrid": "cloud2grid.core.grid",
    "FREE": "cloud2grid.core.grid",
    "OCCUPIED": "cloud2grid.core.grid",
    "UNKNOWN": "cloud2grid.core.grid",
    "PointLabel": "cloud2grid.core.labels",
    "Cloud2GridError": "cloud2grid.core.errors",
    "convert": "cloud2grid.pipelines.convert",
    "Converter": "cloud2grid.pipelines.convert",
    "read": "cloud2grid.io.readers",
    "read_map": "cloud2grid.io.mapfile",
    "write_map": "cloud2grid.io.mapfile",
    "Fuser": "cloud2grid.fusion",
    "read_trajectory": "cloud2grid.frames.poses",
}
_RENAMED = {"read": "read_cloud"}

__all__ = [
    "FREE",
    "OCCUPIED",
    "UNKNOWN",
    "Cloud2GridError",
    "Converter",
    "Fuser",
    "GridSpec",
    "OccupancyGrid",
    "PointCloud",
    "PointLabel",
    "__version__",
    "convert",
    "read",
    "read_map",
    "read_trajectory",
    "write_map",
]

if TYPE_CHECKING:
    from cloud2grid.core.cloud import PointCloud
    from cloud2grid.core.errors import Cloud2GridError
    from cloud2grid.core.grid import FREE, OCCUPIED, UNKNOWN, GridSpec, OccupancyGrid
    from cloud2grid.core.labels import PointLabel
    from cloud2grid.frames.poses import read_trajectory
    from cloud2grid.fusion import Fuser
    from cloud2grid.io.mapfile import read_map, write_map
    from cloud2grid.io.readers import read_cloud as read
    from cloud2grid.pipelines.convert import Converter, convert


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'cloud2grid' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), _RENAMED.get(name, name))
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(__all__)
