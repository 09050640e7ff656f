"""The ROS 1 side of the live-node benchmarks (bench_ros1.py, bench_ros2.py): roscore on loopback,
the node in one process, a probe in another that publishes a cloud and timestamps each grid."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import textwrap
import time
import xmlrpc.client
from pathlib import Path

import numpy as np

#: the probe: publishes the cloud of ``argv[1]`` (an npz of ``xyz`` and ``shape``) on /points
#: ``argv[2]`` times at ``argv[3]`` Hz and prints the latencies of the grids it receives on /grid
ROS1_PROBE = textwrap.dedent(
    """
    import json, sys, time
    import numpy as np
    import rospy
    from nav_msgs.msg import OccupancyGrid
    from sensor_msgs.msg import PointCloud2, PointField
    from cloud2grid import PointCloud
    from cloud2grid.ros.pointcloud2 import encode

    frames, rate = int(sys.argv[2]), float(sys.argv[3])
    z = np.load(sys.argv[1])
    shape = tuple(z["shape"]) if z["shape"].size else None
    cloud = PointCloud(z["xyz"], shape=shape, frame_id="sensor")
    rospy.init_node("bench_probe")
    lat, arrivals = [], []
    def on_grid(m):
        now = rospy.Time.now()
        lat.append((now - m.header.stamp).to_sec() * 1e3)
        arrivals.append(time.perf_counter())
    rospy.Subscriber("/grid", OccupancyGrid, on_grid, queue_size=100)
    pub = rospy.Publisher("/points", PointCloud2, queue_size=1)
    deadline = time.time() + 30
    while pub.get_num_connections() == 0 and time.time() < deadline:
        time.sleep(0.05)
    p = encode(cloud)
    msg = PointCloud2()
    msg.header.frame_id = "sensor"
    msg.height, msg.width = p.height, p.width
    msg.fields = [PointField(name=f.name, offset=f.offset, datatype=f.datatype, count=f.count) for f in p.fields]
    msg.is_bigendian, msg.point_step, msg.row_step, msg.data, msg.is_dense = (
        p.is_bigendian, p.point_step, p.row_step, p.data, p.is_dense)
    for _ in range(5):
        msg.header.stamp = rospy.Time.now(); pub.publish(msg); time.sleep(0.4)
    time.sleep(1.0)
    lat.clear(); arrivals.clear()
    t0 = time.perf_counter()
    for k in range(frames):
        msg.header.stamp = rospy.Time.now()
        pub.publish(msg)
        time.sleep(max(0.0, t0 + (k + 1) / rate - time.perf_counter()))
    t1 = time.perf_counter()
    time.sleep(1.5)
    print(json.dumps({"latency_ms": sorted(lat), "received": len([a for a in arrivals if a <= t1 + 0.2]),
                      "seconds": t1 - t0, "sent": frames}))
    """
)


def stop(p: subprocess.Popen[bytes]) -> None:
    """Stop a node / roscore as Ctrl-C would, killing it if it does not exit in time."""
    if p.poll() is None:
        p.send_signal(signal.SIGINT)
        try:
            p.wait(timeout=20)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


def save_cloud(path: Path, xyz: np.ndarray, shape: tuple[int, int] | None) -> Path:
    """Write a cloud as the probes read it."""
    np.savez(path, xyz=xyz, shape=np.array(shape or (), np.int64))
    return path


def latency_summary(out: str) -> dict[str, float]:
    """Median and p90 latency (ms), received and sent rates (Hz) from a probe's output."""
    r = json.loads(out.strip().splitlines()[-1])
    lat = r["latency_ms"]
    return {
        "median_ms": lat[len(lat) // 2] if lat else float("nan"),
        "p90_ms": lat[int(len(lat) * 0.9)] if lat else float("nan"),
        "rate_hz": r["received"] / r["seconds"],
        "sent_hz": r["sent"] / r["seconds"],
    }


def start_roscore(tmp: Path) -> tuple[subprocess.Popen[bytes] | None, dict[str, str]]:
    """roscore on a free loopback port and the environment that points at it; (None, {}) when
    this interpreter cannot import rospy."""
    if subprocess.run([sys.executable, "-c", "import rospy"], capture_output=True).returncode:
        return None, {}
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = int(s.getsockname()[1])
    env = dict(os.environ, ROS_MASTER_URI=f"http://127.0.0.1:{port}", ROS_IP="127.0.0.1", ROS_HOME=str(tmp))
    core = subprocess.Popen(["roscore", "-p", str(port)], env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)  # fmt: skip
    master = xmlrpc.client.ServerProxy(env["ROS_MASTER_URI"])
    for _ in range(150):
        try:
            master.getSystemState("/bench")
            break
        except OSError:
            time.sleep(0.2)
    return core, env


def run_ros1(cloud: Path, method: str, params: dict[str, str], frames: int, rate: float, env: dict[str, str],
             tmp: Path) -> dict[str, float]:  # fmt: skip
    """The ROS 1 node with ``method`` and ``params`` against the probe publishing ``cloud``."""
    args = [f"_{k}:={v}" for k, v in {"method": method, **params}.items()]
    node = subprocess.Popen([sys.executable, "-m", "cloud2grid.nodes.ros1", "points:=/points", *args], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)  # fmt: skip
    try:
        (tmp / "probe1.py").write_text(ROS1_PROBE)
        out = subprocess.run([sys.executable, str(tmp / "probe1.py"), str(cloud), str(frames), str(rate)], env=env,
                             capture_output=True, text=True, timeout=600, check=True)  # fmt: skip
    finally:
        stop(node)
    return latency_summary(out.stdout)
