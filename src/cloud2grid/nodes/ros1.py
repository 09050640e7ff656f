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

Multi-frame mode (``~fuse:=true``, needs ``~target_frame``, the TF fixed frame such as odom
or map): every cloud on ``points`` and every sensor_msgs/LaserScan on ``scan`` is fused at its
TF pose into one rolling log-odds map around the sensor (``cloud2grid.fusion.Fuser``), and
the map is published on ``grid`` at ``~publish_rate`` Hz (default 1) whenever a frame was
fused since. ``~fusion`` holds the fusion parameters as a dictionary (``FusionParams``:
``window`` m, default 20; ``p_hit``, ``p_miss``, ``max_range``, ``dynamic`` …; the resolution
is the method's).

    rosrun-style:  cloud2grid ros1 points:=/camera/depth/points _method:=slope _deviation:=30
"""

from __future__ import annotations

import sys
import threading
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from cloud2grid.core.errors import Cloud2GridError, ConfigError
from cloud2grid.frames.transforms import quaternion_to_matrix, transform_cloud
from cloud2grid.fusion import Fuser, fusion_params
from cloud2grid.nodes.common import HeapTrimmer, converter_from_params
from cloud2grid.ros.laserscan import decode_scan
from cloud2grid.ros.messages import GRID_TYPE, grid_message, labelled_cloud_message
from cloud2grid.ros.pointcloud2 import decode

__all__ = ["Node", "main"]

_RESERVED = {"method", "config", "target_frame", "tf_timeout", "fuse", "publish_rate", "fusion"}
#: fused mode's default rolling window, m (FusionParams' own default grows the map without bound)
FUSED_WINDOW = 20.0


class Node:
    """The node's state: method, parameters, publishers, optional TF buffer."""

    def __init__(self, rospy: Any) -> None:
        from nav_msgs.msg import OccupancyGrid as GridMsg
        from sensor_msgs.msg import PointCloud2

        self.rospy = rospy
        private = {k.lstrip("~"): v for k, v in _private_params(rospy).items()}
        nested = {k.split("/", 1)[1]: private.pop(k) for k in list(private) if k.startswith("fusion/")}
        if nested:  # ~fusion given as a dictionary arrives as fusion/NAME parameters
            private["fusion"] = {**(private.get("fusion") or {}), **nested}
        self._trim_heap = HeapTrimmer()
        self.converter, warnings = converter_from_params(private, _RESERVED)
        for w in warnings:
            rospy.logwarn("cloud2grid: %s", w)
        self.target_frame: str | None = private.get("target_frame") or None
        self.tf_timeout = float(private.get("tf_timeout", 0.1))
        self.tf_buffer: Any = None
        if self.target_frame:
            import tf2_ros

            self.tf_buffer = tf2_ros.Buffer()
            self._tf_listener = tf2_ros.TransformListener(self.tf_buffer)
        self.grid_pub = rospy.Publisher("grid", GridMsg, queue_size=1, latch=True)
        self.cloud_pub = rospy.Publisher("labelled_points", PointCloud2, queue_size=1)
        self.fuser: Fuser | None = None
        self._lock = threading.Lock()
        self._fused_stamp: Any = None
        if private.get("fuse", False):
            self._start_fusion(rospy, private)
        self.sub = rospy.Subscriber("points", PointCloud2, self.callback, queue_size=1, buff_size=1 << 24)
        rospy.loginfo(
            "cloud2grid: method %s on %s -> %s, %s", self.converter.method.name, self.sub.resolved_name,
            self.grid_pub.resolved_name, self.cloud_pub.resolved_name,
        )  # fmt: skip

    def _start_fusion(self, rospy: Any, private: dict[str, Any]) -> None:
        """Fused mode: the Fuser, the LaserScan subscriber and the publishing timer."""
        from sensor_msgs.msg import LaserScan

        if not self.target_frame:
            raise ConfigError("~fuse needs ~target_frame: the TF fixed frame the map is built in (odom, map)")
        values = private.get("fusion") or {}
        if not isinstance(values, dict):
            raise ConfigError(f"~fusion must be a dictionary of fusion parameters, got {values!r}")
        values = {"window": FUSED_WINDOW, **values, "resolution": self.converter.params.resolution}
        self.fuser = Fuser(
            fusion_params(values), self.converter.method, self.converter.params, frame_id=self.target_frame
        )
        rate = float(private.get("publish_rate", 1.0))
        if not rate > 0:
            raise ConfigError(f"~publish_rate must be a positive rate in Hz, got {rate}")
        self.scan_sub = rospy.Subscriber("scan", LaserScan, self.scan_callback, queue_size=10)
        self.timer = rospy.Timer(rospy.Duration(1.0 / rate), self._publish_fused)
        rospy.loginfo(
            "cloud2grid: fusing into a rolling map in %r published at %g Hz", self.target_frame, rate
        )

    def scan_callback(self, msg: Any) -> None:
        """Fused mode: fuse one LaserScan at its TF pose."""
        try:
            scan = decode_scan(msg)
            self._fuse(scan.cloud, msg.header, scan.no_return, scan.range_max)
        except Cloud2GridError as exc:
            self.rospy.logwarn("cloud2grid: skipped a scan: %s", exc)
        except Exception as exc:  # a live node must survive whatever arrives
            self.rospy.logerr("cloud2grid: skipped a scan (%s: %s)", type(exc).__name__, exc)
        finally:
            self._trim_heap()

    def _fuse(self, cloud: Any, header: Any, no_return: Any = None, range_max: float | None = None) -> None:
        assert self.fuser is not None
        if not cloud.frame_id:
            raise Cloud2GridError("empty header.frame_id: the frame is unknown")
        pose = self._lookup(cloud.frame_id, header.stamp)
        with self._lock:
            self.fuser.insert(cloud, pose, no_return=no_return, range_max=range_max)
            self._fused_stamp = header.stamp

    def _publish_fused(self, _event: Any = None) -> None:
        """Publish the rolling map if a frame was fused since the last time."""
        if self.fuser is None:
            return
        with self._lock:
            if self._fused_stamp is None:
                return
            stamp, self._fused_stamp = self._fused_stamp, None
            grid = self.fuser.grid(layers=False)
        header = self._header(
            type("H", (), {"stamp": stamp, "frame_id": grid.spec.frame_id})(), grid.spec.frame_id
        )
        self.grid_pub.publish(grid_message(grid, header, _make_ros1))

    def callback(self, msg: Any) -> None:
        """Convert one cloud (fused mode: fuse it); log and survive anything wrong with it."""
        try:
            self._handle(msg)
        finally:
            self._trim_heap()

    def _handle(self, msg: Any) -> None:
        t0 = time.perf_counter()
        if self.fuser is not None:
            try:
                self._fuse(decode(msg), msg.header)
            except Cloud2GridError as exc:
                self.rospy.logwarn("cloud2grid: skipped a cloud: %s", exc)
            except Exception as exc:  # a live node must survive whatever arrives
                self.rospy.logerr("cloud2grid: skipped a cloud (%s: %s)", type(exc).__name__, exc)
            return
        try:
            cloud = decode(msg)
            frame = None
            if self.tf_buffer is not None and self.target_frame:
                if cloud.frame_id != self.target_frame:
                    cloud = transform_cloud(
                        cloud, self._lookup(cloud.frame_id, msg.header.stamp), self.target_frame
                    )
                frame = "body"  # TF frames follow REP-103 body axes
            result = self.converter.run(cloud, frame=frame)
            cloud, grid = result.cloud, result.grid
        except Cloud2GridError as exc:
            self.rospy.logwarn("cloud2grid: skipped a cloud: %s", exc)
            return
        except Exception as exc:  # a live node must survive whatever arrives
            self.rospy.logerr("cloud2grid: skipped a cloud (%s: %s)", type(exc).__name__, exc)
            return
        self.grid_pub.publish(grid_message(grid, self._header(msg.header, grid.spec.frame_id), _make_ros1))
        self.cloud_pub.publish(
            labelled_cloud_message(grid, cloud, self._header(msg.header, cloud.frame_id), _make_ros1)
        )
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

    def _header(self, header: Any, frame_id: str) -> Any:
        from std_msgs.msg import Header

        return Header(stamp=header.stamp, frame_id=frame_id or header.frame_id)


def _make_ros1(msgtype: str, **fields: Any) -> Any:
    """A ``ros.messages`` factory over rospy's generated classes (OccupancyGrid.data must be a list)."""
    import importlib

    package, _, name = msgtype.split("/")
    if msgtype == GRID_TYPE:
        fields["data"] = fields["data"].tolist()
    return getattr(importlib.import_module(f"{package}.msg"), name)(**fields)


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
