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
   height, the foot of a slope).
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
from typing import Any, ClassVar, Literal, NamedTuple

import numba as nb
import numpy as np
import numpy.typing as npt
from pydantic import Field, field_validator, model_validator

from cloud2grid.core.cloud import PointCloud
from cloud2grid.core.errors import EmptyCloudError, MissingFieldsError
from cloud2grid.core.grid import FREE, OCCUPIED, UNKNOWN, GridSpec, OccupancyGrid
from cloud2grid.core.labels import PointLabel
from cloud2grid.methods import register_method
from cloud2grid.methods.base import Method, MethodParams, fit_grid, range_mask
from cloud2grid.methods.normals import (
    DEFAULT_IMAGE_BLOCK,
    DEFAULT_IMAGE_STRIDE,
    DEFAULT_MAX_DEPTH_JUMP,
    DEFAULT_VOXEL_FRACTION,
    NormalField,
    normal_field_of,
)

__all__ = ["SlopeParams", "Votes", "levelling_rotation", "run_slope", "vote_slopes"]


class SlopeParams(MethodParams):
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


# PointLabel values as plain ints for the compiled loops
_INVALID, _GROUND, _OBSTACLE, _IGNORED, _NO_NORMAL = 0, 1, 2, 3, 4


Rot9 = tuple[float, float, float, float, float, float, float, float, float]
Perm = tuple[int, int, int]
Signs = tuple[float, float, float]


