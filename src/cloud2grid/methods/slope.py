"""``slope``: Cloud_To_Map done right — surface slope per point, one vote per point, per cell.

1. Every point gets a surface normal from its neighbours within ``search_radius``
   (``cloud2grid.methods.normals``: image-space windows on H × W frames, PCL radius
   search on a voxel grid otherwise, or the cloud's own ``normal_x/y/z``).
2. Its slope is the angle between normal and ground normal g, ``acos(|n · g|)``
   — the absolute value makes it independent of the normal's sign, so clouds with
   no single viewpoint (accumulated maps) work.
3. A point steeper than ``deviation`` degrees votes +1 (obstacle) in its cell,
   any other −1 (traversable). With ``ground_tolerance`` > 0, a point less than
   that above its cell's lowest point never votes obstacle (kerbs below a step
   height, the foot of a slope). The step test (``step_test``, on with the terrain): a point
   at least ``step_height`` (default ``max_step``) above the ground is an obstacle whatever
   its slope, and its cell is occupied whatever the votes of the ground beside it.
4. A cell with at least ``min_points`` votes is occupied (100) when its vote sum
   is greater than ``buffer`` and free (0) otherwise — equality is free (the
   reference left such cells unset). Cells with fewer votes, and cells no point
   fell in, are unknown (−1).

Heights are measured along g: ``h = p · g − ground_z``. Points with ``h >
max_obstacle_height`` (ceilings, overhangs, tree crowns) are ignored: no
normal, no vote. For g ≠ +z the grid lies in the *levelled frame*: the cloud's
frame turned by the smallest rotation that takes g to +z (``extras
['levelling_rotation']``); the default g = +z keeps the cloud's frame.
"""

from __future__ import annotations

import math
import time
from typing import Any, ClassVar, Literal

import numpy as np
import numpy.typing as npt
from pydantic import Field, field_validator, model_validator

from cloud2grid.core.cloud import PointCloud
from cloud2grid.core.errors import ConfigError, EmptyCloudError, MissingFieldsError
from cloud2grid.core.grid import FREE, OCCUPIED, UNKNOWN, GridSpec, OccupancyGrid
from cloud2grid.core.labels import PointLabel
from cloud2grid.kernels.binning import cell_indices
from cloud2grid.kernels.slope import select_levelled, vote_slopes
from cloud2grid.methods.base import Extent, Method, Tiling, fit_grid, range_mask
from cloud2grid.methods.ground import (
    GroundedParams,
    GroundModel,
    fit_ground,
    ground_layers,
    image_face_cells,
    negative_cells,
    steps_on_grid,
)
from cloud2grid.methods.normals import (
    DEFAULT_IMAGE_BLOCK,
    DEFAULT_IMAGE_STRIDE,
    DEFAULT_MAX_DEPTH_JUMP,
    DEFAULT_VOXEL_FRACTION,
    NormalField,
    NormalOptions,
    normal_field_of,
)

__all__ = ["SLOPE", "SlopeParams", "levelling_rotation", "run_slope"]


