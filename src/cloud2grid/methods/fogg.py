"""``fogg``: Fast Occupancy Grid Generation (mit-drl/fogg) done right.

The cloud is expected in a gravity-aligned, z-up frame with the ground at
``ground_z`` (what the frames/ground alignment produces); ``sensor_pose`` is
the sensor's pose in it (the frame origin, axes unrotated, when unknown).

1. **Range filter**: keep points whose forward depth — the distance along the
   sensor's viewing axis, ``depth_axis`` of ``sensor_pose`` (x for body-convention
   poses, REP-103 ``camera_link`` and ``kinect_frame``; z for optical-frame
   poses) — or, with ``range_mode: euclidean``, whose distance from the sensor
   lies in [depth_min, depth_max]; the shared min/max_range apply too.
2. **Ground cut and clearance band** (the reference has neither): points within
   ``ground_tolerance`` of the ground plane (down to ``ground_below`` under it, when set)
   are ground (free-space evidence) —
   or, with ``ground_test: normals``, points whose surface normal is within
   ``ground_max_slope`` of vertical and that lie at most ``ground_max_height``
   above ``ground_z`` (ramps, uneven floors; normals from
   ``cloud2grid.methods.normals``, the slope method's estimator); points more
   than ``max_obstacle_height`` above ground and points below the ground band are
   ignored; the rest are obstacle points. On the terrain (``ground_model`` terrain)
   with depth noise (``terrain.range_noise``, camera presets) a point within three
   standard deviations of it (3 × range_noise × range²) lies on it, whatever
   ``ground_tolerance`` — the height method's least obstacle height at that range.
3. **Voxel grid** (PCL VoxelGrid): obstacle points → one centroid per voxel of
   leaf_x × leaf_y × leaf_z with at least ``min_points_per_voxel`` points. With
   ``voxel_frame: sensor`` the lattice is the sensor's optical frame at the sensor
   origin (x right, y down, z forward — the frame the reference ran VoxelGrid in,
   so leaf_z is the leaf along the viewing axis), with ``cloud`` the cloud's axes.
4. **Euclidean clusters** (PCL EuclideanClusterExtraction) of the centroids:
   chains of neighbours at most ``cluster_tolerance`` apart. Cluster sizes count
   voxels, like PCL's. Clusters smaller than ``min_cluster_size`` are noise;
   clusters larger than ``max_cluster_size`` are kept and flagged ``oversize``
   (PCL drops them silently — with the floor in view that was every obstacle).
5. **Footprints** of the clusters on the ground plane: ``rectangle`` (the
   minimum-area rectangle, as the reference's cv2.minAreaRect), ``convex_hull``
   or ``cells`` (only the cells the cluster's points fall in), grown by
   ``footprint_padding`` (default half a leaf: centroids sit inside the surface
   they sample). Oversize clusters (walls, furniture chains) get ``cells``
   unless ``oversize: footprint``. Footprints are rasterized conservatively:
   every cell a footprint touches is occupied.
6. **Three states**: occupied (100) inside footprints and wherever an obstacle
   point falls (noise too, unless ``noise: unknown``); free (0) where ground
   points fell and — when the sensor pose is known — along 2D rays from the
   sensor to every observed cell up to the first occupied (or noise) cell;
   unknown (−1) elsewhere. A cell holding an obstacle point is never free.

Outputs: the grid; per point a ``PointLabel`` and ``point_fields["cluster"]``
(int32 cluster id, −1 for ground, noise and ignored points); one record per
cluster in ``extras["clusters"]``; layers ``ground_points``,
``obstacle_points``, ``noise_points``, ``footprint``, ``ray_free``.

The grid: ``spec`` if given, else ``extent``, else — as the reference's
occ_width/occ_height (metres) — ``occ_height`` m from the sensor forward along
its heading by ``occ_width`` m across it, centred on the heading line (the grid
turns with the heading), else fitted to the ground and obstacle points, the
footprints and the sensor position (+ ``margin``); footprint parts outside a
fixed grid are clipped.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any, ClassVar, Literal

import numpy as np
import numpy.typing as npt
from pydantic import Field, model_validator

from cloud2grid.core.cloud import PointCloud
from cloud2grid.core.errors import EmptyCloudError
from cloud2grid.core.grid import FREE, OCCUPIED, UNKNOWN, GridSpec, OccupancyGrid
from cloud2grid.core.labels import PointLabel
from cloud2grid.kernels.binning import cell_indices
from cloud2grid.kernels.clusters import cluster_footprints, convex_hull, euclidean_clusters, group_by_label
from cloud2grid.kernels.raster import bin_labelled_points, fill_convex_polygons
from cloud2grid.kernels.raycast import cast_free
from cloud2grid.kernels.voxel import CLOUD_FRAME, BandFilter, BandVoxels, VoxelFrame, classify_voxelize
from cloud2grid.methods.base import Method, fit_grid, range_mask
from cloud2grid.methods.ground import (
    GroundedParams,
    GroundModel,
    fit_ground,
    ground_layers,
    image_face_cells,
    negative_cells,
    steps_on_grid,
)

__all__ = ["FoggParams", "run_fogg"]


class FoggParams(GroundedParams):
    """Parameters of the ``fogg`` method (metres unless stated). Reference = mit-drl/fogg's node parameters."""

    resolution_alias: ClassVar[str | None] = "occ_resolution"

    occ_resolution: float | None = Field(
        None,
        gt=0,
        description="the reference's name for resolution, m/cell: when set it replaces resolution "
        "(an error if both are set to different non-default values)",
    )
    occ_width: float | None = Field(
        None,
        gt=0,
        description="grid extent across the sensor's heading, half to each side, m (reference: occ_width); "
        "set with occ_height; unset = fit the grid to the data",
    )
    occ_height: float | None = Field(
        None,
        gt=0,
        description="grid extent along the sensor's heading, from the sensor forward, m (reference: occ_height)",
    )
    range_mode: Literal["depth", "euclidean"] = Field(
        "depth",
        description="depth = distance along the sensor's viewing axis (the reference's optical-axis depth); "
        "euclidean = distance from the sensor",
    )
    depth_axis: Literal["x", "z"] = Field(
        "x",
        description="viewing axis of sensor_pose: x for body-convention poses (REP-103 camera_link), "
        "z for optical-frame poses; with no pose, that axis of the cloud frame",
    )
    depth_min: float = Field(
        0.0, ge=0, description="keep points at least this deep / far, m (reference: depth_min)"
    )
    depth_max: float | None = Field(
        1.8,
        gt=0,
        description="keep points at most this deep / far, m; unset = no limit (reference: depth_max)",
    )
    leaf_x: float = Field(
        0.03, gt=0, description="voxel leaf along the lattice's x axis, m (reference: leaf_x)"
    )
    leaf_y: float = Field(
        0.03, gt=0, description="voxel leaf along the lattice's y axis, m (reference: leaf_y)"
    )
    leaf_z: float = Field(
        0.01,
        gt=0,
        description="voxel leaf along the lattice's z axis (the viewing axis in the sensor lattice), m",
    )
    voxel_frame: Literal["sensor", "cloud"] = Field(
        "sensor",
        description="voxel lattice: sensor = the sensor's optical axes (x right, y down, z forward) at the sensor, "
        "as the reference; cloud = the cloud frame's axes and origin",
    )
    min_points_per_voxel: int = Field(
        1, ge=1, description="voxels with fewer points are dropped (their points are noise)"
    )
    cluster_tolerance: float = Field(
        0.03,
        gt=0,
        description="neighbour distance that joins two voxels into one cluster, m (reference); at or below "
        "leaf_x/leaf_y, neighbouring centroids sit right at the limit and surfaces split (0.05 is robust)",
    )
    min_cluster_size: int = Field(
        400, ge=1, description="clusters with fewer voxels are noise: no footprint, cluster id -1 (reference)"
    )
    max_cluster_size: int = Field(
        5000, ge=1, description="clusters with more voxels are flagged oversize, never dropped (reference)"
    )
    ground_test: Literal["plane", "normals"] = Field(
        "plane",
        description="ground test: plane = within ground_tolerance of ground_z; normals = surface slope "
        "(the slope method's normal test) at most ground_max_slope and at most ground_max_height high",
    )
    ground_z: float = Field(0.0, description="height of the ground plane in the cloud's z-up frame, m")
    ground_tolerance: float = Field(
        0.02,
        gt=0,
        description="points within this of the ground plane are ground (free evidence), m; also the "
        "depth of the band kept below it",
    )
    ground_below: float | None = Field(
        None,
        gt=0,
        description="depth of the band kept below the ground: points down to this below it are in the band "
        "(ground, or obstacles over unseen ground), m; unset = ground_tolerance. The airborne preset keeps "
        "max_drop, as the terrain rules do (a terrain on a steep hillside lies a little above returns)",
    )
    ground_max_slope: float = Field(
        15.0,
        gt=0,
        le=90,
        description="ground_test: normals — steepest traversable surface, DEGREES from level",
    )
    ground_max_height: float = Field(
        0.3,
        gt=0,
        description="ground_test: normals — traversable surfaces higher than this above ground_z are obstacles "
        "(table tops), m",
    )
    normal_radius: float = Field(
        0.06, gt=0, description="ground_test: normals — neighbourhood radius of the surface normals, m"
    )
    max_obstacle_height: float = Field(
        2.0, description="points higher than this above ground are ignored (clearance band top), m"
    )
    footprint: Literal["rectangle", "convex_hull", "cells"] = Field(
        "rectangle",
        description="cluster footprint: rectangle (minimum-area, the reference), convex_hull (tighter) "
        "or cells (only the cells its points fall in)",
    )
    footprint_padding: float | None = Field(
        None,
        ge=0,
        description="grow footprints by this on every side before filling, m; unset = half the larger xy leaf "
        "(voxel centroids sit up to half a leaf inside the surface they sample)",
    )
    oversize: Literal["cells", "footprint"] = Field(
        "cells",
        description="clusters above max_cluster_size: cells = occupy only the cells their points fall in "
        "(a wall's rectangle would cover the room), footprint = like the others",
    )
    noise: Literal["occupied", "unknown"] = Field(
        "occupied",
        description="cells holding only noise points (small clusters, dropped voxels): occupied, or unknown; "
        "never free",
    )
    raycast: bool = Field(
        True,
        description="mark cells free along 2D rays from the sensor to observed cells (needs the sensor pose)",
    )

    @model_validator(mode="after")
    def _check(self) -> FoggParams:
        if self.depth_max is not None and not self.depth_max > self.depth_min:
            raise ValueError("depth_max must be greater than depth_min")
        if self.min_cluster_size > self.max_cluster_size:
            raise ValueError("min_cluster_size must not exceed max_cluster_size")
        if not self.max_obstacle_height > self.ground_tolerance:
            raise ValueError("max_obstacle_height must be greater than ground_tolerance")
        if self.ground_below is not None and self.ground_below < self.ground_tolerance:
            raise ValueError("ground_below must not be less than ground_tolerance")
        if (self.occ_width is None) != (self.occ_height is None):
            raise ValueError("set occ_width and occ_height together (or neither, to fit the grid)")
        if self.occ_width is not None and self.extent is not None:
            raise ValueError("set either extent or occ_width/occ_height, not both")
        return self


