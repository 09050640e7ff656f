"""Scale: 10^8-point accumulated maps in bounded memory (not a test).

A synthetic accumulated map is generated once into a scratch directory (``--workdir``,
default ``$TMPDIR/cloud2grid-bench-scale``): real LiDAR scans from ../shared/data (Velodyne
VLS-128, HDL-32E, Hesai XT32, VLP-16, Ouster-128 and the PCL room scan), each cropped to
25 m, levelled to its ground and laid out as copies on an 11 m lattice with a random yaw,
a random shift and 1 cm Gaussian noise on every coordinate, until ``--points`` points are
written (PCD binary x y z, float32; written block by block, never held). A ``--small``
map (10^7 points) is made the same way.

Every measurement is a separate child process (``cloud2grid convert ...``, the CLI a user
runs): wall time from start to exit and the child's peak RSS from ``os.wait4``'s rusage
(``ru_maxrss``, i.e. what the kernel counted for that process: file pages it mapped count,
the page cache it reads through does not) and its CPU seconds (user + system: what the run
costs whatever else the machine does). The load average is printed beside every figure: the
machine has 2 cores shared with other people, and the wall times move with it. The height,
slope and terrain ground model (height on ``--ground-model terrain``) runs are the peers of
each other in the same run (``--no-terrain`` skips the terrain rows).
The height reduction's per-core throughput is measured in this process on one thread
(``kernels.height.accumulate_height`` on 10^7 points already in memory, median of 7 runs).

    python bench/bench_scale.py [--points 1e8] [--small 1e7] [--no-terrain] [--markdown bench/results/bench_scale.md]
"""

from __future__ import annotations

import argparse
import math
import os
import shutil
import statistics
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "data"
SCANS = (
    "lidar/nebula_velodyne_vls128_1585897255376374245.pcd",
    "lidar/fastgicp_251370668.pcd",
    "lidar/nebula_hesai_xt32_1673400678101968885.pcd",
    "lidar/nebula_velodyne_vlp16_1673400472138016708.pcd",
    "lidar/patchwork_128beam_000002.pcd",
    "lidar/pcldata_room_scan1.pcd",
)
CROP = 25.0  # m around each scan's sensor
SPACING = 11.0  # m between the copies (neighbours overlap, as in an accumulated SLAM map)
NOISE = 0.01  # m, per coordinate
RESOLUTION = 0.1  # m/cell of the benchmark maps


def _scans() -> list[np.ndarray]:
    from cloud2grid.io.readers import read_cloud

    out = []
    for rel in SCANS:
        c = read_cloud(SHARED / rel)
        p = c.xyz[c.finite_mask()].astype(np.float64)
        p = p[
            (np.abs(p).sum(axis=1) > 0)
            & (np.hypot(p[:, 0], p[:, 1]) < CROP)
            & (np.hypot(p[:, 0], p[:, 1]) > 0.5)
        ]
        z = p[np.hypot(p[:, 0], p[:, 1]) < 15, 2]
        lowest = z[z < np.median(z)]
        hist, edges = np.histogram(lowest, bins=np.arange(lowest.min(), lowest.max() + 0.05, 0.05))
        ground = edges[int(np.argmax(hist))] + 0.025  # the densest 5 cm layer below the median: the ground
        p[:, 2] -= ground
        out.append(p)
    return out


def make_map(path: Path, n: int, seed: int = 0) -> tuple[int, float]:
    """Write the accumulated map of ``n`` points to ``path`` (see the module docstring)."""
    scans = _scans()
    rng = np.random.default_rng(seed)
    per = sum(len(s) for s in scans) / len(scans)
    copies = math.ceil(n / per)
    side = math.ceil(math.sqrt(copies))
    header = (
        "# .PCD v0.7 - cloud2grid bench_scale accumulated map\nVERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\n"
        f"COUNT 1 1 1\nWIDTH {n}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\nDATA binary\n"
    )
    t0 = time.perf_counter()
    written = 0
    tmp = path.with_suffix(".part")
    with tmp.open("wb") as fh:
        fh.write(header.encode("ascii"))
        k = 0
        while written < n:
            s = scans[k % len(scans)]
            i, j = k % side, k // side
            yaw = rng.uniform(0, 2 * math.pi)
            c, sn = math.cos(yaw), math.sin(yaw)
            rot = np.array([[c, -sn, 0.0], [sn, c, 0.0], [0.0, 0.0, 1.0]])
            shift = np.array([i * SPACING, j * SPACING, 0.0]) + rng.uniform(-2, 2, 3) * (1, 1, 0)
            pts = s @ rot.T + shift + rng.normal(0.0, NOISE, s.shape)
            take = min(len(pts), n - written)
            fh.write(pts[:take].astype(np.float32).tobytes())
            written += take
            k += 1
    tmp.replace(path)
    return k, time.perf_counter() - t0


