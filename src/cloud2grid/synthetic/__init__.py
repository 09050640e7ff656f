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
from cloud2grid.synthetic.terrain import REGIONS, Region, camera_pose, score_regions, terrain_scene

__all__ = [
    "DEFAULT_BOXES",
    "REGIONS",
    "Block",
    "Box",
    "Frame",
    "Region",
    "World",
    "camera_frame",
    "camera_pose",
    "depth_image",
    "footprint",
    "frame_stats",
    "kinect_frame",
    "laser_frame",
    "lidar_frame",
    "room_world",
    "score_regions",
    "street_world",
    "terrain_scene",
    "yaw_pose",
]
