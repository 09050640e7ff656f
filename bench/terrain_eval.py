"""Terrain model evaluation: accuracy, terrain RMSE, coverage and speed on ../shared/data, with
Patchwork++ in the same run.

    python bench/terrain_eval.py [--out out/terrain_eval] [--runs 20] [--only kitti,isprs,...]

Data are read from ../shared/data and never copied (KITTI is CC BY-NC-SA). Per dataset:

* labelled LiDAR / ALS: cell scores (0.2 m LiDAR, 1 m ALS cells) of the terrain height rule
  against two ground truths: ``terrain band`` — a cell is occupied when it holds a non-ground
  point at most 2 m above the *labelled ground surface* (linear interpolation of the labelled
  ground points), free when it holds only ground points — and ``flat band`` (the 2 m band
  above the floor plane, what ``cloud2grid evaluate`` used before the terrain model). ALS
  cells are also scored with no band (every non-ground point occupies its cell).
* terrain RMSE: terrain height at the reference ground points minus their z (ISPRS
  ``*-ground.pcd``; labelled ground points for SemanticKITTI and LAS class 2).
* unlabelled LiDAR and RGB-D frames: PNGs (terrain height, point labels) for a look.
* speed: terrain estimation median over ``--runs`` runs, single thread, beside
  pypatchworkpp ``estimateGround`` on the same points.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

import _timing  # noqa: F401  (single thread before numpy / numba start)
from cloud2grid.core.cloud import PointCloud
from cloud2grid.core.grid import GridSpec
from cloud2grid.frames.terrain import Terrain, TerrainParams, estimate_terrain
from cloud2grid.kernels.binning import cell_indices
from cloud2grid.kernels.terrain import classify_points
from cloud2grid.pipelines.scoring import classes_of, point_classes, score_grid

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"
FT = 0.3048  # international foot, m
US_FT = 1200.0 / 3937.0  # US survey foot, m

LIDAR = TerrainParams()
ALS = TerrainParams(cell_size=1.0, max_slope=50.0, tolerance=0.3, gap=0.3, max_rms=0.15, full_count=1.0)
RGBD = TerrainParams(cell_size=0.1, tolerance=0.03, gap=0.03, max_rms=0.015, full_count=20.0)

OBSTACLE = {"lidar": 0.1, "als": 0.5, "rgbd": 0.05}
BAND = 2.0


# ------------------------------------------------------------------ loading


def _prepared(path: Path, preset: str | None) -> tuple[Any, Any]:
    from cloud2grid.pipelines.convert import Converter, load_cloud

    conv = Converter.from_options("height", source={"preset": preset} if preset else None)
    _raw, cloud, prep = load_cloud(path, conv, strict=False)
    return cloud, prep


def _read(path: Path) -> Any:
    from cloud2grid.io.readers import read_cloud

    return read_cloud(path)


# ------------------------------------------------------------------ scoring


def gt_surface(xyz: npt.NDArray[np.float64], ground: npt.NDArray[np.bool_]) -> npt.NDArray[np.float64]:
    """Labelled ground surface under every point: linear interpolation of the ground points
    (nearest ground point outside their convex hull)."""
    from scipy.interpolate import griddata

    lin = griddata(xyz[ground, :2], xyz[ground, 2], xyz[:, :2], method="linear")
    near = griddata(xyz[ground, :2], xyz[ground, 2], xyz[:, :2], method="nearest")
    out: npt.NDArray[np.float64] = np.where(np.isnan(lin), near, lin)
    return out


def truth_grid(
    idx: npt.NDArray[np.int64], classes: npt.NDArray[np.int8], above: npt.NDArray[np.float64] | None, n: int
) -> npt.NDArray[np.int8]:
    """Occupied = a non-ground point with ``above`` ≤ BAND (all when None); free = ground only."""
    ok = idx >= 0
    ng = ok & (classes == 0)
    if above is not None:
        ng &= above <= BAND
    g = ok & (classes == 1)
    gt = np.full(n, -1, dtype=np.int8)
    gt[np.bincount(idx[g], minlength=n) > 0] = 0
    gt[np.bincount(idx[ng], minlength=n) > 0] = 100
    return gt


def grid_of(
    idx: npt.NDArray[np.int64], occupied: npt.NDArray[np.bool_], seen: npt.NDArray[np.bool_], n: int
) -> npt.NDArray[np.int8]:
    pred = np.full(n, -1, dtype=np.int8)
    pred[np.bincount(idx[seen & (idx >= 0)], minlength=n) > 0] = 0
    pred[np.bincount(idx[occupied & (idx >= 0)], minlength=n) > 0] = 100
    return pred


def scores(pred: npt.NDArray[np.int8], gt: npt.NDArray[np.int8]) -> dict[str, float]:
    s = score_grid(pred, gt)
    occ, free = s["occupied"], s["free"]
    return {
        "occ_f1": occ["f1"], "occ_p": occ["precision"], "occ_r": occ["recall"],  # type: ignore[index]
        "free_f1": free["f1"], "false_free": s["false_free_rate"], "coverage": s["coverage"],  # type: ignore[index]
    }  # fmt: skip


def terrain_labels(
    xyz: npt.NDArray[np.float32], keep: npt.NDArray[np.bool_], ter: Terrain, obstacle: float, top: float
) -> tuple[npt.NDArray[np.uint8], npt.NDArray[np.float32]]:
    return classify_points(
        xyz,
        keep & ~ter.outliers,
        ter.height,
        ter.evidence,
        ter.lattice,
        ter.shape,
        obstacle,
        0.5,
        top,
        True,
        ter.gradient,
    )


def median_ms(fn: Any, runs: int) -> float:
    fn()
    t = []
    for _ in range(runs):
        t0 = time.perf_counter()
        fn()
        t.append((time.perf_counter() - t0) * 1e3)
    return float(np.median(t))


def patchwork(xyz: npt.NDArray[np.float64], sensor_height: float) -> tuple[Any, npt.NDArray[np.bool_]] | None:
    try:
        import pypatchworkpp as pw
    except ImportError:
        return None
    p = pw.Parameters()
    p.sensor_height = sensor_height
    p.verbose = False
    seg = pw.patchworkpp(p)
    pts = np.hstack([xyz, np.zeros((len(xyz), 1))])

    def run() -> None:
        seg.estimateGround(pts)

    run()
    ground = np.zeros(len(xyz), dtype=np.bool_)
    ground[np.asarray(seg.getGroundIndices(), dtype=np.int64)] = True
    return run, ground


# ------------------------------------------------------------------ pictures


def picture(
    path: Path, ter: Terrain, xyz: npt.NDArray[np.float32], labels: npt.NDArray[np.uint8], res: float
) -> None:
    """Left: terrain height (evidence cells bright); right: points by label (ground grey,
    obstacle red, overhang blue, negative magenta, ignored light)."""
    import cv2

    t = ter.height
    fin = np.isfinite(t)
    if not fin.any():
        return
    lo, hi = np.percentile(t[fin], [2, 98])
    v = np.clip((t - lo) / max(hi - lo, 1e-6) * 255, 0, 255)
    img = cv2.applyColorMap(np.nan_to_num(v).astype(np.uint8), cv2.COLORMAP_JET)
    img[~fin] = 0
    img[fin & ~ter.evidence] = (img[fin & ~ter.evidence] * 0.55).astype(np.uint8)
    scale = max(1, round(ter.cell_size / res))
    img = cv2.resize(img, (t.shape[1] * scale, t.shape[0] * scale), interpolation=cv2.INTER_NEAREST)
    lab = np.full(img.shape, 255, dtype=np.uint8)
    fin = np.isfinite(xyz).all(axis=1)
    px = np.zeros(len(xyz), dtype=np.int64)
    py = np.zeros(len(xyz), dtype=np.int64)
    px[fin] = ((xyz[fin, 0] - ter.lattice[0]) / (ter.cell_size / scale)).astype(np.int64)
    py[fin] = ((xyz[fin, 1] - ter.lattice[1]) / (ter.cell_size / scale)).astype(np.int64)
    ok = fin & (px >= 0) & (py >= 0) & (px < lab.shape[1]) & (py < lab.shape[0])
    colours = {1: (160, 160, 160), 2: (0, 0, 230), 3: (220, 220, 220), 5: (230, 120, 0), 6: (200, 0, 200)}
    for code in (3, 1, 5, 6, 2):
        m = ok & (labels == code)
        lab[py[m], px[m]] = colours[code]
    out = np.concatenate([img[::-1], lab[::-1]], axis=1)
    if out.shape[1] > 2400:
        f = 2400 / out.shape[1]
        out = cv2.resize(out, (2400, int(out.shape[0] * f)), interpolation=cv2.INTER_AREA)
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), out)


# ------------------------------------------------------------------ datasets


def eval_labelled(
    name: str,
    xyz: npt.NDArray[np.float32],
    classes: npt.NDArray[np.int8],
    keep: npt.NDArray[np.bool_],
    params: TerrainParams,
    kind: str,
    res: float,
    sensor: npt.NDArray[np.float64] | None,
    sensor_ground: float | None,
    ego: float,
    runs: int,
    out: Path,
    pw_height: float,
    reference_ground: npt.NDArray[np.float64] | None = None,
) -> list[dict[str, Any]]:
    rows: list[dict[str, Any]] = []

    def est() -> Terrain:
        return estimate_terrain(
            xyz, params, keep=keep, sensor=sensor, sensor_ground=sensor_ground, ego_radius=ego
        )

    ter = est()
    t_ms = median_ms(est, runs)
    top = BAND if kind != "als" else 1e9
    labels, _ = terrain_labels(xyz, keep, ter, OBSTACLE[kind], top)
    xyz64 = xyz.astype(np.float64)
    use = keep & (classes >= 0)
    gsurf = gt_surface(xyz64, use & (classes == 1))
    spec = GridSpec.fit(xyz, res, mask=keep)
    idx = cell_indices(xyz, *spec.raster())
    idx[~keep | (classes < 0)] = -1
    n = spec.n_cells
    truths = {"terrain band": truth_grid(idx, classes, xyz64[:, 2] - gsurf, n)}
    if kind == "als":
        truths["no band"] = truth_grid(idx, classes, None, n)
    else:
        truths["flat band"] = truth_grid(idx, classes, xyz64[:, 2], n)
    occupied = (labels == 2) | (labels == 6)
    seen = occupied | (labels == 1)
    pred = grid_of(idx, occupied, seen, n)
    rmse_pts = reference_ground if reference_ground is not None else xyz64[use & (classes == 1)]
    err = ter.at(rmse_pts[:, :2]).astype(np.float64) - rmse_pts[:, 2]
    rmse = float(np.sqrt(np.nanmean(err**2)))
    for gt_name, gt in truths.items():
        rows.append({"dataset": name, "truth": gt_name, "method": "terrain (height rule)", **scores(pred, gt),
                     "terrain_rmse": rmse, "ms": t_ms, "points": int(keep.sum())})  # fmt: skip
    # Patchwork++ on the same points: its ground free, the rest occupied within the band above
    # the plane (flat) — the projection bench/accuracy.py uses
    pwx = xyz64[keep]
    if sensor is not None:
        pwx = pwx - sensor
    else:
        lo, hi = pwx.min(axis=0), pwx.max(axis=0)
        pwx = pwx - [(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, np.percentile(pwx[:, 2], 2) + pw_height]
    res_pw = patchwork(pwx, pw_height)
    if res_pw is not None:
        run, g_pw = res_pw
        pw_ms = median_ms(run, runs)
        ground = np.zeros(len(xyz), dtype=np.bool_)
        ground[np.flatnonzero(keep)[g_pw]] = True
        band_ok = np.ones(len(xyz), dtype=np.bool_) if kind == "als" else xyz64[:, 2] <= BAND
        occ_pw = keep & ~ground & band_ok
        pred_pw = grid_of(idx, occ_pw, keep & (ground | band_ok), n)
        g_xyz = xyz64[ground]
        from scipy.interpolate import griddata

        pw_err = griddata(g_xyz[:, :2], g_xyz[:, 2], rmse_pts[:, :2], method="linear") - rmse_pts[:, 2]
        for gt_name, gt in truths.items():
            rows.append({"dataset": name, "truth": gt_name, "method": "Patchwork++ (ground → free)",
                         **scores(pred_pw, gt), "terrain_rmse": float(np.sqrt(np.nanmean(pw_err**2))),
                         "ms": pw_ms, "points": int(keep.sum())})  # fmt: skip
    picture(out / f"{name.split()[0]}.png", ter, xyz, labels, res)
    return rows


def kitti(runs: int, out: Path) -> list[dict[str, Any]]:
    d = DATA / "lidar_labeled"
    cloud, _ = _prepared(d / "o3dml_semkitti_seq01_000000_points.npy", "velodyne_hdl64")
    lab = np.load(d / "o3dml_semkitti_seq01_000000_labels.npy").reshape(-1)
    classes = point_classes(lab, "semantickitti-learning")
    so = cloud.sensor_origin
    r = np.linalg.norm(cloud.xyz - so.astype(np.float32), axis=1)
    keep = np.isfinite(r) & (r >= 2.0)
    return eval_labelled("SemanticKITTI-01-000000", cloud.xyz, classes, keep, LIDAR, "lidar", 0.2, so, 0.0,
                         2.0, runs, out, 1.73)  # fmt: skip


def isprs(runs: int, out: Path) -> list[dict[str, Any]]:
    rows = []
    for s in ("samp11", "samp51"):
        c = _read(DATA / "als" / f"isprs_{s}-utm.pcd")
        g = _read(DATA / "als" / f"isprs_{s}-utm-ground.pcd")
        mask = np.load(DATA / "als" / f"isprs_{s}-utm.ground_mask.npy").reshape(-1)
        xyz = c.xyz.astype(np.float64)
        o = np.floor(xyz.min(axis=0))
        classes = point_classes(mask, "mask")
        keep = np.ones(len(xyz), dtype=np.bool_)
        ref = g.xyz.astype(np.float64) - o
        rows += eval_labelled(f"ISPRS-{s}", (xyz - o).astype(np.float32), classes, keep, ALS, "als", 1.0,
                              None, None, 0.0, runs, out, 1.73, ref)  # fmt: skip
    return rows


def las(runs: int, out: Path) -> list[dict[str, Any]]:
    rows = []
    for fname, unit in (("laspy_autzen_trim.laz", FT), ("laspy_nebraska_wkt_geotiff.las", US_FT)):
        c = _read(DATA / "als" / fname)
        xyz = c.xyz.astype(np.float64) * unit
        xyz -= np.floor(xyz.min(axis=0))
        cls = c.fields["classification"]
        classes = classes_of(PointCloud(xyz.astype(np.float32)), cls, "asprs")
        keep = ~np.isin(cls, [7, 18])  # every return but noise: unclassified ones are scored by height
        rows += eval_labelled(f"{fname.split('_')[1]}-LAS(m)", xyz.astype(np.float32), classes, keep, ALS, "als",
                              1.0, None, None, 0.0, runs, out, 1.73)  # fmt: skip
    return rows


SCANS = {
    "nebula_velodyne_vls128_1585897255376374245.pcd": "velodyne_vls128",
    "fastgicp_251370668.pcd": "velodyne_hdl32",
    "nebula_velodyne_vlp16_1673400472138016708.pcd": "velodyne_vlp16",
    "nebula_hesai_xt32_1673400678101968885.pcd": "hesai_xt32",
    "patchwork_128beam_000002.pcd": "ouster_os1",
    "pcldata_room_scan1.pcd": "velodyne_vlp16",
}


def scans(runs: int, out: Path) -> list[dict[str, Any]]:
    rows = []
    for fname, preset in SCANS.items():
        path = DATA / "lidar" / fname
        cloud, prep = _prepared(path, preset)
        xyz = cloud.xyz
        so = cloud.sensor_origin if cloud.sensor_origin is not None else np.zeros(3)
        r = np.linalg.norm(xyz - so.astype(np.float32), axis=1)
        nonzero = np.any(xyz != 0, axis=1)
        ego = 0.5 if "room" not in fname else 0.6
        keep = np.isfinite(r) & (r >= ego) & nonzero
        ground = 0.0 if prep.aligned else None

        def est(keep: npt.NDArray[np.bool_] = keep, so: Any = so, ground: Any = ground, ego: float = ego,
                xyz: Any = xyz) -> Terrain:  # fmt: skip
            return estimate_terrain(xyz, LIDAR, keep=keep, sensor=so, sensor_ground=ground, ego_radius=ego)

        ter = est()
        ms = median_ms(est, runs)
        labels, _ = terrain_labels(xyz, keep, ter, OBSTACLE["lidar"], BAND)
        spec = GridSpec.fit(xyz, 0.2, mask=keep)
        idx = cell_indices(xyz, *spec.raster())
        n = spec.n_cells
        with_pts = np.bincount(idx[keep & (idx >= 0)], minlength=n) > 0
        decided = np.bincount(idx[np.isin(labels, (1, 2, 6)) & (idx >= 0)], minlength=n) > 0
        row = {"dataset": fname.split(".")[0], "truth": "-", "method": "terrain", "coverage": float(decided[with_pts].mean()),
               "floor": prep.ground.describe() if prep.ground else "", "ms": ms, "points": int(keep.sum())}  # fmt: skip
        pwx = xyz[keep].astype(np.float64) - so
        h_s = float(-np.percentile(pwx[:, 2], 1)) if ground is None else float(so[2])
        res_pw = patchwork(pwx, max(h_s, 0.3))
        if res_pw is not None:
            row["patchwork_ms"] = median_ms(res_pw[0], runs)
        rows.append(row)
        picture(out / f"{fname.split('.')[0]}.png", ter, xyz, labels, 0.2)
    return rows


RGBD_FILES = {
    "pcl_office1.pcd": "kinect",
    "pcldata_pairwise_capture0001.pcd": "kinect",
    "open3d_TUM_depth.png": "tum_fr3",
    "pcl_grabber_frame_20121214T142255.814212_depth.tiff": "kinect",
}


def rgbd(runs: int, out: Path) -> list[dict[str, Any]]:
    rows = []
    for fname, preset in RGBD_FILES.items():
        cloud, prep = _prepared(DATA / "rgbd" / fname, preset)
        xyz = cloud.xyz
        so = cloud.sensor_origin if cloud.sensor_origin is not None else np.zeros(3)
        keep = np.isfinite(xyz).all(axis=1)
        ground = 0.0 if prep.aligned else None

        def est(
            keep: npt.NDArray[np.bool_] = keep, so: Any = so, ground: Any = ground, xyz: Any = xyz
        ) -> Terrain:
            return estimate_terrain(xyz, RGBD, keep=keep, sensor=so, sensor_ground=ground)

        ter = est()
        ms = median_ms(est, runs)
        labels, _ = terrain_labels(xyz, keep, ter, OBSTACLE["rgbd"], BAND)
        fin = np.isfinite(ter.height) & ter.evidence
        dev = float(np.percentile(np.abs(ter.height[fin]), 95)) if prep.aligned and fin.any() else math.nan
        rows.append({"dataset": fname.split(".")[0], "truth": "-", "method": "terrain", "ms": ms,
                     "points": int(keep.sum()), "floor": prep.ground.describe() if prep.ground else "",
                     "evidence_p95_abs_z": dev})  # fmt: skip
        picture(out / f"{fname.split('.')[0]}.png", ter, xyz, labels, 0.05)
    return rows


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("out/terrain_eval"))
    ap.add_argument("--runs", type=int, default=20)
    ap.add_argument("--only", default="kitti,isprs,las,scans,rgbd")
    args = ap.parse_args()
    rows: list[dict[str, Any]] = []
    for part in args.only.split(","):
        rows += globals()[part](args.runs, args.out)
    for r in rows:
        items = []
        for k, v in r.items():
            items.append(f"{k} {v:.3f}" if isinstance(v, float) else f"{k} {v}")
        print(" | ".join(items))
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "terrain_eval.json").write_text(json.dumps(rows, indent=1, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
