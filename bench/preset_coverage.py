"""Presets alone: ``convert FILE --preset P -m M`` on every shared file a preset matches, for every
method — the coverage of the map (cells holding points that the map marks known) and the time.

    python bench/preset_coverage.py [--markdown out.md] [--methods height,slope,fogg]

Issue 10 §2 asks for coverage ≥ 0.9 with the preset and nothing else (issue 11 §3: ≥ 0.95 for
the slope method's normals on LiDAR). Data are read from ../shared/data, never copied.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

import _timing  # noqa: F401  (single thread before numpy / numba start)
from cloud2grid.core.errors import NoFloorError
from cloud2grid.core.grid import UNKNOWN
from cloud2grid.kernels.binning import cell_indices
from cloud2grid.pipelines.convert import Converter, load_cloud

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"

#: (preset, file) pairs: every preset that has a matching file in ../shared/data
FILES: list[tuple[str, str]] = [
    ("kinect", "rgbd/pcl_office1.pcd"),
    ("kinect", "rgbd/pcldata_pairwise_capture0001.pcd"),
    ("kinect", "rgbd/pcl_grabber_frame_20121214T142255.814212_depth.tiff"),
    ("tum_fr3", "rgbd/open3d_TUM_depth.png"),
    ("velodyne_hdl64", "lidar_labeled/o3dml_semkitti_seq01_000000_points.npy"),
    ("velodyne_hdl32", "lidar/fastgicp_251370668.pcd"),
    ("velodyne_vlp16", "lidar/nebula_velodyne_vlp16_1673400472138016708.pcd"),
    ("velodyne_vls128", "lidar/nebula_velodyne_vls128_1585897255376374245.pcd"),
    ("ouster_os1", "lidar/patchwork_128beam_000002.pcd"),
    ("hesai_xt32", "lidar/nebula_hesai_xt32_1673400678101968885.pcd"),
    ("als", "als/isprs_samp11-utm.pcd"),
    ("als", "als/isprs_samp51-utm.pcd"),
]


def local_copy(path: Path, tmp: Path) -> Path:
    """Map coordinates (UTM) moved to a local origin in float64 and saved as .npy (the PCD reader
    keeps them as read; MANIFEST: subtract a local origin first)."""
    from cloud2grid.io.readers import read_cloud

    c = read_cloud(path)
    xyz = c.xyz.astype(np.float64)
    out = tmp / (path.stem + ".npy")
    np.save(out, (xyz - np.floor(xyz.min(axis=0))).astype(np.float32))
    return out


#: scans whose floor the sensor does not see: the preset alone refuses (exit 3, NoFloorError);
#: mapped with the floor given as the user is told to (``--ground-z``), where it is known
GROUND_Z = {
    "nebula_velodyne_vlp16_1673400472138016708.pcd": -0.72,
    "nebula_hesai_xt32_1673400678101968885.pcd": -0.6,
}


def coverage(preset: str, path: Path, method: str) -> dict[str, Any] | None:
    params = None
    conv = Converter.from_options(method, source={"preset": preset})
    t0 = time.perf_counter()
    try:
        _raw, cloud, prep = load_cloud(path, conv)
    except NoFloorError:
        if path.name not in GROUND_Z:
            print(f"{preset:16s} {path.name[:40]:40s} {method:6s} refused: no visible floor", flush=True)
            return None
        params = {"ground_z": GROUND_Z[path.name]}
        conv = Converter.from_options(method, params=params, source={"preset": preset})
        t0 = time.perf_counter()
        _raw, cloud, prep = load_cloud(path, conv)
    t1 = time.perf_counter()
    grid = conv.method.run(cloud, conv.params, None)
    t2 = time.perf_counter()
    spec = grid.spec
    idx = cell_indices(cloud.xyz, *spec.raster())
    # the ego radius is the preset's own: points inside it are not the map's to mark
    origin = cloud.sensor_origin if cloud.sensor_origin is not None else np.zeros(3)
    r = np.linalg.norm(cloud.xyz - origin.astype(np.float32), axis=1)
    use = (idx >= 0) & (r >= conv.params.min_range)
    if conv.params.max_range is not None:
        use &= r <= conv.params.max_range
    n = spec.n_cells
    with_points = np.bincount(idx[use], minlength=n) > 0
    # cells holding a point in the clearance band above the ground of the preset's height method
    ref_conv = Converter.from_options("height", params=params, source={"preset": preset})
    ref = ref_conv.method.run(cloud, ref_conv.params, spec)
    band = float(getattr(conv.params, "max_obstacle_height", None) or 2.0)
    ground = ref.layers.get("terrain_height")
    base = ground.ravel()[np.maximum(idx, 0)] if ground is not None else np.zeros(len(idx), np.float32)
    with np.errstate(invalid="ignore"):
        low = use & ~(cloud.xyz[:, 2] - base > band)
    in_band = np.bincount(idx[low], minlength=n) > 0
    known = grid.data.ravel() != UNKNOWN
    return {
        "preset": preset,
        "file": path.name,
        "method": method,
        "coverage": float(np.count_nonzero(known & with_points)) / max(1, int(np.count_nonzero(with_points))),
        "coverage_band": float(np.count_nonzero(known & in_band)) / max(1, int(np.count_nonzero(in_band))),
        "aligned": prep.aligned,
        "given": "" if params is None else f"--ground-z {params['ground_z']}",
        "read_ms": (t1 - t0) * 1e3,
        "method_ms": (t2 - t1) * 1e3,
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--markdown", type=Path)
    ap.add_argument("--methods", default="height,slope,fogg")
    args = ap.parse_args()
    rows = []
    tmp = Path(tempfile.mkdtemp())
    for preset, rel in FILES:
        path = DATA / rel
        if not path.exists():
            print(f"(skipped {rel}: not in ../shared/data)", file=sys.stderr)
            continue
        if preset == "als" and path.suffix == ".pcd":
            path = local_copy(path, tmp)
        for method in args.methods.split(","):
            r = coverage(preset, path, method)
            if r is None:
                continue
            rows.append(r)
            print(f"{preset:16s} {r['file'][:40]:40s} {method:6s} coverage {r['coverage']:.3f} "
                  f"(in band {r['coverage_band']:.3f})  {r['method_ms']:8.1f} ms  aligned {r['aligned']} {r['given']}",
                  flush=True)  # fmt: skip
    lines = [
        "| preset | file | method | coverage: cells with points | cells with points in the band | method ms |"
        " floor given |",
        "|---|---|---|---:|---:|---:|---|",
    ]
    lines += [
        f"| {r['preset']} | {r['file']} | {r['method']} | {r['coverage']:.3f} | {r['coverage_band']:.3f} | "
        f"{r['method_ms']:.0f} | {r['given']} |"
        for r in rows
    ]
    text = "\n".join(lines) + "\n"
    if args.markdown:
        args.markdown.parent.mkdir(parents=True, exist_ok=True)
        args.markdown.write_text(text)
    worst = min((r["coverage"] for r in rows), default=float("nan"))
    print(f"lowest coverage {worst:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