# ---------------------------------------------------------------- sensor geometry


def _sensor(
    cloud: PointCloud, params: FoggParams
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64], bool]:
    """(origin (3,), rotation (3, 3), known): the sensor pose, or the frame origin when unknown."""
    if cloud.sensor_pose is None:
        return np.zeros(3), np.eye(3), False
    return cloud.sensor_pose[:3, 3].copy(), cloud.sensor_pose[:3, :3].copy(), True


def _traversable(cloud: PointCloud, params: FoggParams) -> npt.NDArray[np.uint8] | None:
    """Per point 1 = surface no steeper than ground_max_slope, 0 = steeper, 2 = no normal; None for
    the plane test. Normals from ``cloud2grid.methods.normals`` (image windows on H × W frames)."""
    if params.ground_test != "normals":
        return None
    from cloud2grid.methods.normals import estimate_normals

    nz = np.abs(estimate_normals(cloud, params.normal_radius)[:, 2])
    flat = nz >= np.float32(math.cos(math.radians(params.ground_max_slope)))
    out: npt.NDArray[np.uint8] = flat.astype(np.uint8)
    out[np.isnan(nz)] = 2
    return out


def _above_terrain(
    cloud: PointCloud,
    model: GroundModel,
    trav: npt.NDArray[np.uint8] | None,
    origin: npt.NDArray[np.float64],
    params: FoggParams,
) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.uint8], npt.NDArray[np.float64]]:
    """The cloud with z replaced by the height above the terrain (NaN over unknown terrain and for
    impossible returns), the traversable flags with points over unseen ground made obstacles,
    and the sensor at its height above the terrain."""
    ter = model.terrain
    assert ter is not None
    work = cloud.xyz.copy()
    h = ter.height_above(cloud.xyz)
    h[ter.outliers] = np.nan
    noise = model.range_noise
    if noise > 0 and model.sensor is not None:
        # depth noise: a point within 3 sigma (noise x range²) of the terrain lies on it, the height
        # method's least obstacle height at that range (beyond ground_tolerance)
        d = cloud.xyz.astype(np.float64) - model.sensor[:3]
        with np.errstate(invalid="ignore"):
            allow = 3.0 * noise * np.einsum("ij,ij->i", d, d)
            on = (np.abs(h) <= allow) & (allow > params.ground_tolerance)
        h[on] = 0.0
    work[:, 2] = h
    out = np.full(len(cloud), 2, dtype=np.uint8) if trav is None else trav.copy()
    if params.require_ground_evidence:
        flat, ok = ter.cells_of(cloud.xyz)
        seen = np.zeros(len(cloud), dtype=np.bool_)
        seen[ok] = ter.support.ravel()[flat[ok]]
        out[~seen & np.isfinite(h)] = 0
    o = origin.copy()
    below = ter.at(origin[None, :2])[0]
    if np.isfinite(below):
        o[2] -= below
    return work, out, o


