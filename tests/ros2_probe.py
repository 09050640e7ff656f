"""The other process of the ROS 2 node tests: runs with the ROS 2 venv's Python (rclpy), talks to
the node over real DDS and reports what it saw as JSON on stdout (grids as .npz files).

    python tests/ros2_probe.py PLAN.json OUT_DIR

The plan is a list of steps, run in order:

* ``{"op": "cloud", "file": F, "frame": "lidar", "stamp_ns": 0, "expect_grid": true}``: publish the
  cloud read from F (any format cloud2grid reads; ``"depth": {...}`` passes reader options) on
  ``points`` until a new grid arrives (best-effort input: republished every second), and save it
  as ``grid_<k>.npz`` with the labelled cloud's labels; with ``"expect_grid": false`` publish it
  once and check that no grid arrives within ``"quiet"`` s.
* ``{"op": "malformed", "kind": "no_z" | "truncated" | "no_frame", "file": F, "expect": TEXT}``:
  publish a broken message until the node's /rosout log says TEXT.
* ``{"op": "set", "params": {name: value}}`` / ``{"op": "get", "names": [...]}`` /
  ``{"op": "describe", "names": [...]}``: the node's parameter services.
* ``{"op": "qos"}``: the QoS of the node's ``points`` subscription and ``grid`` publisher;
  ``{"op": "late_join"}``: the stamp of the grid a subscription made now receives (transient local).
* ``{"op": "bag", "file": BAG, "topic": "/points", "count": N}``: publish the bag's /tf_static
  (transient local, as tf2_ros' static broadcaster) once, then for each of its first N clouds the
  /tf messages up to its stamp and the cloud itself, saving each grid (``bag_<k>.npz``). A
  LaserScan topic goes out on ``scan``; ``"fused": true`` expects no labelled cloud.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import rclpy
from nav_msgs.msg import OccupancyGrid
from rcl_interfaces.msg import Log
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.srv import DescribeParameters, GetParameters, SetParameters
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from sensor_msgs.msg import LaserScan, PointCloud2, PointField

from cloud2grid import PointCloud
from cloud2grid.io.readers import read_cloud
from cloud2grid.ros.pointcloud2 import decode, encode

TIMEOUT = 60.0


class Probe:
    def __init__(self, node_name: str) -> None:
        self.node = Node("probe")
        self.target = node_name  # the cloud2grid node's full name, e.g. /t123/cloud2grid
        latched = QoSProfile(
            depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
        )
        self.grids: list[Any] = []
        self.clouds: list[Any] = []
        self.logs: list[str] = []
        self.node.create_subscription(OccupancyGrid, "grid", self.grids.append, latched)
        self.node.create_subscription(PointCloud2, "labelled_points", self.clouds.append, 10)
        self.node.create_subscription(Log, "/rosout", lambda m: self.logs.append(m.msg), 100)
        self.pub = self.node.create_publisher(PointCloud2, "points", qos_profile_sensor_data)
        self.tf_pub: Any = None

    def spin_until(
        self, cond: Any, timeout: float = TIMEOUT, every: float | None = None, act: Any = None
    ) -> bool:
        deadline = time.monotonic() + timeout
        last = -1e9
        while time.monotonic() < deadline:
            if act is not None and every is not None and time.monotonic() - last >= every:
                act()
                last = time.monotonic()
            rclpy.spin_once(self.node, timeout_sec=0.02)
            if cond():
                return True
        return False

    def new_grid(
        self, msg: Any, timeout: float = TIMEOUT, pub: Any = None, labelled: bool = True
    ) -> tuple[Any, Any] | None:
        """Publish ``msg`` (on ``pub``, default ``points``; again every second: the input is best
        effort) until the grid (and, if ``labelled``, the labelled cloud) of its stamp come — a
        late grid of an earlier cloud does not count."""
        pub = pub or self.pub
        stamp = (msg.header.stamp.sec, msg.header.stamp.nanosec)

        def mine(msgs: list[Any]) -> Any:
            return next(
                (m for m in reversed(msgs) if (m.header.stamp.sec, m.header.stamp.nanosec) == stamp), None
            )

        ok = self.spin_until(
            lambda: mine(self.grids) is not None and (not labelled or mine(self.clouds) is not None),
            timeout,
            every=1.0,
            act=lambda: pub.publish(msg),
        )
        return (mine(self.grids), mine(self.clouds)) if ok else None

    def logged(self, text: str, msg: PointCloud2 | None = None, timeout: float = TIMEOUT) -> bool:
        """Wait until the node's /rosout log says ``text`` (publishing ``msg`` every second)."""
        act = None if msg is None else (lambda: self.pub.publish(msg))
        return self.spin_until(lambda: any(text in s for s in self.logs), timeout, every=1.0, act=act)

    def wait_node(self) -> None:
        ok = self.spin_until(
            lambda: self.pub.get_subscription_count() > 0 and self.node.count_publishers("grid") > 0
        )
        if not ok:
            raise SystemExit("the node's points subscription / grid publisher never showed up")

    def call(self, srv: Any, name: str, req: Any) -> Any:
        client = self.node.create_client(srv, f"{self.target}/{name}")
        if not client.wait_for_service(timeout_sec=TIMEOUT):
            raise SystemExit(f"service {self.target}/{name} not available")
        fut = client.call_async(req)
        rclpy.spin_until_future_complete(self.node, fut, timeout_sec=TIMEOUT)
        if fut.result() is None:
            raise SystemExit(f"service {name} did not answer")
        return fut.result()


