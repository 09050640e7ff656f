"""LaserScan decoding and fusing a bag: poses from /tf + /tf_static or an Odometry topic, typed
errors for missing poses, hold-out scoring, and the killian bag."""

from __future__ import annotations

import math
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from cloud2grid.core.errors import ConfigError, InputError
from cloud2grid.fusion import Fuser
from cloud2grid.pipelines.fuse import fuse_bag
from cloud2grid.ros.laserscan import decode_scan
from cloud2grid.ros.tf import TransformLookupError
from cloud2grid.synthetic import laser_frame, room_world, yaw_pose
from tests.bagutil import _header, tf_msg, typestore

T0 = 1_700_000_000_000_000_000
DT = 100_000_000
N = 30
LASER_Z = 0.3


def _path(k: int) -> tuple[float, float, float]:
    return 1.0 + 6.0 * k / (N - 1), 2.0 + 0.8 * math.sin(k / 5), 0.1 * k


def _beams(k: int) -> np.ndarray:
    """The synthetic room's ranges for scan k (360 beams over 360°, 20 m range_max; inf = none)."""
    x, y, yaw = _path(k)
    fr = laser_frame(room_world(), k, yaw_pose(x, y, LASER_Z, yaw), beams=360, range_max=20.0)
    a = -math.pi + 2 * math.pi * (np.arange(360) + 0.5) / 360
    r = np.full(360, np.inf)
    pts = fr.cloud.xyz.astype(np.float64)
    ang = np.arctan2(pts[:, 1], pts[:, 0])
    k_idx = np.rint((ang - a[0]) / (2 * math.pi / 360)).astype(int) % 360
    r[k_idx] = np.hypot(pts[:, 0], pts[:, 1])
    return r


def _scan_msg(ts: Any, stamp: int, ranges: np.ndarray) -> Any:
    return ts.types["sensor_msgs/msg/LaserScan"](
        header=_header(ts, True, stamp, "laser"), angle_min=-math.pi + math.pi / 360,
        angle_max=math.pi - math.pi / 360, angle_increment=2 * math.pi / 360, time_increment=0.0,
        scan_time=0.1, range_min=0.05, range_max=20.0, ranges=ranges.astype(np.float32),
        intensities=np.zeros(0, np.float32),
    )  # fmt: skip


