"""Synthetic scenes whose correct grid is known cell by cell (tests, benchmarks, demos)."""

from __future__ import annotations

from cloud2grid.synthetic.rgbd import DEFAULT_BOXES, Box, camera_frame, depth_image, frame_stats, kinect_frame
from cloud2grid.synthetic.sequences import (
    Block,
    Frame,
    World,
    footprint,
    laser_frame,
    lidar_frame,
    room_world,
    street_world,
    yaw_pose,
)

__all__ = [
    "DEFAULT_BOXES",
    "Block",
    "Box",
    "Frame",
    "World",
    "camera_frame",
    "depth_image",
    "footprint",
    "frame_stats",
    "kinect_frame",
    "laser_frame",
    "lidar_frame",
    "room_world",
    "street_world",
    "yaw_pose",
]
