"""Synthetic scenes with known geometry, for tests, benchmarks and examples (numpy only)."""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from cloud2grid.core.cloud import PointCloud

__all__ = ["Box", "camera_frame", "depth_image", "kinect_frame"]

Box = tuple[float, float, float, float, float, float]
"""Axis-aligned box (xmin, ymin, zmin, xmax, ymax, zmax), metres."""

DEFAULT_BOXES: tuple[Box, ...] = (
    (1.5, -0.6, 0.0, 1.9, -0.2, 0.4),
    (2.2, 0.3, 0.0, 2.5, 0.9, 0.8),
    (3.0, -1.2, 0.0, 3.2, -0.9, 1.2),
)


def kinect_frame(
    *,
    height: float = 1.0,
    tilt_deg: float = 15.0,
    width_px: int = 640,
    height_px: int = 480,
    fx: float = 525.0,
    fy: float = 525.0,
    wall_x: float = 4.0,
    boxes: tuple[Box, ...] = DEFAULT_BOXES,
    max_depth: float = 5.0,
    noise: float = 0.002,
    seed: int = 0,
) -> PointCloud:
    """Ray-cast a 640 × 480 depth camera over a floor (z = 0), a wall and boxes.

    The camera sits ``height`` m above the floor at x = y = 0, looks along +x,
    pitched ``tilt_deg`` down. The cloud is organized (height_px × width_px) in
    the z-up world frame (x forward, y left), with NaN where a ray hits nothing
    within ``max_depth`` m, Gaussian range noise of ``noise`` m × depth², and the
    camera pose as ``sensor_pose``.
    """
    v, u = np.mgrid[0:height_px, 0:width_px].astype(np.float64)
    cx, cy = (width_px - 1) / 2, (height_px - 1) / 2
    # optical rays (x right, y down, z forward) → body (x forward, y left, z up)
    d_opt = np.stack([(u - cx) / fx, (v - cy) / fy, np.ones_like(u)], axis=-1).reshape(-1, 3)
    d_body = np.stack([d_opt[:, 2], -d_opt[:, 0], -d_opt[:, 1]], axis=1)
    t = math.radians(tilt_deg)
    pitch = np.array([[math.cos(t), 0, math.sin(t)], [0, 1, 0], [-math.sin(t), 0, math.cos(t)]])
    d = d_body @ pitch.T
    o = np.array([0.0, 0.0, height])

    best = np.full(len(d), np.inf)
    with np.errstate(divide="ignore", invalid="ignore"):
        t_floor = np.where(d[:, 2] < 0, -height / d[:, 2], np.inf)
        t_wall = np.where(d[:, 0] > 0, (wall_x - o[0]) / d[:, 0], np.inf)
        best = np.minimum(best, np.minimum(t_floor, t_wall))
        for box in boxes:
            lo, hi = np.array(box[:3]), np.array(box[3:])
            t1 = (lo - o) / d
            t2 = (hi - o) / d
            t_near = np.nanmax(np.minimum(t1, t2), axis=1)
            t_far = np.nanmin(np.maximum(t1, t2), axis=1)
            hit = (t_far >= t_near) & (t_near > 0)
            best = np.where(hit & (t_near < best), t_near, best)
    depth = best * (d @ pitch[:, 0])  # distance along the optical axis
    rng = np.random.default_rng(seed)
    best = best + rng.normal(0.0, 1.0, len(best)) * noise * depth**2
    pts = o + d * best[:, None]
    pts[~np.isfinite(best) | (depth > max_depth) | (depth <= 0)] = np.nan
    pose = np.eye(4)
    pose[:3, :3] = pitch
    pose[:3, 3] = o
    return PointCloud(
        pts.astype(np.float32), shape=(height_px, width_px), frame_id="base_link", sensor_pose=pose
    )


#: optical axes (x right, y down, z forward) in body axes (x forward, y left, z up)
_OPTICAL_TO_BODY = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


def camera_frame(frame_id: str = "camera_depth_optical_frame", **scene: object) -> PointCloud:
    """``kinect_frame(**scene)`` as the camera itself delivers it: points in its optical frame
    (x right, y down, z forward), no sensor pose — what a depth camera driver publishes."""
    world = kinect_frame(**scene)  # type: ignore[arg-type]
    assert world.sensor_pose is not None
    pose = world.sensor_pose
    body = (world.xyz.astype(np.float64) - pose[:3, 3]) @ pose[:3, :3]  # sensor body axes
    opt = body @ _OPTICAL_TO_BODY  # = (C^T p) row-wise
    return PointCloud(opt.astype(np.float32), shape=world.shape, frame_id=frame_id)


def depth_image(**scene: object) -> npt.NDArray[np.uint16]:
    """``camera_frame(**scene)`` as a 16-bit depth image in millimetres (0 = no return); the
    intrinsics are fx = fy = 525 (or the scene's), cx = (width − 1) / 2, cy = (height − 1) / 2."""
    cam = camera_frame("camera_depth_optical_frame", **scene)
    assert cam.shape is not None
    z = cam.xyz[:, 2].reshape(cam.shape)
    mm = np.where(np.isfinite(z), np.round(z * 1000.0), 0.0)
    return np.clip(mm, 0, 65535).astype(np.uint16)


def frame_stats(cloud: PointCloud) -> dict[str, float]:
    """Small summary used by tests: valid count and z range of the finite points."""
    z: npt.NDArray[np.float32] = cloud.xyz[cloud.finite_mask(), 2]
    return {"valid": float(len(z)), "zmin": float(z.min()), "zmax": float(z.max())}
