"""Soak of a live node: good and malformed PointCloud2 at 30 Hz for 10 minutes (not a test).

``--node ros1``: roscore on loopback and the ROS 1 node (``python -m cloud2grid.nodes.ros1``);
``--node ros2``: the ROS 2 node from the ROS 2 venv (``--ros2-python``), Fast DDS on loopback as
in bench_ros2.py. Height method by default. In another process a driver that publishes a synthetic 640×480 frame at ``--rate`` Hz for
``--minutes`` minutes; every ``--bad-every``-th message is malformed, cycling through the kinds
in ``BAD`` (all points NaN, zero width, no x field, a data size that does not match, a stray
point 1000 km away, an unknown field datatype, a 1-point cloud). The driver counts the grids
that come back for good messages; this script samples the node's resident memory
(``/proc/<pid>/status`` VmRSS) every few seconds and counts the node's "skipped a cloud" log
lines (typed / untyped). The first ``--warmup-s`` seconds of the run
(kernels loaded for each code path a message takes, allocator arenas filling) are not measured;
growth = median RSS of the last minute over the median of the first measured minute; the
least-squares trend over the whole measured window is given beside it (one sample lands mid-frame,
another between frames: single samples differ by a frame's arrays), and the load average, since
the machine is shared.

    python bench/soak.py [--node ros1|ros2] [--minutes 10] [--warmup-s 60] [--rate 30] [--bad-every 10] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _ros_live import start_roscore, stop

ROOT = Path(__file__).resolve().parents[1]
BAD = ("nan", "zero_width", "no_x", "short_data", "stray_point", "bad_datatype", "one_point")

#: the driver's set-up per ROS: subscribe /grid (answered stamps, arrival times), publish /points,
#: wait for the node; ``stamp(msg)`` stamps a message now and returns the stamp in ns, ``wait(s)``
#: sleeps (ROS 1) or spins (ROS 2) for s seconds
PRELUDE = {
    "ros1": """
import rospy
from nav_msgs.msg import OccupancyGrid
from sensor_msgs.msg import PointCloud2, PointField
rospy.init_node("soak_driver")
answered, arrivals = set(), []
def on_grid(m):
    answered.add(m.header.stamp.to_nsec())
    arrivals.append(time.time())
rospy.Subscriber("/grid", OccupancyGrid, on_grid, queue_size=100)
pub = rospy.Publisher("/points", PointCloud2, queue_size=1)
deadline = time.time() + 60
while pub.get_num_connections() == 0 and time.time() < deadline:
    time.sleep(0.05)
def stamp(msg):
    msg.header.stamp = rospy.Time.now()
    return msg.header.stamp.to_nsec()
wait = time.sleep
""",
    "ros2": """
import rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy, DurabilityPolicy, qos_profile_sensor_data
from nav_msgs.msg import OccupancyGrid
from sensor_msgs.msg import PointCloud2, PointField
rclpy.init()
n = Node("soak_driver")
answered, arrivals = set(), []
def on_grid(m):
    answered.add(m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec)
    arrivals.append(time.time())
q = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
n.create_subscription(OccupancyGrid, "/grid", on_grid, q)
pub = n.create_publisher(PointCloud2, "/points", qos_profile_sensor_data)
def wait(seconds):
    end = time.perf_counter() + seconds
    while True:
        left = end - time.perf_counter()
        if left <= 0:
            return
        rclpy.spin_once(n, timeout_sec=min(0.005, left))
deadline = time.time() + 60
while (pub.get_subscription_count() == 0 or n.count_publishers("/grid") == 0) and time.time() < deadline:
    wait(0.05)
def stamp(msg):
    t = time.time_ns()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(t, 1_000_000_000)
    return t
""",
}

#: the messages and the publishing loop, the same for both
DRIVER = """
import json, sys, time
import numpy as np
from cloud2grid.core.cloud import PointCloud
from cloud2grid.ros.pointcloud2 import encode
from cloud2grid.synthetic import kinect_frame

seconds, rate, bad_every = float(sys.argv[1]), float(sys.argv[2]), int(sys.argv[3])
kinds = sys.argv[4].split(",")
PRELUDE

