"""Synthetic posed sequences with a known world: boxes on a ground plane, optional movers.

The world is a set of axis-aligned boxes (walls, furniture, a person, a car) standing on
the ground z = 0, some of them moving from frame to frame. Sensors are ray-cast exactly
(slab test against every box, plus the ground plane): a 2D laser (``laser_frame``) or a
multi-ring 3D LiDAR (``lidar_frame``). Each frame comes with the sensor's exact pose, so
a fused map can be checked cell by cell against the boxes (``footprint``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from cloud2grid.core.cloud import PointCloud

__all__ = [
    "Block",
    "Frame",
    "World",
    "footprint",
    "laser_frame",
    "lidar_frame",
    "room_world",
    "street_world",
    "yaw_pose",
]

F64 = npt.NDArray[np.float64]


@dataclass(frozen=True)
class Block:
    """An axis-aligned box [x0, x1] × [y0, y1] × [z0, z1] (m); a mover adds ``track[k]`` (x, y)
    to its position in frame k."""

    x0: float
    y0: float
    x1: float
    y1: float
    z0: float = 0.0
    z1: float = 2.5
    track: tuple[tuple[float, float], ...] | None = None

    def at(self, frame: int) -> tuple[F64, F64]:
        """(lo, hi) corners in frame ``frame``."""
        dx, dy = (0.0, 0.0) if self.track is None else self.track[min(frame, len(self.track) - 1)]
        lo = np.array([self.x0 + dx, self.y0 + dy, self.z0])
        hi = np.array([self.x1 + dx, self.y1 + dy, self.z1])
        return lo, hi


@dataclass
class World:
    """Static boxes, moving boxes and (optionally) a ground plane at z = 0."""

    static: list[Block] = field(default_factory=list)
    movers: list[Block] = field(default_factory=list)
    ground: bool = True

    def boxes(self, frame: int) -> tuple[F64, F64]:
        """(B, 3) lower and upper corners of every box in frame ``frame``."""
        both = [b.at(frame) for b in (*self.static, *self.movers)]
        if not both:
            return np.empty((0, 3)), np.empty((0, 3))
        return np.array([b[0] for b in both]), np.array([b[1] for b in both])


@dataclass(frozen=True)
class Frame:
    """One synthetic frame: returns in the sensor frame, beams with no return, the sensor pose."""

    cloud: PointCloud
    no_return: npt.NDArray[np.float32]
    pose: F64
    range_max: float


def yaw_pose(x: float, y: float, z: float, yaw: float) -> F64:
    """4 × 4 pose of a level sensor at (x, y, z) heading ``yaw`` (rad)."""
    c, s = math.cos(yaw), math.sin(yaw)
    m = np.eye(4)
    m[:2, :2] = [[c, -s], [s, c]]
    m[:3, 3] = (x, y, z)
    return m


def _cast(world: World, frame: int, origin: F64, dirs: F64, range_max: float) -> F64:
    """Distance along each unit direction to the first surface (inf when none within range)."""
    lo, hi = world.boxes(frame)
    best = np.full(len(dirs), np.inf)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / dirs
        if len(lo):
            t1 = (lo[None, :, :] - origin) * inv[:, None, :]
            t2 = (hi[None, :, :] - origin) * inv[:, None, :]
            t1 = np.where(np.isnan(t1), -np.inf, t1)
            t2 = np.where(np.isnan(t2), np.inf, t2)
            tmin = np.minimum(t1, t2).max(axis=2)
            tmax = np.maximum(t1, t2).min(axis=2)
            hit = (tmax >= tmin) & (tmin > 1e-9)
            best = np.where(hit, tmin, np.inf).min(axis=1)
        if world.ground:
            tg = np.where(dirs[:, 2] < 0, -origin[2] / dirs[:, 2], np.inf)
            best = np.minimum(best, tg)
    best[best > range_max] = np.inf
    return best


def _frame(world: World, k: int, pose: F64, dirs_s: F64, range_max: float, noise: float, seed: int) -> Frame:
    r = _cast(world, k, pose[:3, 3], dirs_s @ pose[:3, :3].T, range_max)
    if noise > 0:
        rng = np.random.default_rng(seed + k)
        r = r + rng.normal(0.0, noise, len(r))
    ok = np.isfinite(r)
    pts = (dirs_s[ok] * r[ok, None]).astype(np.float32)
    free = (dirs_s[~ok] * range_max).astype(np.float32)
    return Frame(PointCloud(pts, frame_id="sensor", stamp_ns=k * 100_000_000), free, pose, range_max)


def laser_frame(
    world: World,
    k: int,
    pose: F64,
    *,
    beams: int = 360,
    fov: float = 2 * math.pi,
    range_max: float = 30.0,
    noise: float = 0.0,
    seed: int = 0,
) -> Frame:
    """A 2D laser scan (beams in the sensor's xy plane over ``fov`` rad) of frame ``k``."""
    a = -fov / 2 + fov * (np.arange(beams) + 0.5) / beams
    dirs = np.stack([np.cos(a), np.sin(a), np.zeros(beams)], axis=1)
    return _frame(world, k, pose, dirs, range_max, noise, seed)


def lidar_frame(
    world: World,
    k: int,
    pose: F64,
    *,
    rings: int = 64,
    azimuths: int = 1875,
    elevation: tuple[float, float] = (-24.8, 2.0),
    range_max: float = 80.0,
    noise: float = 0.0,
    seed: int = 0,
) -> Frame:
    """A spinning multi-ring LiDAR frame (HDL-64-like by default: 64 × 1875 = 120k beams)."""
    el = np.radians(np.linspace(elevation[0], elevation[1], rings))
    az = 2 * math.pi * np.arange(azimuths) / azimuths
    e, a = np.meshgrid(el, az, indexing="ij")
    dirs = np.stack([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)], axis=-1).reshape(-1, 3)
    return _frame(world, k, pose, dirs, range_max, noise, seed)


