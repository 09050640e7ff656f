"""The one benchmark command: the speed targets with their peers, every method end to end, the
floor search, and the first-run (cold numba cache) times of single commands (not a test).

* **Targets** (issue 14 §5, ``targets.py``): frame preparation, height, fogg with the reference's
  depth filter and a floor cut, organized slope and whole-frame fogg on the synthetic 640×480
  Kinect frame, each against its target, with PCL 1.13 (the ../shared/tools/pcl_harness C++
  harness, built into bench/out/pcl), Open3D and numpy peers timed in the same run.
* **All methods**: height, slope, fogg and the floor search on the synthetic frame, a real RGB-D
  frame and a real LiDAR scan, with Open3D (``voxel_down_sample`` + ``estimate_normals`` beside
  slope, ground cut + ``voxel_down_sample`` + ``cluster_dbscan`` beside fogg) and Patchwork++
  (beside the floor search on the LiDAR scan) in the same run.
* **First run** (``bench_coldstart.py``): each command as a fresh process on an empty numba cache
  and again on the cache it left.

Single thread; medians and spread of ``--runs`` repetitions after warm-up (numba compilation
excluded). Peers are the optional ``bench`` extra; missing ones are listed, not fatal.
Writes ``bench/out/bench_all.md`` and ``.json`` (untracked); ``--readme`` also rewrites the
README's benchmark tables (between the ``<!-- bench:... -->`` markers) — on purpose only.

    python bench/run_all.py [--runs 40] [--out bench/out] [--readme] [--no-coldstart] [--only coldstart ...]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

import _timing  # noqa: F401  (single-thread environment first)
from _readme import README, replace_section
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


#: the parts of the run (and README sections): targets (+ their profile), every method, first runs
SECTIONS = ("targets", "all", "coldstart")


def _load() -> str:
    path = Path("/proc/loadavg")
    return " ".join(path.read_text().split()[:3]) if path.exists() else "?"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=40)
    ap.add_argument("--out", type=Path, default=Path(__file__).resolve().parent / "out")
    ap.add_argument("--readme", action="store_true", help="also rewrite the README's benchmark tables")
    ap.add_argument("--no-coldstart", action="store_true", help="skip the first-run (cold cache) timings")
    ap.add_argument("--coldstart-runs", type=int, default=3)
    ap.add_argument(
        "--only",
        nargs="+",
        choices=SECTIONS,
        help="run these parts only (with --readme, only their README tables are rewritten; the results go "
        "to bench_all-PART.md/json)",
    )
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    parts = set(args.only or SECTIONS)
    if args.no_coldstart:
        parts.discard("coldstart")
    import targets

    target_text = prof_text = text = ""
    target_rows: list[dict[str, Any]] = []
    target_notes: list[str] = []
    prof: dict[str, Any] = {}
    rows: list[dict[str, Any]] = []
    missing: list[str] = []
    if "targets" in parts:
        o3d, _pw, _missing = peers()
        load0 = _load()
        target_rows, target_notes = targets.bench(args.runs, args.out, o3d)
        target_text = targets.markdown(target_rows, target_notes, args.runs, (load0, _load()))
        print(target_text, flush=True)
        unmet = [r["key"] for r in target_rows if not r["met"]]
        prof = targets.profile(args.runs, unmet)
        prof_text = targets.profile_markdown(prof, args.runs)
        print(prof_text, flush=True)
    if "all" in parts:
        rows, missing = bench(args.runs)
        text = markdown(rows, missing, args.runs)
        print(text, flush=True)
    cold_text, cold_rows, cold_warmup = "", [], {}
    if "coldstart" in parts:
        import bench_coldstart

        load1 = _load()
        cold_rows, cold_warmup = bench_coldstart.bench(args.coldstart_runs, [])
        cold_text = bench_coldstart.markdown(cold_rows, args.coldstart_runs, load1, cold_warmup)
        print(cold_text, flush=True)
    stem = (
        "bench_all" if parts == set(SECTIONS) else "bench_all-" + "-".join(p for p in SECTIONS if p in parts)
    )
    (args.out / f"{stem}.md").write_text("\n".join(t for t in (target_text, prof_text, text, cold_text) if t))
    (args.out / f"{stem}.json").write_text(
        json.dumps(
            {
                "runs": args.runs,
                "targets": target_rows,
                "target_notes": target_notes,
                "target_profile": prof,
                "rows": rows,
                "missing_peers": missing,
                "coldstart": cold_rows,
                "coldstart_warmup": cold_warmup,
            },
            indent=2,
        )
    )
    if args.readme:
        readme = README.read_text()
        if target_text:
            readme = replace_section(readme, "targets", target_text)
            readme = replace_section(readme, "profile", prof_text)
        if text:
            readme = replace_section(readme, "all", text)
        if cold_text:
            readme = replace_section(readme, "coldstart", cold_text)
        README.write_text(readme)
        print(f"rewrote the benchmark tables of {README}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
