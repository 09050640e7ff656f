"""Cell-level accuracy of height, slope and fogg with the presets alone — beside the flat-plane
ground and Patchwork++ in the same run — on labelled scans from ../shared/data (read from there,
never committed: KITTI is CC BY-NC-SA).

    python bench/accuracy.py [--markdown out.md] [--json out.json] [--readme]

``--readme`` rewrites the README's accuracy table (between ``<!-- bench:accuracy -->`` markers).

Every row is ``cloud2grid evaluate`` (``pipelines.evaluate.evaluate_file``) with ``--preset`` and
the evaluation's cell size, nothing else: SemanticKITTI with ``velodyne_hdl64 -r 0.2``, the ISPRS
and LAS airborne scans with ``als`` (moved to a local origin first; LAS units come from the
file's CRS). "plane" rows are the height method against the floor plane (``ground_model
plane``) for comparison. The ground truth's clearance band is measured two ways: above the
labelled ground surface (``terrain band``: a tree 5 m above a hillside is not an obstacle
because the hill rises) and above the floor plane (``plane band``, what evaluate did before the
terrain model). Terrain RMSE: the map's ``terrain_height`` at the reference ground points (ISPRS
``*-ground.pcd``; the ground-labelled points elsewhere). Patchwork++ (sensor height 1.73 m; a
virtual sensor above the centre for ALS) is projected with the ground-truth rule itself: its
ground points free, the rest occupied within the band above the floor plane.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from _readme import publish
from cloud2grid.core.extras import MissingDependencyError, require
from cloud2grid.pipelines.convert import Converter, load_cloud
from cloud2grid.pipelines.evaluate import evaluate_file, load_labels
from cloud2grid.pipelines.scoring import classes_of, ground_truth_grid, labelled_ground, score_grid

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"

DATASETS: list[dict[str, Any]] = [
    {
        "name": "SemanticKITTI seq 01 #0 (HDL-64)",
        "input": DATA / "lidar_labeled" / "o3dml_semkitti_seq01_000000_points.npy",
        "labels": DATA / "lidar_labeled" / "o3dml_semkitti_seq01_000000_labels.npy",
        "label_map": "semantickitti-learning",
        "preset": "velodyne_hdl64",
        "resolution": 0.2,
    },
    *(
        {
            "name": f"ISPRS {s} (ALS)",
            "input": DATA / "als" / f"isprs_{s}-utm.pcd",
            "labels": DATA / "als" / f"isprs_{s}-utm.ground_mask.npy",
            "ground": DATA / "als" / f"isprs_{s}-utm-ground.pcd",
            "label_map": "mask",
            "preset": "als",
            "resolution": 1.0,
            "local": True,
        }
        for s in ("samp11", "samp51")
    ),
    {
        "name": "Autzen LAZ (ALS)",
        "input": DATA / "als" / "laspy_autzen_trim.laz",
        "labels": None,
        "label_map": "asprs",
        "preset": "als",
        "resolution": 1.0,
    },
]


def _local(path: Path, origin: np.ndarray | None, tmp: Path) -> tuple[Path, np.ndarray]:
    """The file's points moved to a local origin in float64, saved as .npy (MANIFEST: UTM first)."""
    from cloud2grid.io.readers import read_cloud

    xyz = read_cloud(path).xyz.astype(np.float64)
    o = np.floor(xyz.min(axis=0)) if origin is None else origin
    out = tmp / (path.stem + ".npy")
    np.save(out, (xyz - o).astype(np.float32))
    return out, o


def _row(name: str, method: str, truth: str, res: dict[str, Any]) -> dict[str, Any]:
    c = res["cells"]
    ter = res.get("terrain") or {}
    return {
        "dataset": name, "method": method, "truth": truth,
        "occ_f1": c["occupied"]["f1"], "free_f1": c["free"]["f1"], "false_free": c["false_free_rate"],
        "coverage": c["coverage"], "terrain_rmse": ter.get("rmse", float("nan")),
    }  # fmt: skip


