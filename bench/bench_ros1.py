"""End-to-end latency and sustained rate of the live ROS 1 node on a 640×480 cloud (not a test).

Starts roscore on loopback, the node (``python -m cloud2grid.nodes.ros1``) and, in another
process, a publisher/subscriber that sends synthetic 640×480 Kinect frames at ``--rate`` Hz
and timestamps each grid as it arrives: latency = arrival time − cloud stamp (both wall clock),
rate = grids received per second while publishing (the ROS 1 rows of bench_ros2.py, on this
cloud alone; the node and probe are bench/_ros_live.py).

    python bench/bench_ros1.py [--frames 100] [--rate 30] [--methods height,slope,fogg]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

from _ros_live import run_ros1, save_cloud, start_roscore, stop


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=100)
    ap.add_argument("--rate", type=float, default=30.0)
    ap.add_argument("--methods", default="height,slope,fogg")
    ap.add_argument("--markdown", type=Path)
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp())
    core, env = start_roscore(tmp)
    if core is None:
        print("(skipped: rospy not importable by this Python; see the README's ROS section)")
        return 0
    from cloud2grid.synthetic import kinect_frame

    vga = kinect_frame()
    cloud = save_cloud(tmp / "vga.npz", vga.xyz, vga.shape)
    per_method = {"fogg": {"depth_max": "6.0"}}
    lines = [
        f"**ROS 1 node, synthetic 640×480 cloud (307,200 points, 3.7 MB of x, y, z) published at {args.rate:g} Hz, "
        f"{args.frames} frames; latency = grid arrival in another process − cloud stamp**",
        "",
        "| method | latency median ms | latency p90 ms | grids received / s |",
        "|---|---:|---:|---:|",
    ]
    try:
        for m in args.methods.split(","):
            r = run_ros1(cloud, m, per_method.get(m, {}), args.frames, args.rate, env, tmp)
            lines.append(
                f"| {m} | {r['median_ms']:.1f} | {r['p90_ms']:.1f} | {r['rate_hz']:.1f} (sent {r['sent_hz']:.1f}) |"
            )
    finally:
        stop(core)
    text = "\n".join(lines) + "\n"
    print(text)
    if args.markdown:
        args.markdown.write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
