"""First-run (cold numba cache) and warm wall time of single CLI commands (not a test).

Each command runs as a fresh process: "cold" with an empty ``NUMBA_CACHE_DIR`` (a fresh
install, every kernel the command needs is compiled), "warm" with the cache the cold run left.
Medians of ``--runs`` repetitions; the kernels a cold run compiled and their compile time come
from the run's own report on stderr (``compiled N kernels in S s``).

    python bench/bench_coldstart.py [--runs 3] [--out bench/out] [--only convert-height ...]
"""

from __future__ import annotations

import argparse
import json
import os
import re
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "data"
OFFICE = DATA / "rgbd" / "pcl_office1.pcd"
DEPTH = DATA / "rgbd" / "open3d_TUM_depth.png"
LIDAR = DATA / "lidar" / "nebula_velodyne_vls128_1585897255376374245.pcd"
CLI = [
    sys.executable,
    "-c",
    "import sys; from cloud2grid.cli import main; sys.argv[0] = 'cloud2grid'; main()",
]


def commands(out: Path) -> dict[str, list[str]]:
    """name → CLI arguments (files from ../shared/data)."""
    o = str(out)
    office = str(OFFICE)
    return {
        "convert height": ["convert", office, "-o", f"{o}/h.yaml"],
        "convert slope": ["convert", office, "-m", "slope", "-o", f"{o}/s.yaml"],
        "convert fogg": ["convert", office, "-m", "fogg", "--frame", "optical", "--align-ground", "-o", f"{o}/f.yaml"],
        "convert --align-ground": ["convert", office, "--frame", "optical", "--align-ground", "-o", f"{o}/a.yaml"],
        "convert depth image (tum_fr1, slope)": ["convert", str(DEPTH), "--preset", "tum_fr1", "-m", "slope", "-o", f"{o}/d.yaml"],
        "convert LiDAR (fogg, sensor pose)": [
            "convert", str(LIDAR), "-m", "fogg", "--sensor-pose", "0,0,1.9", "-r", "0.1", "-o", f"{o}/l.yaml",
            "--range-mode", "euclidean", "--depth-max", "40", "--cluster-tolerance", "0.3", "--min-cluster-size", "5",
            "--leaf-x", "0.1", "--leaf-y", "0.1", "--leaf-z", "0.1", "--ground-tolerance", "0.15",
        ],
        "info --ground": ["info", office, "--ground", "--frame", "optical"],
    }  # fmt: skip


_COMPILED = re.compile(r"compiled (\d+) kernels in ([0-9.]+) s")


def _children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def run(args: list[str], cache: Path) -> tuple[float, float, int, int, float]:
    """(wall seconds, CPU seconds, exit code, kernels compiled, compile seconds) of one fresh
    process. CPU time is what the run costs itself; wall time includes waiting for the other
    users of a shared machine."""
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache), "OMP_NUM_THREADS": "1", "NUMBA_NUM_THREADS": "1"}
    c0 = _children_cpu()
    t0 = time.perf_counter()
    p = subprocess.run([*CLI, *args], capture_output=True, text=True, env=env, timeout=900)
    wall = time.perf_counter() - t0
    cpu = _children_cpu() - c0
    m = _COMPILED.search(p.stderr)
    return wall, cpu, p.returncode, int(m.group(1)) if m else 0, float(m.group(2)) if m else 0.0


def bench(runs: int, only: list[str]) -> list[dict[str, Any]]:
    rows = []
    with tempfile.TemporaryDirectory(prefix="cloud2grid-coldstart-") as tmp:
        out = Path(tmp) / "maps"
        out.mkdir()
        for name, args in commands(out).items():
            if only and not any(o in name for o in only):
                continue
            cold, cold_cpu, warm, warm_cpu, compiled, compile_s, codes = [], [], [], [], [], [], set()
            for r in range(runs):
                cache = Path(tmp) / f"cache-{len(rows)}-{r}"
                wall, cpu, code, n, s = run(args, cache)  # empty cache: a fresh install
                cold.append(wall)
                cold_cpu.append(cpu)
                compiled.append(n)
                compile_s.append(s)
                codes.add(code)
                wall, cpu, code, n, _ = run(args, cache)  # the cache the cold run left
                warm.append(wall)
                warm_cpu.append(cpu)
                codes.add(code)
                assert n == 0, f"{name}: the warm run compiled {n} kernels"
            rows.append(
                {
                    "command": name,
                    "args": args,
                    "cold_s": statistics.median(cold),
                    "cold_cpu_s": statistics.median(cold_cpu),
                    "warm_s": statistics.median(warm),
                    "warm_cpu_s": statistics.median(warm_cpu),
                    "kernels": int(statistics.median(compiled)),
                    "compile_s": statistics.median(compile_s),
                    "runs": runs,
                    "exit_codes": sorted(codes),
                }
            )
            r0 = rows[-1]
            print(
                f"{name:40s} cold {r0['cold_s']:5.1f} s (CPU {r0['cold_cpu_s']:5.1f} s; compiling {r0['kernels']} "
                f"kernels {r0['compile_s']:4.1f} s)  warm {r0['warm_s']:4.1f} s  exit {sorted(codes)}",
                flush=True,
            )
    return rows


def markdown(rows: list[dict[str, Any]], runs: int, load: str) -> str:
    lines = [
        f"**First run on an empty numba cache vs warm: one process per run, median of {runs}** "
        f"(load average at the start: {load})",
        "",
        "| command | cold wall | cold CPU | kernels compiled | compiling | warm wall | ≤ 5 s cold |",
        "|---|---:|---:|---:|---:|---:|---|",
    ]
    for r in rows:
        ok = "yes" if r["cold_s"] <= 5.0 else "**no**"
        lines.append(
            f"| `{r['command']}` | {r['cold_s']:.1f} s | {r['cold_cpu_s']:.1f} s | {r['kernels']} | "
            f"{r['compile_s']:.1f} s | {r['warm_s']:.1f} s | {ok} |"
        )
    return "\n".join(lines) + "\n"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--out", type=Path, default=Path(__file__).resolve().parent / "out")
    ap.add_argument("--only", nargs="*", default=[], help="run the commands whose name contains one of these")
    args = ap.parse_args()
    if not OFFICE.exists():
        print(f"skipped: {OFFICE} not found", file=sys.stderr)
        return 0
    load = " ".join(Path("/proc/loadavg").read_text().split()[:3]) if Path("/proc/loadavg").exists() else "?"
    rows = bench(args.runs, args.only)
    text = markdown(rows, args.runs, load)
    print(text)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "bench_coldstart.md").write_text(text)
    (args.out / "bench_coldstart.json").write_text(json.dumps({"runs": args.runs, "rows": rows}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
