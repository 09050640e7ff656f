"""Terrain estimation time beside Patchwork++'s estimateGround on the same points, single thread.

    python bench/bench_terrain.py [--runs 20] [--markdown out.md]

Scans as the presets prepare them (floor-aligned, ego radius removed): SemanticKITTI seq 01 #0
(90k points), the VLS-128 street scan cut to the 120k points nearest the sensor, a VGA depth
frame (TUM, 248k valid pixels) and a Kinect PCD (254k). Medians over ``--runs`` runs after a
warm-up; the machine is shared, so compare the ratio column.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import numpy as np

import _timing
from cloud2grid.methods.base import range_mask
from cloud2grid.methods.ground import fit_ground
from cloud2grid.pipelines.convert import Converter, load_cloud

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"

SCANS = [
    (
        "SemanticKITTI seq 01 #0",
        "lidar_labeled/o3dml_semkitti_seq01_000000_points.npy",
        "velodyne_hdl64",
        None,
    ),
    (
        "VLS-128 street, 120k nearest",
        "lidar/nebula_velodyne_vls128_1585897255376374245.pcd",
        "velodyne_vls128",
        120_000,
    ),
    ("TUM depth frame, VGA", "rgbd/open3d_TUM_depth.png", "tum_fr3", None),
    ("Kinect PCD (pcl office1), VGA", "rgbd/pcl_office1.pcd", "kinect", None),
]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=20)
    ap.add_argument("--markdown", type=Path)
    args = ap.parse_args()
    try:
        import pypatchworkpp as pw
    except ImportError:
        pw = None
        print("(pypatchworkpp not installed: terrain alone)", file=sys.stderr)
    rows: list[dict[str, Any]] = []
    for name, rel, preset, keep_n in SCANS:
        path = DATA / rel
        if not path.exists():
            continue
        conv = Converter.from_options("height", source={"preset": preset})
        _raw, cloud, _prep = load_cloud(path, conv, strict=False)
        params = conv.params
        origin = cloud.sensor_origin if cloud.sensor_origin is not None else np.zeros(3)
        keep = range_mask(cloud, params)
        if keep_n is not None:
            r = np.linalg.norm(cloud.xyz - origin.astype(np.float32), axis=1)
            cut = np.sort(r[keep])[min(keep_n, int(keep.sum())) - 1]
            keep &= r <= cut
        xyz = cloud.xyz

        def terrain(cloud: Any = cloud, params: Any = params, keep: Any = keep) -> None:
            fit_ground(cloud, params, keep)  # what every method runs for ground_model terrain

        t = _timing.measure("terrain", terrain, args.runs)
        row: dict[str, Any] = {"scan": name, "points": int(keep.sum()), "terrain_ms": t.median_ms}
        if pw is not None:
            p = pw.Parameters()
            p.sensor_height = float(origin[2]) if origin[2] > 0.3 else 1.73
            p.verbose = False
            seg = pw.patchworkpp(p)
            pts = np.hstack([(xyz[keep] - origin).astype(np.float64), np.zeros((int(keep.sum()), 1))])
            row["patchwork_ms"] = _timing.measure(
                "patchwork", lambda seg=seg, pts=pts: seg.estimateGround(pts), args.runs
            ).median_ms
            row["ratio"] = row["terrain_ms"] / row["patchwork_ms"]
        rows.append(row)
        print(row, flush=True)
    lines = [
        "| scan | points | terrain ms | Patchwork++ ms | terrain / Patchwork++ |",
        "|---|---:|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(
            f"| {r['scan']} | {r['points']:,} | {r['terrain_ms']:.1f} | {r.get('patchwork_ms', float('nan')):.1f} | "
            f"{r.get('ratio', float('nan')):.2f} |"
        )
    text = "\n".join(lines) + "\n"
    print(text)
    if args.markdown:
        args.markdown.write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
