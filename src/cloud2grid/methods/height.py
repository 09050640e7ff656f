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

import math

import numpy as np
from pydantic import Field, model_validator

from cloud2grid.core.cloud import PointCloud
from cloud2grid.core.grid import FREE, OCCUPIED, UNKNOWN, GridSpec, OccupancyGrid
from cloud2grid.core.labels import PointLabel
from cloud2grid.kernels.binning import cell_indices
from cloud2grid.kernels.height import classify_height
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
    in_range = range_mask(cloud, params)
    spec = fit_grid(cloud, params, spec, in_range)
    idx = cell_indices(cloud.xyz, *spec.raster())
    hole = params.negative_obstacle_depth if params.negative_obstacle_depth is not None else math.inf
    labels, n_obstacle, n_ground, hmax, hmin = classify_height(
        cloud.xyz, idx, in_range, spec.n_cells, params.ground_z,
        params.min_obstacle_height, params.max_obstacle_height, hole,
    )  # fmt: skip

    data = np.full(spec.n_cells, UNKNOWN, dtype=np.int8)
    data[n_ground > 0] = FREE
    data[n_obstacle >= params.min_obstacle_points] = OCCUPIED

    shape = spec.shape
    layers = {
        "points": (n_obstacle + n_ground).astype(np.float32).reshape(shape),
        "obstacle_points": n_obstacle.astype(np.float32).reshape(shape),
        "ground_points": n_ground.astype(np.float32).reshape(shape),
        "max_height": hmax.reshape(shape),
        "min_height": hmin.reshape(shape),
    }
    per_label = np.bincount(labels, minlength=len(PointLabel))
    n_in_range = int(np.count_nonzero(in_range))
    stats = {
        "points": float(len(cloud)),
        "valid_points": float(len(cloud) - per_label[PointLabel.INVALID]),
        "ground_points": float(per_label[PointLabel.GROUND]),
        "obstacle_points": float(per_label[PointLabel.OBSTACLE]),
        "ignored_points": float(per_label[PointLabel.IGNORED]),
        "out_of_range_points": float(len(cloud) - per_label[PointLabel.INVALID] - n_in_range),
    }
    return OccupancyGrid(spec, data.reshape(shape), layers, labels, "height", stats)


HEIGHT = Method(
    "height", HeightParams, run_height, "height band above a flat ground (the naive projection baseline)"
)
