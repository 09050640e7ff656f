"""A rough-terrain scene whose correct grid is known region by region (numpy only).

The world frame is z up with flat ground at z = 0, x forward from the LiDAR's position above the
origin. The scene holds, within 11 m:

========== ==================================================== ============= ==========
region     geometry                                             right state   why
========== ==================================================== ============= ==========
hillside   15° slope rising along +x from x = 8.2 m             free          traversable
rocks      three 0.3 m high hemispheres on the hillside         occupied      obstacles
crater     0.5 m deep pit, 2 m across, vertical walls            occupied      negative obstacle
curb       0.15 m step up to a sidewalk at y = 3.2 m             occupied      a step
sidewalk   the raised surface beyond the curb                   free          level ground
box        0.5 × 0.5 × 0.4 m box                                 occupied      a flat top
ramp       30° ramp rising along +x to a 0.69 m platform         free          traversable slope
overhang   slab 2.5–2.6 m above the ground                      free          above the band
========== ==================================================== ============= ==========

``terrain_scene`` ray-casts it with a spinning LiDAR (``lidar_scan``) or a wide-angle depth
camera (``camera_scan``) and returns the cloud in the sensor's own frame — what the sensor
would record — with ``Region`` masks to score a grid cell by cell.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from cloud2grid.core.cloud import PointCloud
from cloud2grid.core.grid import FREE, OCCUPIED, GridSpec

__all__ = [
    "CAMERA_X",
    "REGIONS",
    "Region",
    "camera_pose",
    "camera_scan",
    "lidar_scan",
    "observed_cells",
    "scene_source",
    "score_regions",
    "surface_height",
    "terrain_scene",
]

F64 = npt.NDArray[np.float64]

SCENE_RADIUS = 11.0
HILL_X, HILL_X1, HILL_SLOPE = 8.2, 10.0, math.radians(15.0)
ROCKS = ((8.8, -1.6), (9.3, -0.3), (9.1, -2.9))
ROCK_R = 0.3
CRATER_C, CRATER_R, CRATER_DEPTH = (4.3, -2.0), 1.0, 0.5
CURB_Y, CURB_H, CURB_X0 = 3.2, 0.15, 2.0
CURB_BAND = 0.25  # the barrier may lie this far either side of the face, m
BOX = (2.95, 1.25, 3.45, 1.75, 0.4)  # xmin, ymin, xmax, ymax, height
RAMP = (6.0, 0.6, 7.2, 2.2)  # xmin, ymin, xmax, ymax: rises along +x at 30°
RAMP_SLOPE = math.radians(30.0)
PLATFORM_X1 = 7.8  # the platform at the ramp's top ends with a vertical drop here
SLAB = (4.6, -0.5, 5.6, 0.5, 2.5, 2.6)  # xmin, ymin, xmax, ymax, zmin, zmax
#: the heightfield is sampled on this raster (m) for ray casting
RASTER = 0.01
#: the depth camera stands this far forward of the LiDAR (the scene must lie within its depth range)
CAMERA_X = 2.0


def surface_height(x: F64, y: F64) -> F64:
    """Height of the topmost surface below the overhang slab at (x, y), m (−inf outside the scene)."""
    z = np.zeros(np.broadcast(x, y).shape)
    hill = x >= HILL_X
    z = np.where(hill, np.tan(HILL_SLOPE) * (np.minimum(x, HILL_X1) - HILL_X), z)
    for rx, ry in ROCKS:
        r2 = (x - rx) ** 2 + (y - ry) ** 2
        base = np.tan(HILL_SLOPE) * np.maximum(rx - HILL_X, 0.0)
        z = np.where(r2 < ROCK_R**2, np.maximum(z, base + np.sqrt(np.maximum(ROCK_R**2 - r2, 0.0))), z)
    side = (y >= CURB_Y) & (x >= CURB_X0) & ~hill
    z = np.where(side, CURB_H, z)
    cx, cy = CRATER_C
    z = np.where((x - cx) ** 2 + (y - cy) ** 2 < CRATER_R**2, -CRATER_DEPTH, z)
    bx0, by0, bx1, by1, bh = BOX
    z = np.where((x >= bx0) & (x < bx1) & (y >= by0) & (y < by1), bh, z)
    rx0, ry0, rx1, ry1 = RAMP
    across = (y >= ry0) & (y < ry1)
    z = np.where(across & (x >= rx0) & (x < rx1), np.tan(RAMP_SLOPE) * (x - rx0), z)
    z = np.where(across & (x >= rx1) & (x < PLATFORM_X1), np.tan(RAMP_SLOPE) * (rx1 - rx0), z)
    out: F64 = np.where(x**2 + y**2 <= SCENE_RADIUS**2, z, -np.inf)
    return out


def _in_slab(p: F64) -> npt.NDArray[np.bool_]:
    x0, y0, x1, y1, z0, z1 = SLAB
    return (
        (p[..., 0] >= x0)
        & (p[..., 0] < x1)
        & (p[..., 1] >= y0)
        & (p[..., 1] < y1)
        & (p[..., 2] >= z0)
        & (p[..., 2] <= z1)
    )


class _Heightfield:
    """``surface_height`` sampled on a RASTER-m grid over the scene, for fast ray casting."""

    def __init__(self) -> None:
        n = round(2 * SCENE_RADIUS / RASTER) + 2
        c = -SCENE_RADIUS + (np.arange(n) + 0.5) * RASTER
        x, y = np.meshgrid(c, c, indexing="ij")
        self.z = surface_height(x, y).astype(np.float32)
        self.n = n

    def __call__(self, x: F64, y: F64) -> F64:
        i = np.floor((x + SCENE_RADIUS) / RASTER).astype(np.int64)
        j = np.floor((y + SCENE_RADIUS) / RASTER).astype(np.int64)
        ok = (i >= 0) & (j >= 0) & (i < self.n) & (j < self.n)
        out = np.full(len(i), -np.inf)
        out[ok] = self.z[i[ok], j[ok]]
        return out


_FIELD: _Heightfield | None = None


def _field() -> _Heightfield:
    global _FIELD
    if _FIELD is None:
        _FIELD = _Heightfield()
    return _FIELD


def _cast(origin: F64, dirs: F64, max_range: float, step: float = 0.05) -> F64:
    """(M,) range along each unit ray to the first surface (heightfield or slab), inf for none."""
    field = _field()
    n = len(dirs)
    hit = np.full(n, np.inf)
    active = np.arange(n)
    t = np.full(n, 0.05)
    prev = t.copy()
    top = SLAB[5] + 0.5
    while len(active):
        p = origin + dirs[active] * t[active, None]
        done = (p[:, 2] <= field(p[:, 0], p[:, 1])) | _in_slab(p)
        if done.any():  # bisect the last step for the crossing
            idx = active[done]
            lo, hi = prev[idx], t[idx]
            for _ in range(6):
                mid = 0.5 * (lo + hi)
                q = origin + dirs[idx] * mid[:, None]
                inside = (q[:, 2] <= field(q[:, 0], q[:, 1])) | _in_slab(q)
                hi = np.where(inside, mid, hi)
                lo = np.where(inside, lo, mid)
            hit[idx] = hi
        r2 = p[:, 0] ** 2 + p[:, 1] ** 2
        gone = done | (t[active] >= max_range) | (p[:, 2] > top) | (r2 > SCENE_RADIUS**2)
        active = active[~gone]
        prev[active] = t[active]
        t[active] += step
    return hit


def lidar_scan(
    height: float = 0.8, beams: int = 64, fov: tuple[float, float] = (-22.5, 22.5), azimuth_step: float = 0.35,
    noise: float = 0.01, seed: int = 0,
) -> PointCloud:  # fmt: skip
    """A spinning LiDAR ``height`` m above the origin: ``beams`` elevations over ``fov`` (deg),
    one return every ``azimuth_step`` degrees, range noise ``noise`` m; points in the sensor frame
    (x forward, y left, z up), misses dropped."""
    el = np.radians(np.linspace(fov[0], fov[1], beams))
    az = np.radians(np.arange(0.0, 360.0, azimuth_step))
    e, a = np.meshgrid(el, az, indexing="ij")
    d = np.stack([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)], axis=-1).reshape(-1, 3)
    origin = np.array([0.0, 0.0, height])
    r = _cast(origin, d, SCENE_RADIUS + 1.0)
    rng = np.random.default_rng(seed)
    ok = np.isfinite(r)
    r = r[ok] + rng.normal(0.0, noise, int(np.count_nonzero(ok)))
    return PointCloud((d[ok] * r[:, None]).astype(np.float32), frame_id="lidar")


def camera_scan(
    height: float = 1.5, pitch_deg: float = 30.0, size: tuple[int, int] = (240, 320), fov_deg: float = 110.0,
    max_depth: float = 8.0, noise: float = 0.002, seed: int = 0, x: float = CAMERA_X,
) -> PointCloud:  # fmt: skip
    """A depth camera ``height`` m above (``x``, 0), pitched ``pitch_deg`` down, ``size`` = (rows,
    cols) pixels over a horizontal field of view of ``fov_deg``: an organized cloud in the camera's
    optical frame (x right, y down, z forward), NaN for no return within ``max_depth`` m, depth
    noise ``noise`` × depth² m."""
    rows, cols = size
    f = (cols / 2) / math.tan(math.radians(fov_deg) / 2)
    v, u = np.mgrid[0:rows, 0:cols].astype(np.float64)
    ray_opt = np.stack([(u - (cols - 1) / 2) / f, (v - (rows - 1) / 2) / f, np.ones_like(u)], -1).reshape(
        -1, 3
    )
    to_body = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])  # optical → body axes
    t = math.radians(pitch_deg)
    pitch = np.array([[math.cos(t), 0.0, math.sin(t)], [0.0, 1.0, 0.0], [-math.sin(t), 0.0, math.cos(t)]])
    rot = pitch @ to_body  # optical → world
    d = ray_opt @ rot.T
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    origin = np.array([x, 0.0, height])
    r = _cast(origin, d, max_depth / 0.3)
    depth = r * (d @ rot[:, 2])  # along the optical axis; NaN / inf where the ray hits nothing
    rng = np.random.default_rng(seed)
    draw = rng.normal(0.0, 1.0, len(depth))
    fin = np.isfinite(depth)
    depth[fin] += draw[fin] * noise * depth[fin] ** 2
    ok = np.isfinite(depth) & (depth <= max_depth)
    xyz = np.full((len(d), 3), np.nan)
    xyz[ok] = ray_opt[ok] * depth[ok, None]
    return PointCloud(xyz.astype(np.float32), shape=(rows, cols), frame_id="camera_optical_frame")


@dataclass(frozen=True)
class Region:
    """A part of the scene and the state its cells must have."""

    name: str
    state: int

    def contains(self, x: F64, y: F64, margin: float) -> npt.NDArray[np.bool_]:
        """Cell centres (x, y) well inside the region: ``margin`` m from its border (where a cell
        straddles two regions, either state is right)."""
        m = margin
        if self.name == "hillside":
            out = (x >= HILL_X + m) & (x <= HILL_X1 - 0.3) & (y >= -3.4) & (y <= 0.2)
            for rx, ry in ROCKS:
                out &= (x - rx) ** 2 + (y - ry) ** 2 > (ROCK_R + 0.25 + m) ** 2
            return out
        if self.name == "rocks":
            out = np.zeros(np.shape(x), dtype=np.bool_)
            for rx, ry in ROCKS:
                out |= (x - rx) ** 2 + (y - ry) ** 2 <= max(ROCK_R - m, 0.05) ** 2
            return out
        if self.name == "crater":
            cx, cy = CRATER_C
            return (x - cx) ** 2 + (y - cy) ** 2 <= (CRATER_R - m) ** 2
        if self.name == "curb":
            return (np.abs(y - CURB_Y) <= 0.05) & (x >= CURB_X0 + 0.5) & (x <= HILL_X - 0.5)
        if self.name == "sidewalk":
            return (y >= CURB_Y + 0.6 + m) & (y <= CURB_Y + 1.8) & (x >= CURB_X0 + 0.5) & (x <= HILL_X - 0.5)
        if self.name == "box":
            bx0, by0, bx1, by1, _ = BOX
            return (x >= bx0 + m) & (x <= bx1 - m) & (y >= by0 + m) & (y <= by1 - m)
        if self.name == "ramp":
            rx0, ry0, rx1, ry1 = RAMP
            return (x >= rx0 + 0.3 + m) & (x <= rx1 - 0.3 - m) & (y >= ry0 + 0.3 + m) & (y <= ry1 - 0.3 - m)
        if self.name == "overhang":
            x0, y0, x1, y1, _, _ = SLAB
            return (x >= x0 + m) & (x <= x1 - m) & (y >= y0 + m) & (y <= y1 - m)
        raise ValueError(f"no region {self.name!r}")


REGIONS: tuple[Region, ...] = (
    Region("hillside", FREE),
    Region("rocks", OCCUPIED),
    Region("crater", OCCUPIED),
    Region("curb", OCCUPIED),
    Region("sidewalk", FREE),
    Region("box", OCCUPIED),
    Region("ramp", FREE),
    Region("overhang", FREE),
)


def terrain_scene(sensor: str = "lidar", seed: int = 0) -> tuple[PointCloud, tuple[float, float]]:
    """The scene as seen by ``sensor`` — ``lidar``: a 64-beam spinning LiDAR (±22.5°) 0.8 m above
    the origin; ``camera``: a depth camera 1.5 m above (CAMERA_X, 0), pitched 30° down — and the
    sensor's (x, y) in the world frame (a floor-aligned map has its origin under the sensor)."""
    if sensor == "lidar":
        return lidar_scan(seed=seed), (0.0, 0.0)
    if sensor == "camera":
        return camera_scan(seed=seed), (CAMERA_X, 0.0)
    raise ValueError(f"sensor must be lidar or camera, got {sensor!r}")