class SlopeParams(GroundedParams):
    """Parameters of the ``slope`` method. Reference = jacobhuesman/cloud_to_map's node parameters."""

    resolution_alias: ClassVar[str | None] = "cell_resolution"

    cell_resolution: float | None = Field(
        None,
        gt=0,
        description="the reference's name for resolution, m/cell: when set it replaces resolution "
        "(an error if both are set to different non-default values)",
    )
    search_radius: float = Field(
        0.06, gt=0, description="neighbourhood radius for the surface normals, m (reference: search_radius)"
    )
    deviation: float = Field(
        45.0,
        gt=0,
        le=90,
        description="slope cutoff, DEGREES: steeper points vote obstacle (reference: deviation, in radians there)",
    )
    buffer: int = Field(
        0,
        description="a cell is occupied when its vote sum is greater than this, else free (reference: buffer)",
    )
    min_points: int = Field(1, ge=1, description="votes a cell needs before it is decided; fewer = unknown")
    ground_normal: tuple[float, float, float] = Field(
        (0.0, 0.0, 1.0),
        description="ground normal (up) in the cloud's frame, any length; e.g. 0,-1,0 for a camera optical frame",
    )
    ground_z: float = Field(
        0.0, description="ground height along the ground normal, m (for the clearance band)"
    )
    max_obstacle_height: float | None = Field(
        None,
        description="points higher than this above ground_z are ignored (overhangs, ceilings), m; unset = no band",
    )
    step_test: bool | None = Field(
        None,
        description="points at least max_step above the ground vote obstacle whatever their slope (box "
        "lids, desks, roofs, curbs); unset = on with ground_model: terrain, off with ground_model: plane",
    )
    step_height: float | None = Field(
        None,
        gt=0,
        description="the step test's height: points at least this above the ground are obstacles whatever their "
        "slope, m; unset = max_step (the terrain's climb limit); the airborne preset sets the height method's "
        "min_obstacle_height (low vegetation stands lower than the terrain may climb)",
    )
    ground_tolerance: float = Field(
        0.0,
        ge=0,
        description="points less than this above their cell's lowest point never vote obstacle (step height), m; 0 = off",
    )
    normals: Literal["auto", "organized", "radius", "cloud"] = Field(
        "auto",
        description="normal estimator: organized (image windows, H x W clouds), radius (PCL radius search), "
        "cloud (the cloud's normal_x/y/z fields); auto = organized when the cloud is H x W, else radius",
    )
    max_nn: int | None = Field(
        None, ge=3, description="radius normals: at most this many nearest neighbours within the radius"
    )
    voxel_fraction: float = Field(
        DEFAULT_VOXEL_FRACTION,
        ge=0,
        le=2,
        description="radius normals: voxel leaf = this x search_radius, each point takes its voxel's normal; 0 = every point",
    )
    image_block: int = Field(
        DEFAULT_IMAGE_BLOCK,
        ge=1,
        description="organized normals: one normal per block of this many pixels square",
    )
    image_stride: int = Field(
        DEFAULT_IMAGE_STRIDE,
        ge=1,
        description="organized normals: sample every n-th pixel of every n-th row (1 = all)",
    )
    image_window: int | None = Field(
        None,
        ge=0,
        description="organized normals: fixed window half-size, px; unset = search_radius at the pixel's range",
    )
    normal_sigmas: float = Field(
        0.0,
        ge=0,
        description="ground_model: terrain, organized normals with terrain.range_noise — a normal whose slope lies "
        "within this many standard deviations of its depth noise (range_noise x range² along the rays, across "
        "the plane, over the window's spread) of the cutoff is no evidence of the slope: its points take their "
        "terrain cell's plane slope (far from a depth camera a few pixels cannot tell 30° from 45°); 0 = off",
    )
    max_depth_jump: float = Field(
        DEFAULT_MAX_DEPTH_JUMP,
        gt=0,
        description="organized normals: a range step above this x range per pixel is a discontinuity, m/m",
    )

    @field_validator("ground_normal")
    @classmethod
    def _unit_ground_normal(cls, v: tuple[float, float, float]) -> tuple[float, float, float]:
        g = np.asarray(v, dtype=np.float64)
        norm = float(np.linalg.norm(g))
        if not (np.all(np.isfinite(g)) and norm > 1e-12):
            raise ValueError(f"ground_normal must be a finite non-zero vector, got {list(v)}")
        x, y, z = (float(c) for c in g / norm)
        return (x, y, z)

    @model_validator(mode="after")
    def _check_image(self) -> SlopeParams:
        if self.image_stride > self.image_block:
            raise ValueError("image_stride must not exceed image_block")
        if self.max_obstacle_height is not None and not self.max_obstacle_height > 0:
            raise ValueError("max_obstacle_height must be > 0 m above ground_z")
        return self


