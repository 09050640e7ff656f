"""Synthetic scenes whose correct grid is known cell by cell (tests, benchmarks, demos)."""

from __future__ import annotations

from cloud2grid.synthetic.rgbd import DEFAULT_BOXES, Box, camera_frame, depth_image, frame_stats, kinect_frame

__all__ = ["DEFAULT_BOXES", "Box", "camera_frame", "depth_image", "frame_stats", "kinect_frame"]
