"""The live ROS 1 node against a real roscore on loopback (skipped where rospy is not importable)."""

from __future__ import annotations

import json
import math
import os
import shutil
import signal
import socket
import subprocess
import sys
import textwrap
import time
import xmlrpc.client
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from tests.scenes import floor_box_wall_overhang

pytestmark = pytest.mark.skipif(
    subprocess.run(
        [sys.executable, "-c", "import rospy, nav_msgs.msg, sensor_msgs.msg"], capture_output=True
    ).returncode
    != 0
    or shutil.which("roscore") is None,
    reason="ROS 1 (rospy, roscore) not installed: apt-get install ros-core python3-rospy python3-sensor-msgs "
    "python3-nav-msgs python3-tf2-ros, and a venv made with --system-site-packages",
)


def _free_port() -> int:
    """11311 (ROS's default) when it is free, else any free port."""
    for port in (11311, 0):
        with socket.socket() as s:
            try:
                s.bind(("127.0.0.1", port))
            except OSError:
                continue
            return int(s.getsockname()[1])
    raise RuntimeError("no free port")


def _stop(proc: subprocess.Popen[bytes]) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


@pytest.fixture
def ros_env(tmp_path: Path) -> Iterator[dict[str, str]]:
    port = _free_port()
    env = dict(
        os.environ, ROS_MASTER_URI=f"http://127.0.0.1:{port}", ROS_IP="127.0.0.1", ROS_HOME=str(tmp_path)
    )
    core = subprocess.Popen(
        ["roscore", "-p", str(port)], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    master = xmlrpc.client.ServerProxy(env["ROS_MASTER_URI"])
    deadline = time.monotonic() + 30
    while True:
        try:
            master.getSystemState("/probe")
            break
        except OSError:
            if time.monotonic() > deadline or core.poll() is not None:
                _stop(core)
                pytest.fail("roscore did not come up")
            time.sleep(0.2)
    yield env
    _stop(core)


PROBE = textwrap.dedent(
    """
    import json, sys, time
    import numpy as np
    import rospy
    from nav_msgs.msg import OccupancyGrid
    from sensor_msgs.msg import PointCloud2, PointField
    from cloud2grid import PointCloud
    from cloud2grid.ros.pointcloud2 import encode, decode

    rospy.init_node("probe")
    pts = np.load(sys.argv[1])
    if len(sys.argv) > 2:  # the node looks the cloud's frame up in TF
        import tf2_ros
        from geometry_msgs.msg import TransformStamped
        ts = TransformStamped()
        ts.header.stamp = rospy.Time.now()
        ts.header.frame_id, ts.child_frame_id = "base_link", "map"
        ts.transform.translation.x = float(sys.argv[2])
        ts.transform.rotation.w = 1.0
        broadcaster = tf2_ros.StaticTransformBroadcaster()
        broadcaster.sendTransform(ts)
    got = {}
    rospy.Subscriber("/grid", OccupancyGrid, lambda m: got.setdefault("grid", m))
    rospy.Subscriber("/labelled_points", PointCloud2, lambda m: got.setdefault("cloud", m))
    pub = rospy.Publisher("/cloud", PointCloud2, queue_size=10)
    deadline = time.time() + 20
    while pub.get_num_connections() == 0 and time.time() < deadline:
        time.sleep(0.05)

    def msg(cloud, drop_z=False, cut=False):
        p = encode(cloud)
        m = PointCloud2()
        m.header.frame_id = "map"
        m.header.stamp = rospy.Time.now()
        m.height, m.width = p.height, p.width
        fields = [f for f in p.fields if not (drop_z and f.name == "z")]
        m.fields = [PointField(name=f.name, offset=f.offset, datatype=f.datatype, count=f.count) for f in fields]
        m.is_bigendian, m.point_step, m.row_step = p.is_bigendian, p.point_step, p.row_step
        m.data = p.data[: len(p.data) // 2] if cut else p.data
        m.is_dense = p.is_dense
        return m

    cloud = PointCloud(pts, frame_id="map")
    pub.publish(msg(cloud, drop_z=True))   # malformed: no z field
    time.sleep(0.5)
    pub.publish(msg(cloud, cut=True))      # malformed: data shorter than width x point_step
    time.sleep(0.5)
    pub.publish(msg(cloud))
    while ("grid" not in got or "cloud" not in got) and time.time() < deadline:
        time.sleep(0.05)
    g = got.get("grid")
    c = got.get("cloud")
    out = {"ok": g is not None and c is not None}
    if g is not None:
        out.update(width=g.info.width, height=g.info.height, resolution=g.info.resolution,
                   origin=[g.info.origin.position.x, g.info.origin.position.y], data=list(g.data),
                   frame=g.header.frame_id)
    if c is not None:
        lc = decode(c)
        out.update(points=len(lc), labels=sorted(set(lc.fields["label"].tolist())))
    print(json.dumps(out))
    """
)


@pytest.mark.parametrize("shift", [None, 5.0], ids=["own-frame", "tf-target-frame"])
def test_node_publishes_latched_grid_and_survives_malformed_messages(
    ros_env: dict[str, str], tmp_path: Path, shift: float | None
) -> None:
    pts, expected = floor_box_wall_overhang()
    np.save(tmp_path / "scene.npy", pts)
    (tmp_path / "probe.py").write_text(PROBE)
    log = (tmp_path / "node.log").open("wb")
    x0 = 0.0 if shift is None else shift
    args = ["points:=/cloud", "_method:=height", "_resolution:=0.1", f"_extent:=[{x0}, 0.0, {x0 + 2.0}, 1.0]"]
    if shift is not None:
        args.append("_target_frame:=base_link")
    node = subprocess.Popen(
        [sys.executable, "-m", "cloud2grid.nodes.ros1", *args],
        env=ros_env,
        stdout=log,
        stderr=subprocess.STDOUT,
    )
    try:
        probe = subprocess.run(
            [sys.executable, str(tmp_path / "probe.py"), str(tmp_path / "scene.npy"), *([str(shift)] if shift else [])],
            env=ros_env, capture_output=True, timeout=120, text=True,
        )  # fmt: skip
        assert probe.returncode == 0, probe.stderr
        out = json.loads(probe.stdout.strip().splitlines()[-1])
        assert out["ok"], (tmp_path / "node.log").read_text()
        assert node.poll() is None, "the node died"
    finally:
        _stop(node)
        log.close()
    assert (out["width"], out["height"]) == (20, 10)
    assert out["resolution"] == pytest.approx(0.1)
    assert out["origin"] == [x0, 0.0]
    assert out["frame"] == ("map" if shift is None else "base_link")
    np.testing.assert_array_equal(np.array(out["data"], np.int8).reshape(10, 20), expected)
    assert out["points"] == len(pts) and out["labels"] == [1, 2, 3]
    text = (tmp_path / "node.log").read_text()
    assert "skipped a cloud" in text and "no z field" in text
    assert "holds" in text  # the truncated message was reported too


LATCHED = textwrap.dedent(
    """
    import json, sys, time
    import numpy as np
    import rospy
    from nav_msgs.msg import OccupancyGrid
    rospy.init_node("probe_latched")
    got = {}
    rospy.Subscriber("/grid", OccupancyGrid, lambda m: got.setdefault("grid", m))
    deadline = time.time() + 30
    while "grid" not in got and time.time() < deadline:
        time.sleep(0.05)
    g = got.get("grid")
    print(json.dumps(None if g is None else {
        "width": g.info.width, "height": g.info.height, "resolution": g.info.resolution, "frame": g.header.frame_id,
        "origin": [g.info.origin.position.x, g.info.origin.position.y], "data": list(g.data),
        "stamp": g.header.stamp.to_nsec()}))
    """
)


@pytest.mark.shared
def test_node_on_the_real_bag_played_by_rosbag(ros_env: dict[str, str], tmp_path: Path) -> None:
    """`rosbag play` of the Luminar bag into the node; the latched grid equals the offline conversion
    of the bag's last cloud."""
    bag = Path(__file__).resolve().parents[2] / "shared" / "data" / "bags" / "embag_test_luminar.bag"
    if not bag.exists():
        pytest.skip("../shared/data not present")
    if shutil.which("rosbag") is None:
        pytest.skip("rosbag (python3-rosbag) not installed")
    params = {"resolution": 0.5, "ground_z": -3.2, "max_range": 80.0}
    log = (tmp_path / "node.log").open("wb")
    node = subprocess.Popen(
        [sys.executable, "-m", "cloud2grid.nodes.ros1", "points:=/luminar_pointcloud", "_method:=height",
         *(f"_{k}:={v}" for k, v in params.items())],
        env=ros_env, stdout=log, stderr=subprocess.STDOUT,
    )  # fmt: skip
    try:
        time.sleep(3.0)  # node up and subscribed before the bag plays
        play = subprocess.run(["rosbag", "play", "-q", "-r", "0.25", str(bag)], env=ros_env, capture_output=True,
                              timeout=120, text=True)  # fmt: skip
        assert play.returncode == 0, play.stderr
        time.sleep(2.0)
        (tmp_path / "latched.py").write_text(LATCHED)
        probe = subprocess.run([sys.executable, str(tmp_path / "latched.py")], env=ros_env, capture_output=True,
                               timeout=60, text=True)  # fmt: skip
        assert probe.returncode == 0, probe.stderr
        out = json.loads(probe.stdout.strip().splitlines()[-1])
        assert out is not None, (tmp_path / "node.log").read_text()
        assert node.poll() is None
    finally:
        _stop(node)
        log.close()
    from rosbags.highlevel import AnyReader

    from cloud2grid.pipelines.convert import convert
    from cloud2grid.ros.pointcloud2 import decode

    with AnyReader([bag]) as reader:
        conns = [c for c in reader.connections if c.topic == "/luminar_pointcloud"]
        msgs = [reader.deserialize(raw, c.msgtype) for c, _t, raw in reader.messages(connections=conns)]
    last = decode(msgs[-1])
    expected = convert(last, "height", **params)
    assert out["frame"] == "luminar_lidar" and out["resolution"] == pytest.approx(0.5)
    assert (out["width"], out["height"]) == (expected.spec.width, expected.spec.height)
    assert out["stamp"] == last.stamp_ns
    np.testing.assert_array_equal(np.array(out["data"], np.int8), expected.flat_data())


FUSE_PROBE = textwrap.dedent(
    """
    import json, math, sys, time
    import numpy as np
    import rospy, tf2_ros
    from geometry_msgs.msg import TransformStamped
    from nav_msgs.msg import OccupancyGrid
    from sensor_msgs.msg import LaserScan

    rospy.init_node("probe_fuse")
    ranges = np.load(sys.argv[1])
    ts = TransformStamped()
    ts.header.stamp = rospy.Time.now()
    ts.header.frame_id, ts.child_frame_id = "odom", "laser"
    ts.transform.translation.x, ts.transform.translation.y, ts.transform.translation.z = 2.0, 1.5, 0.3
    ts.transform.rotation.w = 1.0
    tf2_ros.StaticTransformBroadcaster().sendTransform(ts)
    got = []
    rospy.Subscriber("/grid", OccupancyGrid, lambda m: got.append(m))
    pub = rospy.Publisher("/scan", LaserScan, queue_size=20)
    deadline = time.time() + 30
    while pub.get_num_connections() == 0 and time.time() < deadline:
        time.sleep(0.05)
    time.sleep(0.5)
    for k in range(6):
        m = LaserScan()
        m.header.frame_id = "laser"
        m.header.stamp = rospy.Time.now()
        m.angle_min, m.angle_increment = -math.pi + math.pi / 360, 2 * math.pi / 360
        m.angle_max = math.pi - math.pi / 360
        m.range_min, m.range_max = 0.05, 20.0
        m.ranges = ranges.tolist()
        pub.publish(m)
        time.sleep(0.3)
    time.sleep(1.5)
    g = got[-1] if got else None
    print(json.dumps(None if g is None else {
        "n": len(got), "frame": g.header.frame_id, "width": g.info.width, "height": g.info.height,
        "resolution": g.info.resolution, "origin": [g.info.origin.position.x, g.info.origin.position.y],
        "data": list(g.data)}))
    """
)


def test_node_fuses_laserscans_into_a_rolling_map(ros_env: dict[str, str], tmp_path: Path) -> None:
    """~fuse:=true: LaserScans at their TF pose, fused into a rolling window published at
    ~publish_rate; the published map is the one an offline Fuser makes from the same scans."""
    from cloud2grid.fusion import Fuser
    from cloud2grid.ros.laserscan import scan_arrays
    from cloud2grid.synthetic import laser_frame, room_world, yaw_pose

    pose = yaw_pose(2.0, 1.5, 0.3, 0.0)
    fr = laser_frame(room_world(), 0, pose, beams=360, range_max=20.0)
    a = -math.pi + 2 * math.pi * (np.arange(360) + 0.5) / 360
    r = np.full(360, np.inf)
    xy = fr.cloud.xyz[:, :2].astype(np.float64)
    r[np.rint((np.arctan2(xy[:, 1], xy[:, 0]) - a[0]) / (2 * math.pi / 360)).astype(int) % 360] = np.hypot(
        xy[:, 0], xy[:, 1]
    )
    np.save(tmp_path / "ranges.npy", r.astype(np.float32))
    (tmp_path / "probe.py").write_text(FUSE_PROBE)
    log = (tmp_path / "node.log").open("wb")
    args = [
        "_fuse:=true",
        "_target_frame:=odom",
        "_resolution:=0.1",
        "_publish_rate:=4.0",
        "_fusion:={window: 8.0}",
    ]
    node = subprocess.Popen(
        [sys.executable, "-m", "cloud2grid.nodes.ros1", *args],
        env=ros_env,
        stdout=log,
        stderr=subprocess.STDOUT,
    )
    try:
        probe = subprocess.run(
            [sys.executable, str(tmp_path / "probe.py"), str(tmp_path / "ranges.npy")],
            env=ros_env, capture_output=True, timeout=120, text=True,
        )  # fmt: skip
        assert probe.returncode == 0, probe.stderr
        out = json.loads(probe.stdout.strip().splitlines()[-1])
        assert out is not None, (tmp_path / "node.log").read_text()
        assert node.poll() is None, "the node died"
    finally:
        _stop(node)
        log.close()
    assert out["frame"] == "odom" and (out["width"], out["height"]) == (80, 80)
    assert out["n"] >= 2  # published repeatedly while scans arrived
    f = Fuser({"resolution": 0.1, "window": 8.0}, frame_id="odom")
    pts, free, _, _ = scan_arrays(r, -math.pi + math.pi / 360, 2 * math.pi / 360, 0.05, 20.0)
    from cloud2grid.core.cloud import PointCloud

    for _ in range(6):
        f.insert(PointCloud(pts), pose, no_return=free, range_max=20.0)
    g = f.grid(layers=False)
    assert out["origin"] == pytest.approx([g.spec.origin_x, g.spec.origin_y])
    np.testing.assert_array_equal(np.array(out["data"], np.int8).reshape(80, 80), g.data)