@dataclass
class Run:
    name: str
    command: str
    seconds: float
    cpu: float  # user + system CPU seconds of the child (what the run costs, whatever else runs)
    peak_mb: float
    load: tuple[float, float]
    rc: int
    out: str


def run(name: str, args: list[str], env: dict[str, str] | None = None) -> Run:
    """One child process: wall time and peak RSS (rusage of that child)."""
    exe = [str(Path(sys.executable).with_name("cloud2grid"))]  # the console script of this venv
    cmd = exe + args
    la0 = os.getloadavg()[0]
    t0 = time.perf_counter()
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:
        os.close(r)
        os.dup2(w, 1)
        os.dup2(w, 2)
        os.execve(cmd[0], cmd, {**os.environ, **(env or {})})
    os.close(w)
    chunks = []
    while True:
        data = os.read(r, 65536)
        if not data:
            break
        chunks.append(data)
    _, status, usage = os.wait4(pid, 0)
    seconds = time.perf_counter() - t0
    os.close(r)
    la1 = os.getloadavg()[0]
    text = b"".join(chunks).decode("utf-8", "replace")
    shown = "cloud2grid " + " ".join(args)
    return Run(
        name,
        shown,
        seconds,
        usage.ru_utime + usage.ru_stime,
        usage.ru_maxrss / 1024,
        (la0, la1),
        os.waitstatus_to_exitcode(status),
        text,
    )


def throughput(n: int = 10_000_000, runs: int = 7) -> tuple[float, float]:
    """Median points per second of the height reduction on one thread, and the spread (p10..p90 s)."""
    os.environ["NUMBA_NUM_THREADS"] = "1"
    from cloud2grid.core.grid import GridSpec
    from cloud2grid.kernels.height import HEIGHT_LABELS, accumulate_height

    rng = np.random.default_rng(1)
    xyz = np.column_stack([rng.uniform(0, 400, n), rng.uniform(0, 400, n), rng.uniform(-0.2, 2.5, n)]).astype(
        np.float32
    )
    spec = GridSpec.fit(xyz, RESOLUTION)
    geom, w, h = spec.raster()
    times = []
    for k in range(runs + 1):
        a = np.zeros(spec.n_cells, np.int32)
        b = np.zeros(spec.n_cells, np.int32)
        hx = np.full(spec.n_cells, np.nan, np.float32)
        hn = np.full(spec.n_cells, np.nan, np.float32)
        lab = np.zeros(HEIGHT_LABELS, np.int64)
        t0 = time.perf_counter()
        accumulate_height(
            xyz, geom, w, h, origin=None, range_min=0.0, range_max=math.inf, ground_z=0.0,
            min_obstacle_height=0.1, max_obstacle_height=2.0, hole_depth=math.inf,
            n_obstacle=a, n_ground=b, hmax=hx, hmin=hn, per_label=lab,
        )  # fmt: skip
        if k:  # the first run compiles / loads the kernel
            times.append(time.perf_counter() - t0)
    return n / statistics.median(times), statistics.median(times)


