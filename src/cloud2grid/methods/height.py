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
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from pydantic import Field, model_validator

from cloud2grid.core.cloud import PointCloud
from cloud2grid.core.grid import FREE, OCCUPIED, UNKNOWN, GridSpec, OccupancyGrid
from cloud2grid.core.labels import PointLabel
from cloud2grid.kernels.height import HEIGHT_LABELS, accumulate_height
from cloud2grid.methods.base import CellReduction, Extent, Method, MethodParams, fit_grid, range_extent

__all__ = ["HEIGHT", "HeightParams", "HeightStats", "run_height"]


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


@dataclass
class HeightStats:
    """Per-cell statistics of the height method (flat, row-major) and per-label point counts;
    ``merge_height`` adds two of them (counts add, extremes take max / min): exact, any order."""

    n_obstacle: npt.NDArray[np.int32]
    n_ground: npt.NDArray[np.int32]
    hmax: npt.NDArray[np.float32]
    hmin: npt.NDArray[np.float32]
    per_label: npt.NDArray[np.int64]
    points: int = 0
    in_range: int = 0


def start_height(spec: GridSpec, params: HeightParams) -> HeightStats:
    """Empty statistics for ``spec``."""
    n = spec.n_cells
    return HeightStats(
        np.zeros(n, np.int32), np.zeros(n, np.int32), np.full(n, np.nan, np.float32),
        np.full(n, np.nan, np.float32), np.zeros(HEIGHT_LABELS, np.int64),
    )  # fmt: skip


def _hole(params: HeightParams) -> float:
    return params.negative_obstacle_depth if params.negative_obstacle_depth is not None else math.inf


def add_height(
    stats: HeightStats,
    cloud: PointCloud,
    params: HeightParams,
    spec: GridSpec,
    labels: npt.NDArray[np.uint8] | None = None,
) -> None:
    """Accumulate ``cloud`` into ``stats`` (and give each point its label in ``labels``)."""
    stats.in_range += accumulate_height(
        cloud.xyz, *spec.raster(), origin=cloud.sensor_origin, range_min=params.min_range,
        range_max=math.inf if params.max_range is None else params.max_range, ground_z=params.ground_z,
        min_obstacle_height=params.min_obstacle_height, max_obstacle_height=params.max_obstacle_height,
        hole_depth=_hole(params), n_obstacle=stats.n_obstacle, n_ground=stats.n_ground, hmax=stats.hmax,
        hmin=stats.hmin, per_label=stats.per_label, labels=labels,
    )  # fmt: skip
    stats.points += len(cloud)


def merge_height(a: HeightStats, b: HeightStats) -> HeightStats:
    """``a`` with ``b`` added (in place)."""
    a.n_obstacle += b.n_obstacle
    a.n_ground += b.n_ground
    np.fmax(a.hmax, b.hmax, out=a.hmax)
    np.fmin(a.hmin, b.hmin, out=a.hmin)
    a.per_label += b.per_label
    a.points += b.points
    a.in_range += b.in_range
    return a


def finish_height(stats: HeightStats, params: HeightParams, spec: GridSpec) -> OccupancyGrid:
    """The grid from the statistics (see the module docstring for the rule)."""
    n_obstacle, n_ground = stats.n_obstacle, stats.n_ground
    data = np.full(spec.n_cells, UNKNOWN, dtype=np.int8)
    data[n_ground > 0] = FREE
    data[n_obstacle >= params.min_obstacle_points] = OCCUPIED
    shape = spec.shape
    layers = {
        "points": (n_obstacle + n_ground).astype(np.float32).reshape(shape),
        "obstacle_points": n_obstacle.astype(np.float32).reshape(shape),
        "ground_points": n_ground.astype(np.float32).reshape(shape),
        "max_height": stats.hmax.reshape(shape),
        "min_height": stats.hmin.reshape(shape),
    }
    per_label = stats.per_label
    n = stats.points
    result = {
        "points": float(n),
        "valid_points": float(n - per_label[PointLabel.INVALID]),
        "ground_points": float(per_label[PointLabel.GROUND]),
        "obstacle_points": float(per_label[PointLabel.OBSTACLE]),
        "ignored_points": float(per_label[PointLabel.IGNORED]),
        "out_of_range_points": float(n - per_label[PointLabel.INVALID] - stats.in_range),
    }
    return OccupancyGrid(spec, data.reshape(shape), layers, None, "height", result)


def _extent(cloud: PointCloud, params: HeightParams) -> Extent:
    return range_extent(cloud, params)


def run_height(cloud: PointCloud, params: HeightParams, spec: GridSpec | None = None) -> OccupancyGrid:
    """Project ``cloud`` onto a grid by the height band; see the module docstring."""
    spec = fit_grid(cloud, params, spec, in_range=True)
    stats = start_height(spec, params)
    labels = np.empty(len(cloud), dtype=np.uint8)
    add_height(stats, cloud, params, spec, labels)
    grid = finish_height(stats, params, spec)
    grid.point_labels = labels
    return grid


HEIGHT_REDUCTION: CellReduction[HeightParams, HeightStats] = CellReduction(
    _extent, start_height, add_height, merge_height, finish_height, bytes_per_cell=16
)

HEIGHT = Method(
    "height",
    HeightParams,
    run_height,
    "height band above a flat ground (the naive projection baseline)",
    reduction=HEIGHT_REDUCTION,
)
