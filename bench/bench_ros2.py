"""Live nodes side by side: latency and sustained rate of the ROS 2 and the ROS 1 node (not a test).

For each node, cloud and method, in the same run: the node in one process, a probe in another
that publishes the cloud at ``--rate`` Hz for ``--frames`` frames and timestamps every grid as
it arrives. latency = grid arrival − cloud stamp (both the probe's wall clock); rate = grids
received per second of publishing. Clouds: a synthetic 640 × 480 Kinect frame (307,200 points,
organized) and the first 120,000 points of a real Velodyne VLS-128 street scan (../shared/data).

ROS 2: the ROS 2 venv (``make .venv-ros2/.installed``; ``--ros2-python``), Fast DDS with the
loopback large-data profile (tests/fastdds_loopback.xml), its own ROS_DOMAIN_ID.
ROS 1: roscore on loopback and this interpreter (needs rospy).

    python bench/bench_ros2.py [--frames 100] [--rate 30] [--methods height,slope,fogg] [--markdown F]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import textwrap
from pathlib import Path

import numpy as np

from _ros_live import latency_summary, run_ros1, save_cloud, start_roscore, stop

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "data"
SCAN = SHARED / "lidar" / "nebula_velodyne_vls128_1585897255376374245.pcd"
PROFILE = ROOT / "tests" / "fastdds_loopback.xml"

#: per-cloud, per-method parameters (grids of a sensible size; fogg's depth filter on the scan)
PARAMS: dict[tuple[str, str], dict[str, str]] = {
    ("vga", "height"): {"resolution": "0.05"},
    ("vga", "slope"): {"resolution": "0.05"},
    ("vga", "fogg"): {"depth_max": "6.0"},
    ("scan", "height"): {"resolution": "0.2", "ground_z": "-1.9", "max_range": "60.0"},
    ("scan", "slope"): {"resolution": "0.2", "ground_z": "-1.9", "max_range": "60.0", "search_radius": "0.5"},
    ("scan", "fogg"): {"resolution": "0.2", "ground_z": "-1.9", "depth_max": "60.0", "range_mode": "euclidean",
                       "leaf_x": "0.1", "leaf_y": "0.1", "leaf_z": "0.1", "cluster_tolerance": "0.3",
                       "min_cluster_size": "5", "max_cluster_size": "100000"},
}  # fmt: skip

ROS2_PROBE = textwrap.dedent(
    """
    import json, sys, time
    import numpy as np
    import rclpy
    from rclpy.node import Node
    from rclpy.qos import QoSProfile, ReliabilityPolicy, DurabilityPolicy, qos_profile_sensor_data
    from nav_msgs.msg import OccupancyGrid
    from sensor_msgs.msg import PointCloud2, PointField
    from cloud2grid import PointCloud
    from cloud2grid.ros.pointcloud2 import encode

    frames, rate = int(sys.argv[2]), float(sys.argv[3])
    z = np.load(sys.argv[1])
    shape = tuple(z["shape"]) if z["shape"].size else None
    cloud = PointCloud(z["xyz"], shape=shape, frame_id="sensor")
    rclpy.init()
    n = Node("bench_probe")
    lat, arrivals = [], []
    def on_grid(m):
        now = time.time_ns()
        lat.append((now - (m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec)) / 1e6)
        arrivals.append(time.perf_counter())
    q = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
    n.create_subscription(OccupancyGrid, "/grid", on_grid, q)
    pub = n.create_publisher(PointCloud2, "/points", qos_profile_sensor_data)
    deadline = time.time() + 60
    while (pub.get_subscription_count() == 0 or n.count_publishers("/grid") == 0) and time.time() < deadline:
        rclpy.spin_once(n, timeout_sec=0.05)
    p = encode(cloud)
    msg = PointCloud2()
    msg.header.frame_id = "sensor"
    msg.height, msg.width = p.height, p.width
    msg.fields = [PointField(name=f.name, offset=f.offset, datatype=f.datatype, count=f.count) for f in p.fields]
    msg.is_bigendian, msg.point_step, msg.row_step, msg.is_dense = p.is_bigendian, p.point_step, p.row_step, p.is_dense
    msg.data = p.data
    def send():
        t = time.time_ns()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(t, 1_000_000_000)
        pub.publish(msg)
    def spin_for(seconds):
        end = time.perf_counter() + seconds
        while time.perf_counter() < end:
            rclpy.spin_once(n, timeout_sec=max(0.0, min(0.005, end - time.perf_counter())))
    for _ in range(5):  # warm-up (JIT from cache, matching, shared memory)
        send(); spin_for(0.4)
    spin_for(1.0)
    lat.clear(); arrivals.clear()
    t0 = time.perf_counter()
    for k in range(frames):
        send()
        spin_for(max(0.0, t0 + (k + 1) / rate - time.perf_counter()))
    t1 = time.perf_counter()
    spin_for(1.5)
    print(json.dumps({"latency_ms": sorted(lat), "received": len([a for a in arrivals if a <= t1 + 0.2]),
                      "seconds": t1 - t0, "sent": frames}))
    """
)


def _clouds(tmp: Path) -> dict[str, tuple[Path, str]]:
    from cloud2grid.io.readers import read_cloud
    from cloud2grid.synthetic import kinect_frame

    out = {}
    vga = kinect_frame()
    out["vga"] = (
        save_cloud(tmp / "vga.npz", vga.xyz, vga.shape),
        f"synthetic 640×480 frame ({len(vga):,} points, organized)",
    )
    if SCAN.exists():
        scan = read_cloud(SCAN)
        xyz = scan.xyz[np.isfinite(scan.xyz).all(axis=1)][:120_000]
        out["scan"] = (
            save_cloud(tmp / "scan.npz", xyz, None),
            f"VLS-128 street scan, first {len(xyz):,} points",
        )
    return out


def run_ros2(py: Path, cloud: Path, method: str, params: dict[str, str], frames: int, rate: float, tmp: Path,
             domain: str) -> dict[str, float]:  # fmt: skip
    env = {
        k: v for k, v in os.environ.items() if not k.startswith(("ROS_", "RMW_", "FASTRTPS_", "_ROS_WHEELS"))
    }
    env.update(ROS_DOMAIN_ID=domain, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               FASTRTPS_DEFAULT_PROFILES_FILE=str(PROFILE))  # fmt: skip
    args = [a for k, v in {"method": method, **params}.items() for a in ("-p", f"{k}:={v}")]
    node = subprocess.Popen([str(py.with_name("cloud2grid")), "ros2", "--ros-args", *args], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)  # fmt: skip
    try:
        (tmp / "probe2.py").write_text(ROS2_PROBE)
        out = subprocess.run([str(py), str(tmp / "probe2.py"), str(cloud), str(frames), str(rate)], env=env,
                             capture_output=True, text=True, timeout=600, check=True)  # fmt: skip
    finally:
        stop(node)
    return latency_summary(out.stdout)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=100)
    ap.add_argument("--rate", type=float, default=30.0)
    ap.add_argument("--methods", default="height,slope,fogg")
    ap.add_argument("--ros2-python", type=Path, default=ROOT / ".venv-ros2" / "bin" / "python")
    ap.add_argument("--markdown", type=Path)
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp())
    clouds = _clouds(tmp)
    have2 = args.ros2_python.exists()
    core, env1 = start_roscore(tmp)
    rows = []
    try:
        for key, (path, _desc) in clouds.items():
            for m in args.methods.split(","):
                params = PARAMS[(key, m)]
                for kind in ("ROS 2", "ROS 1"):
                    if kind == "ROS 2" and have2:
                        r = run_ros2(args.ros2_python, path, m, params, args.frames, args.rate, tmp,
                                     str(1 + os.getpid() % 100))  # fmt: skip
                    elif kind == "ROS 1" and core is not None:
                        r = run_ros1(path, m, params, args.frames, args.rate, env1, tmp)
                    else:
                        continue
                    rows.append((key, m, kind, r))
                    print(key, m, kind, r, flush=True)
    finally:
        if core is not None:
            stop(core)
    lines = [
        f"**Live nodes at {args.rate:g} Hz, {args.frames} frames per row, node and publisher/subscriber in two "
        "processes on loopback; latency = grid arrival − cloud stamp** (`python bench/bench_ros2.py`)",
        "",
        *(f"- `{k}`: {d}" for k, (_p, d) in clouds.items()),
        *([] if have2 else ["- ROS 2 rows missing: no ROS 2 venv (make .venv-ros2/.installed)"]),
        *([] if core is not None else ["- ROS 1 rows missing: rospy not importable by this Python"]),
        "",
        "| cloud | method | node | latency median ms | latency p90 ms | grids received / s |",
        "|---|---|---|---:|---:|---:|",
    ]
    for key, m, kind, r in rows:
        lines.append(
            f"| {key} | {m} | {kind} | {r['median_ms']:.1f} | {r['p90_ms']:.1f} | "
            f"{r['rate_hz']:.1f} (sent {r['sent_hz']:.1f}) |"
        )
    text = "\n".join(lines) + "\n"
    print(text)
    if args.markdown:
        args.markdown.write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