def _odom_msg(ts: Any, stamp: int, x: float, y: float, yaw: float) -> Any:
    t = ts.types
    pose = t["geometry_msgs/msg/Pose"](
        position=t["geometry_msgs/msg/Point"](x=x, y=y, z=0.0),
        orientation=t["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2)),
    )
    return t["nav_msgs/msg/Odometry"](
        header=_header(ts, True, stamp, "odom"), child_frame_id="base_link",
        pose=t["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=np.zeros(36)),
        twist=t["geometry_msgs/msg/TwistWithCovariance"](
            twist=t["geometry_msgs/msg/Twist"](
                linear=t["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0),
                angular=t["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0),
            ),
            covariance=np.zeros(36),
        ),
    )  # fmt: skip


def _write_bag(path: Path, *, late_scan: bool = False) -> Path:
    """A ROS 1 bag of the synthetic room: /scan, /tf (odom → base_link), /tf_static (base_link →
    laser, 0.3 m up) and /odom; ``late_scan`` adds a scan 5 s after the last pose."""
    from rosbags.rosbag1 import Writer

    ts = typestore(True)
    with Writer(path) as w:
        c_scan = w.add_connection("/scan", "sensor_msgs/msg/LaserScan", typestore=ts)
        c_tf = w.add_connection("/tf", "tf2_msgs/msg/TFMessage", typestore=ts)
        c_st = w.add_connection("/tf_static", "tf2_msgs/msg/TFMessage", typestore=ts)
        c_od = w.add_connection("/odom", "nav_msgs/msg/Odometry", typestore=ts)
        ser = ts.serialize_ros1
        w.write(
            c_st,
            T0,
            ser(
                tf_msg(ts, True, "base_link", "laser", (0.0, 0.0, LASER_Z), 0.0, 0), "tf2_msgs/msg/TFMessage"
            ),
        )
        for k in range(N):
            st = T0 + k * DT
            x, y, yaw = _path(k)
            w.write(
                c_tf,
                st,
                ser(tf_msg(ts, True, "odom", "base_link", (x, y, 0.0), yaw, st), "tf2_msgs/msg/TFMessage"),
            )
            w.write(c_od, st, ser(_odom_msg(ts, st, x, y, yaw), "nav_msgs/msg/Odometry"))
            w.write(c_scan, st, ser(_scan_msg(ts, st, _beams(k)), "sensor_msgs/msg/LaserScan"))
        if late_scan:
            st = T0 + (N + 50) * DT
            w.write(c_scan, st, ser(_scan_msg(ts, st, _beams(0)), "sensor_msgs/msg/LaserScan"))
    return path


def test_decode_scan_follows_rep117() -> None:
    ranges = [1.0, math.inf, math.nan, -math.inf, 0.05, 30.0, 5.0, 29.99]
    msg = SimpleNamespace(
        header=SimpleNamespace(frame_id="laser", stamp=SimpleNamespace(sec=3, nanosec=5)),
        angle_min=0.0, angle_increment=math.pi / 4, range_min=0.1, range_max=30.0, ranges=ranges,
        intensities=list(range(8)),
    )  # fmt: skip
    s = decode_scan(msg)
    np.testing.assert_allclose(s.cloud.xyz[:, :2], [[1.0, 0.0], [5 * math.cos(3 * math.pi / 2), -5.0], [29.99 * math.cos(7 * math.pi / 4), -29.99 * math.sin(math.pi / 4)]], atol=1e-4)  # fmt: skip
    assert s.cloud.fields["beam"].tolist() == [0, 6, 7]
    assert s.cloud.fields["intensity"].tolist() == [0, 6, 7]
    # inf and >= range_max: free up to range_max; NaN, -inf and below range_min: no information
    np.testing.assert_allclose(np.hypot(s.no_return[:, 0], s.no_return[:, 1]), [30.0, 30.0])
    assert s.dropped == 3 and s.cloud.stamp_ns == 3_000_000_005 and s.cloud.frame_id == "laser"


def test_fuse_laserscan_bag_tf_and_odometry_agree(tmp_path: Path) -> None:
    bag = _write_bag(tmp_path / "room.bag")
    a = fuse_bag(bag, tmp_path / "tf", "/scan", fixed_frame="odom", fusion={"resolution": 0.1})
    b = fuse_bag(bag, tmp_path / "odom", "/scan", odom_topic="/odom", fusion={"resolution": 0.1})
    assert a.frames == b.frames == N
    np.testing.assert_array_equal(a.grid.data, b.grid.data)
    assert a.grid.spec.frame_id == "odom"
    c = a.grid.counts()
    assert c["occupied"] > 200 and c["free"] > 3000
    # the same frames through the Python API give the same map
    f = Fuser({"resolution": 0.1}, frame_id="odom")
    for k in range(N):
        x, y, yaw = _path(k)
        fr = laser_frame(room_world(), k, yaw_pose(x, y, LASER_Z, yaw), beams=360, range_max=20.0)
        f.insert(fr.cloud, fr.pose, no_return=fr.no_return, range_max=fr.range_max)
    direct = f.grid()
    assert abs(direct.counts()["occupied"] - c["occupied"]) <= 0.05 * c["occupied"]
    assert {p.name for p in a.written} >= {"map.yaml", "map.pgm", "map.png"}
    # the yaml says where the map lies and what placed the scans
    import yaml

    meta_a = yaml.safe_load((tmp_path / "tf" / "map.yaml").read_text())["cloud2grid"]
    meta_b = yaml.safe_load((tmp_path / "odom" / "map.yaml").read_text())["cloud2grid"]
    assert meta_a["map_frame"] == "odom" and meta_a["pose_source"] == "/tf into odom"
    assert meta_b["pose_source"] == "nav_msgs/Odometry on /odom" and meta_b["frames_fused"] == N
    assert meta_a["topic"] == "/scan" and meta_a["method"] == "fusion+height"


def test_missing_pose_is_a_typed_error_naming_frames_and_time(tmp_path: Path) -> None:
    bag = _write_bag(tmp_path / "late.bag", late_scan=True)
    with pytest.raises(TransformLookupError, match=r"'laser' to 'odom' at t = 1700000008\.000 s"):
        fuse_bag(bag, tmp_path / "o", "/scan", fixed_frame="odom", fusion={"resolution": 0.1})
    r = fuse_bag(
        bag, tmp_path / "o", "/scan", fixed_frame="odom", fusion={"resolution": 0.1}, skip_missing=True
    )
    assert (r.frames, r.skipped) == (N, 1)
    with pytest.raises(ConfigError, match="needs the sensor's pose"):
        fuse_bag(bag, tmp_path / "o", "/scan")
    with pytest.raises(ConfigError, match=r"no LaserScan or PointCloud2 topic '/nope'.*/scan"):
        fuse_bag(bag, tmp_path / "o", "/nope", fixed_frame="odom")
    with pytest.raises(ConfigError, match="frame 'map' is not in the bag's transforms"):
        fuse_bag(bag, tmp_path / "o", "/scan", fixed_frame="map")
    with pytest.raises(ConfigError, match="no Odometry topic '/tf'"):
        fuse_bag(bag, tmp_path / "o", "/scan", odom_topic="/tf")


def test_holdout_scores_the_map(tmp_path: Path) -> None:
    bag = _write_bag(tmp_path / "room.bag")
    r = fuse_bag(bag, tmp_path / "h", "/scan", fixed_frame="odom", fusion={"resolution": 0.1}, holdout=5)
    q = r.quality
    assert q is not None and r.held_out == 6 and r.frames == N - 6
    assert q.endpoints > 1500
    assert q.endpoint_agreement > 0.99  # an exact world: every held-out return lands on the mapped walls
    assert q.ray_conflict < 0.02  # grazing rays through wall-face cells (mixed cells) only
    assert r.grid.stats["holdout_endpoint_agreement"] == pytest.approx(q.endpoint_agreement)


@pytest.mark.shared
def test_killian_first_minutes(shared: Path, tmp_path: Path) -> None:
    """The real 2D-laser bag, first 10 minutes (≈ 150 scans), 0.05 m, every 10th scan held out."""
    r = fuse_bag(
        shared / "bags" / "killian_laser_tf.bag", tmp_path, "/scan", fixed_frame="odom",
        fusion={"resolution": 0.05}, end=600.0, holdout=10,
    )  # fmt: skip
    q = r.quality
    assert q is not None and r.frames > 100
    assert q.endpoint_agreement >= 0.90
    assert q.ray_conflict <= 0.02
    with pytest.raises(InputError):
        fuse_bag(shared / "bags" / "killian_laser_tf.bag", tmp_path, "/scan", fixed_frame="odom", end=-1.0)
