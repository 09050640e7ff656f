"""The killian hold-out figures with *raw odometry* instead of the bag's SLAM-corrected poses.

The bag (../shared/data/bags/killian_laser_tf.bag) carries only the loop-closed poses. The log it
was made from, rtb-data's ``killian.g2o`` (MIT; PyPI ``rtb-data`` 2.0.0, ``rtbdata/data/killian.g2o.zip``),
also holds the sequential odometry edges (``EDGE_SE2 i i+1``, scan-matched odometry): chaining
them from the first vertex gives the raw-odometry trajectory (it drifts by up to ~300 m over
the 2 h). Each bag scan is matched to its vertex by time (the ROBOTLASER1 timestamps) and fused
at that pose (base_link → laser 0.3 m up, as in the bag), every 10th scan held out.

    pip install rtb-data   # 45 MB, bench only
    .venv/bin/python bench/killian_raw_odometry.py [--g2o PATH] [--resolution 0.05]
"""

from __future__ import annotations

import argparse
import io
import math
import sys
import zipfile
from pathlib import Path

import numpy as np

from cloud2grid.fusion import Fuser
from cloud2grid.pipelines.fuse import bag_frames, evaluate_holdout, fuse_frames

KILLIAN = Path(__file__).resolve().parents[2] / "shared" / "data" / "bags" / "killian_laser_tf.bag"


def _g2o_text(path: Path | None) -> str:
    if path is None:
        try:
            import rtbdata  # type: ignore[import-not-found]
        except ImportError:
            sys.exit("needs rtb-data (pip install rtb-data) or --g2o PATH to killian.g2o")
        path = Path(rtbdata.__file__).parent / "data" / "killian.g2o.zip"
    if path.suffix == ".zip":
        with zipfile.ZipFile(path) as z:
            name = next(n for n in z.namelist() if n.endswith("killian.g2o") and not n.startswith("__"))
            return io.TextIOWrapper(z.open(name), encoding="utf-8").read()
    return path.read_text(encoding="utf-8")


def raw_odometry(text: str) -> tuple[dict[int, int], dict[int, tuple[float, float, float]]]:
    """(vertex → stamp ns, vertex → raw-odometry pose x, y, theta) from a g2o log."""
    first: tuple[float, float, float] | None = None
    edges: dict[int, tuple[float, float, float]] = {}
    stamps: dict[int, int] = {}
    for line in text.splitlines():
        p = line.split()
        if not p:
            continue
        if p[0] == "VERTEX_SE2" and first is None:
            first = (float(p[2]), float(p[3]), float(p[4]))
        elif p[0] == "EDGE_SE2" and int(p[2]) == int(p[1]) + 1:
            edges[int(p[1])] = (float(p[3]), float(p[4]), float(p[5]))
        elif p[0] == "ROBOTLASER1":
            stamps[len(stamps)] = round(float(p[-3]) * 1e9)
    assert first is not None
    poses = {0: first}
    x, y, th = first
    for i in range(len(edges)):
        dx, dy, dth = edges[i]
        x, y, th = (
            x + math.cos(th) * dx - math.sin(th) * dy,
            y + math.sin(th) * dx + math.cos(th) * dy,
            th + dth,
        )
        poses[i + 1] = (x, y, th)
    return stamps, poses


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--g2o", type=Path)
    ap.add_argument("--resolution", type=float, default=0.05)
    args = ap.parse_args(argv)
    stamps, poses = raw_odometry(_g2o_text(args.g2o))
    by_stamp = {s: poses[v] for v, s in stamps.items() if v in poses}
    laser = np.eye(4)
    laser[2, 3] = 0.3
    for name, use_raw in (("SLAM-corrected poses (/tf)", False), ("raw odometry (chained EDGE_SE2)", True)):
        frames = []
        for f in bag_frames(KILLIAN, "/scan", fixed_frame="odom"):
            if use_raw:
                best = (
                    min(by_stamp, key=lambda s, t=f.stamp_ns: abs(s - t))
                    if f.stamp_ns not in by_stamp
                    else f.stamp_ns
                )
                x, y, th = by_stamp[best]
                base = np.eye(4)
                base[:2, :2] = [[math.cos(th), -math.sin(th)], [math.sin(th), math.cos(th)]]
                base[:2, 3] = (x, y)
                f = type(f)(f.index, f.stamp_ns, f.cloud, base @ laser, f.no_return, f.range_max)
            frames.append(f)
        fuser = Fuser({"resolution": args.resolution}, frame_id="odom")
        _, held = fuse_frames(frames, fuser, holdout=10)
        q = evaluate_holdout(fuser.grid(layers=False), held)
        print(f"killian, {name}, {args.resolution:g} m: {q.describe()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
