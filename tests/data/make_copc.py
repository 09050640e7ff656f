"""Makes tests/data/yard.copc.laz, the COPC test file (run once; needs ``pip install copclib``).

A 12 x 8 m synthetic yard (ground, a box, a wall; 9,000 points, seed 7) in a projected CRS
far from the origin (x 500 000 m, y 4 000 000 m: the reader's local origin applies), written
as a two-level COPC octree: every 8th point in the root node, the rest in the depth-1 node of
its octant. cloud2grid reads it back by spatial queries (laspy's CopcReader).
"""

from __future__ import annotations

from pathlib import Path

import copclib as copc
import numpy as np

OUT = Path(__file__).with_name("yard.copc.laz")


def points() -> np.ndarray:
    rng = np.random.default_rng(7)
    n = 6000
    ground = np.column_stack([rng.uniform(0, 12, n), rng.uniform(0, 8, n), rng.normal(0, 0.02, n)])
    box = np.column_stack([rng.uniform(3, 4, 1500), rng.uniform(2, 3.5, 1500), rng.uniform(0, 0.8, 1500)])
    wall = np.column_stack([np.full(1500, 9.02), rng.uniform(0, 8, 1500), rng.uniform(0, 2.5, 1500)])
    pts = np.round(np.concatenate([ground, box, wall]), 3)
    pts[:, 0] += 500_000.0
    pts[:, 1] += 4_000_000.0
    return pts


def main() -> None:
    pts = points()
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    cfg = copc.CopcConfigWriter(
        point_format_id=6, scale=(0.001, 0.001, 0.001), offset=(500_000.0, 4_000_000.0, 0.0)
    )
    cfg.las_header.min = copc.Vector3(*lo)
    cfg.las_header.max = copc.Vector3(*hi)
    cfg.copc_info.spacing = 1.0
    span = float(max(hi - lo))
    centre = lo + span / 2  # the octree cube: [lo, lo + span] on every axis
    cfg.copc_info.center_x, cfg.copc_info.center_y, cfg.copc_info.center_z = (float(v) for v in centre)
    cfg.copc_info.halfsize = span / 2
    writer = copc.FileWriter(str(OUT), cfg)
    header = writer.copc_config.las_header
    octant = np.minimum(np.floor((pts - lo) / (span / 2)), 1).astype(int)
    root = np.arange(len(pts)) % 8 == 0
    groups = {(0, 0, 0, 0): np.flatnonzero(root)}
    for key in {tuple(o) for o in octant[~root]}:
        groups[(1, *key)] = np.flatnonzero(~root & (octant == key).all(axis=1))
    for (d, x, y, z), idx in sorted(groups.items()):
        batch = copc.Points(header)
        for k in idx:
            p = batch.CreatePoint()
            p.x, p.y, p.z = (float(v) for v in pts[k])
            p.intensity = int(k % 1000)
            p.classification = 2 if pts[k, 2] < 0.1 else 1
            batch.AddPoint(p)
        writer.AddNode(copc.VoxelKey(d, x, y, z), batch)
    writer.Close()
    print(f"wrote {OUT} ({len(pts)} points, {len(groups)} nodes)")


if __name__ == "__main__":
    main()