def patchwork(ds: dict[str, Any], path: Path, labels: Path | None) -> list[dict[str, Any]]:
    try:
        pw = require("pypatchworkpp", "bench", "the Patchwork++ comparison")
    except MissingDependencyError as exc:
        print(f"(skipped Patchwork++: {exc})", file=sys.stderr)
        return []
    conv = Converter.from_options(
        "height", params={"resolution": ds["resolution"]}, source={"preset": ds["preset"]}
    )
    raw, cloud, _ = load_cloud(path, conv, strict=False)
    classes = classes_of(cloud, load_labels(labels, raw, ds["label_map"]), ds["label_map"])
    xyz = cloud.xyz.astype(np.float64)
    als = ds["preset"] == "als"
    fin = np.isfinite(xyz).all(axis=1)
    if als:
        lo, hi = xyz[fin].min(axis=0), xyz[fin].max(axis=0)
        xyz = xyz - [(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, np.percentile(xyz[fin, 2], 2) + 1.73]
    else:
        xyz = xyz - cloud.sensor_origin
    p = pw.Parameters()
    p.sensor_height = 1.73
    p.verbose = False
    seg = pw.patchworkpp(p)
    seg.estimateGround(np.hstack([np.where(fin[:, None], xyz, 0.0), np.zeros((len(xyz), 1))]))
    ground = np.zeros(len(xyz), dtype=np.bool_)
    ground[np.asarray(seg.getGroundIndices(), dtype=np.int64)] = True
    spec = conv.method.run(cloud, conv.params, None).spec  # the height method's grid
    band = None if als else 2.0
    pred = ground_truth_grid(cloud, ground.astype(np.int8), spec, max_obstacle_height=band)
    rows = []
    for truth, surface in (("terrain band", labelled_ground(cloud, classes)), ("plane band", None)):
        gt = ground_truth_grid(cloud, classes, spec, max_obstacle_height=band, ground_height=surface)
        rows.append(
            _row(
                ds["name"], "Patchwork++ (ground free, rest occupied)", truth, {"cells": score_grid(pred, gt)}
            )
        )
    return rows


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--markdown", type=Path)
    ap.add_argument("--json", type=Path)
    ap.add_argument("--readme", action="store_true", help="also rewrite the README's accuracy table")
    args = ap.parse_args()
    rows: list[dict[str, Any]] = []
    tmp = Path(tempfile.mkdtemp())
    for ds in DATASETS:
        path, labels, ground = Path(ds["input"]), ds["labels"], ds.get("ground")
        if not path.exists():
            print(f"(skipped {ds['name']}: {path} not found)", file=sys.stderr)
            continue
        if ds.get("local"):
            path, origin = _local(path, None, tmp)
            if ground is not None:
                ground, _ = _local(Path(ground), origin, tmp)
        source = {"preset": ds["preset"]}
        runs = [(m, {"resolution": ds["resolution"]}) for m in ("height", "slope", "fogg")]
        runs.append(("height (plane)", {"resolution": ds["resolution"], "ground_model": "plane"}))
        for label, params in runs:
            method = label.split()[0]
            for truth, ref in (("terrain band", "terrain"), ("plane band", "plane")):
                res = evaluate_file(path, labels, ds["label_map"], method=method, params=params, source=source,
                                    band_reference=ref, ground_truth_ground=ground)  # fmt: skip
                rows.append(_row(ds["name"], label, truth, res))
        rows += patchwork(ds, path, None if labels is None else Path(labels))
    head = "| scan | method | ground truth | occupied F1 | free F1 | false-free | coverage | terrain RMSE m |"
    lines = [head, "|---|---|---|---:|---:|---:|---:|---:|"]
    for r in rows:
        lines.append(
            f"| {r['dataset']} | {r['method']} | {r['truth']} | {r['occ_f1']:.3f} | {r['free_f1']:.3f} | "
            f"{r['false_free']:.3f} | {r['coverage']:.3f} | {r['terrain_rmse']:.3f} |"
        )
    text = "\n".join(lines) + "\n"
    publish(text, "accuracy", markdown=args.markdown, readme=args.readme)
    if args.json:
        args.json.write_text(json.dumps(rows, indent=2, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
