"""The known-answer rough-terrain scene, region by region, with the presets (issue 11 §5).

    python bench/terrain_scene.py [--seeds 0 1 2] [--readme]

Scores ``cloud2grid.synthetic.terrain`` exactly as tests/test_terrain_scene.py does (share of each
region's observed cells in the right state, judged on the returns the preset keeps) for the LiDAR
(``ouster_os1``) and the depth camera (``tum_fr3`` + its extrinsic), height / slope / fogg. With
several ``--seeds`` (independent noise draws of the same scene) each entry is the lowest share over
them. ``--readme`` rewrites the README's scene table (between ``<!-- bench:scene -->`` markers).
"""

from __future__ import annotations

import argparse
import sys

from _readme import publish
from cloud2grid.methods.base import range_mask
from cloud2grid.pipelines.convert import Converter
from cloud2grid.synthetic.terrain import REGIONS, scene_source, score_regions, terrain_scene

TARGET = 0.95
METHODS = ("height", "slope", "fogg")
STATES = {"hillside": "free", "rocks": "occupied", "crater": "occupied", "curb": "occupied", "sidewalk": "free",
          "box": "occupied", "ramp": "free", "overhang": "free"}  # fmt: skip
LABELS = {"curb": "curb line", "ramp": "ramp 30°", "overhang": "under the overhang"}


def scores(sensor: str, method: str, seed: int) -> dict[str, float]:
    """Region → share of right cells for one sensor, method and noise draw."""
    cloud, _ = terrain_scene(sensor, seed=seed)
    source, offset = scene_source(sensor)
    conv = Converter.from_options(method, source=source)
    res = conv.run(cloud)
    kept = res.cloud.xyz[range_mask(res.cloud, conv.params)]
    return {k: v[0] for k, v in score_regions(res.grid.data, res.grid.spec, kept, offset).items()}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0])
    ap.add_argument("--readme", action="store_true", help="also rewrite the README's scene table")
    args = ap.parse_args()
    low: dict[tuple[str, str, str], float] = {}
    for sensor in ("lidar", "camera"):
        for method in METHODS:
            for seed in args.seeds:
                for region, share in scores(sensor, method, seed).items():
                    key = (sensor, method, region)
                    low[key] = min(low.get(key, 1.0), share)
    seeds = ", ".join(str(s) for s in args.seeds)
    lines = [
        "| region | LiDAR (`ouster_os1`) height / slope / fogg | RGB-D (`tum_fr3`) height / slope / fogg |",
        "|---|---|---|",
    ]
    for r in REGIONS:
        cells = []
        for sensor in ("lidar", "camera"):
            vals = [low[(sensor, m, r.name)] for m in METHODS]
            cells.append(" / ".join(f"**{v:.3f}**" if v < TARGET else f"{v:.3f}" for v in vals))
        lines.append(f"| {LABELS.get(r.name, r.name)}, {STATES[r.name]} | {cells[0]} | {cells[1]} |")
    note = f"\n(noise draw{'s' if len(args.seeds) > 1 else ''} {seeds}{'; the lowest share of them' if len(args.seeds) > 1 else ''}; bold: below {TARGET:.0%})\n"
    text = "\n".join(lines) + "\n" + note
    publish(text, "scene", readme=args.readme)
    return 0


if __name__ == "__main__":
    sys.exit(main())
