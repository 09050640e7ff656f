"""``height``: the height band above the ground — a flat plane, or the local terrain.

With the cloud in a z-up frame and the ground at ``ground_z`` (``ground_model: plane``), or at
the terrain estimated from the cloud under each point (``ground_model: terrain``, see
``cloud2grid.methods.ground``), each point's height above ground ``h`` decides its label:

* ``h < min_obstacle_height`` → ground return (free evidence);
* ``min_obstacle_height <= h <= max_obstacle_height`` → obstacle;
* ``h > max_obstacle_height`` → ignored (overhangs, ceilings, tree crowns);
* optionally ``h < -negative_obstacle_depth`` → obstacle (holes, drop-offs).

A cell is occupied (100) when it holds at least ``min_obstacle_points``
obstacle points, free (0) when it holds ground returns and is not occupied,
and unknown (−1) otherwise — including cells no point falls in.

With ``ground_model: terrain`` the rules of ``cloud2grid.methods.ground`` apply on top: points
over cells where no bare ground was seen are obstacles, points above the band are
overhangs, points more than ``max_drop`` below the terrain, terrain drops and step cells are
obstacles; the map gets the terrain layers. On a stream the terrain is estimated first
(``pipelines.terrain``), then the chunks are labelled on it and reduced per cell
(``HEIGHT_TERRAIN``): the one-pass grid.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt
from pydantic import Field, model_validator

from cloud2grid.core.cloud import PointCloud
from cloud2grid.core.errors import ConfigError
from cloud2grid.core.grid import FREE, OCCUPIED, UNKNOWN, GridSpec, OccupancyGrid
from cloud2grid.core.labels import PointLabel
from cloud2grid.kernels.binning import cell_indices
from cloud2grid.kernels.height import HEIGHT_LABELS, accumulate_height
from cloud2grid.methods.base import (
    CellReduction,
    Extent,
    Method,
    TerrainReduction,
    fit_grid,
    range_extent,
    range_mask,
)
from cloud2grid.methods.ground import (
    FACE_BAND,
    GroundCells,
    GroundedParams,
    GroundModel,
    face_cells,
    fit_ground,
    ground_layers_from,
    image_face_cells,
    negative_cells,
    reduce_labelled,
    steps_from_cells,
)

__all__ = ["HEIGHT", "HeightParams", "HeightStats", "run_height"]


class HeightParams(GroundedParams):
    """Parameters of the ``height`` method (heights in metres above the ground: ``ground_z`` or the terrain)."""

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
    """Accumulate ``cloud`` into ``stats`` (and give each point its label in ``labels``); heights
    above ``ground_z`` (the plane: a chunk alone cannot give the terrain)."""
    _add(stats, cloud, params, spec, labels, params.ground_z)


def _add(
    stats: HeightStats,
    cloud: PointCloud,
    params: HeightParams,
    spec: GridSpec,
    labels: npt.NDArray[np.uint8] | None,
    ground_z: float,
) -> None:
    stats.in_range += accumulate_height(
        cloud.xyz, *spec.raster(), origin=cloud.sensor_origin, range_min=params.min_range,
        range_max=math.inf if params.max_range is None else params.max_range, ground_z=ground_z,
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
    ground_z = params.ground_z
    if params.ground_model != "plane":
        t0 = time.perf_counter()
        in_range = range_mask(cloud, params)
        model = fit_ground(cloud, params, in_range)
        if model.kind == "terrain":
            return _run_terrain(cloud, params, spec, in_range, model, time.perf_counter() - t0)
        ground_z = model.ground_z  # ground_model auto found that the floor plane fits
    stats = start_height(spec, params)
    labels = np.empty(len(cloud), dtype=np.uint8)
    _add(stats, cloud, params, spec, labels, ground_z)
    grid = finish_height(stats, params, spec)
    grid.point_labels = labels
    return grid


def _stream_start(spec: GridSpec, params: HeightParams) -> HeightStats:
    if params.ground_model != "plane":  # the stream estimates the terrain first (HEIGHT_TERRAIN)
        raise ConfigError("the plane reduction cannot run on the terrain: stream with HEIGHT_TERRAIN")
    return start_height(spec, params)


def _run_terrain(
    cloud: PointCloud,
    params: HeightParams,
    spec: GridSpec,
    in_range: npt.NDArray[np.bool_],
    model: GroundModel,
    terrain_s: float,
) -> OccupancyGrid:
    t1 = time.perf_counter()
    stats = start_terrain_height(spec, params, model)
    labels = np.empty(len(cloud), dtype=np.uint8)
    _add_terrain(stats, cloud, params, spec, model, in_range, labels)
    if model.image_faces:
        stats.image_steps = image_face_cells(model, spec, cloud, in_range, params).ravel()
    grid = finish_terrain_height(stats, params, spec, model)
    grid.point_labels = labels
    grid.stats["time_terrain_ms"] = terrain_s * 1e3
    grid.stats["time_labels_ms"] = (time.perf_counter() - t1) * 1e3
    return grid


@dataclass
class TerrainHeightStats:
    """Per map cell statistics of the height method on the terrain (``GroundCells`` with the
    obstacle and ground counts) and per-label point counts: a cloud accumulated chunk by chunk
    in input order gives exactly the whole cloud's (``finish_terrain_height``)."""

    cells: GroundCells
    per_label: npt.NDArray[np.int64]
    points: int = 0
    outliers: int = 0
    out_of_range: int = 0
    #: the ground and obstacle returns in input order and their heights above the terrain, for
    #: the scan-line face test at the end (``GroundModel.scan_faces``); ``face_points`` -1 once
    #: more than FACE_POINTS came
    faces: list[npt.NDArray[np.float32]] = field(default_factory=list)
    face_heights: list[npt.NDArray[np.float32]] = field(default_factory=list)
    face_points: int = 0
    #: (cells,) the image-column face cells of an organized frame (``image_face_cells``; one pass)
    image_steps: npt.NDArray[np.bool_] | None = None


