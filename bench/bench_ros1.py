"""End-to-end latency and sustained rate of the live ROS 1 node on a 640×480 cloud (not a test).

Starts roscore on loopback, the node (``python -m cloud2grid.nodes.ros1``) and, in another
process, a publisher/subscriber that sends synthetic 640×480 Kinect frames at ``--rate`` Hz
and timestamps each grid as it arrives: latency = arrival time − cloud stamp (both wall clock),
rate = grids received per second while publishing.

    python bench/bench_ros1.py [--frames 100] [--rate 30] [--methods height,slope,fogg]
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import textwrap
import time
import xmlrpc.client
from pathlib import Path

PROBE = textwrap.dedent(
    """
    import json, sys, time
    import numpy as np
    import rospy
    from nav_msgs.msg import OccupancyGrid
    from sensor_msgs.msg import PointCloud2, PointField
    from cloud2grid.ros.pointcloud2 import encode
    from cloud2grid.synthetic import kinect_frame

    frames, rate = int(sys.argv[1]), float(sys.argv[2])
    rospy.init_node("bench_probe")
    lat, arrivals = [], []
    def on_grid(m):
        now = rospy.Time.now()
        lat.append((now - m.header.stamp).to_sec() * 1e3)
        arrivals.append(time.perf_counter())
    rospy.Subscriber("/grid", OccupancyGrid, on_grid, queue_size=100)
    pub = rospy.Publisher("/cloud", PointCloud2, queue_size=1)
    deadline = time.time() + 30
    while pub.get_num_connections() == 0 and time.time() < deadline:
        time.sleep(0.05)
    p = encode(kinect_frame())
    msg = PointCloud2()
    msg.header.frame_id = "base_link"
    msg.height, msg.width = p.height, p.width
    msg.fields = [PointField(name=f.name, offset=f.offset, datatype=f.datatype, count=f.count) for f in p.fields]
    msg.is_bigendian, msg.point_step, msg.row_step, msg.data, msg.is_dense = (
        p.is_bigendian, p.point_step, p.row_step, p.data, p.is_dense)
    for _ in range(5):  # warm-up (JIT from cache, connections)
        msg.header.stamp = rospy.Time.now(); pub.publish(msg); time.sleep(0.3)
    time.sleep(1.0)
    lat.clear(); arrivals.clear()
    t0 = time.perf_counter()
    for k in range(frames):
        msg.header.stamp = rospy.Time.now()
        pub.publish(msg)
        time.sleep(max(0.0, t0 + (k + 1) / rate - time.perf_counter()))
    t1 = time.perf_counter()
    time.sleep(1.0)
    print(json.dumps({"latency_ms": sorted(lat), "received": len([a for a in arrivals if a <= t1 + 0.2]),
                      "seconds": t1 - t0, "sent": frames}))
    """
)


def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _stop(p: subprocess.Popen[bytes]) -> None:
    if p.poll() is None:
        p.send_signal(signal.SIGINT)
        try:
            p.wait(timeout=15)
        except subprocess.TimeoutExpired:
            p.kill()


def run(
    method: str, frames: int, rate: float, params: list[str], env: dict[str, str], probe: Path
) -> dict[str, float]:
    node = subprocess.Popen(
        [sys.executable, "-m", "cloud2grid.nodes.ros1", "points:=/cloud", f"_method:={method}", *params],
        env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    try:
        out = subprocess.run([sys.executable, str(probe), str(frames), str(rate)], env=env, capture_output=True,
                             text=True, timeout=600, check=True)  # fmt: skip
    finally:
        _stop(node)
    r = json.loads(out.stdout.strip().splitlines()[-1])
    lat = r["latency_ms"]
    med = lat[len(lat) // 2] if lat else float("nan")
    p90 = lat[int(len(lat) * 0.9)] if lat else float("nan")
    return {
        "median_ms": med,
        "p90_ms": p90,
        "rate_hz": r["received"] / r["seconds"],
        "sent_hz": r["sent"] / r["seconds"],
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=100)
    ap.add_argument("--rate", type=float, default=30.0)
    ap.add_argument("--methods", default="height,slope,fogg")
    ap.add_argument("--markdown", type=Path)
    args = ap.parse_args()
    if subprocess.run([sys.executable, "-c", "import rospy"], capture_output=True).returncode:
        print("(skipped: rospy not importable by this Python; see the README's ROS section)")
        return 0
    port = _port()
    tmp = Path(tempfile.mkdtemp())
    env = dict(os.environ, ROS_MASTER_URI=f"http://127.0.0.1:{port}", ROS_IP="127.0.0.1", ROS_HOME=str(tmp))
    core = subprocess.Popen(
        ["roscore", "-p", str(port)], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    master = xmlrpc.client.ServerProxy(env["ROS_MASTER_URI"])
    for _ in range(150):
        try:
            master.getSystemState("/bench")
            break
        except OSError:
            time.sleep(0.2)
    probe = tmp / "probe.py"
    probe.write_text(PROBE)
    per_method = {"height": [], "slope": [], "fogg": ["_depth_max:=6.0"]}
    lines = [
        f"**ROS 1 node, synthetic 640×480 cloud (307,200 points, 3.7 MB of x, y, z) published at {args.rate:g} Hz, "
        f"{args.frames} frames; latency = grid arrival in another process − cloud stamp**",
        "",
        "| method | latency median ms | latency p90 ms | grids received / s |",
        "|---|---:|---:|---:|",
    ]
    try:
        for m in args.methods.split(","):
            r = run(m, args.frames, args.rate, per_method.get(m, []), env, probe)
            lines.append(
                f"| {m} | {r['median_ms']:.1f} | {r['p90_ms']:.1f} | {r['rate_hz']:.1f} (sent {r['sent_hz']:.1f}) |"
            )
    finally:
        _stop(core)
    text = "\n".join(lines) + "\n"
    print(text)
    if args.markdown:
        args.markdown.write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