def _msg(cloud: PointCloud, frame: str, stamp_ns: int, kind: str | None = None) -> PointCloud2:
    p = encode(cloud)
    m = PointCloud2()
    m.header.frame_id = "" if kind == "no_frame" else frame
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(int(stamp_ns), 1_000_000_000)
    m.height, m.width = p.height, p.width
    fields = [f for f in p.fields if not (kind == "no_z" and f.name == "z")]
    m.fields = [PointField(name=f.name, offset=f.offset, datatype=f.datatype, count=f.count) for f in fields]
    m.is_bigendian, m.point_step, m.row_step, m.is_dense = (
        p.is_bigendian,
        p.point_step,
        p.row_step,
        p.is_dense,
    )
    data = p.data[: len(p.data) // 2] if kind == "truncated" else p.data
    m.data = bytes(data)
    return m


def _save(path: Path, g: Any, c: Any | None) -> dict[str, Any]:
    info = {
        "width": g.info.width, "height": g.info.height, "resolution": g.info.resolution,
        "origin": [g.info.origin.position.x, g.info.origin.position.y, g.info.origin.position.z],
        "orientation": [g.info.origin.orientation.x, g.info.origin.orientation.y,
                        g.info.origin.orientation.z, g.info.origin.orientation.w],
        "frame": g.header.frame_id, "stamp_ns": g.header.stamp.sec * 1_000_000_000 + g.header.stamp.nanosec,
    }  # fmt: skip
    labels = np.zeros(0, np.uint8) if c is None else decode(c).fields["label"]
    info["cloud_frame"] = None if c is None else c.header.frame_id
    np.savez(path, data=np.asarray(g.data, np.int8), labels=labels)
    info["file"] = str(path)
    return info


def _scan_msg(m: Any) -> LaserScan:
    """An rclpy LaserScan from a rosbags one."""
    out = LaserScan()
    out.header.frame_id = m.header.frame_id
    out.header.stamp.sec, out.header.stamp.nanosec = m.header.stamp.sec, m.header.stamp.nanosec
    for name in ("angle_min", "angle_max", "angle_increment", "time_increment", "scan_time", "range_min",
                 "range_max"):  # fmt: skip
        setattr(out, name, float(getattr(m, name)))
    out.ranges = [float(v) for v in m.ranges]
    out.intensities = [float(v) for v in m.intensities]
    return out


def _tf_msg(m: Any) -> Any:
    from geometry_msgs.msg import TransformStamped
    from tf2_msgs.msg import TFMessage

    out = TFMessage()
    for t in m.transforms:
        ts = TransformStamped()
        ts.header.frame_id, ts.child_frame_id = t.header.frame_id, t.child_frame_id
        ts.header.stamp.sec, ts.header.stamp.nanosec = t.header.stamp.sec, t.header.stamp.nanosec
        tr, q = t.transform.translation, t.transform.rotation
        ts.transform.translation.x, ts.transform.translation.y, ts.transform.translation.z = tr.x, tr.y, tr.z
        r = ts.transform.rotation
        r.x, r.y, r.z, r.w = q.x, q.y, q.z, q.w
        out.transforms.append(ts)
    return out


def run(plan: list[dict[str, Any]], out: Path, node_name: str) -> list[Any]:
    probe = Probe(node_name)
    probe.wait_node()
    results: list[Any] = []
    for k, step in enumerate(plan):
        op = step["op"]
        if op == "cloud":
            cloud = read_cloud(step["file"], **step.get("reader", {}))
            msg = _msg(cloud, step.get("frame", "lidar"), step.get("stamp_ns", 0))
            if step.get("expect_grid", True):
                got = probe.new_grid(msg)
                if got is None:
                    raise SystemExit(f"step {k}: no grid within {TIMEOUT} s")
                results.append(_save(out / f"grid_{k}.npz", *got))
            else:  # a cloud the node must refuse: its error is logged, no grid comes
                probe.spin_until(lambda: False, timeout=1.5)  # let earlier republished clouds drain
                before = len(probe.grids)
                seen = probe.logged(step["expect"], msg)
                probe.spin_until(lambda: False, timeout=float(step.get("quiet", 2.0)))
                results.append({"grid": len(probe.grids) > before, "log_seen": seen})
        elif op == "malformed":
            cloud = read_cloud(step["file"])
            msg = _msg(cloud, "lidar", 0, step["kind"])
            before = len(probe.grids)
            seen = probe.logged(step["expect"], msg)
            results.append({"log_seen": seen, "grid": len(probe.grids) > before})
        elif op == "set":
            req = SetParameters.Request(
                parameters=[Parameter(n, value=v).to_parameter_msg() for n, v in step["params"].items()]
            )
            res = probe.call(SetParameters, "set_parameters", req)
            results.append([{"ok": r.successful, "reason": r.reason} for r in res.results])
        elif op == "get":
            res = probe.call(GetParameters, "get_parameters", GetParameters.Request(names=step["names"]))
            results.append(
                [
                    Parameter.from_parameter_msg(ParameterMsg(name=n, value=v)).value
                    for n, v in zip(step["names"], res.values, strict=True)
                ]
            )
        elif op == "describe":
            res = probe.call(
                DescribeParameters, "describe_parameters", DescribeParameters.Request(names=step["names"])
            )
            results.append([
                {"name": d.name, "type": d.type, "description": d.description, "constraints": d.additional_constraints,
                 "read_only": d.read_only,
                 "range": [[r.from_value, r.to_value] for r in list(d.floating_point_range) + list(d.integer_range)]}
                for d in res.descriptors
            ])  # fmt: skip
        elif op == "bag":
            results.append(_bag(probe, step, out))
        elif op == "qos":  # the QoS the node's endpoints offer / request, as DDS discovery reports it
            ns = probe.target.rsplit("/", 1)[0]

            def info(endpoints: list[Any]) -> list[dict[str, Any]]:
                return [
                    {"node": e.node_name, "reliability": e.qos_profile.reliability.name.lower(),
                     "durability": e.qos_profile.durability.name.lower()}  # (depth is not in discovery)
                    for e in endpoints if e.node_name == "cloud2grid"
                ]  # fmt: skip

            results.append({
                "points": info(probe.node.get_subscriptions_info_by_topic(f"{ns}/points")),
                "grid": info(probe.node.get_publishers_info_by_topic(f"{ns}/grid")),
            })  # fmt: skip
        elif op == "late_join":  # a new subscriber (as Nav2's costmap starting late) gets the last map
            results.append(_late_join(probe))
        else:
            raise SystemExit(f"unknown step {op!r}")
    probe.node.destroy_node()
    return results


def _late_join(probe: Probe) -> int | None:
    late: list[Any] = []
    qos = QoSProfile(
        depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
    )
    probe.node.create_subscription(OccupancyGrid, "grid", late.append, qos)
    probe.spin_until(lambda: bool(late), timeout=20)
    return None if not late else late[0].header.stamp.sec * 1_000_000_000 + late[0].header.stamp.nanosec


def _bag(probe: Probe, step: dict[str, Any], out: Path) -> list[Any]:
    from rosbags.highlevel import AnyReader
    from tf2_msgs.msg import TFMessage

    tf_qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
    static_qos = QoSProfile(
        depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
    )
    tf_pub = probe.node.create_publisher(TFMessage, "/tf", tf_qos)
    static_pub = probe.node.create_publisher(TFMessage, "/tf_static", static_qos)
    probe.spin_until(lambda: tf_pub.get_subscription_count() > 0 and static_pub.get_subscription_count() > 0)
    saved = []
    with AnyReader([Path(step["file"])]) as reader:
        msgs, clouds, last = [], 0, None
        for conn, t, raw in reader.messages():
            if last is not None and t > last:
                break  # past the last cloud's /tf and /tf_static (same bag time)
            if conn.topic in ("/tf", "/tf_static", step["topic"]):
                msgs.append((conn.topic, reader.deserialize(raw, conn.msgtype)))
                if conn.topic == step["topic"]:
                    clouds += 1
                    last = t if clouds == step["count"] else None
    for topic, m in msgs:
        if topic == "/tf_static":
            static_pub.publish(_tf_msg(m))
    # the bag has each cloud first, then the /tf of its time: the cloud goes out first, so the
    # node has to wait for its transform (as a live driver often makes it)
    groups: list[tuple[Any, list[Any]]] = []
    for topic, m in msgs:
        if topic == step["topic"]:
            groups.append((m, []))
        elif topic == "/tf":
            if groups:
                groups[-1][1].append(m)
            else:
                tf_pub.publish(_tf_msg(m))
    scans = "ranges" in dir(groups[0][0]) if groups else False
    scan_pub = probe.node.create_publisher(LaserScan, "scan", qos_profile_sensor_data) if scans else None
    if scan_pub is not None:
        probe.spin_until(lambda: scan_pub.get_subscription_count() > 0)
    for m, tfs in groups:
        stamp = m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec
        msg = _scan_msg(m) if scans else _msg(decode(m), m.header.frame_id, stamp)
        pub = scan_pub or probe.pub
        pub.publish(msg)
        for t in tfs:
            tf_pub.publish(_tf_msg(t))
        got = probe.new_grid(msg, pub=pub, labelled=not step.get("fused", False))
        if got is None:
            raise SystemExit(f"no grid for the bag cloud at {stamp}")
        saved.append(_save(out / f"bag_{len(saved)}.npz", *got))
    return saved


def main() -> int:
    plan = json.loads(Path(sys.argv[1]).read_text())
    out = Path(sys.argv[2])
    rclpy.init(args=sys.argv)
    try:
        results = run(plan["steps"], out, plan["node"])
    finally:
        rclpy.try_shutdown()
    print(json.dumps(results))
    return 0


if __name__ == "__main__":
    sys.exit(main())
