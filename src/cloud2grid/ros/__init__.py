"""ROS adapters. ``pointcloud2`` is numpy-only; nothing here is imported by the core."""
