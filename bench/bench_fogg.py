"""The fogg method on 640 × 480 Kinect-class frames, side by side with Open3D (not a test).

Single thread (``_timing`` sets the thread variables before numpy / numba /
Open3D load), median and 10–90 % spread of ``--runs`` repetitions after
warm-up, in one process, on

* a synthetic ``kinect_frame()`` (z-up, sensor pose known);
* ../shared/data/rgbd/pcl_office1.pcd and pcldata_pairwise_capture0001.pcd,
  camera optical frames expressed z-up with the floor at z = 0: optical → body
  axes, then levelled by a least-squares floor plane (seeded at the MANIFEST's
  1.006 m / 10.9° for the pairwise frame; for office1 at the lowest large
  plane, 1.36 m below the camera — the MANIFEST's 0.67 m plane is a desk).

``ours`` is ``run_fogg`` on the in-memory cloud: range filter, ground cut,
voxel grid, clusters, footprints, rasterization, rays, outputs. The Open3D
peer is the same range filter + ground cut in numpy (it keeps exactly our
obstacle points; checked), then ``voxel_down_sample`` + ``cluster_dbscan(
eps=cluster_tolerance, min_points=1)`` (Euclidean clustering) — no
footprints, no grid, so it does less work; Open3D's voxel grid is cubic
(leaf_x).

JIT compile time is measured separately, in fresh subprocesses: once with an
empty NUMBA_CACHE_DIR (everything compiles) and once with that cache filled.

    python bench/bench_fogg.py [--runs 20] [--markdown out.md]
"""

from __future__ import annotations

import argparse
import math
import os
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path
from typing import Any

import numpy as np

import _timing  # noqa: F401  (sets the single-thread environment first)
from _timing import Timing, measure
from cloud2grid import PointCloud
from cloud2grid.core.errors import EmptyCloudError
from cloud2grid.core.extras import require
from cloud2grid.io.readers import read_cloud
from cloud2grid.methods import get_method
from cloud2grid.synthetic import kinect_frame

SHARED = Path(__file__).resolve().parents[2] / "shared" / "data"

# (file, floor seed: camera height above the floor (m), camera pitch down (deg))
REAL_FRAMES = [("pcl_office1.pcd", 1.36, 4.5), ("pcldata_pairwise_capture0001.pcd", 1.006, 10.9)]

# optical (x right, y down, z forward) → body (x forward, y left, z up)
OPTICAL_TO_BODY = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


def level_optical(cloud: PointCloud, height: float, tilt_deg: float) -> tuple[PointCloud, float, float]:
    """The optical-frame cloud in a z-up frame with the floor at z = 0 and the camera above the origin.

    The floor: a small RANSAC (fixed seed, 20k sampled points) for the plane with most 2 cm inliers
    within 10° and 3 cm of the seed plane (camera ``height`` m above it, pitched ``tilt_deg`` down),
    then a least-squares refit of its 2 cm inliers. Returns the cloud (sensor pose set, body axes) and the
    fitted camera height (m) and tilt (deg).
    """
    p = cloud.xyz.astype(np.float64) @ OPTICAL_TO_BODY.T
    t = math.radians(tilt_deg)
    n0 = np.array([-math.sin(t), 0.0, math.cos(t)])  # world up in body axes, camera pitched down
    q = p[np.isfinite(p).all(axis=1)]
    rng = np.random.default_rng(0)
    sample = q[rng.choice(len(q), min(len(q), 20000), replace=False)]
    best, best_count = (n0, height), -1
    for _ in range(1000):
        a, b, c = sample[rng.choice(len(sample), 3, replace=False)]
        n = np.cross(b - a, c - a)
        if np.linalg.norm(n) < 1e-9:
            continue
        n = n / np.linalg.norm(n)
        n = n if n @ n0 > 0 else -n
        d = -float(n @ a)
        if n @ n0 < math.cos(math.radians(10.0)) or abs(d - height) > 0.03:
            continue
        count = int(np.count_nonzero(np.abs(sample @ n + d) < 0.02))
        if count > best_count:
            best, best_count = (n, d), count
    n, d = best
    inliers = q[np.abs(q @ n + d) < 0.02]
    centre = inliers.mean(axis=0)
    n = np.linalg.svd(inliers - centre, full_matrices=False)[2][2]
    n = n if n @ n0 > 0 else -n
    d = -float(n @ centre)
    # rotation taking n to +z, keeping the camera's forward direction in the x-z plane
    x = np.array([1.0, 0.0, 0.0]) - n * n[0]
    x /= np.linalg.norm(x)
    rot = np.stack([x, np.cross(n, x), n])  # rows: world axes in body coordinates
    xyz = (p @ rot.T).astype(np.float32)
    xyz[:, 2] += np.float32(d)
    pose = np.eye(4)
    pose[:3, :3] = rot
    pose[2, 3] = d
    level = PointCloud(xyz, shape=cloud.shape, frame_id="floor", sensor_pose=pose)
    return level, d, math.degrees(math.acos(min(1.0, float(n[2]))))


