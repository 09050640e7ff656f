"""The speed targets of issue 14 §5, each timed with its peer in the same run (used by run_all.py).

One 640 × 480 synthetic Kinect frame (``cloud2grid.synthetic.kinect_frame``: camera 1 m above
the floor, pitched 15° down, boxes and a wall) and the real RGB-D frame pcl_office1.pcd. Every
stage is timed single-threaded, ``runs`` times after warm-up, in two blocks with the peers run
in between (the machine is shared: load comes and goes; the blocks share it with the peers);
the median over both blocks is reported, with the 10th percentile (an idle core) and the CPU
time (``time.thread_time``: what the stage costs the process itself).

Peers: PCL 1.13 through the ../shared/tools/pcl_harness C++ harness (PassThrough + VoxelGrid +
EuclideanClusterExtraction + cv::minAreaRect + fillConvexPoly with the floor cut, and
IntegralImageNormalEstimation), built into bench/out/pcl for this frame's geometry; Open3D
(ground cut + voxel_down_sample + cluster_dbscan) for the whole frame; numpy for the height
projection; one memory pass (a copy of the points) for the frame transform.
"""

from __future__ import annotations

import cProfile
import pstats
import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

import _pcl
from bench_stages import numpy_height
from cloud2grid.core.cloud import PointCloud
from cloud2grid.frames.prepare import prepare_cloud
from cloud2grid.frames.transforms import FRAMES, invert, transform_cloud
from cloud2grid.io.readers import read_cloud
from cloud2grid.methods import get_method
from cloud2grid.synthetic import kinect_frame

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"
OFFICE = DATA / "rgbd" / "pcl_office1.pcd"

#: (key, what, target ms) — issue 14 §5
TARGETS: tuple[tuple[str, str, float], ...] = (
    ("prepare", "`frames.prepare.prepare_cloud` (optical → body + extrinsic)", 0.6),
    ("height", "height method", 1.5),
    ("fogg_floorcut", "fogg, the reference's depth filter (0–1.8 m) and a floor cut", 2.0),
    ("slope", "slope, organized VGA", 2.5),
    ("fogg_whole", "fogg, whole frame (depth_max 6)", 8.0),
)