def _lift_below(
    work: npt.NDArray[np.float32], copy: bool, ground_z: float, params: FoggParams
) -> npt.NDArray[np.float32]:
    """``work`` with the points between ``ground_below`` and ``ground_tolerance`` below the ground
    lifted to the band's foot (``ground_below``), so that the band keeps them."""
    assert params.ground_below is not None
    out = work.copy() if copy else work
    z = out[:, 2]
    foot = np.float32(ground_z - params.ground_tolerance)
    if float(foot) < ground_z - params.ground_tolerance:  # the band's float64 test must keep it
        foot = np.nextafter(foot, np.float32(np.inf))
    with np.errstate(invalid="ignore"):
        lift = (z < foot) & (z >= np.float32(ground_z - params.ground_below))
    z[lift] = foot
    return out


def _band(
    params: FoggParams, origin: npt.NDArray[np.float64], forward: npt.NDArray[np.float64]
) -> BandFilter:
    axis = forward if params.range_mode == "depth" else np.zeros(3)
    o = (float(origin[0]), float(origin[1]), float(origin[2]))
    return BandFilter(
        origin=o,
        axis=(float(axis[0]), float(axis[1]), float(axis[2])),
        depth_min=params.depth_min,
        depth_max=math.inf if params.depth_max is None else params.depth_max,
        range_min=params.min_range,
        range_max=math.inf if params.max_range is None else params.max_range,
        ground_z=params.ground_z,
        ground_tolerance=params.ground_tolerance,
        max_height=params.max_obstacle_height,
        ground_max_height=params.ground_max_height,
    )