def _level(rot: npt.NDArray[np.float64] | None) -> tuple[int, Perm, Signs, Rot9]:
    """How the kernels level points, as scalars (kept in registers, where array elements would be
    reloaded for every point): mode 0 = as is (g = +z); 1 = signed axis permutation (axis-aligned
    g, e.g. an optical frame: ``p'[i] = sign[i] · p[perm[i]]``, exact); 2 = ``rot @ p``."""
    if rot is None:
        return 0, (0, 1, 2), (1.0, 1.0, 1.0), (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
    perm = np.argmax(np.abs(rot), axis=1)
    signs = np.sign(rot[np.arange(3), perm])
    mode = 1 if np.array_equal(np.abs(rot), np.eye(3)[perm]) else 2
    p0, p1, p2 = (int(v) for v in perm)
    s0, s1, s2 = (float(v) for v in signs)
    r = tuple(float(v) for v in rot.ravel())
    return mode, (p0, p1, p2), (s0, s1, s2), r  # type: ignore[return-value]


@nb.njit(cache=True, inline="always")
def _point(
    xyz: npt.NDArray[np.float32], k: int, mode: int, perm: Perm, signs: Signs, r: Rot9
) -> tuple[np.float32, np.float32, np.float32]:
    """Point k in the levelled frame, float32 like the cloud (see ``_level``)."""
    if mode == 0:
        return xyz[k, 0], xyz[k, 1], xyz[k, 2]
    if mode == 1:
        return (
            np.float32(signs[0]) * xyz[k, perm[0]],
            np.float32(signs[1]) * xyz[k, perm[1]],
            np.float32(signs[2]) * xyz[k, perm[2]],
        )
    x = xyz[k, 0]
    y = xyz[k, 1]
    z = xyz[k, 2]
    return (
        np.float32(r[0] * x + r[1] * y + r[2] * z),
        np.float32(r[3] * x + r[4] * y + r[5] * z),
        np.float32(r[6] * x + r[7] * y + r[8] * z),
    )


@nb.njit(cache=True, nogil=True)
def _select(
    xyz: npt.NDArray[np.float32],
    mode: int,
    perm: Perm,
    signs: Signs,
    rot: Rot9,
    keep: npt.NDArray[np.bool_],
    use_keep: bool,
    zmax: float,
) -> tuple[npt.NDArray[np.bool_], npt.NDArray[np.float32], int]:
    """One pass: (N,) finite points (within ``keep`` if used) whose levelled z ≤ zmax, and the
    levelled x, y bounds of those as a (2, 3) array [min, max] (z = 0): fits the grid the
    points would."""
    n = xyz.shape[0]
    use = np.empty(n, dtype=np.bool_)
    inf = np.float32(np.inf)
    x0 = y0 = inf
    x1 = y1 = -inf
    count = 0
    for k in range(n):  # branch-free: NaN holes in camera frames would defeat the predictor
        x, y, z = _point(xyz, k, mode, perm, signs, rot)
        ok = bool(math.isfinite(x) & math.isfinite(y) & math.isfinite(z) & (z <= zmax))
        if use_keep:
            ok = ok and bool(keep[k])
        use[k] = ok
        count += 1 if ok else 0
        x0 = min(x0, x if ok else inf)
        y0 = min(y0, y if ok else inf)
        x1 = max(x1, x if ok else -inf)
        y1 = max(y1, y if ok else -inf)
    box = np.array([[x0, y0, 0.0], [x1, y1, 0.0]], dtype=np.float32)
    return use, box, count


@nb.njit(cache=True, inline="always")
def _cell(x: np.float32, y: np.float32, g: npt.NDArray[np.float64], width: int, height: int) -> int:
    """Flat cell of (x, y), −1 outside: the arithmetic of ``kernels.binning.cell_indices``.
    g = (origin_x, origin_y, cos yaw, sin yaw, 1 / resolution)."""
    dx = x - g[0]
    dy = y - g[1]
    gx = math.floor((g[2] * dx + g[3] * dy) * g[4])
    gy = math.floor((-g[3] * dx + g[2] * dy) * g[4])
    if gx < 0 or gy < 0 or gx >= width or gy >= height:
        return -1
    return int(gy) * width + int(gx)


@nb.njit(cache=True, nogil=True)
def _vote(
    xyz: npt.NDArray[np.float32],
    mode: int,
    perm: Perm,
    signs: Signs,
    rot: Rot9,
    use: npt.NDArray[np.bool_],
    geom: npt.NDArray[np.float64],
    width: int,
    height: int,
    rep_index: npt.NDArray[np.int64],
    rows: int,
    cols: int,
    block: int,
    rep_slope: npt.NDArray[np.float32],
    deviation: float,
    tolerance: float,
) -> tuple[
    npt.NDArray[np.uint8],
    npt.NDArray[np.float32],
    npt.NDArray[np.int32],
    npt.NDArray[np.int32],
    npt.NDArray[np.int32],
    npt.NDArray[np.float64],
    npt.NDArray[np.int64],
]:
    n = xyz.shape[0]
    n_cells = width * height
    n_invalid = n_ground = n_obstacle = n_ignored = 0
    labels = np.empty(n, dtype=np.uint8)
    slope = np.empty(n, dtype=np.float32)
    votes = np.zeros(n_cells, dtype=np.int32)
    n_obst = np.zeros(n_cells, dtype=np.int32)
    n_pts = np.zeros(n_cells, dtype=np.int32)
    slope_sum = np.zeros(n_cells, dtype=np.float64)
    step = tolerance > 0.0
    low = np.full(n_cells if step else 0, np.inf, dtype=np.float32)
    if step:  # local ground: the lowest eligible point of each cell
        for k in range(n):
            if use[k]:
                x, y, z = _point(xyz, k, mode, perm, signs, rot)
                c = _cell(x, y, geom, width, height)
                if c >= 0 and z < low[c]:
                    low[c] = z
    by_block = block > 0  # organized: representative = pixel block (row-major), else rep_index
    wb = (cols + block - 1) // block if by_block else 0
    for v in range(rows):
        row = (v // block) * wb if by_block else 0
        bu = 0
        left = block
        for u in range(cols):
            k = v * cols + u
            if by_block:
                rep = row + bu
                left -= 1
                if left == 0:
                    left = block
                    bu += 1
            else:
                rep = rep_index[k]
            s = np.float32(np.nan)
            if not use[k]:
                finite = math.isfinite(xyz[k, 0]) and math.isfinite(xyz[k, 1]) and math.isfinite(xyz[k, 2])
                label = _IGNORED if finite else _INVALID
            else:
                x, y, z = _point(xyz, k, mode, perm, signs, rot)
                c = _cell(x, y, geom, width, height)
                if rep >= 0:
                    s = rep_slope[rep]
                if c < 0:
                    label = _IGNORED
                    s = np.float32(np.nan)
                elif math.isnan(s):
                    label = _NO_NORMAL
                else:
                    n_pts[c] += 1
                    slope_sum[c] += s
                    if s > deviation and not (step and z - low[c] < tolerance):
                        label = _OBSTACLE
                        votes[c] += 1
                        n_obst[c] += 1
                    else:
                        label = _GROUND
                        votes[c] -= 1
            labels[k] = label
            slope[k] = s
            n_invalid += label == _INVALID
            n_ground += label == _GROUND
            n_obstacle += label == _OBSTACLE
            n_ignored += label == _IGNORED
    per_label = np.array(
        [n_invalid, n_ground, n_obstacle, n_ignored, n - n_invalid - n_ground - n_obstacle - n_ignored]
    )
    return labels, slope, votes, n_obst, n_pts, slope_sum, per_label


class Votes(NamedTuple):
    """What ``vote_slopes`` found: per point and per cell (flat, row-major)."""

    labels: npt.NDArray[np.uint8]  #: (N,) PointLabel
    slope_deg: npt.NDArray[np.float32]  #: (N,) slope of each voting point, NaN for the others
    votes: npt.NDArray[np.int32]  #: (cells,) +1 per obstacle point, −1 per traversable point
    obstacle_points: npt.NDArray[np.int32]  #: (cells,) obstacle votes
    points: npt.NDArray[np.int32]  #: (cells,) votes cast
    slope_sum: npt.NDArray[np.float64]  #: (cells,) sum of the voters' slopes, degrees
    per_label: npt.NDArray[np.int64]  #: (5,) points per PointLabel


def vote_slopes(
    xyz: npt.NDArray[np.float32],
    use: npt.NDArray[np.bool_],
    spec: GridSpec,
    field: NormalField,
    rep_slope: npt.NDArray[np.float32],
    deviation: float,
    tolerance: float = 0.0,
    rot: npt.NDArray[np.float64] | None = None,
) -> Votes:
    """Label every point and sum the votes per cell of ``spec``.

    Args:
        xyz: (N, 3) points, m; ``rot @ p`` is their levelled position (z along the ground
            normal; ``rot`` None = already levelled).
        use: (N,) True for the points that may vote (finite, in range, in the band).
        spec: the grid; points outside it are ignored.
        field: the normals; ``rep_slope`` holds the slope of each of its representatives.
        rep_slope: (M,) float32 slope per representative, degrees, NaN where no normal.
        deviation: slope cutoff, degrees (strictly steeper = obstacle).
        tolerance: step height, m: points lower than this above their cell's lowest
            eligible point are traversable whatever their slope (0 = off).
        rot: (3, 3) levelling rotation.
    """
    if field.layout is not None:
        rows, cols, block = field.layout
        rep_index = np.empty(0, dtype=np.int64)
    else:
        assert field.index is not None
        rows, cols, block = 1, len(xyz), 0
        rep_index = field.index
    geom = np.array(
        [
            spec.origin_x,
            spec.origin_y,
            math.cos(spec.origin_yaw),
            math.sin(spec.origin_yaw),
            1.0 / spec.resolution,
        ]
    )
    return Votes(
        *_vote(
            np.ascontiguousarray(xyz, dtype=np.float32),
            *_level(rot),
            use,
            geom,
            spec.width,
            spec.height,
            rep_index,
            rows,
            cols,
            block,
            np.ascontiguousarray(rep_slope, dtype=np.float32),
            float(deviation),
            float(tolerance),
        )
    )


def _normals(cloud: PointCloud, use: npt.NDArray[np.bool_], params: SlopeParams) -> NormalField:
    if params.normals == "cloud":
        return _cloud_normals(cloud, use)
    return normal_field_of(
        cloud,
        use,
        params.search_radius,
        max_nn=params.max_nn,
        voxel_fraction=params.voxel_fraction,
        organized="auto" if params.normals == "auto" else params.normals == "organized",
        image_block=params.image_block,
        image_stride=params.image_stride,
        image_window=params.image_window,
        max_depth_jump=params.max_depth_jump,
    )


def run_slope(cloud: PointCloud, params: SlopeParams, spec: GridSpec | None = None) -> OccupancyGrid:
    """Classify points by slope and vote per cell; see the module docstring."""
    g = np.asarray(params.ground_normal, dtype=np.float64)
    rot = None if g[2] >= 1.0 - 1e-12 else levelling_rotation(g)
    ranged = params.min_range > 0 or params.max_range is not None
    keep = range_mask(cloud, params) if ranged else np.empty(0, dtype=np.bool_)
    zmax = math.inf if params.max_obstacle_height is None else params.ground_z + params.max_obstacle_height
    use, box, count = _select(cloud.xyz, *_level(rot), keep, ranged, zmax)
    if spec is None and params.extent is None and count == 0:
        raise EmptyCloudError(
            "no finite points left within the range limits and below max_obstacle_height "
            f"(min_range {params.min_range} m, max_range {params.max_range} m, "
            f"max_obstacle_height {params.max_obstacle_height} m above ground_z {params.ground_z} m)"
        )
    spec = fit_grid(PointCloud(box, frame_id=cloud.frame_id), params, spec)

    field = _normals(cloud, use, params)
    with np.errstate(invalid="ignore"):
        cos = np.minimum(np.abs(field.normals.astype(np.float64) @ g), 1.0)
    rep_slope = np.degrees(np.arccos(cos)).astype(np.float32)
    v = vote_slopes(cloud.xyz, use, spec, field, rep_slope, params.deviation, params.ground_tolerance, rot)

    decided = v.points >= params.min_points
    data = np.full(spec.n_cells, UNKNOWN, dtype=np.int8)
    data[decided] = FREE
    data[decided & (v.votes > params.buffer)] = OCCUPIED
    shape = spec.shape
    with np.errstate(invalid="ignore", divide="ignore"):
        mean_slope = (v.slope_sum / v.points).astype(np.float32)
    layers = {
        "votes": v.votes.astype(np.float32).reshape(shape),
        "obstacle_points": v.obstacle_points.astype(np.float32).reshape(shape),
        "points": v.points.astype(np.float32).reshape(shape),
        "mean_slope_deg": mean_slope.reshape(shape),
    }
    per_label = v.per_label
    stats = {
        "points": float(len(cloud)),
        "valid_points": float(len(cloud) - per_label[PointLabel.INVALID]),
        "ground_points": float(per_label[PointLabel.GROUND]),
        "obstacle_points": float(per_label[PointLabel.OBSTACLE]),
        "ignored_points": float(per_label[PointLabel.IGNORED]),
        "no_normal_points": float(per_label[PointLabel.NO_NORMAL]),
        "normal_representatives": float(len(field.normals)),
    }
    extras: dict[str, Any] = {"normals": field.method}
    if rot is not None:
        extras["ground_normal"] = [float(c) for c in g]
        extras["levelling_rotation"] = rot.tolist()
    return OccupancyGrid(
        spec, data.reshape(shape), layers, v.labels, "slope", stats, {"slope_deg": v.slope_deg}, extras
    )


SLOPE = register_method(
    Method(
        "slope",
        SlopeParams,
        run_slope,
        "Cloud_To_Map: surface slope of every point against the ground normal, votes per cell",
    )
)
