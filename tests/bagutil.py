"""Write small ROS 1 / ROS 2 bags with rosbags for the tests (PointCloud2 + /tf + /tf_static)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from cloud2grid import PointCloud
from cloud2grid.ros.pointcloud2 import encode

TF_MSG = "geometry_msgs/TransformStamped[] transforms"


def typestore(ros1: bool) -> Any:
    ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    if "tf2_msgs/msg/TFMessage" not in ts.types:
        ts.register(get_types_from_msg(TF_MSG, "tf2_msgs/msg/TFMessage"))
    return ts


def _header(ts: Any, ros1: bool, stamp: int, frame: str) -> Any:
    t = ts.types["builtin_interfaces/msg/Time"](sec=stamp // 10**9, nanosec=stamp % 10**9)
    h = ts.types["std_msgs/msg/Header"]
    return h(seq=0, stamp=t, frame_id=frame) if ros1 else h(stamp=t, frame_id=frame)


def pc2(ts: Any, ros1: bool, cloud: PointCloud, stamp: int) -> Any:
    p = encode(cloud)
    pf = ts.types["sensor_msgs/msg/PointField"]
    return ts.types["sensor_msgs/msg/PointCloud2"](
        header=_header(ts, ros1, stamp, cloud.frame_id), height=p.height, width=p.width,
        fields=[pf(name=f.name, offset=f.offset, datatype=f.datatype, count=f.count) for f in p.fields],
        is_bigendian=False, point_step=p.point_step, row_step=p.row_step,
        data=np.frombuffer(p.data, np.uint8), is_dense=p.is_dense,
    )  # fmt: skip


def tf_msg(
    ts: Any, ros1: bool, parent: str, child: str, xyz: tuple[float, float, float], yaw: float, stamp: int
) -> Any:
    t = ts.types
    tr = t["geometry_msgs/msg/Transform"](
        translation=t["geometry_msgs/msg/Vector3"](x=xyz[0], y=xyz[1], z=xyz[2]),
        rotation=t["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2)),
    )
    stamped = t["geometry_msgs/msg/TransformStamped"](
        header=_header(ts, ros1, stamp, parent), child_frame_id=child, transform=tr
    )
    return t["tf2_msgs/msg/TFMessage"](transforms=[stamped])


def write_bag(
    path: Path,
    clouds: list[tuple[int, PointCloud]],
    *,
    ros1: bool,
    topic: str = "/points",
    static: list[tuple[str, str, tuple[float, float, float], float]] = (),  # type: ignore[assignment]
    dynamic: list[tuple[int, str, str, tuple[float, float, float], float]] = (),  # type: ignore[assignment]
) -> Path:
    """A bag with ``clouds`` (stamp ns, cloud) on ``topic`` plus the given transforms."""
    ts = typestore(ros1)
    ser = ts.serialize_ros1 if ros1 else ts.serialize_cdr
    if ros1:
        from rosbags.rosbag1 import Writer as Writer1

        writer: Any = Writer1(path)
    else:
        from rosbags.rosbag2 import Writer as Writer2

        writer = Writer2(path, version=9)
    with writer:
        c_pts = writer.add_connection(topic, "sensor_msgs/msg/PointCloud2", typestore=ts)
        c_tf = writer.add_connection("/tf", "tf2_msgs/msg/TFMessage", typestore=ts)
        c_st = writer.add_connection("/tf_static", "tf2_msgs/msg/TFMessage", typestore=ts)
        first = min(s for s, _ in clouds) if clouds else 1
        for parent, child, xyz, yaw in static:
            writer.write(
                c_st, first - 1, ser(tf_msg(ts, ros1, parent, child, xyz, yaw, 0), "tf2_msgs/msg/TFMessage")
            )
        for stamp, parent, child, xyz, yaw in dynamic:
            writer.write(
                c_tf, stamp, ser(tf_msg(ts, ros1, parent, child, xyz, yaw, stamp), "tf2_msgs/msg/TFMessage")
            )
        for stamp, cloud in clouds:
            writer.write(c_pts, stamp, ser(pc2(ts, ros1, cloud, stamp), "sensor_msgs/msg/PointCloud2"))
    return path