def numpy_filter(cloud: PointCloud, depth_max: float, ground_tol: float, top: float) -> np.ndarray:
    """The same range filter + ground cut + clearance band in plain numpy: the obstacle points."""
    assert cloud.sensor_pose is not None
    origin = cloud.sensor_pose[:3, 3].astype(np.float32)
    axis = cloud.sensor_pose[:3, 0].astype(np.float32)
    with np.errstate(invalid="ignore"):
        depth = (cloud.xyz - origin) @ axis
        z = cloud.xyz[:, 2]
        keep = (depth >= 0) & (depth <= depth_max) & (z > ground_tol) & (z <= top)
    return cloud.xyz[keep]


def open3d_pipeline(o3d: Any, cloud: PointCloud, depth_max: float, leaf: float, tol: float) -> int:
    """numpy filter → Open3D cloud, voxel_down_sample, cluster_dbscan (Euclidean clusters); clusters."""
    pts = numpy_filter(cloud, depth_max, 0.02, 2.0)
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts.astype(np.float64)))
    down = pc.voxel_down_sample(leaf)
    labels = np.asarray(down.cluster_dbscan(eps=tol, min_points=1))
    return int(labels.max()) + 1 if len(labels) else 0


def bench_frame(name: str, cloud: PointCloud, values: dict[str, Any], runs: int, o3d: Any) -> list[str]:
    method = get_method("fogg")
    params = method.make_params(values)
    try:
        grid = method.run(cloud, params, None)
    except EmptyCloudError:  # nothing within the depth filter and band: fogg refuses (exit 3), no map to time
        none = " | ".join("–" for _ in STAGES)
        return [
            f"| {name} | – | 0 | – | – | refused: no point in the depth range and band | – | – |",
            f"| {name} | {none} |",
        ]
    stage_samples: list[dict[str, float]] = []

    def run() -> None:
        stage_samples.append(method.run(cloud, params, None).stats)

    ours = measure("ours", run, runs)
    peer: Timing | None = None
    if o3d is not None:
        dmax = math.inf if params.depth_max is None else params.depth_max
        assert len(numpy_filter(cloud, dmax, params.ground_tolerance, params.max_obstacle_height)) == int(
            grid.stats["obstacle_points"]
        )
        peer = measure(
            "open3d",
            lambda: open3d_pipeline(o3d, cloud, dmax, params.leaf_x, params.cluster_tolerance),
            runs,
        )
    stages = {
        k.removeprefix("time_").removesuffix("_ms"): float(np.median([s[k] for s in stage_samples[-runs:]]))
        for k in stage_samples[0]
        if k.startswith("time_")
    }
    s = grid.stats
    ratio = f"{peer.median_ms / ours.median_ms:.1f}×" if peer is not None else "–"
    row = (
        f"| {name} | {int(s['valid_points']):,} | {int(s['obstacle_points']):,} | {int(s['voxels']):,} "
        f"| {int(s['clusters'])} ({int(s['oversize_clusters'])} oversize) "
        f"| **{ours.median_ms:.2f}** ({ours.p10_ms:.2f}–{ours.p90_ms:.2f}) "
        f"| {peer.median_ms:.2f} ({peer.p10_ms:.2f}–{peer.p90_ms:.2f}) | {ratio} |"
        if peer is not None
        else f"| {name} | {int(s['valid_points']):,} | {int(s['obstacle_points']):,} | {int(s['voxels']):,} "
        f"| {int(s['clusters'])} | **{ours.median_ms:.2f}** | – | – |"
    )
    detail = f"| {name} | " + " | ".join(f"{stages[k]:.2f}" for k in STAGES) + " |"
    return [row, detail]