def _lattice(params: FoggParams, origin: npt.NDArray[np.float64], rot: npt.NDArray[np.float64]) -> VoxelFrame:
    """The voxel lattice: the sensor's optical axes at the sensor, or the cloud frame."""
    if params.voxel_frame == "cloud":
        return CLOUD_FRAME
    # an optical pose already has the axes; body axes: x right = −y, y down = −z, z forward = x
    axes = rot.T if params.depth_axis == "z" else np.stack([-rot[:, 1], -rot[:, 2], rot[:, 0]])
    rows = tuple(tuple(float(v) for v in row) for row in axes)
    return VoxelFrame((float(origin[0]), float(origin[1]), float(origin[2])), rows)  # type: ignore[arg-type]


def _heading(forward: npt.NDArray[np.float64]) -> float:
    """Yaw of the viewing axis projected on the ground plane, rad (0 when it looks straight down/up)."""
    if math.hypot(forward[0], forward[1]) < 1e-6:
        return 0.0
    return math.atan2(forward[1], forward[0])


# ---------------------------------------------------------------- clusters and footprints


def _cluster_ids(sizes: npt.NDArray[np.int64], params: FoggParams) -> tuple[npt.NDArray[np.int32], int]:
    """Component → cluster id (−1 for components below min_cluster_size), ids by size, largest first."""
    comp = np.flatnonzero(sizes >= params.min_cluster_size)
    comp = comp[np.argsort(-sizes[comp], kind="stable")]
    ids = np.full(len(sizes), -1, dtype=np.int32)
    ids[comp] = np.arange(len(comp), dtype=np.int32)
    return ids, len(comp)


