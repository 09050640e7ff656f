"""The one benchmark command: every method end to end, the floor search, and the peers, on a
synthetic 640×480 Kinect frame, a real RGB-D frame and a real LiDAR scan (not a test).

Single thread; median and 10–90 % spread of ``--runs`` repetitions after warm-up (numba
compilation excluded), the peers timed in the same run on the same points:

* Open3D — ``voxel_down_sample`` + ``estimate_normals`` (radius search) beside ``slope``, and
  ``voxel_down_sample`` + ``cluster_dbscan`` beside ``fogg``;
* Patchwork++ (``pypatchworkpp``) ground segmentation beside our floor search and the slope
  method on the LiDAR scan.

Peers are the optional ``bench`` extra; missing ones are listed, not fatal. Writes
``bench/results/bench_all.md`` (embedded in the README) and ``bench_all.json``.

    python bench/run_all.py [--runs 20] [--out bench/results]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

import _timing  # noqa: F401  (single-thread environment first)
from _timing import Timing, measure
from cloud2grid import PointCloud
from cloud2grid.core.extras import MissingDependencyError, require
from cloud2grid.frames.floor import LIDAR_GROUND, estimate_ground
from cloud2grid.frames.prepare import prepare_cloud
from cloud2grid.io.readers import read_cloud
from cloud2grid.methods import get_method
from cloud2grid.synthetic import kinect_frame

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"
OFFICE = DATA / "rgbd" / "pcl_office1.pcd"
VLS = DATA / "lidar" / "nebula_velodyne_vls128_1585897255376374245.pcd"

# Per dataset: the cloud in a z-up frame with the floor at z = 0, parameters per method, peer settings.
RGBD = {
    "height": {"resolution": 0.05},
    "slope": {"resolution": 0.05, "search_radius": 0.06},
    "fogg": {"resolution": 0.05, "depth_max": 6.0},
}
LIDAR = {
    "height": {"resolution": 0.1, "max_range": 40.0, "min_obstacle_height": 0.3},
    "slope": {"resolution": 0.1, "max_range": 40.0, "search_radius": 0.3},
    "fogg": {"resolution": 0.1, "max_range": 40.0, "range_mode": "euclidean", "depth_max": 40.0, "ground_tolerance": 0.15,
             "leaf_x": 0.1, "leaf_y": 0.1, "leaf_z": 0.1, "cluster_tolerance": 0.3, "min_cluster_size": 5},
}  # fmt: skip


def datasets() -> list[tuple[str, PointCloud, dict[str, dict[str, Any]], str]]:
    out = [("synthetic 640×480 Kinect frame", kinect_frame(), RGBD, "camera")]
    if OFFICE.exists():
        office, _ = prepare_cloud(read_cloud(OFFICE), frame="optical", align_ground=True)
        out.append(("pcl_office1.pcd (aligned)", office, RGBD, "camera"))
    if VLS.exists():
        vls = read_cloud(VLS)
        pose = np.eye(4)
        pose[2, 3] = 1.9  # ground ≈ −1.9 m (MANIFEST): floor to z = 0, sensor 1.9 m up
        vls2, _ = prepare_cloud(vls, frame="body", sensor_pose=pose)
        out.append(("VLS-128 scan (208,680 points)", vls2, LIDAR, "lidar"))
    return out


def peers() -> tuple[Any, Any, list[str]]:
    missing = []
    try:
        o3d = require("open3d", "bench", "the Open3D comparison")
    except MissingDependencyError as exc:
        o3d, _ = None, missing.append(f"Open3D ({exc})")
    try:
        pw = require("pypatchworkpp", "bench", "the Patchwork++ comparison")
    except MissingDependencyError as exc:
        pw, _ = None, missing.append(f"Patchwork++ ({exc})")
    return o3d, pw, missing


def bench(runs: int) -> tuple[list[dict[str, Any]], list[str]]:
    o3d, pw, missing = peers()
    rows: list[dict[str, Any]] = []

    def add(ds: str, stage: str, t: Timing, peer: Timing | None = None, peer_name: str = "") -> None:
        rows.append({"dataset": ds, "stage": stage, "median_ms": t.median_ms, "p10_ms": t.p10_ms, "p90_ms": t.p90_ms,
                     "runs": t.runs, "peer": peer_name or None, "peer_median_ms": peer.median_ms if peer else None,
                     "ratio": (peer.median_ms / t.median_ms) if peer else None})  # fmt: skip

    for name, cloud, params, kind in datasets():
        finite = cloud.xyz[cloud.finite_mask()]
        for m in ("height", "slope", "fogg"):
            method = get_method(m)
            p = method.make_params(params[m])
            t = measure(f"{m}", lambda method=method, p=p, c=cloud: method.run(c, p, None), runs)
            peer, peer_name = None, ""
            if o3d is not None and m in ("slope", "fogg"):
                pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(finite.astype(np.float64)))
                if m == "slope":
                    r = float(p.search_radius)  # type: ignore[attr-defined]
                    leaf = 0.6 * r

                    def peer_fn(pc: Any = pc, leaf: float = leaf, r: float = r) -> None:
                        v = pc.voxel_down_sample(leaf)
                        v.estimate_normals(o3d.geometry.KDTreeSearchParamRadius(r))

                    peer_name = "Open3D voxel_down_sample + estimate_normals"
                else:
                    fp = p
                    above = finite[
                        (finite[:, 2] > fp.ground_tolerance) & (finite[:, 2] <= fp.max_obstacle_height)
                    ]  # type: ignore[attr-defined]
                    obst = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(above.astype(np.float64)))
                    leaf3 = (fp.leaf_x, fp.leaf_y, fp.leaf_z)  # type: ignore[attr-defined]
                    tol = float(fp.cluster_tolerance)  # type: ignore[attr-defined]

                    # Open3D voxels are cubic: its leaf is our xy leaf (fewer voxels than ours: kind to the peer)
                    def peer_fn(pc: Any = obst, leaf: float = leaf3[0], tol: float = tol) -> None:
                        v = pc.voxel_down_sample(leaf)
                        v.cluster_dbscan(eps=tol, min_points=1)

                    peer_name = "Open3D ground cut + voxel_down_sample + cluster_dbscan"
                peer = measure(peer_name, peer_fn, max(5, runs // 4), warmup=1)
            add(name, f"{m} (end to end)", t, peer, peer_name)
        g_params = LIDAR_GROUND if kind == "lidar" else None
        t = measure("floor search", lambda g=g_params, c=cloud: estimate_ground(c, g), runs)
        peer, peer_name = None, ""
        if pw is not None and kind == "lidar":
            pwp = pw.Parameters()
            pwp.sensor_height = 1.9
            seg = pw.patchworkpp(pwp)
            sensor_frame = np.hstack([finite - [0, 0, 1.9], np.zeros((len(finite), 1))]).astype(np.float64)
            peer_name = "Patchwork++ estimateGround"
            peer = measure(peer_name, lambda seg=seg, x=sensor_frame: seg.estimateGround(x), runs)
        add(name, "floor search (estimate_ground)", t, peer, peer_name)
    return rows, missing


def markdown(rows: list[dict[str, Any]], missing: list[str], runs: int) -> str:
    lines = [
        f"**All methods and peers, single thread, median (p10–p90) of {runs} runs, ms**",
        "",
        "| data | stage | ours | peer | peer ms | peer ÷ ours |",
        "|---|---|---:|---|---:|---:|",
    ]
    for r in rows:
        peer = f"{r['peer_median_ms']:.2f}" if r["peer_median_ms"] is not None else ""
        ratio = f"{r['ratio']:.1f}×" if r["ratio"] is not None else ""
        lines.append(
            f"| {r['dataset']} | {r['stage']} | {r['median_ms']:.2f} ({r['p10_ms']:.2f}–{r['p90_ms']:.2f}) | "
            f"{r['peer'] or ''} | {peer} | {ratio} |"
        )
    if missing:
        lines += ["", "Peers not measured: " + "; ".join(missing)]
    return "\n".join(lines) + "\n"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=20)
    ap.add_argument("--out", type=Path, default=Path(__file__).resolve().parent / "results")
    args = ap.parse_args()
    rows, missing = bench(args.runs)
    text = markdown(rows, missing, args.runs)
    print(text)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "bench_all.md").write_text(text)
    (args.out / "bench_all.json").write_text(
        json.dumps({"runs": args.runs, "rows": rows, "missing_peers": missing}, indent=2)
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
