"""Building ROS messages from grids and clouds, once for every ROS binding.

A *factory* ``make(msgtype, **fields)`` creates a message of a ROS type name such as
``"nav_msgs/msg/OccupancyGrid"``: rosbags' typestore classes for bags
(``typestore_factory``), rospy's or rclpy's generated classes in the live nodes. The
factory adapts array fields to what its binding takes (numpy, list, bytes).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from cloud2grid.core.cloud import PointCloud
from cloud2grid.core.grid import OccupancyGrid
from cloud2grid.ros.pointcloud2 import encode

__all__ = [
    "GRID_TYPE",
    "PC2_TYPE",
    "MessageFactory",
    "grid_message",
    "labelled_cloud_message",
    "labelled_fields",
    "typestore_factory",
    "yaw_quaternion",
]

GRID_TYPE = "nav_msgs/msg/OccupancyGrid"
PC2_TYPE = "sensor_msgs/msg/PointCloud2"

MessageFactory = Callable[..., Any]
"""``make(msgtype: str, **fields) -> message``."""


def yaw_quaternion(yaw: float) -> tuple[float, float, float, float]:
    """(x, y, z, w) of a rotation by ``yaw`` radians about +z."""
    return 0.0, 0.0, math.sin(yaw / 2.0), math.cos(yaw / 2.0)


def grid_message(grid: OccupancyGrid, header: Any, make: MessageFactory) -> Any:
    """nav_msgs/OccupancyGrid of ``grid`` (``header``: the binding's std_msgs/Header)."""
    s = grid.spec
    qx, qy, qz, qw = yaw_quaternion(s.origin_yaw)
    pose = make(
        "geometry_msgs/msg/Pose",
        position=make("geometry_msgs/msg/Point", x=float(s.origin_x), y=float(s.origin_y), z=0.0),
        orientation=make("geometry_msgs/msg/Quaternion", x=qx, y=qy, z=qz, w=qw),
    )
    info = make(
        "nav_msgs/msg/MapMetaData",
        map_load_time=header.stamp, resolution=float(s.resolution), width=s.width, height=s.height, origin=pose,
    )  # fmt: skip
    return make(GRID_TYPE, header=header, info=info, data=grid.flat_data())


def labelled_fields(grid: OccupancyGrid) -> dict[str, np.ndarray]:
    """Per-point fields published with the cloud: the method's (``cluster`` …) and ``label``."""
    extra = dict(grid.point_fields)
    if grid.point_labels is not None:
        extra["label"] = grid.point_labels
    return extra


def labelled_cloud_message(grid: OccupancyGrid, cloud: PointCloud, header: Any, make: MessageFactory) -> Any:
    """sensor_msgs/PointCloud2 of ``cloud`` with each point's label and method fields."""
    p = encode(cloud, labelled_fields(grid))
    fields = [
        make("sensor_msgs/msg/PointField", name=f.name, offset=f.offset, datatype=f.datatype, count=f.count)
        for f in p.fields
    ]
    return make(
        PC2_TYPE, header=header, height=p.height, width=p.width, fields=fields, is_bigendian=p.is_bigendian,
        point_step=p.point_step, row_step=p.row_step, data=p.data, is_dense=p.is_dense,
    )  # fmt: skip


def typestore_factory(typestore: Any) -> MessageFactory:
    """A factory over a rosbags typestore (byte payloads become uint8 arrays, as rosbags expects)."""

    def make(msgtype: str, **fields: Any) -> Any:
        if isinstance(fields.get("data"), (bytes, bytearray, memoryview)):
            fields["data"] = np.frombuffer(fields["data"], np.uint8)
        return typestore.types[msgtype](**fields)

    return make