#: the synthetic worlds are shifted by this much (m) so that no surface lies on a cell border
OFFSET = (0.013, 0.017)


def _shifted(boxes: list[Block]) -> list[Block]:
    ox, oy = OFFSET
    return [Block(b.x0 + ox, b.y0 + oy, b.x1 + ox, b.y1 + oy, b.z0, b.z1, b.track) for b in boxes]


def room_world(
    width: float = 8.0,
    depth: float = 5.0,
    wall: float = 0.2,
    height: float = 2.5,
    *,
    ceiling: bool = False,
    cabinet: tuple[float, float, float, float] = (4.8, 3.0, 5.6, 3.8),
) -> World:
    """A closed room [0, width] × [0, depth] inside (+ ``OFFSET``), walls ``wall`` thick and
    ``height`` tall, a 1 m tall cabinet ``cabinet`` = (x0, y0, x1, y1) whose inside no sensor sees,
    optionally a ceiling slab at ``height``. Keep the sizes multiples of the grid resolution."""
    w, d, t = width, depth, wall
    boxes = [
        Block(-t, -t, w + t, 0.0, 0.0, height),  # south
        Block(-t, d, w + t, d + t, 0.0, height),  # north
        Block(-t, 0.0, 0.0, d, 0.0, height),  # west
        Block(w, 0.0, w + t, d, 0.0, height),  # east
        Block(*cabinet, 0.0, 1.0),
    ]
    if ceiling:
        boxes.append(Block(-t, -t, w + t, d + t, height, height + 0.2))
    return World(_shifted(boxes))


def street_world(length: float = 120.0, width: float = 16.0, seed: int = 0) -> World:
    """A straight street [0, length] between two building rows, with parked boxes and poles."""
    rng = np.random.default_rng(seed)
    boxes = [
        Block(-10.0, width / 2, length + 10, width / 2 + 3, 0.0, 12.0),
        Block(-10.0, -width / 2 - 3, length + 10, -width / 2, 0.0, 10.0),
    ]
    for x in np.arange(5.0, length, 9.0):
        side = 1 if rng.random() < 0.5 else -1
        y = side * (width / 2 - 2.0)
        boxes.append(Block(x, y - 1.0, x + 4.2, y + 1.0, 0.0, 1.4))  # parked car
        boxes.append(Block(x + 6, -side * (width / 2 - 0.8), x + 6.4, -side * (width / 2 - 0.4), 0.0, 4.0))
    return World(_shifted(boxes))


def footprint(
    boxes: Sequence[Block],
    resolution: float,
    shape: tuple[int, int],
    origin: tuple[float, float],
    frame: int = 0,
    *,
    z_band: tuple[float, float] = (-math.inf, math.inf),
) -> npt.NDArray[np.bool_]:
    """(height, width) True for the cells whose centre a box covers (its xy footprint in frame
    ``frame``), counting only boxes whose z range meets ``z_band``."""
    h, w = shape
    cx = origin[0] + (np.arange(w) + 0.5) * resolution
    cy = origin[1] + (np.arange(h) + 0.5) * resolution
    out = np.zeros(shape, dtype=np.bool_)
    for b in boxes:
        lo, hi = b.at(frame)
        if hi[2] < z_band[0] or lo[2] > z_band[1]:
            continue
        out |= ((cy >= lo[1]) & (cy < hi[1]))[:, None] & ((cx >= lo[0]) & (cx < hi[0]))[None, :]
    return out
