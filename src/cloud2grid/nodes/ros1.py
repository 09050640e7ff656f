"""Live ROS 1 node: PointCloud2 in, latched nav_msgs/OccupancyGrid and labelled cloud out.

A thin adapter over the library (rospy from Debian's ROS packages; the core
never imports it). Topics (remap as usual): subscribes ``points``
(sensor_msgs/PointCloud2, queue size 1 so stale frames are dropped), publishes
``grid`` (latched nav_msgs/OccupancyGrid) and ``labelled_points``
(PointCloud2 with ``label`` and method fields such as ``cluster``).

Private parameters: ``~method`` (default height), ``~config`` (a YAML config
file as ``cloud2grid config dump`` writes), ``~target_frame`` (look the cloud's
frame up in TF at the message stamp), ``~tf_timeout`` (s, default 0.1), and any
parameter of the method under its own name — ``~search_radius``,
``~deviation``, ``~buffer``, ``~cell_resolution``, ``~leaf_x``,
``~cluster_tolerance``, ``~min_cluster_size``, ``~depth_max``, ``~ground_z`` …
(see ``cloud2grid methods NAME``). A malformed message is logged and skipped.
Processing time per frame is logged at debug level.

    rosrun-style:  cloud2grid ros1 points:=/camera/depth/points _method:=slope _deviation:=30
"""

from __future__ import annotations

import sys
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from cloud2grid.core.errors import Cloud2GridError
from cloud2grid.core.grid import OccupancyGrid
from cloud2grid.frames.transforms import matrix_to_quaternion, quaternion_to_matrix, transform_cloud
from cloud2grid.methods import Method, MethodParams
from cloud2grid.pipelines.config import resolve_params
from cloud2grid.ros.pointcloud2 import decode, encode

__all__ = ["Node", "main"]

_RESERVED = {"method", "config", "target_frame", "tf_timeout"}