def _label(n: int) -> str:
    return f"{n / 1e6:g}M"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--points", type=float, default=1e8)
    ap.add_argument("--small", type=float, default=1e7)
    ap.add_argument("--workdir", type=Path, default=Path(tempfile.gettempdir()) / "cloud2grid-bench-scale")
    ap.add_argument("--memory", default="2G", help="memory budget of the streamed runs")
    ap.add_argument("--markdown", type=Path)
    ap.add_argument("--skip-big", action="store_true", help="only the 10^7-point runs")
    ap.add_argument("--no-terrain", action="store_true", help="skip the runs on the terrain ground model")
    ap.add_argument("--clean", action="store_true", help="delete the generated maps afterwards")
    args = ap.parse_args()
    work = args.workdir
    work.mkdir(parents=True, exist_ok=True)
    maps = {}
    small_n, big_n = int(args.small), int(args.points)
    sl, bl = _label(small_n), _label(big_n)
    for label, n in (("small", small_n), ("big", big_n)):
        if label == "big" and args.skip_big:
            continue
        path = work / f"map_{n}.pcd"
        if not path.exists():
            copies, secs = make_map(path, n)
            print(f"generated {path} ({n:,} points, {copies} scan copies) in {secs:.1f} s", flush=True)
        maps[label] = path
    out = work / "out"
    out.mkdir(exist_ok=True)
    res = ["-r", str(RESOLUTION), "--no-png"]
    runs: list[Run] = []
    small = maps["small"]
    cases: list[tuple[str, list[str]]] = [
        (
            f"{sl} height, one pass (today)",
            ["convert", str(small), "-o", str(out / "h1.yaml"), "--no-stream", *res],
        ),
        (
            f"{sl} height, streamed",
            ["convert", str(small), "-o", str(out / "h2.yaml"), "--stream", "--memory", args.memory, *res],
        ),
        (
            f"{sl} slope r=0.5 m, one pass (today)",
            [
                "convert",
                str(small),
                "-o",
                str(out / "s1.yaml"),
                "-m",
                "slope",
                "--no-stream",
                *res,
                "--search-radius",
                "0.5",
            ],
        ),
        (
            f"{sl} slope r=0.5 m, streamed (tiles)",
            [
                "convert",
                str(small),
                "-o",
                str(out / "s2.yaml"),
                "-m",
                "slope",
                "--stream",
                "--memory",
                args.memory,
                *res,
                "--search-radius",
                "0.5",
            ],
        ),
    ]
    if not args.no_terrain:
        cases += [
            (
                f"{sl} height + terrain, one pass",
                [
                    "convert",
                    str(small),
                    "-o",
                    str(out / "t1.yaml"),
                    "--no-stream",
                    *res,
                    "--ground-model",
                    "terrain",
                ],
            ),
            (
                f"{sl} height + terrain, streamed",
                [
                    "convert",
                    str(small),
                    "-o",
                    str(out / "t2.yaml"),
                    "--stream",
                    "--memory",
                    args.memory,
                    *res,
                    "--ground-model",
                    "terrain",
                ],
            ),
        ]
    if "big" in maps:
        big = maps["big"]
        cases.append(
            (
                f"{bl} height, streamed",
                ["convert", str(big), "-o", str(out / "H.yaml"), "--stream", "--memory", args.memory, *res],
            )
        )
        if not args.no_terrain:
            cases.append(
                (
                    f"{bl} height + terrain, streamed",
                    [
                        "convert",
                        str(big),
                        "-o",
                        str(out / "T.yaml"),
                        "--stream",
                        "--memory",
                        args.memory,
                        *res,
                        "--ground-model",
                        "terrain",
                    ],
                )
            )
    for f in out.glob("*"):
        f.unlink()  # no map of an earlier run may pass for this run's
    # warm-up: every command once on a small map, so numba's cache holds the compiled kernels and
    # no measured run pays for compiling them (a fresh checkout compiles on its first run)
    warm = work / "warmup.pcd"
    if not warm.exists():
        make_map(warm, 200_000, seed=9)
    for _name, a in cases:
        run("warm-up", [warm.as_posix() if x in (str(small), str(maps.get("big", small))) else x for x in a])
    for f in out.glob("*"):
        f.unlink()
    for name, a in cases:
        r = run(name, a)
        runs.append(r)
        status = (
            "" if r.rc == 0 else f"  EXIT {r.rc}: {r.out.strip().splitlines()[-1] if r.out.strip() else ''}"
        )
        print(
            f"{name}: {r.seconds:.1f} s (CPU {r.cpu:.1f} s), peak RSS {r.peak_mb:,.0f} MB, "
            f"load {r.load[0]:.2f} -> {r.load[1]:.2f}{status}",
            flush=True,
        )
        for line in r.out.splitlines():  # the terrain stream's stages, seconds each
            if line.strip().startswith("terrain:"):
                print(f"    {line.strip()}", flush=True)
    same: dict[str, bool] = {}
    for what, a, b in (
        ("height", "h1.pgm", "h2.pgm"),
        ("slope", "s1.pgm", "s2.pgm"),
        ("terrain", "t1.pgm", "t2.pgm"),
    ):
        if (out / a).exists() and (out / b).exists():
            same[what] = (out / a).read_bytes() == (out / b).read_bytes()
            print(f"{sl} {what}: streamed map == one-pass map: {same[what]}")
    pps, secs = throughput()
    print(f"height reduction: {pps / 1e6:.1f} M points/s on one core ({secs * 1e3:.0f} ms for 10 M points)")
    lines = [
        "**Scale** (`python bench/bench_scale.py`): synthetic accumulated maps of real scans, PCD binary, "
        f"{RESOLUTION} m cells; each row is one `cloud2grid convert` child process on this 2-core machine "
        "(shared with other people: load average before → after each run shown)",
        "",
        "| run | wall s | CPU s | peak RSS MB | load | command |",
        "|---|---:|---:|---:|---|---|",
    ]
    for r in runs:
        flag = "" if r.rc == 0 else f" (exit {r.rc})"
        lines.append(
            f"| {r.name}{flag} | {r.seconds:.1f} | {r.cpu:.1f} | {r.peak_mb:,.0f} | {r.load[0]:.1f} → {r.load[1]:.1f} | `{r.command.replace(str(work), '$W')}` |"
        )
    lines += [
        "",
        f"Height reduction kernel: **{pps / 1e6:.0f} M points/s per core** (one thread, 10 M points in memory, median of 7).",
    ]
    for what, ok in same.items():
        lines.append(f"{sl} streamed {what} map identical to the one-pass map: {ok}.")
    text = "\n".join(lines) + "\n"
    print(text)
    if args.markdown:
        args.markdown.parent.mkdir(parents=True, exist_ok=True)
        args.markdown.write_text(text)
    if args.clean:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
