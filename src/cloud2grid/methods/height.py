"""``height``: the naive projection baseline (height band above a flat ground).

With the cloud in a z-up frame and the ground at ``ground_z``, each point's
height above ground ``h = z - ground_z`` decides its label:

* ``h < min_obstacle_height`` → ground return (free evidence);
* ``min_obstacle_height <= h <= max_obstacle_height`` → obstacle;
* ``h > max_obstacle_height`` → ignored (overhangs, ceilings, tree crowns);
* optionally ``h < -negative_obstacle_depth`` → obstacle (holes, drop-offs).

A cell is occupied (100) when it holds at least ``min_obstacle_points``
obstacle points, free (0) when it holds ground returns and is not occupied,
and unknown (−1) otherwise — including cells no point falls in.
"""

from __future__ import annotations

import numpy as np
from pydantic import Field, model_validator

from cloud2grid.cloud import PointCloud
from cloud2grid.grid import FREE, OCCUPIED, UNKNOWN, GridSpec, OccupancyGrid
from cloud2grid.kernels.binning import cell_indices, scatter_max, scatter_min
from cloud2grid.labels import PointLabel
from cloud2grid.methods import register_method
from cloud2grid.methods.base import Method, MethodParams, fit_grid, range_mask

__all__ = ["HeightParams", "run_height"]


class HeightParams(MethodParams):
    """Parameters of the ``height`` method (heights in metres above ``ground_z``)."""

    ground_z: float = Field(0.0, description="height of the ground plane in the cloud's z-up frame, m")
    min_obstacle_height: float = Field(
        0.1,
        description="points at least this high above ground are obstacles; lower ones are ground returns, m",
    )
    max_obstacle_height: float = Field(
        2.0, description="points higher than this above ground are ignored (clearance band top), m"
    )
    negative_obstacle_depth: float | None = Field(
        None,
        gt=0,
        description="points deeper than this below ground are obstacles (holes, drop-offs), m; unset = off",
    )
    min_obstacle_points: int = Field(1, ge=1, description="obstacle points a cell needs to be occupied")

    @model_validator(mode="after")
    def _check_band(self) -> HeightParams:
        if not self.max_obstacle_height > self.min_obstacle_height:
            raise ValueError("max_obstacle_height must be greater than min_obstacle_height")
        return self


def run_height(cloud: PointCloud, params: HeightParams, spec: GridSpec | None = None) -> OccupancyGrid:
    """Project ``cloud`` onto a grid by the height band; see the module docstring."""
    finite = cloud.finite_mask()
    in_range = range_mask(cloud, params)
    spec = fit_grid(cloud, params, spec, in_range)
    n_cells = spec.n_cells
    idx = cell_indices(cloud.xyz, spec)
    h = cloud.xyz[:, 2] - np.float32(params.ground_z)
    inside = in_range & (idx >= 0)
    obstacle = inside & (h >= params.min_obstacle_height) & (h <= params.max_obstacle_height)
    ground = inside & (h < params.min_obstacle_height)
    if params.negative_obstacle_depth is not None:
        hole = ground & (h < -params.negative_obstacle_depth)
        obstacle |= hole
        ground &= ~hole

    labels = np.full(len(cloud), PointLabel.IGNORED, dtype=np.uint8)
    labels[~finite] = PointLabel.INVALID
    labels[ground] = PointLabel.GROUND
    labels[obstacle] = PointLabel.OBSTACLE

    n_obstacle = np.bincount(idx[obstacle], minlength=n_cells)
    n_ground = np.bincount(idx[ground], minlength=n_cells)
    used = idx.copy()
    used[~(obstacle | ground)] = -1

    data = np.full(n_cells, UNKNOWN, dtype=np.int8)
    data[n_ground > 0] = FREE
    data[n_obstacle >= params.min_obstacle_points] = OCCUPIED

    shape = spec.shape
    layers = {
        "points": (n_obstacle + n_ground).astype(np.float32).reshape(shape),
        "obstacle_points": n_obstacle.astype(np.float32).reshape(shape),
        "ground_points": n_ground.astype(np.float32).reshape(shape),
        "max_height": scatter_max(used, h, n_cells).reshape(shape),
        "min_height": scatter_min(used, h, n_cells).reshape(shape),
    }
    stats = {
        "points": float(len(cloud)),
        "valid_points": float(np.count_nonzero(finite)),
        "ground_points": float(np.count_nonzero(ground)),
        "obstacle_points": float(np.count_nonzero(obstacle)),
        "out_of_range_points": float(np.count_nonzero(finite & ~in_range)),
        "outside_grid_points": float(np.count_nonzero(in_range & (idx < 0))),
        "ignored_points": float(np.count_nonzero(inside & ~(obstacle | ground))),
    }
    return OccupancyGrid(spec, data.reshape(shape), layers, labels, "height", stats)


HEIGHT = register_method(
    Method(
        "height", HeightParams, run_height, "height band above a flat ground (the naive projection baseline)"
    )
)