def camera_pose(height: float = 1.5, pitch_deg: float = 30.0, x: float = CAMERA_X) -> F64:
    """(4, 4) pose of ``camera_scan``'s camera (body axes: x forward, y left, z up) in the world
    frame — the extrinsic a robot would know (``sensor_pose``)."""
    t = math.radians(pitch_deg)
    pose = np.eye(4)
    pose[:3, :3] = [[math.cos(t), 0.0, math.sin(t)], [0.0, 1.0, 0.0], [-math.sin(t), 0.0, math.cos(t)]]
    pose[:3, 3] = [x, 0.0, height]
    return pose


def scene_source(sensor: str) -> tuple[dict[str, Any], tuple[float, float]]:
    """The conversion's ``source`` options for ``terrain_scene(sensor)`` — the preset alone for the
    LiDAR (``ouster_os1``: floor alignment puts the map's origin under it), ``tum_fr3`` with the
    camera's extrinsic (``camera_pose``, already world-aligned) — and the map frame's origin in the
    world, for ``score_regions``."""
    if sensor == "lidar":
        return {"preset": "ouster_os1"}, (0.0, 0.0)
    if sensor == "camera":
        return {"preset": "tum_fr3", "sensor_pose": camera_pose().tolist(), "align_ground": False}, (0.0, 0.0)
    raise ValueError(f"sensor must be lidar or camera, got {sensor!r}")


