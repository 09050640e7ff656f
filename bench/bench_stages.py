"""Per-stage timings of the conversion pipeline on a 640 × 480 frame (not a test).

Runs single-threaded, reports the median and the 10–90 % spread of ``--runs``
repetitions (after warm-up, so numba compilation is excluded), on

* a synthetic Kinect-like frame (307,200 points, organized, z-up), and
* a real RGB-D frame, ../shared/data/rgbd/pcl_office1.pcd, when present.

Also times a plain-numpy height projection (np.unique / np.bincount, the usual
vectorized approach) on the same data, as a baseline.

    python bench/bench_stages.py [--runs 20] [--markdown out.md]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

import _timing  # noqa: F401  (sets single-thread environment first)
from _timing import Timing, measure, table
from cloud2grid import GridSpec, PointCloud
from cloud2grid.io.mapfile import write_map
from cloud2grid.io.preview import write_png
from cloud2grid.io.readers import read_cloud
from cloud2grid.kernels.binning import cell_indices
from cloud2grid.methods import get_method
from cloud2grid.synthetic import kinect_frame

SHARED = Path(__file__).resolve().parents[2] / "shared" / "data"


def numpy_height(xyz: np.ndarray, res: float, ground_z: float, lo: float, hi: float) -> np.ndarray:
    """The vectorized-numpy baseline: fit, bin with np.unique, classify, fill a three-state grid."""
    p = xyz[np.isfinite(xyz).all(axis=1)]
    mn = np.floor(p[:, :2].min(axis=0) / res) * res
    ij = np.floor((p[:, :2] - mn) / res).astype(np.int64)
    w, h = ij.max(axis=0) + 1
    flat = ij[:, 1] * w + ij[:, 0]
    hh = p[:, 2] - ground_z
    cells, inv = np.unique(flat, return_inverse=True)
    obst = np.bincount(inv, weights=(hh >= lo) & (hh <= hi), minlength=len(cells))
    grnd = np.bincount(inv, weights=hh < lo, minlength=len(cells))
    grid = np.full(w * h, -1, np.int8)
    grid[cells[grnd > 0]] = 0
    grid[cells[obst > 0]] = 100
    return grid.reshape(h, w)


def bench_cloud(label: str, cloud: PointCloud, path: Path | None, ground_z: float, runs: int) -> list[Timing]:
    method = get_method("height")
    params = method.make_params({"resolution": 0.05, "ground_z": ground_z})
    spec = GridSpec.fit(cloud.xyz, 0.05)
    grid = method(cloud, params)
    out = Path(tempfile.mkdtemp())
    t: list[Timing] = []
    if path is not None:
        t.append(measure(f"read {path.name}", lambda: read_cloud(path), runs))
    t.append(measure("finite mask", cloud.finite_mask, runs))
    t.append(measure("fit grid to extent", lambda: GridSpec.fit(cloud.xyz, 0.05), runs))
    t.append(measure("bin points to cells", lambda: cell_indices(cloud.xyz, *spec.raster()), runs))
    t.append(measure("height method (total)", lambda: method(cloud, params), runs))
    t.append(
        measure(
            "  peer: numpy np.unique height projection",
            lambda: numpy_height(cloud.xyz, 0.05, ground_z, 0.1, 2.0),
            runs,
        )
    )
    t.append(measure("write map.yaml + map.pgm", lambda: write_map(grid, out / "map.yaml"), runs))
    t.append(measure("write preview png", lambda: write_png(grid, out / "map.png"), runs))
    return t


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=20)
    ap.add_argument("--markdown", type=Path, help="also write the tables to this file")
    args = ap.parse_args()

    sections = []
    frame = kinect_frame()
    sections.append(
        table(
            "synthetic 640×480 Kinect-like frame (307,200 points)",
            bench_cloud("synthetic", frame, None, 0.0, args.runs),
        )
    )
    office = SHARED / "rgbd" / "pcl_office1.pcd"
    if office.exists():
        cloud = read_cloud(office)
        # optical frame (y down): express it z-up for the height method, ground guessed 1.5 m below
        zup = PointCloud(
            np.stack([cloud.xyz[:, 2], -cloud.xyz[:, 0], -cloud.xyz[:, 1]], axis=1), shape=cloud.shape
        )
        sections.append(
            table(
                f"real RGB-D frame {office.name} (640×480, binary_compressed)",
                bench_cloud("office", zup, office, -1.5, args.runs),
            )
        )
    else:
        sections.append(f"(skipped the real frame: {office} not found)\n")
    text = "\n".join(sections)
    print(text)
    if args.markdown:
        args.markdown.write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
