"""Terrain estimation time beside Patchwork++'s estimateGround on the same points, single thread.

    python bench/bench_terrain.py [--runs 20] [--markdown out.md] [--readme]

Scans as the presets prepare them (floor-aligned, ego radius removed): SemanticKITTI seq 01 #0
(90k points), the VLS-128 street scan cut to the 120k points nearest the sensor, a VGA depth
frame (TUM, 248k valid pixels) and a Kinect PCD (254k). Medians over ``--runs`` runs after a
warm-up; the machine is shared, so compare the ratio column (and the CPU-time columns: process
time, one thread). The stage columns (CPU) split ``fit_ground``: LOCAL (lattice bounds + binning,
cell statistics, patch planes: ``terrain_cells``), GLOBAL (``terrain_from_cells``), the field of
view (``FieldOfView.of``, for the missing-ground test: taken on that test's first use, not part of
``fit_ground``) — the rest is CLASSIFY and the ground model. ``--readme`` rewrites the README's
terrain table and the issue-11 targets under it (between ``<!-- bench:terrain -->`` markers).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

import _timing
from _readme import publish
from cloud2grid.frames.terrain import _lattice, terrain_cells, terrain_from_cells
from cloud2grid.frames.view import FieldOfView
from cloud2grid.methods.base import range_mask
from cloud2grid.methods.ground import fit_ground, terrain_settings, wants_view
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
    ap.add_argument("--readme", action="store_true", help="also rewrite the README's terrain table")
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
        cpu = _timing.measure("terrain", terrain, args.runs, clock=time.process_time)
        row: dict[str, Any] = {
            "scan": name, "points": int(keep.sum()), "terrain_ms": t.median_ms, "terrain_cpu_ms": cpu.median_ms,
        }  # fmt: skip
        row.update(_stages(cloud, params, keep, args.runs))
        if pw is not None:
            p = pw.Parameters()
            p.sensor_height = float(origin[2]) if origin[2] > 0.3 else 1.73
            p.verbose = False
            seg = pw.patchworkpp(p)
            pts = np.hstack([(xyz[keep] - origin).astype(np.float64), np.zeros((int(keep.sum()), 1))])
            row["patchwork_ms"] = _timing.measure(
                "patchwork", lambda seg=seg, pts=pts: seg.estimateGround(pts), args.runs
            ).median_ms
            row["patchwork_cpu_ms"] = _timing.measure(
                "patchwork",
                lambda seg=seg, pts=pts: seg.estimateGround(pts),
                args.runs,
                clock=time.process_time,
            ).median_ms
            row["ratio"] = row["terrain_ms"] / row["patchwork_ms"]
        rows.append(row)
        print(row, flush=True)
    nan = float("nan")
    lines = [
        "| scan | points | terrain ms | CPU ms | LOCAL | GLOBAL | view | Patchwork++ ms | CPU ms | "
        "terrain / Patchwork++ |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(
            f"| {r['scan']} | {r['points']:,} | {r['terrain_ms']:.1f} | {r['terrain_cpu_ms']:.1f} | "
            f"{r['local_cpu_ms']:.1f} | {r['global_cpu_ms']:.1f} | {r['view_cpu_ms']:.1f} | "
            f"{r.get('patchwork_ms', nan):.1f} | {r.get('patchwork_cpu_ms', nan):.1f} | {r.get('ratio', nan):.2f} |"
        )
    lines.append(f"\nload average {' / '.join(f'{v:.2f}' for v in os.getloadavg())} at the end")
    lines.append("")
    lines += _targets(rows)
    text = "\n".join(lines) + "\n"
    publish(text, "terrain", markdown=args.markdown, readme=args.readme)
    return 0


#: issue 11 §7: single-thread terrain estimation time per kind of scan, ms
TARGETS = {"lidar": 8.0, "vga": 3.0}


def _targets(rows: list[dict[str, Any]]) -> list[str]:
    """The issue's targets against the CPU medians (one thread: the wall time of a quiet core)."""
    out = []
    for r in rows:
        kind = "vga" if "VGA" in r["scan"] else "lidar"
        limit = TARGETS[kind]
        ok = r["terrain_cpu_ms"] <= limit
        out.append(
            f"- {r['scan']}: {r['terrain_cpu_ms']:.1f} ms CPU (wall {r['terrain_ms']:.1f}) against ≤ {limit:g} ms — "
            + ("met" if ok else "**not met**")
        )
    return out


def _stages(cloud: Any, params: Any, keep: Any, runs: int) -> dict[str, float]:
    """CPU medians of fit_ground's stages, run as fit_ground runs them."""
    st = terrain_settings(params, cloud.frame_id, cloud.sensor_origin)
    tp = st.params
    xyz = cloud.xyz
    lattice, shape = _lattice(xyz, keep, tp.cell_size, None)
    cells = terrain_cells(xyz, tp, lattice, shape, keep=keep, sensor=st.sensor)

    def local() -> None:
        la, sh = _lattice(xyz, keep, tp.cell_size, None)
        terrain_cells(xyz, tp, la, sh, keep=keep, sensor=st.sensor)

    def glob() -> None:
        terrain_from_cells(
            cells, tp, lattice, sensor=st.sensor, sensor_ground=st.sensor_ground, ego_radius=st.ego_radius
        )

    pose = cloud.sensor_pose
    out = {
        "local_cpu_ms": _timing.measure("local", local, runs, clock=time.process_time).median_ms,
        "global_cpu_ms": _timing.measure("global", glob, runs, clock=time.process_time).median_ms,
        "view_cpu_ms": 0.0,
    }
    if pose is not None and wants_view(params, pose):
        out["view_cpu_ms"] = _timing.measure(
            "view", lambda: FieldOfView.of(xyz, pose), runs, clock=time.process_time
        ).median_ms
    return out


if __name__ == "__main__":
    sys.exit(main())