def observed_cells(
    xyz: npt.NDArray[np.float32], spec: GridSpec, offset: tuple[float, float], band: float = 2.0
) -> npt.NDArray[np.bool_]:
    """(cells,) True where a point lies at most ``band`` m above the scene's true surface (a cell
    holding only points of the overhang above it says nothing about the space a robot needs)."""
    p = np.asarray(xyz, dtype=np.float64)
    p = p[np.isfinite(p).all(axis=1)]
    h = p[:, 2] - surface_height(p[:, 0] + offset[0], p[:, 1] + offset[1])
    ij = spec.world_to_cell(p[:, :2])
    inside = spec.contains(ij)
    idx = np.where(inside, ij[:, 1] * spec.width + ij[:, 0], -1)
    sel = (idx >= 0) & (h <= band)
    out: npt.NDArray[np.bool_] = np.bincount(idx[sel], minlength=spec.n_cells) > 0
    return out


def score_regions(
    data: npt.NDArray[np.int8], spec: GridSpec, xyz: npt.NDArray[np.float32], offset: tuple[float, float],
    regions: tuple[Region, ...] = REGIONS,
) -> dict[str, tuple[float, int, int]]:  # fmt: skip
    """Per region: (share of its cells in the right state, cells judged, cells in the region).

    A grid (``data`` on ``spec``, in a frame whose origin is ``offset`` in the world; ``xyz``
    the points it was made from, in that frame) is judged on the region's observed cells —
    those holding a point within 2 m of the true surface: a scan leaves gaps between its lines,
    and a cell no return reached is rightly unknown — except the crater, all of whose cells must
    be occupied: missing ground behind a drop edge is an obstacle. Cells within half a cell of a
    region's border are left out.
    """
    j, i = np.mgrid[0 : spec.height, 0 : spec.width]
    c = spec.cell_to_world(np.stack([i.ravel(), j.ravel()], axis=1))
    x = c[:, 0] + offset[0]
    y = c[:, 1] + offset[1]
    flat = np.asarray(data).ravel()
    seen = observed_cells(xyz, spec, offset)
    out = {}
    for r in regions:
        inside = r.contains(x, y, spec.resolution / 2)
        if r.name == "curb":  # a line: along it, a cell next to the face must be occupied
            out[r.name] = _line_score(flat, x, y, inside, seen, spec.resolution)
            continue
        judged = inside if r.name == "crater" else inside & seen
        n = int(np.count_nonzero(judged))
        right = float(np.count_nonzero(flat[judged] == r.state)) / n if n else float("nan")
        out[r.name] = (right, n, int(np.count_nonzero(inside)))
    return out


def _line_score(
    flat: npt.NDArray[np.int8], x: F64, y: F64, inside: npt.NDArray[np.bool_], seen: npt.NDArray[np.bool_],
    res: float,
) -> tuple[float, int, int]:  # fmt: skip
    """The curb as a barrier: the share of the observed stretches of it (res-long pieces along x) in
    which a cell within CURB_BAND of the face (y = CURB_Y) is occupied — a robot coming up to it is
    stopped there. A stretch is observed when the sensor saw the face or the sidewalk behind it
    (the ground in front of it alone says nothing about the curb: a camera's frustum can end there)."""
    band = max(CURB_BAND, 1.5 * res)
    near = inside | ((np.abs(y - CURB_Y) <= band) & (x >= CURB_X0 + 0.5) & (x <= HILL_X - 0.5))
    key = np.floor(x / res).astype(np.int64)
    cols = np.unique(key[near & seen & (y >= CURB_Y - res)])
    hit = np.unique(key[near & (flat == OCCUPIED)])
    n = len(cols)
    right = float(np.count_nonzero(np.isin(cols, hit))) / n if n else float("nan")
    return right, n, len(np.unique(key[inside]))
