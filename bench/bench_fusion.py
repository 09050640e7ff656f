"""Fusion speed and quality: killian end to end, a 100-frame 120k-point LiDAR sequence, OctoMap
(pyoctomap ``insertPointCloud``) side by side in the same run, the ray kernel, memory per cell.

    .venv/bin/python bench/bench_fusion.py [--runs 3] [--markdown bench/results/bench_fusion.md]

Every figure is measured after a JIT warm-up, single thread. The machine is shared: wall times
are reported next to this process's CPU time (``time.process_time``), and peers are compared
by ratios of the same run. The killian bag needs ../shared/data (skipped when absent); the
LiDAR sequence is synthetic (``cloud2grid.synthetic.street_world`` + ``lidar_frame``, 64 rings
× 1875 azimuths, 80 m): generating it is not timed.
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

import _timing  # noqa: F401  (one thread everywhere, before numpy / numba load)
from cloud2grid.fusion import Fuser
from cloud2grid.kernels.fusion import integrate_frame
from cloud2grid.synthetic import Block, lidar_frame, street_world, yaw_pose

SHARED = Path(__file__).resolve().parents[2] / "shared" / "data"
KILLIAN = SHARED / "bags" / "killian_laser_tf.bag"


def _timed(fn: Any, runs: int) -> tuple[float, float, Any]:
    """(median wall s, median CPU s, last result) over ``runs`` runs after one warm-up run."""
    fn()
    walls, cpus = [], []
    out = None
    for _ in range(runs):
        w0, c0 = time.perf_counter(), time.process_time()
        out = fn()
        walls.append(time.perf_counter() - w0)
        cpus.append(time.process_time() - c0)
    return statistics.median(walls), statistics.median(cpus), out


def bench_killian(runs: int) -> list[str]:
    if not KILLIAN.is_file():
        return ["killian: ../shared/data not present, skipped"]
    from cloud2grid.pipelines.fuse import fuse_bag

    out = Path(tempfile.mkdtemp())

    def run(holdout: int = 0) -> Any:
        return fuse_bag(
            KILLIAN, out, "/scan", fixed_frame="odom", fusion={"resolution": 0.05}, holdout=holdout
        )

    wall, cpu, res = _timed(run, runs)
    q = run(10).quality
    g = res.grid
    lines = [
        "| killian_laser_tf.bag, 1937 LaserScans, 0.05 m, end to end (read bag + /tf, fuse, write map.yaml/pgm/png) "
        f"| {wall:.2f} s wall, {cpu:.2f} s CPU | {res.frames / wall:.0f} frames/s | target <= 5 s |",
        f"| killian map | {g.spec.width} x {g.spec.height} cells, {g.counts()['occupied']} occupied, "
        f"{g.counts()['free']} free | state {g.stats['state_bytes'] / 1e6:.0f} MB | |",
    ]
    if q is not None:
        lines.append(
            f"| killian, every 10th scan held out | {100 * q.endpoint_agreement:.2f} % of {q.endpoints} returns within "
            f"one cell of an occupied cell | {100 * q.ray_conflict:.2f} % of {q.crossed} crossed cells occupied "
            "| targets >= 90 %, <= 2 % |"
        )
    return lines


def lidar_sequence(frames: int) -> tuple[list[Any], list[np.ndarray]]:
    world = street_world(length=frames * 1.0 + 40.0)
    world.movers.append(
        Block(12.013, -3.583, 16.413, -1.783, 0.0, 1.6, tuple((1.5 * k, 0.0) for k in range(frames)))
    )
    seq = [lidar_frame(world, k, yaw_pose(5 + 1.0 * k, 0.0, 1.73, 0.0)) for k in range(frames)]
    return seq, [f.pose for f in seq]


def bench_lidar(runs: int, frames: int, octomap_frames: int) -> list[str]:
    t0 = time.perf_counter()
    seq, _ = lidar_sequence(frames)
    n_pts = np.mean([len(f.cloud) for f in seq])
    gen = time.perf_counter() - t0

    def fuse(n: int = frames) -> Fuser:
        f = Fuser(
            {"resolution": 0.1, "max_range": 80.0, "clear_band": (0.1, 2.0)}, "height", {"ground_z": 0.0}
        )
        for fr in seq[:n]:
            f.insert(fr.cloud, fr.pose, no_return=fr.no_return, range_max=fr.range_max)
        return f

    wall, cpu, _f = _timed(fuse, runs)
    method_ms = []
    f2 = Fuser({"resolution": 0.1, "max_range": 80.0, "clear_band": (0.1, 2.0)}, "height", {"ground_z": 0.0})
    for fr in seq:
        method_ms.append(
            f2.insert(fr.cloud, fr.pose, no_return=fr.no_return, range_max=fr.range_max).method_ms
        )
    lines = [
        f"| {frames}-frame LiDAR sequence ({n_pts / 1e3:.0f}k returns/frame, synthetic, generated in {gen:.0f} s), "
        f"0.1 m, height method per frame | {frames / wall:.1f} frames/s wall, {frames / cpu:.1f} frames/s CPU "
        f"| method {statistics.median(method_ms):.1f} ms/frame | target >= 20 frames/s |",
    ]
    # OctoMap side by side: same frames, same resolution and max range, insertPointCloud (world-frame points)
    try:
        import pyoctomap
    except ImportError:
        return [
            *lines,
            "| OctoMap (pyoctomap) | not installed (pip install pyoctomap, the bench extra) | | |",
        ]
    sub = seq[:octomap_frames]
    world_pts = [(fr.cloud.xyz.astype(np.float64) @ fr.pose[:3, :3].T + fr.pose[:3, 3]) for fr in sub]
    origins = [fr.pose[:3, 3].astype(np.float64) for fr in sub]
    total = sum(len(p) for p in world_pts)

    def octo() -> None:
        tree = pyoctomap.OcTree(0.1)
        for pts, o in zip(world_pts, origins, strict=True):
            tree.insertPointCloud(pts, o, 80.0)

    def ours() -> None:
        f = Fuser(
            {"resolution": 0.1, "max_range": 80.0, "clear_band": (0.1, 2.0)}, "height", {"ground_z": 0.0}
        )
        for fr in sub:
            f.insert(fr.cloud, fr.pose, no_return=fr.no_return, range_max=fr.range_max)

    ow, oc, _ = _timed(octo, 1)
    cw, cc, _ = _timed(ours, runs)
    lines += [
        f"| OctoMap insertPointCloud, same {octomap_frames} frames, 0.1 m, max range 80 m | {total / ow / 1e3:.1f}k points/s "
        f"wall ({total / oc / 1e3:.1f}k CPU) | | |",
        f"| cloud2grid Fuser, same frames (method + 2D ray casting) | {total / cw / 1e3:.0f}k points/s wall "
        f"({total / cc / 1e3:.0f}k CPU) | {ow / cw:.0f}x OctoMap (wall), {oc / cc:.0f}x (CPU) | target >= 20x |",
    ]
    return lines


def bench_kernel(runs: int) -> list[str]:
    rng = np.random.default_rng(0)
    w = h = 2000
    n = w * h
    state = (np.zeros(n, np.float32), np.zeros(n, np.uint16), np.zeros(n, np.uint16), np.zeros(n, np.uint16))
    void = np.zeros(0, np.uint16)
    o = (w / 2 + 0.3, h / 2 + 0.3)
    m = 200_000
    a = rng.uniform(0, 2 * math.pi, m)
    r = rng.uniform(5, 200, m)  # 0.5 - 20 m at 0.1 m
    ends = np.stack([o[0] + r * np.cos(a), o[1] + r * np.sin(a)], axis=1)
    through = np.zeros(m, bool)
    none = np.empty(0, np.int64)
    lo = (0.85, -0.41, -1.99, 3.48)
    stamp = [0]

    lines = []
    for k, what in (
        (0, "every ray in full"),
        (2, "rays stop on cleared cells (ray_stop 2, the default at this density)"),
    ):

        def run(k: int = k) -> tuple[int, int, int]:
            stamp[0] = stamp[0] % 1000 + 1
            return integrate_frame(*state, void, w, stamp[0], o, ends, through, none, none, lo, early_stop=k)

        wall, cpu, res = _timed(run, runs)
        lines.append(
            f"| ray kernel, {m // 1000}k rays of 5-200 cells (mean {r.mean():.0f}) from one origin, {what} "
            f"| {m / wall / 1e6:.2f} M rays/s wall ({m / cpu / 1e6:.2f} M CPU) | {res[0] / cpu / 1e6:.0f} M cells/s CPU "
            "| target >= 1 M rays/s |"
        )
    return lines


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--frames", type=int, default=100)
    ap.add_argument("--octomap-frames", type=int, default=2)
    ap.add_argument("--markdown", type=Path)
    args = ap.parse_args(argv)
    lines = [
        "**Fusion** (single thread, after JIT; medians of the runs)",
        "",
        "| what | figure | | target |",
        "|---|---|---|---|",
    ]
    lines += bench_kernel(args.runs)
    lines += bench_killian(args.runs)
    lines += bench_lidar(args.runs, args.frames, args.octomap_frames)
    text = "\n".join(lines) + "\n"
    sys.stdout.write(text)
    if args.markdown:
        args.markdown.write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