STAGES = ("filter_voxel", "cluster", "footprint_bin", "raster", "raycast")


def jit_times() -> tuple[float, float, float]:
    """(import s, first call with an empty NUMBA_CACHE_DIR s, first call with the cache filled s)."""
    code = textwrap.dedent(
        """
        import time
        t0 = time.perf_counter()
        import cloud2grid.methods.fogg as f
        from cloud2grid.synthetic import kinect_frame
        t1 = time.perf_counter()
        cloud = kinect_frame(width_px=80, height_px=60, fx=66.0, fy=66.0)  # wide: boxes within 1.8 m
        t2 = time.perf_counter()
        f.run_fogg(cloud, f.FoggParams())
        t3 = time.perf_counter()
        print(t1 - t0, t3 - t2)
        """
    )
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache, "NUMBA_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
        cold = subprocess.run(
            [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True
        )
        warm = subprocess.run(
            [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True
        )
    imp, first = (float(v) for v in cold.stdout.split())
    _, cached = (float(v) for v in warm.stdout.split())
    return imp, first, cached


def main() -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--runs", type=int, default=20)
    ap.add_argument("--markdown", type=Path, help="also write the tables to this file")
    ap.add_argument("--no-jit", action="store_true", help="skip the compile-time subprocesses")
    args = ap.parse_args()
    try:
        o3d = require("open3d", "bench", "the Open3D comparison")
    except Exception as exc:  # report and run without the peer
        print(f"(Open3D unavailable: {exc})")
        o3d = None

    frames: list[tuple[str, PointCloud]] = [("synthetic kinect_frame()", kinect_frame())]
    notes = []
    for fname, height, tilt in REAL_FRAMES:
        path = SHARED / "rgbd" / fname
        if not path.exists():
            notes.append(f"(skipped {fname}: {path} not found)")
            continue
        cloud, h, t = level_optical(read_cloud(path), height, tilt)
        frames.append((fname, cloud))
        notes.append(f"{fname}: floor plane fitted {h:.3f} m below the camera, camera pitched {t:.1f}° down")

    configs = [
        ("full frame: depth_max 6 m, other parameters at the reference defaults", {"depth_max": 6.0}),
        ("reference depth filter: depth 0–1.8 m (all defaults)", {}),
    ]
    out: list[str] = []
    for title, values in configs:
        out += [
            f"**fogg, {title}** (median and p10–p90 of {args.runs} runs, ms, single thread; Open3D = numpy "
            "range filter + ground cut, voxel_down_sample, cluster_dbscan)",
            "",
            "| frame | finite points | obstacle points | voxels | clusters | ours end to end | Open3D | Open3D / ours |",
            "|---|---:|---:|---:|---:|---:|---:|---:|",
        ]
        details = ["", "per stage (ms, medians):", "", "| frame | " + " | ".join(STAGES) + " |",
                   "|---|" + "---:|" * len(STAGES)]  # fmt: skip
        for name, cloud in frames:
            row, detail = bench_frame(name, cloud, values, args.runs, o3d)
            out.append(row)
            details.append(detail)
        out += [*details, ""]
    out += [f"- {n}" for n in notes]
    if not args.no_jit:
        imp, cold, warm = jit_times()
        out += [
            "",
            f"JIT: import {imp:.2f} s; first fogg call {cold:.2f} s with an empty NUMBA_CACHE_DIR (compiling), "
            f"{warm:.2f} s with the cache filled (fresh processes).",
        ]
    text = "\n".join(out) + "\n"
    print(text)
    if args.markdown:
        args.markdown.write_text(text)
    return 0


if __name__ == "__main__":
    t0 = time.perf_counter()
    rc = main()
    print(f"(bench took {time.perf_counter() - t0:.0f} s)")
    sys.exit(rc)
