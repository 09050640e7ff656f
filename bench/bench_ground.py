"""Timings of frames and ground handling (not a test): floor search per frame, alignment, point
transforms and depth back-projection, single-threaded, medians of ``--runs`` runs after warm-up.

Frames: a synthetic 640 × 480 Kinect frame in the optical frame, and, when ../shared/data is
present, the real RGB-D frames (pairwise capture, TUM depth PNG, office, tabletop) and two
LiDAR scans (VLS-128, KITTI HDL-64). Peer: Open3D's ``segment_plane`` (RANSAC, 2 cm, 1000
iterations — the largest plane, not the floor) on the same valid points, when Open3D imports.

    python bench/bench_ground.py [--runs 20] [--markdown out.md]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

import _timing  # noqa: F401  (sets single-thread environment first)
from _timing import Timing, measure, table
from cloud2grid import PointCloud
from cloud2grid.frames.floor import CAMERA_GROUND, LIDAR_GROUND, GroundParams, align_ground, estimate_ground
from cloud2grid.frames.transforms import get_frame, invert, make_transform, transform_cloud
from cloud2grid.io.readers import read_cloud
from cloud2grid.kernels.depth import backproject
from cloud2grid.synthetic import kinect_frame

SHARED = Path(__file__).resolve().parents[2] / "shared" / "data"


def _synthetic_optical() -> PointCloud:
    world = kinect_frame(height=1.0, tilt_deg=15.0)
    assert world.sensor_pose is not None
    cam = transform_cloud(world, get_frame("optical").transform.T @ invert(world.sensor_pose))
    return PointCloud(cam.xyz, shape=cam.shape, frame_id="camera_optical_frame")


def _open3d() -> object | None:
    try:
        import open3d
    except ImportError:
        return None
    return open3d


def bench_frame(
    label: str, cloud: PointCloud, frame: str, params: GroundParams, runs: int, o3d: object | None
) -> tuple[list[Timing], str]:
    est = estimate_ground(cloud, params, frame)
    what = f"{label}: {est.describe()}" if est.found else f"{label}: {est.describe()[:140]}"
    t = [measure(f"{label}: estimate_ground", lambda: estimate_ground(cloud, params, frame), runs)]
    t.append(
        measure(
            f"{label}: align_ground (estimate + transform)", lambda: align_ground(cloud, params, frame), runs
        )
    )
    if o3d is not None:
        pts = o3d.utility.Vector3dVector(cloud.xyz[cloud.finite_mask()].astype(np.float64))  # type: ignore[attr-defined]
        pc = o3d.geometry.PointCloud(pts)  # type: ignore[attr-defined]
        t.append(
            measure(f"  peer: Open3D segment_plane ({label})", lambda: pc.segment_plane(0.02, 3, 1000), runs)
        )
    return t, what


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=20)
    ap.add_argument("--markdown", type=Path, help="also write the tables to this file")
    args = ap.parse_args()
    o3d = _open3d()
    sections: list[str] = []
    notes: list[str] = []

    frames: list[tuple[str, PointCloud, str, GroundParams]] = [
        ("synthetic 640x480", _synthetic_optical(), "optical", CAMERA_GROUND)
    ]
    rgbd = SHARED / "rgbd"
    if rgbd.is_dir():
        frames += [
            (
                "pairwise_capture0001",
                read_cloud(rgbd / "pcldata_pairwise_capture0001.pcd"),
                "optical",
                CAMERA_GROUND,
            ),
            (
                "TUM_depth.png",
                read_cloud(rgbd / "open3d_TUM_depth.png", intrinsics="tum_fr3", depth_scale=1 / 5000),
                "optical",
                CAMERA_GROUND,
            ),
            ("office1", read_cloud(rgbd / "pcl_office1.pcd"), "optical", CAMERA_GROUND),
            (
                "table_scene (no floor)",
                read_cloud(rgbd / "pcl_table_scene_mug_stereo_textured.pcd"),
                "optical",
                CAMERA_GROUND,
            ),
        ]
    else:
        notes.append(f"(skipped the real frames: {rgbd} not found)")
    timings: list[Timing] = []
    for label, cloud, frame, params in frames:
        t, what = bench_frame(label, cloud, frame, params, args.runs, o3d)
        timings += t
        notes.append(what)
    sections.append(table("floor search on 640 × 480 RGB-D frames (307,200 points)", timings))

    lidar = SHARED / "lidar" / "nebula_velodyne_vls128_1585897255376374245.pcd"
    kitti = SHARED / "lidar_labeled" / "o3dml_semkitti_seq01_000000_points.npy"
    lt: list[Timing] = []
    for label, path in (("VLS-128 (208,680 pts)", lidar), ("KITTI HDL-64 (90,404 pts)", kitti)):
        if path.exists():
            t, what = bench_frame(label, read_cloud(path), "body", LIDAR_GROUND, args.runs, None)
            lt += t
            notes.append(what)
    if lt:
        sections.append(table("floor search on LiDAR scans (LiDAR profile)", lt))

    frame = frames[0][1]
    tr = make_transform([0.1, -0.2, 1.0], rpy=[0.1, 0.2, 0.3])
    other: list[Timing] = [
        measure("transform_cloud, 307,200 points (NaNs kept)", lambda: transform_cloud(frame, tr), args.runs)
    ]
    tiff = rgbd / "pcl_grabber_frame_20121214T142255.814212_depth.tiff"
    if tiff.exists():
        import cv2

        img = cv2.imread(str(tiff), cv2.IMREAD_UNCHANGED)
        other.append(
            measure(
                "depth back-projection kernel, 640x480",
                lambda: backproject(img, 0.001, 525, 525, 320, 240),
                args.runs,
            )
        )
        other.append(
            measure(
                "read depth TIFF → cloud (decode + back-project)",
                lambda: read_cloud(tiff, intrinsics="525,525,320,240"),
                args.runs,
            )
        )
    sections.append(table("transforms and depth images", other))
    if o3d is None:
        notes.append("(Open3D not importable: peer timings skipped)")
    text = "\n".join(sections) + "\n" + "\n".join(f"- {n}" for n in notes) + "\n"
    print(text)
    if args.markdown:
        args.markdown.write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