#: the scan-line face test collects at most this many returns (a scan; a stream of a bigger
#: cloud with a sensor position goes without it)
FACE_POINTS = 8_000_000


#: labels whose points count as obstacles in a cell (NEGATIVE: below the terrain, a hole)
_OBSTACLE_LABELS = (int(PointLabel.OBSTACLE), int(PointLabel.NEGATIVE))


def start_terrain_height(spec: GridSpec, params: HeightParams, model: GroundModel) -> TerrainHeightStats:
    """Empty statistics for ``spec`` on ``model`` (a terrain)."""
    del params
    counted = (*_OBSTACLE_LABELS, int(PointLabel.GROUND))
    cells = GroundCells.start(spec.n_cells, model, hmax_labels=counted, obstacle_labels=_OBSTACLE_LABELS)
    return TerrainHeightStats(cells, np.zeros(len(PointLabel), np.int64))


def add_terrain_height(
    stats: TerrainHeightStats, cloud: PointCloud, params: HeightParams, spec: GridSpec, model: GroundModel
) -> None:
    """Accumulate ``cloud`` (the whole cloud or a chunk of it) labelled on ``model``'s terrain."""
    limited = params.min_range > 0 or params.max_range is not None  # else range_mask = the finite points
    _add_terrain(stats, cloud, params, spec, model, range_mask(cloud, params) if limited else None, None)


def _add_terrain(
    stats: TerrainHeightStats,
    cloud: PointCloud,
    params: HeightParams,
    spec: GridSpec,
    model: GroundModel,
    in_range: npt.NDArray[np.bool_] | None,
    labels: npt.NDArray[np.uint8] | None,
) -> None:
    """``in_range`` None: no range limits (every finite point is in range: the kernel tests finiteness)."""
    faces = model.scan_faces and stats.face_points >= 0
    heights = None
    if faces:
        labels = np.empty(len(cloud), dtype=np.uint8) if labels is None else labels
        heights = np.empty(len(cloud), dtype=np.float32)
    outliers, out_of_range = reduce_labelled(
        stats.cells, model, cloud.xyz, in_range, spec, params.min_obstacle_height, params.max_obstacle_height,
        params, stats.per_label, labels, heights,
    )  # fmt: skip
    if heights is not None and labels is not None:
        with np.errstate(invalid="ignore"):  # the face test's band (methods.ground.face_cells)
            near = np.abs(heights) <= np.float32(FACE_BAND * params.max_step)
        sel = ((labels == PointLabel.GROUND) | (labels == PointLabel.OBSTACLE)) & near
        n = int(np.count_nonzero(sel))
        if stats.face_points + n > FACE_POINTS:
            stats.faces.clear()
            stats.face_heights.clear()
            stats.face_points = -1
        elif n:
            stats.faces.append(cloud.xyz[sel])
            stats.face_heights.append(heights[sel])
            stats.face_points += n
    stats.outliers += outliers
    stats.points += len(cloud)
    stats.out_of_range += out_of_range