class Node:
    """The node's state: method, parameters, publishers, optional TF buffer."""

    def __init__(self, rospy: Any) -> None:
        from nav_msgs.msg import OccupancyGrid as GridMsg
        from sensor_msgs.msg import PointCloud2

        self.rospy = rospy
        private = {k.lstrip("~"): v for k, v in _private_params(rospy).items()}
        method_values = {k: v for k, v in private.items() if k not in _RESERVED}
        self.method: Method[Any]
        self.params: MethodParams
        self.method, self.params = resolve_params(private.get("method"), private.get("config"), method_values)
        self.target_frame: str | None = private.get("target_frame") or None
        self.tf_timeout = float(private.get("tf_timeout", 0.1))
        self.tf_buffer: Any = None
        if self.target_frame:
            import tf2_ros

            self.tf_buffer = tf2_ros.Buffer()
            self._tf_listener = tf2_ros.TransformListener(self.tf_buffer)
        self.grid_pub = rospy.Publisher("grid", GridMsg, queue_size=1, latch=True)
        self.cloud_pub = rospy.Publisher("labelled_points", PointCloud2, queue_size=1)
        self.sub = rospy.Subscriber("points", PointCloud2, self.callback, queue_size=1, buff_size=1 << 24)
        rospy.loginfo(
            "cloud2grid: method %s on %s -> %s, %s", self.method.name, self.sub.resolved_name,
            self.grid_pub.resolved_name, self.cloud_pub.resolved_name,
        )  # fmt: skip

    def callback(self, msg: Any) -> None:
        """Convert one cloud; log and survive anything wrong with it."""
        t0 = time.perf_counter()
        try:
            cloud = decode(msg)
            if self.tf_buffer is not None and self.target_frame and cloud.frame_id != self.target_frame:
                cloud = transform_cloud(
                    cloud, self._lookup(cloud.frame_id, msg.header.stamp), self.target_frame
                )
            grid = self.method.run(cloud, self.params, None)
        except Cloud2GridError as exc:
            self.rospy.logwarn("cloud2grid: skipped a cloud: %s", exc)
            return
        except Exception as exc:  # a live node must survive whatever arrives
            self.rospy.logerr("cloud2grid: skipped a cloud (%s: %s)", type(exc).__name__, exc)
            return
        self.grid_pub.publish(self._grid_msg(grid, msg.header))
        self.cloud_pub.publish(self._cloud_msg(grid, cloud, msg.header))
        self.rospy.logdebug(
            "cloud2grid: %d points -> %s in %.1f ms",
            len(cloud),
            grid.spec.shape,
            (time.perf_counter() - t0) * 1e3,
        )

    def _lookup(self, source: str, stamp: Any) -> np.ndarray:
        import tf2_ros

        try:
            ts = self.tf_buffer.lookup_transform(
                self.target_frame, source, stamp, self.rospy.Duration(self.tf_timeout)
            )
        except (
            tf2_ros.LookupException,
            tf2_ros.ConnectivityException,
            tf2_ros.ExtrapolationException,
        ) as exc:
            raise Cloud2GridError(f"no transform from {source!r} to {self.target_frame!r}: {exc}") from None
        tr, q = ts.transform.translation, ts.transform.rotation
        m = np.eye(4)
        m[:3, :3] = quaternion_to_matrix(q.x, q.y, q.z, q.w)
        m[:3, 3] = (tr.x, tr.y, tr.z)
        return m

    def _grid_msg(self, grid: OccupancyGrid, header: Any) -> Any:
        from nav_msgs.msg import OccupancyGrid as GridMsg

        s = grid.spec
        out = GridMsg()
        out.header.stamp = header.stamp
        out.header.frame_id = s.frame_id or header.frame_id
        out.info.map_load_time = header.stamp
        out.info.resolution = s.resolution
        out.info.width, out.info.height = s.width, s.height
        out.info.origin.position.x, out.info.origin.position.y = s.origin_x, s.origin_y
        c, sn = np.cos(s.origin_yaw), np.sin(s.origin_yaw)
        qx, qy, qz, qw = matrix_to_quaternion(np.array([[c, -sn, 0], [sn, c, 0], [0, 0, 1]]))
        o = out.info.origin.orientation
        o.x, o.y, o.z, o.w = qx, qy, qz, qw
        out.data = grid.flat_data().tolist()  # OccupancyGrid.data rejects bytes
        return out

    def _cloud_msg(self, grid: OccupancyGrid, cloud: Any, header: Any) -> Any:
        from sensor_msgs.msg import PointCloud2, PointField

        extra = dict(grid.point_fields)
        if grid.point_labels is not None:
            extra["label"] = grid.point_labels
        p = encode(cloud, extra)
        out = PointCloud2()
        out.header.stamp = header.stamp
        out.header.frame_id = cloud.frame_id or header.frame_id
        out.height, out.width = p.height, p.width
        out.fields = [
            PointField(name=f.name, offset=f.offset, datatype=f.datatype, count=f.count) for f in p.fields
        ]
        out.is_bigendian, out.point_step, out.row_step = p.is_bigendian, p.point_step, p.row_step
        out.data, out.is_dense = p.data, p.is_dense
        return out


def _private_params(rospy: Any) -> dict[str, Any]:
    ns = rospy.get_name() + "/"
    return {name[len(ns) :]: rospy.get_param(name) for name in rospy.get_param_names() if name.startswith(ns)}


def main(argv: Sequence[str] | None = None) -> int:
    """Run the node until shutdown; returns the exit code."""
    try:
        import rospy
    except ImportError:
        sys.stderr.write(
            "error: the ROS 1 node needs rospy (Debian: apt-get install ros-core python3-rospy python3-sensor-msgs "
            "python3-nav-msgs python3-tf2-ros) and a Python that can import it (/usr/bin/python3, or a venv made "
            "with --system-site-packages)\n"
        )
        return 2
    rospy.init_node("cloud2grid", argv=list(argv) if argv is not None else sys.argv)
    try:
        Node(rospy)
    except Cloud2GridError as exc:
        rospy.logfatal("cloud2grid: %s", exc)
        return exc.exit_code
    rospy.spin()
    return 0


if __name__ == "__main__":
    sys.exit(main())