def message(cloud):
    p = encode(cloud)
    msg = PointCloud2()
    msg.header.frame_id = "base_link"
    msg.height, msg.width = p.height, p.width
    msg.fields = [PointField(name=f.name, offset=f.offset, datatype=f.datatype, count=f.count) for f in p.fields]
    msg.is_bigendian, msg.point_step, msg.row_step, msg.data, msg.is_dense = (
        p.is_bigendian, p.point_step, p.row_step, p.data, p.is_dense)
    return msg

good = message(kinect_frame())
frame = kinect_frame()
bad = {}
bad["nan"] = message(PointCloud(np.full((5000, 3), np.nan, np.float32), frame_id="base_link"))
m = message(frame); m.width = 0; m.height = 0; m.row_step = 0; m.data = b""; bad["zero_width"] = m
m = message(frame); m.fields = [f for f in m.fields if f.name != "x"]; bad["no_x"] = m
m = message(frame); m.data = bytes(m.data)[: len(m.data) // 2]; bad["short_data"] = m
stray = frame.xyz.copy(); stray[0] = [1e6, 0.0, 0.0]
bad["stray_point"] = message(PointCloud(stray, shape=frame.shape, frame_id="base_link"))
m = message(frame); m.fields[0].datatype = 42; bad["bad_datatype"] = m
bad["one_point"] = message(PointCloud(np.array([[1.0, 0.0, 0.0]], np.float32), frame_id="base_link"))

for _ in range(10):  # warm-up: kernels from the cache, connections
    stamp(good); pub.publish(good); wait(0.2)
wait(1.0)
sent_good, sent_bad, k = [], {kd: 0 for kd in kinds}, 0
t0 = time.time()
print(json.dumps({"start": t0}), flush=True)
while time.time() - t0 < seconds:
    k += 1
    if k % bad_every == 0:
        kind = kinds[(k // bad_every) % len(kinds)]
        msg = bad[kind]
        sent_bad[kind] += 1
    else:
        msg = good
    ns = stamp(msg)
    pub.publish(msg)
    if msg is good:
        sent_good.append(ns)
    wait(max(0.0, t0 + k / rate - time.time()))
t1 = time.time()
wait(2.0)
got = [s for s in sent_good if s in answered]
gaps = [b - a for a, b in zip(arrivals, arrivals[1:]) if t0 <= a <= t1]
print(json.dumps({"seconds": t1 - t0, "sent_good": len(sent_good), "sent_bad": sent_bad,
                  "answered_good": len(got), "grids": len([a for a in arrivals if t0 <= a <= t1 + 2]),
                  "max_gap_s": max(gaps) if gaps else None,
                  "last_answer_before_end_s": (t1 - max(arrivals)) if arrivals else None}), flush=True)
"""


def _ros2_env(domain: str) -> dict[str, str]:
    """bench_ros2's environment: no ROS 1 variables, its own domain, loopback discovery, Fast DDS's
    large-data profile."""
    env = {
        k: v for k, v in os.environ.items() if not k.startswith(("ROS_", "RMW_", "FASTRTPS_", "_ROS_WHEELS"))
    }
    env.update(ROS_DOMAIN_ID=domain, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               FASTRTPS_DEFAULT_PROFILES_FILE=str(ROOT / "tests" / "fastdds_loopback.xml"))  # fmt: skip
    return env


def _rss_mib(pid: int) -> float | None:
    try:
        with open(f"/proc/{pid}/status") as fh:
            for line in fh:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024
    except OSError:
        return None
    return None


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--node", choices=("ros1", "ros2"), default="ros1")
    ap.add_argument("--ros2-python", type=Path, default=ROOT / ".venv-ros2" / "bin" / "python")
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--rate", type=float, default=30.0)
    ap.add_argument("--bad-every", type=int, default=10)
    ap.add_argument("--method", default="height")
    ap.add_argument("--sample-s", type=float, default=5.0)
    ap.add_argument("--warmup-s", type=float, default=60.0)
    ap.add_argument("--markdown", type=Path)
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp())
    core: subprocess.Popen[bytes] | None = None
    if args.node == "ros1":
        core, env = start_roscore(tmp)
        if core is None:
            print("(skipped: rospy not importable by this Python; see the README's ROS section)")
            return 0
        py = Path(sys.executable)
        node_cmd = [str(py), "-m", "cloud2grid.nodes.ros1", "points:=/points", f"_method:={args.method}"]
    else:
        py = args.ros2_python
        if not py.exists():
            print(f"(skipped: no ROS 2 venv at {py}; make .venv-ros2/.installed)")
            return 0
        env = _ros2_env(str(1 + os.getpid() % 100))
        node_cmd = [str(py.with_name("cloud2grid")), "ros2", "--ros-args", "-p", f"method:={args.method}"]
    driver_py = tmp / "driver.py"
    driver_py.write_text(DRIVER.replace("PRELUDE", PRELUDE[args.node]))
    node_log = (tmp / "node.log").open("wb")
    node = subprocess.Popen(node_cmd, env=env, stdout=node_log, stderr=subprocess.STDOUT)
    samples: list[tuple[float, float]] = []
    load_before = os.getloadavg()
    try:
        driver = subprocess.Popen(
            [str(py), str(driver_py), str(args.minutes * 60 + args.warmup_s), str(args.rate),
             str(args.bad_every), ",".join(BAD)],
            env=env, stdout=subprocess.PIPE, text=True,
        )  # fmt: skip
        assert driver.stdout is not None
        start = json.loads(driver.stdout.readline())["start"]
        while driver.poll() is None:
            r = _rss_mib(node.pid)
            if r is not None:
                samples.append((time.time() - start, r))
            time.sleep(args.sample_s)
        result = json.loads(driver.stdout.read().strip().splitlines()[-1])
        alive = node.poll() is None
    finally:
        stop(node)
        if core is not None:
            stop(core)
        node_log.close()
    duration = result["seconds"]
    w = args.warmup_s
    first = [r for t, r in samples if w <= t <= w + 60]
    last = [r for t, r in samples if t >= duration - 60]
    rss0, rss1 = statistics.median(first), statistics.median(last)
    growth = 100.0 * (rss1 - rss0) / rss0
    measured = [(t, r) for t, r in samples if t >= w]
    trend = statistics.linear_regression([t for t, _ in measured], [r for _, r in measured]).slope * 60.0
    trend_pct = 100.0 * trend * (duration - w) / 60.0 / statistics.median(r for _, r in measured)
    load = (load_before[0], os.getloadavg()[0])
    log = (tmp / "node.log").read_text(errors="replace")
    skipped_lines = sum(1 for line in log.splitlines() if "skipped a cloud" in line)
    untyped_lines = sum(1 for line in log.splitlines() if "skipped a cloud (" in line)
    row = {
        **result,
        "node_alive": alive,
        "rss_first_min_mib": rss0,
        "rss_last_min_mib": rss1,
        "rss_max_mib": max(r for _, r in samples),
        "rss_growth_pct": growth,
        "rss_trend_mib_per_min": trend,
        "rss_trend_pct_over_run": trend_pct,
        "load_avg_1min_start_end": load,
        "samples": len(samples),
        "node_skipped": skipped_lines,
        "node_skipped_untyped": untyped_lines,
        "node": args.node,
        "method": args.method,
        "rate": args.rate,
        "bad_every": args.bad_every,
    }
    answered = 100.0 * result["answered_good"] / max(result["sent_good"], 1)
    text = (
        f"| {args.node}: {(duration - w) / 60:.1f} min at {args.rate:g} Hz ({args.method}) after {w:g} s warm-up | "
        f"{result['sent_good']:,} good, "
        f"{sum(result['sent_bad'].values()):,} malformed ({', '.join(BAD)}) | {result['answered_good']:,} good "
        f"answered ({answered:.1f} %), {skipped_lines:,} skipped by the node ({untyped_lines} untyped), longest gap {result['max_gap_s']:.2f} s, node alive: {alive} | "
        f"{rss0:.0f} → {rss1:.0f} MiB ({growth:+.2f} %), max {row['rss_max_mib']:.0f} MiB; trend "
        f"{trend:+.2f} MiB/min ({trend_pct:+.1f} % over the run) | {load[0]:.1f} / {load[1]:.1f} |"
    )
    head = (
        "| soak | messages (whole run) | answers | node RSS first → last measured minute (growth) | load avg |\n"
        "|---|---|---|---|---|"
    )
    print(head + "\n" + text)
    if args.markdown:
        args.markdown.write_text(head + "\n" + text + "\n")
    if args.json:
        row["rss_samples"] = samples
        args.json.write_text(json.dumps(row, indent=1))
    return 0 if alive and growth < 5.0 else 1


if __name__ == "__main__":
    sys.exit(main())