def _rectangle(
    rect: npt.NDArray[np.float64],
) -> tuple[npt.NDArray[np.float64], list[float], list[float], float]:
    """Corners (4, 2), centre, [length, width] (length ≥ width) and the long side's direction
    (degrees in (−90, 90]) of a ``cluster_footprints`` rectangle row."""
    cx, cy, lu, lv, ux, uy = (float(v) for v in rect)
    u = np.array([ux, uy]) * lu / 2
    v = np.array([-uy, ux]) * lv / 2
    c = np.array([cx, cy])
    corners = np.array([c - u - v, c + u - v, c + u + v, c - u + v])
    dx, dy = (ux, uy) if lu >= lv else (-uy, ux)
    angle = math.degrees(math.atan2(dy, dx))
    if angle <= -90.0:
        angle += 180.0
    elif angle > 90.0:
        angle -= 180.0
    return corners, [cx, cy], [max(lu, lv), min(lu, lv)], angle


def _grow_rectangle(corners: npt.NDArray[np.float64], pad: float) -> npt.NDArray[np.float64]:
    """The rectangle with every side moved out by ``pad`` m (it contains the rectangle ⊕ a disk of radius pad)."""
    centre = corners.mean(axis=0)
    u = corners[1] - corners[0]
    v = corners[2] - corners[1]
    lu, lv = float(np.hypot(*u)), float(np.hypot(*v))
    du = u / lu if lu > 0 else np.array([1.0, 0.0])
    dv = v / lv if lv > 0 else np.array([-du[1], du[0]])
    hu = du * (lu / 2 + pad)
    hv = dv * (lv / 2 + pad)
    return np.array([centre - hu - hv, centre + hu - hv, centre + hu + hv, centre - hu + hv])


def _grow_hull(hull: npt.NDArray[np.float64], pad: float) -> npt.NDArray[np.float64]:
    """Convex hull of the hull's vertices ± pad in x and y (contains the hull ⊕ a disk of radius pad)."""
    offsets = np.array([[-pad, -pad], [pad, -pad], [pad, pad], [-pad, pad]])
    return convex_hull((hull[:, None, :] + offsets[None]).reshape(-1, 2))


def _area(poly: npt.NDArray[np.float64]) -> float:
    """Shoelace area of a polygon, m²."""
    x, y = poly[:, 0], poly[:, 1]
    return float(abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))) / 2.0)