def levelling_rotation(g: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """(3, 3) smallest rotation R with R @ g = +z, for a unit vector g (identity for g = +z;
    a half turn about x for g = −z)."""
    gx, gy, gz = (float(c) for c in np.asarray(g, dtype=np.float64))
    if gz <= -1.0 + 1e-12:
        return np.diag([1.0, -1.0, -1.0])
    vx, vy = gy, -gx  # g × z
    k = np.array([[0.0, 0.0, vy], [0.0, 0.0, -vx], [-vy, vx, 0.0]])
    rot: npt.NDArray[np.float64] = np.eye(3) + k + (k @ k) / (1.0 + gz)
    return rot


def _cloud_normals(cloud: PointCloud, use: npt.NDArray[np.bool_]) -> NormalField:
    f = cloud.fields
    if all(k in f for k in ("normal_x", "normal_y", "normal_z")):
        n = np.stack(
            [np.asarray(f[k], dtype=np.float32).reshape(-1) for k in ("normal_x", "normal_y", "normal_z")],
            axis=1,
        )
    elif "normal" in f and np.shape(f["normal"]) == (len(cloud), 3):
        n = np.asarray(f["normal"], dtype=np.float32)
    else:
        raise MissingFieldsError(
            "normals='cloud' needs normal_x, normal_y, normal_z fields (or an (N, 3) 'normal')"
        )
    with np.errstate(invalid="ignore", divide="ignore"):
        n = n / np.linalg.norm(n, axis=1, keepdims=True)
    index = np.where(use, np.arange(len(cloud)), -1).astype(np.int64)
    return NormalField(np.ascontiguousarray(n, dtype=np.float32), index, None, use, "cloud")


def _normals(
    cloud: PointCloud, use: npt.NDArray[np.bool_], params: SlopeParams, range_noise: float = 0.0
) -> NormalField:
    if params.normals == "cloud":
        return _cloud_normals(cloud, use)
    options = NormalOptions(
        params.search_radius, params.max_nn, params.voxel_fraction,
        "auto" if params.normals == "auto" else params.normals == "organized",
        params.image_block, params.image_stride, params.image_window, params.max_depth_jump,
        range_noise=range_noise,
    )  # fmt: skip
    return normal_field_of(cloud, use, options)


def _undecided_slopes(
    field: NormalField, rep_slope: npt.NDArray[np.float32], params: SlopeParams, model: GroundModel,
    xyz: npt.NDArray[np.float32], fallback: npt.NDArray[np.float32],
) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.float32]]:  # fmt: skip
    """(rep_slope, fallback) with the normals too noisy to tell their slope from the cutoff
    (``normal_sigmas``) dropped, and their points' fallback the slope of their terrain cell's own plane
    (its central differences where the cell has none: across a ramp's side face those are steep)."""
    assert field.spread is not None and model.terrain is not None
    with np.errstate(invalid="ignore"):
        sd = np.degrees(field.spread.astype(np.float64))
        noisy = np.abs(rep_slope.astype(np.float64) - params.deviation) < params.normal_sigmas * sd
    if not noisy.any():
        return rep_slope, fallback
    rep = np.where(noisy, np.float32(np.nan), rep_slope).astype(np.float32)
    if field.layout is not None:  # the noisy blocks' pixels, block by block
        h, w, block = field.layout
        wb = -(-w // block)
        grid = noisy.reshape(-1, wb).repeat(block, axis=0).repeat(block, axis=1)[:h, :w]
        mine = grid.ravel() & field.valid
    else:
        idx = field.point_index()
        mine = (idx >= 0) & noisy[np.maximum(idx, 0)]
    ter = model.terrain
    pts = np.flatnonzero(mine)
    flat, inside = ter.cells_of(xyz[pts])
    pts = pts[inside]
    g = ter.gradient.reshape(2, -1)[:, flat[inside]].astype(np.float64)
    with np.errstate(invalid="ignore"):
        plane = np.degrees(np.arctan(np.hypot(g[0], g[1])))
    out = fallback.copy()
    out[pts] = np.where(np.isfinite(plane), plane, fallback[pts])
    return rep, out


def _rotation(params: SlopeParams) -> npt.NDArray[np.float64] | None:
    g = np.asarray(params.ground_normal, dtype=np.float64)
    return None if g[2] >= 1.0 - 1e-12 else levelling_rotation(g)


def _select(
    cloud: PointCloud, params: SlopeParams
) -> tuple[npt.NDArray[np.bool_], npt.NDArray[np.float32], int]:
    """(N,) the points that vote (finite, in range, below the band top), their levelled x, y
    bounds as (2, 3) [min, max] and their count."""
    ranged = params.min_range > 0 or params.max_range is not None
    keep = range_mask(cloud, params) if ranged else None
    zmax = math.inf
    if params.max_obstacle_height is not None and params.ground_model == "plane":
        zmax = params.ground_z + params.max_obstacle_height  # against the terrain the band comes later
    return select_levelled(cloud.xyz, _rotation(params), keep, zmax)


def _fit(
    box: npt.NDArray[np.float32], count: int, params: SlopeParams, spec: GridSpec | None, frame_id: str
) -> GridSpec:
    if spec is None and params.extent is None and count == 0:
        raise EmptyCloudError(
            "no finite points left within the range limits and below max_obstacle_height "
            f"(min_range {params.min_range} m, max_range {params.max_range} m, "
            f"max_obstacle_height {params.max_obstacle_height} m above ground_z {params.ground_z} m)"
        )
    return fit_grid(PointCloud(box, frame_id=frame_id), params, spec)


def select_height(
    xyz: npt.NDArray[np.float32], rot: npt.NDArray[np.float64] | None
) -> npt.NDArray[np.float32]:
    """(N,) height of each point along the ground normal (its levelled z), m."""
    if rot is None:
        return xyz[:, 2]
    out: npt.NDArray[np.float32] = (xyz.astype(np.float64) @ rot[2]).astype(np.float32)
    return out


def run_slope(cloud: PointCloud, params: SlopeParams, spec: GridSpec | None = None) -> OccupancyGrid:
    """Classify points by slope and vote per cell; see the module docstring."""
    t0 = time.perf_counter()
    g = np.asarray(params.ground_normal, dtype=np.float64)
    rot = _rotation(params)
    terrain = params.ground_model != "plane"
    if terrain and rot is not None:
        raise ConfigError(
            "ground_model: terrain needs a z-up cloud (ground_normal 0,0,1): prepare it with a preset, "
            "--frame or --align-ground first"
        )
    use, box, count = _select(cloud, params)
    ground_z = params.ground_z
    above = None
    fallback = None
    model = None
    if terrain:
        model = fit_ground(cloud, params, use)
        if model.kind != "terrain":  # ground_model auto chose the floor plane
            terrain, ground_z, model = False, model.ground_z, None
    if model is not None:
        assert model.terrain is not None
        above = model.height_above(cloud.xyz)
        use &= ~model.terrain.outliers
        if params.max_obstacle_height is not None:
            with np.errstate(invalid="ignore"):
                use &= ~(above > np.float32(params.max_obstacle_height))  # overhangs do not vote
        if params.require_ground_evidence:
            flat, ok = model.terrain.cells_of(cloud.xyz)
            seen = np.zeros(len(cloud), dtype=np.bool_)
            seen[ok] = model.terrain.support.ravel()[flat[ok]]
            above = np.where(seen | ~np.isfinite(above), above, np.float32(np.inf)).astype(np.float32)
        fallback = model.terrain.slope_at(cloud.xyz)
    elif params.step_test:
        above = (select_height(cloud.xyz, rot) - np.float32(ground_z)).astype(np.float32)
    step_on = params.step_test if params.step_test is not None else terrain
    step_height = params.max_step if params.step_height is None else params.step_height
    spec = _fit(box, count, params, spec, cloud.frame_id)
    t1 = time.perf_counter()

    noise = params.terrain.range_noise if model is not None and params.normal_sigmas > 0 else 0.0
    field = _normals(cloud, use, params, noise)
    with np.errstate(invalid="ignore"):
        cos = np.minimum(np.abs(field.normals.astype(np.float64) @ g), 1.0)
    rep_slope = np.degrees(np.arccos(cos)).astype(np.float32)
    if field.spread is not None and model is not None and fallback is not None:
        rep_slope, fallback = _undecided_slopes(field, rep_slope, params, model, cloud.xyz, fallback)
    v = vote_slopes(
        cloud.xyz, use, *spec.raster(), field.index, field.layout, rep_slope,
        params.deviation, params.ground_tolerance, rot,
        above if step_on else None, step_height, fallback,
    )  # fmt: skip

    decided = v.points >= params.min_points
    data = np.full(spec.n_cells, UNKNOWN, dtype=np.int8)
    data[decided] = FREE
    data[decided & (v.votes > params.buffer)] = OCCUPIED
    idx = None
    if model is not None or (step_on and above is not None):
        levelled = cloud.xyz if rot is None else (cloud.xyz.astype(np.float64) @ rot.T).astype(np.float32)
        idx = cell_indices(levelled, *spec.raster())
    if step_on and above is not None and idx is not None:  # a step is not outvoted by the ground beside it
        with np.errstate(invalid="ignore"):
            stands = (v.labels == PointLabel.OBSTACLE) & (above.astype(np.float64) >= step_height)
        data[idx[stands & (idx >= 0)]] = OCCUPIED
    shape = spec.shape
    with np.errstate(invalid="ignore", divide="ignore"):
        mean_slope = (v.slope_sum / v.points).astype(np.float32)
    layers = {
        "votes": v.votes.astype(np.float32).reshape(shape),
        "obstacle_points": v.obstacle_points.astype(np.float32).reshape(shape),
        "points": v.points.astype(np.float32).reshape(shape),
        "mean_slope_deg": mean_slope.reshape(shape),
    }
    labels = v.labels
    if model is not None:
        assert idx is not None
        drop = negative_cells(model, spec, params, np.bincount(idx[idx >= 0], minlength=spec.n_cells) > 0)
        data[drop.ravel() > 0] = OCCUPIED
        h = model.height_above(cloud.xyz)
        steps = steps_on_grid(model, spec, cloud.xyz, idx, labels, params.max_step, h) if step_on else None
        if steps is not None and model.image_faces:
            steps |= image_face_cells(model, spec, cloud, use, params)
        if steps is not None:
            data[steps.ravel()] = OCCUPIED
        counted = (labels == PointLabel.GROUND) | (labels == PointLabel.OBSTACLE)
        layers.update(ground_layers(model, spec, idx, h, counted, params.max_step, drop))
        if steps is not None:
            layers["step"] = np.maximum(layers["step"], steps.astype(np.float32))
        assert model.terrain is not None
        over = model.terrain.outliers
        labels[over & (labels != PointLabel.INVALID)] = PointLabel.IGNORED
        if params.max_obstacle_height is not None:
            with np.errstate(invalid="ignore"):
                labels[(labels == PointLabel.IGNORED) & (h > params.max_obstacle_height)] = (
                    PointLabel.OVERHANG
                )
    t2 = time.perf_counter()
    per_label = v.per_label
    stats = {
        "points": float(len(cloud)),
        "valid_points": float(len(cloud) - per_label[PointLabel.INVALID]),
        "ground_points": float(per_label[PointLabel.GROUND]),
        "obstacle_points": float(per_label[PointLabel.OBSTACLE]),
        "ignored_points": float(per_label[PointLabel.IGNORED]),
        "no_normal_points": float(per_label[PointLabel.NO_NORMAL]),
        "normal_representatives": float(len(field.normals)),
        "time_ground_ms": (t1 - t0) * 1e3,
        "time_normals_votes_ms": (t2 - t1) * 1e3,
    }
    extras: dict[str, Any] = {"normals": field.method, "ground_model": params.ground_model}
    if rot is not None:
        extras["ground_normal"] = [float(c) for c in g]
        extras["levelling_rotation"] = rot.tolist()
    return OccupancyGrid(
        spec, data.reshape(shape), layers, labels, "slope", stats, {"slope_deg": v.slope_deg}, extras
    )


def _tile_margin(params: SlopeParams) -> float:
    """Overlap that makes a tile's normals those of the whole cloud: a point's voxel (one leaf),
    its centroid's neighbours (up to two radii away through the search grid's 3 x 3 x 3 cells)
    and their voxels (one more leaf); one more radius of slack."""
    if params.normals == "cloud":
        return params.resolution
    leaf = params.voxel_fraction * params.search_radius
    return 3.0 * params.search_radius + 2.0 * leaf


def _tile_select(
    cloud: PointCloud, params: SlopeParams
) -> tuple[npt.NDArray[np.bool_], npt.NDArray[np.float64], Extent]:
    if params.ground_model != "plane":
        raise ConfigError(
            "ground_model terrain needs the whole cloud at once (drops and steps look across tiles): "
            "convert in one pass (--no-stream), or use ground_model plane to stream"
        )
    use, box, count = _select(cloud, params)
    rot = _rotation(params)
    xyz = cloud.xyz.astype(np.float64)
    uv = xyz[:, :2] if rot is None else (xyz @ rot.T)[:, :2]
    return use, uv, (box[0].astype(np.float64), box[1].astype(np.float64), count)


def _tile_fit(extent: Extent | None, params: SlopeParams, frame_id: str) -> GridSpec:
    if extent is None:
        return _fit(np.zeros((2, 3), np.float32), 0, params, None, frame_id)
    lo, hi, count = extent
    box = np.array([lo, hi], dtype=np.float32)
    return _fit(box, count, params, None, frame_id)


def _tile_fields(params: SlopeParams) -> tuple[str, ...]:
    return ("normal_x", "normal_y", "normal_z") if params.normals == "cloud" else ()


def _tile_stats(labels: npt.NDArray[np.int64], points: int) -> dict[str, float]:
    return {
        "points": float(points),
        "valid_points": float(points),
        "ground_points": float(labels[PointLabel.GROUND]),
        "obstacle_points": float(labels[PointLabel.OBSTACLE]),
        "ignored_points": float(
            points - labels[PointLabel.GROUND] - labels[PointLabel.OBSTACLE] - labels[PointLabel.NO_NORMAL]
        ),
        "no_normal_points": float(labels[PointLabel.NO_NORMAL]),
    }


SLOPE = Method(
    "slope",
    SlopeParams,
    run_slope,
    "Cloud_To_Map: surface slope of every point against the ground normal, votes per cell",
    tiling=Tiling(_tile_margin, _tile_select, _tile_fit, _tile_fields, run_slope, _tile_stats),
)