def finish_terrain_height(
    stats: TerrainHeightStats, params: HeightParams, spec: GridSpec, model: GroundModel
) -> OccupancyGrid:
    """The grid from the statistics (see the module docstring for the rules on the terrain)."""
    ter = model.terrain
    assert ter is not None
    cells = stats.cells
    n = spec.n_cells
    n_obstacle, n_ground = cells.n_obstacle, cells.n_ground
    drop = negative_cells(model, spec, params, cells.with_points)
    steps = steps_from_cells(model, spec, cells, params.max_step).ravel()
    if stats.face_points > 0:  # the scan-line faces of the collected ground and obstacle returns
        pts = np.concatenate(stats.faces)
        use = np.ones(len(pts), dtype=np.bool_)
        h = np.concatenate(stats.face_heights)
        steps |= face_cells(
            model, spec, pts, cell_indices(pts, *spec.raster()), use, h, params.max_step
        ).ravel()
    if stats.image_steps is not None:
        steps |= stats.image_steps
    data = np.full(n, UNKNOWN, dtype=np.int8)
    data[n_ground > 0] = FREE
    data[(n_obstacle >= params.min_obstacle_points) | (drop.ravel() > 0) | steps] = OCCUPIED
    shape = spec.shape
    layers = {
        "points": (n_obstacle + n_ground).astype(np.float32).reshape(shape),
        "obstacle_points": n_obstacle.astype(np.float32).reshape(shape),
        "ground_points": n_ground.astype(np.float32).reshape(shape),
        **ground_layers_from(model, spec, cells.hmax, params.max_step, drop),
    }
    layers["step"] = np.maximum(layers["step"], steps.reshape(shape).astype(np.float32))
    per_label = stats.per_label
    n_points = stats.points
    result = {
        "points": float(n_points),
        "valid_points": float(n_points - per_label[PointLabel.INVALID]),
        "ground_points": float(per_label[PointLabel.GROUND]),
        "obstacle_points": float(per_label[PointLabel.OBSTACLE]),
        "negative_points": float(per_label[PointLabel.NEGATIVE]),
        "overhang_points": float(per_label[PointLabel.OVERHANG]),
        "ignored_points": float(per_label[PointLabel.IGNORED]),
        "outlier_points": float(stats.outliers),
        "out_of_range_points": float(stats.out_of_range),
        "negative_cells": float(np.count_nonzero(drop > 0)),
        "step_cells": float(np.count_nonzero(steps)),
    }
    extras = {"ground": "terrain", "terrain_cell_size": ter.cell_size}
    return OccupancyGrid(spec, data.reshape(shape), layers, None, "height", result, extras=extras)


HEIGHT_REDUCTION: CellReduction[HeightParams, HeightStats] = CellReduction(
    _extent, _stream_start, add_height, merge_height, finish_height, bytes_per_cell=16
)

HEIGHT_TERRAIN: TerrainReduction[HeightParams, TerrainHeightStats] = TerrainReduction(
    range_mask,
    _extent,
    start_terrain_height,
    add_terrain_height,
    finish_terrain_height,
    bytes_per_cell=GroundCells.BYTES_PER_CELL + 8,
)

HEIGHT = Method(
    "height",
    HeightParams,
    run_height,
    "height band above the ground: a flat plane or the local terrain",
    reduction=HEIGHT_REDUCTION,
    terrain=HEIGHT_TERRAIN,
)