def _footprints(
    bv: BandVoxels, kept_cluster: npt.NDArray[np.int32], n_clusters: int, params: FoggParams
) -> tuple[list[dict[str, Any]], list[npt.NDArray[np.float64]]]:
    """One JSON record per cluster and the polygons (world x, y) to rasterize."""
    pad = params.footprint_padding
    if pad is None:
        pad = 0.5 * max(params.leaf_x, params.leaf_y)
    order, starts = group_by_label(kept_cluster, n_clusters)
    hulls, hull_start, rects, cstats = cluster_footprints(
        bv.centroids, order, starts, bv.counts, params.ground_z
    )
    records: list[dict[str, Any]] = []
    polygons: list[npt.NDArray[np.float64]] = []
    for c in range(n_clusters):
        n_members = int(starts[c + 1] - starts[c])
        corners, centre, size, angle = _rectangle(rects[c])
        oversize = n_members > params.max_cluster_size
        kind = "cells" if oversize and params.oversize == "cells" else params.footprint
        poly: npt.NDArray[np.float64] | None = None
        if kind == "rectangle":
            poly = _grow_rectangle(corners, pad)
        elif kind == "convex_hull":
            hull = hulls[hull_start[c] : hull_start[c + 1]]
            poly = _grow_hull(hull, pad) if pad > 0 else hull
        if poly is not None:
            polygons.append(poly)
        records.append(
            {
                "id": c,
                "points": n_members,
                "raw_points": int(cstats[c, 0]),
                "centre": centre,
                "size": size,
                "angle_deg": angle,
                "height_range": [float(cstats[c, 1]), float(cstats[c, 2])],
                "oversize": oversize,
                "footprint": kind,
                "polygon": None if poly is None else poly.round(6).tolist(),
                "area_m2": None if poly is None else _area(poly),
            }
        )
    return records, polygons


# ---------------------------------------------------------------- the grid