@dataclass
class Sample:
    """Wall and CPU times of the runs of one stage, ms."""

    wall: list[float] = field(default_factory=list)
    cpu: list[float] = field(default_factory=list)

    def add(self, fn: Callable[[], Any], runs: int) -> None:
        for _ in range(runs):
            c0 = time.thread_time()
            t0 = time.perf_counter()
            fn()
            self.wall.append((time.perf_counter() - t0) * 1e3)
            self.cpu.append((time.thread_time() - c0) * 1e3)

    def summary(self) -> dict[str, float]:
        w = sorted(self.wall)
        return {
            "median_ms": statistics.median(w),
            "p10_ms": w[len(w) // 10],
            "p90_ms": w[(9 * len(w)) // 10],
            "cpu_median_ms": statistics.median(self.cpu),
            "runs": len(w),
        }


def _optical(cloud: PointCloud) -> PointCloud:
    """``cloud`` (z-up, with its camera pose) as the camera sends it: its optical frame."""
    to_optical = FRAMES["optical"].transform.T @ invert(cloud.sensor_pose)
    return PointCloud(
        transform_cloud(PointCloud(cloud.xyz), to_optical).xyz,
        shape=cloud.shape,
        frame_id="camera_optical_frame",
    )


def _open3d_fogg(
    o3d: Any, finite: np.ndarray, tol_ground: float, top: float, leaf: float, eps: float
) -> Callable[[], Any]:
    above = finite[(finite[:, 2] > tol_ground) & (finite[:, 2] <= top)].astype(np.float64)
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(above))

    def run() -> None:
        v = pc.voxel_down_sample(leaf)
        v.cluster_dbscan(eps=eps, min_points=1)

    return run


METHODS: dict[str, tuple[str, dict[str, Any]]] = {
    "height": ("height", {"resolution": 0.05}),
    "fogg_floorcut": ("fogg", {"resolution": 0.05}),
    "slope": ("slope", {"resolution": 0.05}),
    "fogg_whole": ("fogg", {"resolution": 0.05, "depth_max": 6.0}),
}


def stages(frame: PointCloud) -> dict[str, Callable[[], Any]]:
    """The timed call of each target on the synthetic frame (``frame``: ``kinect_frame()``)."""
    opt = _optical(frame)
    ours: dict[str, Callable[[], Any]] = {
        "prepare": lambda: prepare_cloud(opt, frame="optical", sensor_pose=frame.sensor_pose),
    }
    for key, (name, values) in METHODS.items():
        m = get_method(name)
        p = m.make_params(values)
        ours[key] = lambda m=m, p=p: m.run(frame, p)
    return ours


def profile(runs: int, keys: list[str], top: int = 6) -> dict[str, list[dict[str, Any]]]:
    """Where each target's time goes: CPU ms per run of the functions that take most (a compiled
    kernel is one call: its own time is the kernel's), from ``cProfile`` over ``runs`` calls after
    warm-up; "everything else" is the CPU median of ``runs`` calls without the profiler (whose
    overhead falls on the many small Python calls) minus the functions listed."""
    fns = stages(kinect_frame())
    out: dict[str, list[dict[str, Any]]] = {}
    for key in keys:
        fn = fns[key]
        fn()
        fn()
        plain = Sample()
        plain.add(fn, runs)
        cpu = plain.summary()["cpu_median_ms"]
        prof = cProfile.Profile(time.thread_time)
        prof.enable()
        for _ in range(runs):
            fn()
        prof.disable()
        st = pstats.Stats(prof)
        rows = []
        for (file, line, name), (_cc, _nc, tt, _ct, _callers) in st.stats.items():  # type: ignore[attr-defined]
            where = f"{Path(file).parent.name}/{Path(file).name}:{name}" if line else name
            rows.append({"function": where, "ms": tt * 1e3 / runs})
        rows.sort(key=lambda r: -r["ms"])
        head = rows[:top]
        head.append({"function": "everything else", "ms": max(0.0, cpu - sum(r["ms"] for r in head))})
        total = sum(r["ms"] for r in head)
        for r in head:
            r["share"] = r["ms"] / total if total else 0.0
        out[key] = head
    return out


def profile_markdown(prof: dict[str, list[dict[str, Any]]], runs: int) -> str:
    """The profile of the targets not met, as a table per target."""
    if not prof:
        return "Every target is met in this run: no profile.\n"
    what = {k: w for k, w, _ in TARGETS}
    lines = [
        f"**Where the time goes in the targets not met** (CPU ms per run, `cProfile` over {runs} runs; a kernel "
        "is one call, its own time is the kernel's; *everything else* = the CPU median without the profiler "
        "minus the rows above)",
        "",
    ]
    for key, rows in prof.items():
        total = sum(r["ms"] for r in rows)
        lines += [
            f"*{what[key]}* — {total:.2f} ms CPU in all:",
            "",
            "| function | ms | share |",
            "|---|---:|---:|",
        ]
        lines += [f"| `{r['function']}` | {r['ms']:.2f} | {100 * r['share']:.0f} % |" for r in rows]
        lines.append("")
    return "\n".join(lines)


def bench(runs: int, out: Path, o3d: Any = None) -> tuple[list[dict[str, Any]], list[str]]:
    """Rows (target, ours, peers) and the notes (peers not measured, PCL's own summary lines)."""
    notes: list[str] = []
    frame = kinect_frame()
    opt = _optical(frame)
    ours: dict[str, tuple[str, Callable[[], Any]]] = {k: ("synthetic", f) for k, f in stages(frame).items()}
    methods = METHODS
    # the same stages on a real frame (no targets: the figures beside them)
    real: dict[str, Callable[[], Any]] = {}
    if OFFICE.exists():
        office_raw = read_cloud(OFFICE)
        pose = np.eye(4)
        pose[2, 3] = 1.34  # the camera's height above the floor found by the floor search
        real["prepare"] = lambda: prepare_cloud(office_raw, frame="optical", sensor_pose=pose)
        office, _ = prepare_cloud(office_raw, frame="optical", align_ground=True)
        for key, (name, values) in methods.items():
            if key == "fogg_floorcut":
                continue  # nothing of that room lies within the reference's 1.8 m
            m = get_method(name)
            p = m.make_params(values)
            real[key] = lambda m=m, p=p: m.run(office, p)

    finite = frame.xyz[frame.finite_mask()]
    rot = frame.sensor_pose @ FRAMES["optical"].transform.T  # optical → z-up, one 4 x 4
    opt64 = opt.xyz.astype(np.float64)
    peers: dict[str, list[tuple[str, Callable[[], Any]]]] = {
        "prepare": [
            ("one memory pass (numpy copy of the points)", lambda: opt.xyz.copy()),
            ("numpy `xyz @ R.T + t`", lambda: (opt64 @ rot[:3, :3].T + rot[:3, 3]).astype(np.float32)),
        ],
        "height": [
            ("numpy np.unique / bincount projection", lambda: numpy_height(frame.xyz, 0.05, 0.0, 0.1, 2.0))
        ],
    }
    if o3d is not None:
        peers["fogg_whole"] = [
            (
                "Open3D ground cut + voxel_down_sample + cluster_dbscan",
                _open3d_fogg(o3d, finite, 0.02, 2.0, 0.03, 0.03),
            )
        ]
    else:
        notes.append("Open3D not installed: no Open3D peer")

    samples: dict[tuple[str, str], Sample] = {}

    def block(n: int) -> None:
        for key, (_, fn) in ours.items():
            samples.setdefault((key, "ours"), Sample()).add(fn, n)
        for key, fn in real.items():
            samples.setdefault((key, "real"), Sample()).add(fn, n)
        for key, lst in peers.items():
            for name, fn in lst:
                samples.setdefault((key, name), Sample()).add(fn, n)

    for fns in (
        list(ours.values()),
        [(None, f) for f in real.values()],
        [p for lst in peers.values() for p in lst],
    ):
        for _, fn in fns:  # warm-up (kernels compiled and loaded)
            fn()
            fn()
    block(runs // 2)
    pcl: dict[str, dict[str, Any]] = {}
    why = _pcl.available()
    if why is None:
        pcl_dir = out / "pcl"
        frame_path = _pcl.frame_file(opt.xyz, pcl_dir)
        for depth, tag in ((1.8, "reference depth 1.8 m"), (6.0, "depth 6 m")):
            exe = _pcl.build(pcl_dir, 1.0, 15.0, depth)
            pcl[tag] = _pcl.run(exe, frame_path, runs)
            notes.append(f"PCL harness ({tag}) on the same frame: {pcl[tag]['summary']}")
    else:
        notes.append(f"PCL harness not measured: {why}")
    block(runs - runs // 2)

    def pcl_peer(tag: str, stage: str) -> dict[str, Any] | None:
        st = pcl.get(tag, {}).get("stages", {}).get(stage)
        return (
            None
            if st is None
            else {"name": f"PCL 1.13 {stage.split('/', 1)[1]}", "median_ms": st["median"], "runs": st["n"]}
        )

    rows = []
    for key, what, target in TARGETS:
        row: dict[str, Any] = {
            "key": key,
            "what": what,
            "target_ms": target,
            "ours": samples[(key, "ours")].summary(),
        }
        if (key, "real") in samples:
            row["office"] = samples[(key, "real")].summary()
        row_peers = [{"name": n, **samples[(key, n)].summary()} for n, _ in peers.get(key, [])]
        if key == "fogg_floorcut":
            row_peers.append(pcl_peer("reference depth 1.8 m", "fogg/pcl full pipeline floorcut"))
        elif key == "slope":
            row_peers.append(
                pcl_peer("reference depth 1.8 m", "c2m/pcl IntegralImage AVERAGE_3D_GRADIENT raw VGA")
            )
        elif key == "fogg_whole":
            row_peers.append(pcl_peer("depth 6 m", "fogg/pcl full pipeline floorcut"))
        row["peers"] = [p for p in row_peers if p is not None]
        med = row["ours"]["median_ms"]
        row["met"] = med <= target
        for p in row["peers"]:
            p["ratio"] = p["median_ms"] / med
        rows.append(row)
    return rows, notes


def markdown(rows: list[dict[str, Any]], notes: list[str], runs: int, load: tuple[str, str]) -> str:
    lines = [
        f"**Speed targets (issue 14 §5): synthetic 640×480 Kinect frame, single thread, median of {runs} "
        f"runs in two blocks with the peers between them** (load average {load[0]} at the start, "
        f"{load[1]} at the end)",
        "",
        "| stage | target | ours: median (p10), CPU | met | peer, same run | peer ms | peer ÷ ours | real frame (pcl_office1) |",
        "|---|---:|---|---|---|---:|---:|---:|",
    ]
    for r in rows:
        o = r["ours"]
        ours = f"{o['median_ms']:.2f} ({o['p10_ms']:.2f}), CPU {o['cpu_median_ms']:.2f}"
        met = "✓" if r["met"] else "**✗**"
        office = f"{r['office']['median_ms']:.2f}" if "office" in r else ""
        peers = r["peers"] or [None]
        for i, p in enumerate(peers):
            cells = [r["what"], f"≤ {r['target_ms']:g}", ours, met] if i == 0 else ["", "", "", ""]
            if p is None:
                cells += ["", "", ""]
            else:
                cells += [p["name"], f"{p['median_ms']:.2f}", f"{p['ratio']:.1f}×"]
            cells.append(office if i == 0 else "")
            lines.append("| " + " | ".join(cells) + " |")
    lines += ["", *(f"- {n}" for n in notes)]
    return "\n".join(lines) + "\n"
