"""The slope method end to end, and its normals beside Open3D's, on camera frames and a LiDAR scan (not a test).

Single thread, medians (and 10–90 % spread) of ``--runs`` repetitions after warm-up
(numba compilation excluded; reported separately at the end), on

* ../shared/data/rgbd/pcl_office1.pcd — a real 640 × 480 Kinect frame in its optical
  frame (ground normal 0,-1,0), organized, then the same points unorganized;
* a synthetic 640 × 480 Kinect frame (``cloud2grid.synthetic.kinect_frame``, z up),
  organized, then unorganized;
* ../shared/data/lidar/nebula_velodyne_vls128_*.pcd (208,680 points) cropped to its
  120,000 points nearest the sensor (radius 0.3 m: LiDAR spacing is far coarser than a
  camera's).

"end to end" = ``run_slope`` on the cloud as read: range/band selection, grid fit,
normals, slope, votes, labels, layers. The peer is Open3D's ``estimate_normals`` with
``KDTreeSearchParamRadius`` at the same radius — normals only, single-threaded — on the
raw points and on our voxel centroids (the points our radius path searches).

    python bench/bench_slope.py [--runs 20] [--markdown out.md] [--no-jit]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

import _timing  # noqa: F401  (sets the single-thread environment first)
from _timing import Timing, measure
from cloud2grid import PointCloud
from cloud2grid.core.extras import require
from cloud2grid.io.readers import read_cloud
from cloud2grid.kernels.voxel import voxelize
from cloud2grid.methods import get_method
from cloud2grid.methods.normals import NormalOptions, normal_field
from cloud2grid.synthetic import kinect_frame

SHARED = Path(__file__).resolve().parents[2] / "shared" / "data"
OFFICE = SHARED / "rgbd" / "pcl_office1.pcd"
LIDAR = SHARED / "lidar" / "nebula_velodyne_vls128_1585897255376374245.pcd"
LIDAR_POINTS = 120_000


@dataclass
class Case:
    """One input and the parameters the slope method gets for it."""

    name: str
    cloud: PointCloud
    params: dict[str, Any]
    target_ms: float


def lidar_crop(cloud: PointCloud, n: int) -> tuple[PointCloud, float]:
    """The ``n`` finite points nearest the sensor, and the range that keeps them (m)."""
    valid = cloud.valid()
    r = np.linalg.norm(valid.xyz.astype(np.float64), axis=1)
    order = np.argsort(r, kind="stable")[:n]
    return valid.select(np.sort(order)), float(r[order[-1]])


def cases() -> tuple[list[Case], list[str]]:
    notes: list[str] = []
    out: list[Case] = []
    frames: list[tuple[str, PointCloud, dict[str, Any]]] = []
    if OFFICE.is_file():
        frames.append(("pcl_office1.pcd (optical frame)", read_cloud(OFFICE), {"ground_normal": (0, -1, 0)}))
    else:
        notes.append(f"(skipped the real frame: {OFFICE} not found)")
    frames.append(("synthetic Kinect frame (z up)", kinect_frame(), {}))
    for name, frame, p in frames:
        out.append(Case(f"{name}, organized 640×480", frame, p, 5.0))
    for name, frame, p in frames:
        flat = frame.valid()
        out.append(Case(f"{name}, unorganized ({len(flat):,} pts)", flat, p, 20.0))
    if LIDAR.is_file():
        crop, reach = lidar_crop(read_cloud(LIDAR), LIDAR_POINTS)
        notes.append(
            f"LiDAR: {LIDAR.name}, the {LIDAR_POINTS:,} finite points nearest the sensor "
            f"(range ≤ {reach:.2f} m) of 208,680; search_radius 0.3 m, resolution 0.1 m"
        )
        out.append(
            Case(
                f"VLS-128 scan ({LIDAR_POINTS:,} pts)", crop, {"search_radius": 0.3, "resolution": 0.1}, 30.0
            )
        )
    else:
        notes.append(f"(skipped the LiDAR scan: {LIDAR} not found)")
    return out, notes


def open3d_normals(o3d: ModuleType, pts: np.ndarray, radius: float) -> Any:
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts.astype(np.float64)))
    pcd.estimate_normals(o3d.geometry.KDTreeSearchParamRadius(radius))
    return pcd


def bench_case(case: Case, o3d: ModuleType | None, runs: int) -> dict[str, Any]:
    method = get_method("slope")
    params = method.make_params(case.params)
    grid = method(case.cloud, params)
    use = case.cloud.finite_mask()
    options = NormalOptions(  # the method's own normal options (methods.slope)
        params.search_radius, params.max_nn, params.voxel_fraction,
        "auto" if params.normals == "auto" else params.normals == "organized",
        params.image_block, params.image_stride, params.image_window, params.max_depth_jump,
    )  # fmt: skip
    end_to_end = measure("end to end", lambda: method(case.cloud, params), runs)
    normals = measure(
        "normals",
        lambda: normal_field(case.cloud, options, mask=use),
        runs,
    )
    row: dict[str, Any] = {
        "case": case,
        "ours": end_to_end,
        "normals": normals,
        "path": grid.extras["normals"],
        "reps": int(grid.stats["normal_representatives"]),
        "counts": grid.counts(),
    }
    if o3d is not None:
        raw = case.cloud.xyz[use]
        cent = voxelize(raw, params.voxel_fraction * params.search_radius).centroids
        r = params.search_radius
        row["o3d_vox"] = measure("open3d voxelized", lambda: open3d_normals(o3d, cent, r), runs)
        row["o3d_raw"] = measure(
            "open3d raw", lambda: open3d_normals(o3d, raw, r), max(3, runs // 4), warmup=1
        )
        row["n_raw"], row["n_vox"] = len(raw), len(cent)
    return row


def jit_times() -> tuple[float, float]:
    """Seconds for a fresh interpreter to import cloud2grid and run the slope method once on an
    organized and an unorganized frame: with an empty numba cache, then with that cache warm."""
    code = (
        "import time; t = time.perf_counter();"
        "from cloud2grid.pipelines.convert import convert; from cloud2grid.synthetic import kinect_frame;"
        "f = kinect_frame(width_px=64, height_px=48, fx=52.5, fy=52.5);"
        "convert(f, 'slope'); convert(f.valid(), 'slope');"
        "print(time.perf_counter() - t)"
    )
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        cold, warm = (
            float(
                subprocess.run(
                    [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True
                ).stdout
            )
            for _ in range(2)
        )
    return cold, warm


def spread(t: Timing) -> str:
    return f"{t.median_ms:.2f} ({t.p10_ms:.2f}–{t.p90_ms:.2f})"


def report(
    rows: list[dict[str, Any]], notes: list[str], o3d_note: str, jit: tuple[float, float] | None
) -> str:
    lines = [
        "**slope method, single thread, median (p10–p90) ms**",
        "",
        "| input | normals path | ours end to end | target | ours normals only | Open3D radius normals, voxelized | ratio | Open3D radius normals, raw | ratio |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        c: Case = r["case"]
        ours: Timing = r["ours"]
        ok = "✓" if ours.median_ms <= c.target_ms else "✗"
        cells = [
            c.name,
            f"{r['path']} ({r['reps']:,} normals)",
            spread(ours),
            f"≤ {c.target_ms:g} {ok}",
            spread(r["normals"]),
        ]
        if "o3d_vox" in r:
            vox, raw = r["o3d_vox"], r["o3d_raw"]
            cells += [
                f"{spread(vox)} ({r['n_vox']:,} pts)",
                f"{vox.median_ms / ours.median_ms:.1f}×",
                f"{spread(raw)} ({r['n_raw']:,} pts)",
                f"{raw.median_ms / ours.median_ms:.0f}×",
            ]
        else:
            cells += ["–", "–", "–", "–"]
        lines.append("| " + " | ".join(cells) + " |")
    lines += ["", "ratio = Open3D normals alone ÷ our whole method (normals + votes + grid)."]
    lines += [o3d_note, *notes]
    if jit is not None:
        cold, warm = jit
        lines += [
            "",
            f"First call in a fresh process (import + slope on a small organized and unorganized frame): "
            f"{cold:.1f} s with an empty numba cache (compilation), {warm:.2f} s with the cache warm "
            "(the max_nn path compiles separately, on first use).",
        ]
    return "\n".join(lines) + "\n"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=20)
    ap.add_argument("--markdown", type=Path, help="also write the table to this file")
    ap.add_argument("--no-jit", action="store_true", help="skip the compile-time measurement")
    ap.add_argument("--only", default="", help="run only the inputs whose name contains this text")
    args = ap.parse_args()
    try:
        o3d = require("open3d", "bench", "the Open3D comparison")
        o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)
        o3d_note = f"Open3D {o3d.__version__}, OMP_NUM_THREADS={os.environ.get('OMP_NUM_THREADS')}."
    except Exception as exc:  # the peer is optional: say so and time ours alone
        o3d = None
        o3d_note = f"Open3D missing, peer columns empty: {exc}"
    todo, notes = cases()
    rows = []
    for case in (c for c in todo if args.only in c.name):
        t0 = time.perf_counter()
        rows.append(bench_case(case, o3d, args.runs))
        print(f"  {case.name}: {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    text = report(rows, notes, o3d_note, None if args.no_jit else jit_times())
    print(text)
    if args.markdown:
        args.markdown.write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