def _grid(
    cloud: PointCloud,
    params: FoggParams,
    spec: GridSpec | None,
    bv: BandVoxels,
    polygons: list[npt.NDArray[np.float64]],
    origin: npt.NDArray[np.float64],
    known: bool,
    yaw: float,
) -> GridSpec:
    """``fit_grid`` over what the map must show (band points, footprints, the sensor), or the
    reference's fixed occ_width × occ_height grid ahead of the sensor."""
    fitted = spec is None and params.extent is None
    res = params.resolution
    if fitted and params.occ_width is not None and params.occ_height is not None:
        width = max(1, math.ceil(params.occ_height / res - 1e-9))
        height = max(1, math.ceil(params.occ_width / res - 1e-9))
        c, s = math.cos(yaw), math.sin(yaw)
        half = height * res / 2.0
        grid = GridSpec(
            res, width, height, float(origin[0]) + s * half, float(origin[1]) - c * half, yaw, cloud.frame_id
        )
        grid.check_cells(params.max_cells)
        return grid
    seen = bv.n_ground + bv.n_obstacle > 0
    if fitted and not seen and not polygons:  # a grid of the sensor's own cell would be a silent blank
        raise EmptyCloudError(
            "no points left after the range filter and the height band "
            f"(depth {params.depth_min}..{params.depth_max} m along the sensor's viewing direction, "
            f"ground_z {params.ground_z} m, band -{params.ground_tolerance}..{params.max_obstacle_height} m); "
            "check the frame (z up?), the sensor pose, ground_z and depth_max"
        )
    corners = [bv.lo, bv.hi] if seen else []
    corners += polygons
    if known:
        corners.append(origin[None, :2])
    pts = np.zeros((sum(np.asarray(a).size // 2 for a in corners), 3), dtype=np.float32)
    if corners:
        pts[:, :2] = np.concatenate([np.asarray(a, dtype=np.float64).reshape(-1, 2) for a in corners])
    return fit_grid(PointCloud(pts, frame_id=cloud.frame_id), params, spec)


@dataclass
class FoggClusters:
    """Steps 1–5 of fogg on one cloud, before the grid: sensor, band voxels, components,
    cluster ids, footprint polygons (world x, y) and their records."""

    origin: npt.NDArray[np.float64]
    rot: npt.NDArray[np.float64]
    known: bool
    forward: npt.NDArray[np.float64]
    bv: BandVoxels
    comps: Any
    kept_cluster: npt.NDArray[np.int32]
    voxel_cluster: npt.NDArray[np.int32]
    n_clusters: int
    records: list[dict[str, Any]]
    polygons: list[npt.NDArray[np.float64]]
    seconds: tuple[float, float, float]
    ground: GroundModel | None = None  #: the terrain the heights were measured from (ground_model terrain)


def fogg_clusters(cloud: PointCloud, params: FoggParams) -> FoggClusters:
    """Range filter, ground cut, voxel grid, Euclidean clusters and footprints of ``cloud``."""
    t0 = time.perf_counter()
    origin, rot, known = _sensor(cloud, params)
    forward = rot[:, 0] if params.depth_axis == "x" else rot[:, 2]
    work, trav, model = cloud.xyz, _traversable(cloud, params), None
    band_origin = origin
    band = _band(params, band_origin, forward)
    if params.ground_model != "plane":  # heights above the local terrain: the ground cut follows it
        model = fit_ground(cloud, params, range_mask(cloud, params))
        if model.kind == "terrain":
            work, trav, band_origin = _above_terrain(cloud, model, trav, origin, params)
            band = _band(params, band_origin, forward)._replace(ground_z=0.0)
        else:  # ground_model auto chose the floor plane
            band = band._replace(ground_z=model.ground_z)
            model = None
    if params.ground_below is not None and params.ground_below > params.ground_tolerance:
        work = _lift_below(work, work is cloud.xyz, band.ground_z, params)
    bv = classify_voxelize(
        work,
        (params.leaf_x, params.leaf_y, params.leaf_z),
        band,
        frame=_lattice(params, band_origin, rot),
        min_points=params.min_points_per_voxel,
        traversable=trav,
    )
    if model is not None:  # points over unknown terrain are valid, only not mapped
        bv.labels[(bv.labels == PointLabel.INVALID) & cloud.finite_mask()] = PointLabel.IGNORED
    if bv.n_finite == 0:
        raise EmptyCloudError(f"cloud has no finite points ({len(cloud)} points, all NaN or infinite)")
    t1 = time.perf_counter()

    comps = euclidean_clusters(bv.centroids, params.cluster_tolerance)
    comp_id, n_clusters = _cluster_ids(comps.sizes, params)
    kept_cluster = comp_id[comps.labels] if len(comps.labels) else np.empty(0, np.int32)
    if params.min_points_per_voxel == 1:
        voxel_cluster = kept_cluster
    else:
        voxel_cluster = np.full(len(bv.voxel_kept), -1, dtype=np.int32)
        sel = bv.voxel_kept >= 0
        voxel_cluster[sel] = kept_cluster[bv.voxel_kept[sel]]
    t2 = time.perf_counter()
    records, polygons = _footprints(bv, kept_cluster, n_clusters, params)
    return FoggClusters(
        origin, rot, known, forward, bv, comps, kept_cluster, voxel_cluster, n_clusters, records, polygons,
        (t0, t1, t2), model,
    )  # fmt: skip


def fogg_cells(
    spec: GridSpec,
    params: FoggParams,
    ground_n: npt.NDArray[np.int32],
    obstacle_n: npt.NDArray[np.int32],
    noise_n: npt.NDArray[np.int32],
    polygons: list[npt.NDArray[np.float64]],
    origin: npt.NDArray[np.float64],
    known: bool,
    extra_occupied: npt.NDArray[np.bool_] | None = None,
) -> tuple[npt.NDArray[np.int8], dict[str, npt.NDArray[np.float32]], int, float]:
    """Steps 6 on a grid from the per-cell point counts and the footprints: (data, layers, ray
    steps, seconds rastering). Everything here is per grid cell or per polygon: a tiled run
    assembles the counts of its tiles and calls this once for the whole grid. ``extra_occupied``
    (height, width): cells occupied besides (the terrain's drops and steps); they block rays."""
    t3 = time.perf_counter()
    shape = spec.shape
    fp = np.zeros(shape, dtype=np.bool_)
    if polygons:
        verts = np.concatenate([spec.world_to_grid(p) for p in polygons])
        starts = np.cumsum([0] + [len(p) for p in polygons]).astype(np.int64)
        fill_convex_polygons(fp, verts, starts)
    ground = ground_n.reshape(shape) > 0
    obstacle = obstacle_n.reshape(shape) > 0
    noise = noise_n.reshape(shape) > 0
    occupied = fp | obstacle
    if extra_occupied is not None:
        occupied |= extra_occupied.reshape(shape)
    if params.noise == "occupied":
        occupied |= noise
    blocked = occupied | noise
    t4 = time.perf_counter()

    ray_free = np.zeros(shape, dtype=np.bool_)
    steps = 0
    if known and params.raycast:
        targets = np.flatnonzero(ground | obstacle | noise)
        ray_free, steps = cast_free(blocked, targets, tuple(spec.world_to_grid(origin[None, :2])[0]))
    data = np.full(shape, UNKNOWN, dtype=np.int8)
    data[(ground | ray_free) & ~blocked] = FREE
    data[occupied] = OCCUPIED
    layers = {
        "ground_points": ground_n.astype(np.float32).reshape(shape),
        "obstacle_points": obstacle_n.astype(np.float32).reshape(shape),
        "noise_points": noise_n.astype(np.float32).reshape(shape),
        "footprint": fp.astype(np.float32),
        "ray_free": ray_free.astype(np.float32),
    }
    return data, layers, steps, t4 - t3


def run_fogg(cloud: PointCloud, params: FoggParams, spec: GridSpec | None = None) -> OccupancyGrid:
    """FOGG with ground handling, PCL-exact clusters, conservative footprints and three states;
    see the module docstring."""
    fc = fogg_clusters(cloud, params)
    t0, t1, t2 = fc.seconds
    bv = fc.bv
    yaw = _heading(fc.forward)
    grid = _grid(cloud, params, spec, bv, fc.polygons, fc.origin, fc.known, yaw)
    labels = bv.labels
    counts = bin_labelled_points(cloud.xyz, labels, bv.point_voxel, fc.voxel_cluster, *grid.raster(), bv.band)
    t3 = time.perf_counter()
    extra = drop = None
    model = fc.ground
    if model is not None:  # the terrain's drops and steps
        idx = cell_indices(cloud.xyz, *grid.raster())
        seen = (counts.ground + counts.obstacle + counts.noise).ravel() > 0
        drop = negative_cells(model, grid, params, seen)
        h = model.height_above(cloud.xyz)
        extra = (drop > 0) | steps_on_grid(model, grid, cloud.xyz, idx, labels, params.max_step, h)
        if model.image_faces:
            extra |= image_face_cells(model, grid, cloud, range_mask(cloud, params), params)
    data, layers, steps, t_raster = fogg_cells(
        grid, params, counts.ground, counts.obstacle, counts.noise, fc.polygons, fc.origin, fc.known, extra
    )
    if model is not None:
        counted = (labels == PointLabel.GROUND) | (labels == PointLabel.OBSTACLE)
        layers.update(ground_layers(model, grid, idx, h, counted, params.max_step, drop))
    t5 = time.perf_counter()

    if params.noise == "unknown":
        labels[(labels == PointLabel.OBSTACLE) & (counts.cluster < 0)] = PointLabel.IGNORED
    n_noise = int(counts.noise.sum())
    n_small = int(np.count_nonzero(fc.comps.sizes < params.min_cluster_size))
    n_over = sum(1 for r in fc.records if r["oversize"])
    stats = {
        "points": float(len(cloud)),
        "valid_points": float(bv.n_finite),
        "ground_points": float(bv.n_ground),
        "obstacle_points": float(bv.n_obstacle),
        "out_of_band_points": float(bv.n_finite - bv.n_ground - bv.n_obstacle),
        "outside_grid_points": float(counts.n_outside),
        "voxels": float(len(bv.centroids)),
        "clusters": float(fc.n_clusters),
        "oversize_clusters": float(n_over),
        "small_clusters": float(n_small),
        "noise_points": float(n_noise),
        "ray_cells": float(steps),
        "time_filter_voxel_ms": (t1 - t0) * 1e3,
        "time_cluster_ms": (t2 - t1) * 1e3,
        "time_footprint_bin_ms": (t3 - t2) * 1e3,
        "time_raster_ms": t_raster * 1e3,
        "time_raycast_ms": (t5 - t3 - t_raster) * 1e3,
    }
    extras: dict[str, Any] = {
        "clusters": fc.records,
        "sensor_origin": [float(v) for v in fc.origin] if fc.known else None,
    }
    return OccupancyGrid(grid, data, layers, labels, "fogg", stats, {"cluster": counts.cluster}, extras)


FOGG = Method(
    "fogg",
    FoggParams,
    run_fogg,
    "FOGG: range filter, ground cut, voxel grid, Euclidean clusters, footprints, rays (three states)",
)
