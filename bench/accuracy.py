"""Cell-level accuracy of height, slope and fogg — and Patchwork++ + height projection — on
labelled scans from ../shared/data (read from there, never committed: KITTI is CC BY-NC-SA).

    python bench/accuracy.py [--markdown out.md] [--json out.json]

Every row is ``cloud2grid evaluate`` (cloud2grid.pipelines.evaluate.evaluate_file) with the
parameters printed beside it; Patchwork++'s ground points are projected with the same
ground-truth rule the evaluation uses (cells with non-ground points within the clearance band
occupied, ground-only cells free) on the height method's grid.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from cloud2grid.core.extras import MissingDependencyError, require
from cloud2grid.core.labels import PointLabel
from cloud2grid.pipelines.config import resolve_config
from cloud2grid.pipelines.convert import Converter, load_cloud
from cloud2grid.pipelines.evaluate import evaluate_file, load_labels
from cloud2grid.pipelines.scoring import ground_truth_grid, point_classes, score_grid, score_points

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"

KITTI = {
    "name": "SemanticKITTI seq 01 #0 (HDL-64, highway)",
    "input": DATA / "lidar_labeled" / "o3dml_semkitti_seq01_000000_points.npy",
    "labels": DATA / "lidar_labeled" / "o3dml_semkitti_seq01_000000_labels.npy",
    "label_map": "semantickitti-learning",
    "source": {"preset": "velodyne_hdl64"},  # z up, floor found and moved to z = 0
    "methods": {
        "height": {"resolution": 0.2, "max_range": 40.0},
        "slope": {
            "resolution": 0.2,
            "max_range": 40.0,
            "search_radius": 0.5,
            "deviation": 25.0,
            "max_obstacle_height": 2.0,
            "ground_tolerance": 0.1,
        },
        "fogg": {
            "resolution": 0.2,
            "max_range": 40.0,
            "range_mode": "euclidean",
            "depth_max": 40.0,
            "ground_tolerance": 0.2,
            "leaf_x": 0.1,
            "leaf_y": 0.1,
            "leaf_z": 0.1,
            "cluster_tolerance": 0.3,
            "min_cluster_size": 5,
            "max_cluster_size": 20000,
            "raycast": True,
        },
    },
    "patchwork_height": 1.73,
}
FT = 0.3048  # Autzen is in international feet; the LAS reader converts to metres
AUTZEN = {
    "name": "Autzen LAZ (ALS, ASPRS classes; file in international feet, read in metres)",
    "input": DATA / "als" / "laspy_autzen_trim.laz",
    "labels": None,  # the file's own classification
    "label_map": "asprs",
    "source": {},
    "patchwork_height": 1.73,
    "virtual_sensor": True,
    "methods": {  # the lengths that were tuned in feet (3 ft cells …), in metres
        "height": {
            "resolution": 3.0 * FT,
            "ground_z": 0.0,
            "min_obstacle_height": 6.0 * FT,
            "max_obstacle_height": 500.0 * FT,
        },
        "slope": {
            "resolution": 3.0 * FT,
            "search_radius": 10.0 * FT,
            "deviation": 35.0,
            "voxel_fraction": 0.0,
        },
        "fogg": {
            "resolution": 3.0 * FT,
            "range_mode": "euclidean",
            "depth_max": 100000.0,
            "raycast": False,
            "ground_test": "normals",
            "normal_radius": 10.0 * FT,
            "ground_max_slope": 35.0,
            "ground_max_height": 2000.0 * FT,
            "max_obstacle_height": 2000.0 * FT,
            "leaf_x": 3.0 * FT,
            "leaf_y": 3.0 * FT,
            "leaf_z": 1.5 * FT,
            "cluster_tolerance": 6.0 * FT,
            "min_cluster_size": 3,
            "max_cluster_size": 100000,
        },
    },
}
ISPRS = [
    {
        "name": f"ISPRS {s} (ALS, {theme})",
        "input": DATA / "als" / f"isprs_{s}-utm.pcd",
        "labels": DATA / "als" / f"isprs_{s}-utm.ground_mask.npy",
        "label_map": "mask",
        "source": {},
        "patchwork_height": 1.73,
        "virtual_sensor": True,
        "methods": {
            "height": {
                "resolution": 1.0,
                "ground_z": gz,
                "min_obstacle_height": 2.0,
                "max_obstacle_height": 200.0,
            },
            "slope": {"resolution": 1.0, "search_radius": 3.0, "deviation": 35.0, "voxel_fraction": 0.0},
            "fogg": {
                "resolution": 1.0,
                "range_mode": "euclidean",
                "depth_max": 100000.0,
                "raycast": False,
                "ground_test": "normals",
                "normal_radius": 3.0,
                "ground_max_slope": 35.0,
                "ground_max_height": 500.0,
                "max_obstacle_height": 500.0,
                "leaf_x": 1.0,
                "leaf_y": 1.0,
                "leaf_z": 0.5,
                "cluster_tolerance": 2.0,
                "min_cluster_size": 3,
                "max_cluster_size": 100000,
            },
        },
    }
    for s, theme, gz in (
        ("samp11", "steep slope, vegetation, buildings", 0.0),
        ("samp51", "steep slope, vegetation", 0.0),
    )
]


def _row(dataset: dict[str, Any], method: str, res: dict[str, Any], params: dict[str, Any]) -> dict[str, Any]:
    c = res["cells"]
    gs = res.get("ground_segmentation") or {}
    return {
        "dataset": dataset["name"], "method": method, "params": params,
        "occ_f1": c["occupied"]["f1"], "occ_iou": c["occupied"]["iou"], "free_f1": c["free"]["f1"],
        "free_iou": c["free"]["iou"], "false_free": c["false_free_rate"], "coverage": c["coverage"],
        "ground_f1": gs.get("f1", float("nan")), "ground_p": gs.get("precision", float("nan")),
        "ground_r": gs.get("recall", float("nan")),
    }  # fmt: skip


def patchwork_row(ds: dict[str, Any]) -> dict[str, Any] | None:
    try:
        pw = require("pypatchworkpp", "bench", "the Patchwork++ comparison")
    except MissingDependencyError as exc:
        print(f"(skipped Patchwork++: {exc})", file=sys.stderr)
        return None
    cfg = resolve_config("height", None, ds["methods"]["height"], (), ds["source"])
    raw, cloud, _ = load_cloud(ds["input"], Converter(cfg))
    lab_path = None if ds["labels"] is None else Path(ds["labels"])
    classes = point_classes(load_labels(lab_path, raw, ds["label_map"]), ds["label_map"])
    params = pw.Parameters()
    params.sensor_height = ds["patchwork_height"]
    seg = pw.patchworkpp(params)
    # Patchwork++ works in the sensor frame: the raw scan; same point order as the aligned cloud
    xyz = (cloud if ds.get("virtual_sensor") else raw).xyz.astype(np.float64)
    if ds.get("virtual_sensor"):  # ALS has no sensor: put one 1.73 m above the lowest ground at the centre
        lo, hi = xyz.min(axis=0), xyz.max(axis=0)
        xyz = xyz - [
            (lo[0] + hi[0]) / 2,
            (lo[1] + hi[1]) / 2,
            np.percentile(xyz[:, 2], 2) + ds["patchwork_height"],
        ]
    seg.estimateGround(np.hstack([xyz, np.zeros((len(xyz), 1))]))
    labels = np.full(len(xyz), PointLabel.OBSTACLE, dtype=np.uint8)
    labels[np.asarray(seg.getGroundIndices(), dtype=np.int64)] = PointLabel.GROUND
    grid = cfg.method.run(cloud, cfg.params, None)  # only for its grid geometry
    band = None if ds.get("virtual_sensor") else cfg.params.max_obstacle_height  # type: ignore[attr-defined]
    pw_classes = np.where(labels == PointLabel.GROUND, 1, 0).astype(np.int8)
    pred = ground_truth_grid(cloud, pw_classes, grid.spec, ground_z=0.0, max_obstacle_height=band)
    gt = ground_truth_grid(cloud, classes, grid.spec, ground_z=0.0, max_obstacle_height=band)
    res = {"cells": score_grid(pred, gt), "ground_segmentation": score_points(labels, classes)}
    return _row(ds, "Patchwork++ + height projection", res, {"sensor_height": ds["patchwork_height"]})


def local_copy(ds: dict[str, Any], tmp: Path) -> dict[str, Any]:
    """The scan shifted to a local origin (float64 → float32 after the shift) as .npy + .npy labels,
    so no sensor pose is invented for a top-down ALS scan."""
    from cloud2grid.io.readers import read_cloud

    cloud = read_cloud(ds["input"])
    lo, _ = cloud.bounds()
    xyz = cloud.xyz.astype(np.float64) - np.floor(lo.astype(np.float64))
    name = Path(ds["input"]).stem
    np.save(tmp / f"{name}.npy", xyz.astype(np.float32))
    labels = load_labels(None if ds["labels"] is None else Path(ds["labels"]), cloud, ds["label_map"])
    np.save(tmp / f"{name}_labels.npy", np.asarray(labels).astype(np.int64))
    return {**ds, "input": tmp / f"{name}.npy", "labels": tmp / f"{name}_labels.npy", "source": {}}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--markdown", type=Path)
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    rows: list[dict[str, Any]] = []
    tmp = Path(tempfile.mkdtemp())
    for ds in [KITTI, AUTZEN, *ISPRS]:
        if not Path(ds["input"]).exists():
            print(f"(skipped {ds['name']}: {ds['input']} not found)", file=sys.stderr)
            continue
        if ds["label_map"] in ("mask", "asprs"):  # map coordinates: move to a local origin first (MANIFEST)
            ds = local_copy(ds, tmp)
        for method, params in ds["methods"].items():
            res = evaluate_file(ds["input"], ds["labels"], ds["label_map"], method=method, params=params,
                                source=ds["source"] or None)  # fmt: skip
            rows.append(_row(ds, method, res, params))
        if "patchwork_height" in ds:
            r = patchwork_row(ds)
            if r is not None:
                rows.append(r)
    head = "| scan | method | occupied F1 / IoU | free F1 / IoU | false-free rate | coverage | ground points P / R / F1 |"
    lines = [head, "|---|---|---:|---:|---:|---:|---:|"]
    for r in rows:
        lines.append(
            f"| {r['dataset']} | {r['method']} | {r['occ_f1']:.3f} / {r['occ_iou']:.3f} | {r['free_f1']:.3f} / "
            f"{r['free_iou']:.3f} | {r['false_free']:.3f} | {r['coverage']:.3f} | "
            f"{r['ground_p']:.3f} / {r['ground_r']:.3f} / {r['ground_f1']:.3f} |"
        )
    text = "\n".join(lines) + "\n"
    print(text)
    if args.markdown:
        args.markdown.write_text(text)
    if args.json:
        args.json.write_text(json.dumps(rows, indent=2, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
