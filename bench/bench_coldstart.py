"""First-run (cold numba cache), after-install and warm wall time of single CLI commands (not a test).

Each command runs as a fresh process: "cold" with an empty ``NUMBA_CACHE_DIR`` (no warmup: a
fresh install that skipped ``make``'s ``cloud2grid warmup``, every kernel the command needs is
compiled), "after install" on a cache filled only by ``cloud2grid warmup`` (what ``make`` leaves
behind: the first run of a command after installing), "warm" with the cache the cold run left.
Medians of ``--runs`` repetitions (wall and CPU); the kernels a run compiled and their compile
time come from the run's own report on stderr (``compiled N kernels in S s``).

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
        "convert fogg": ["convert", office, "-m", "fogg", "--frame", "optical", "--align-ground", "--depth-max", "6", "-o", f"{o}/f.yaml"],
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


def warmup(cache: Path) -> tuple[float, float]:
    """(wall, CPU) seconds of ``cloud2grid warmup`` filling the empty cache ``cache``."""
    wall, cpu, code, _, _ = run(["warmup", "--quiet"], cache)
    if code != 0:
        raise SystemExit(f"cloud2grid warmup failed (exit {code})")
    return wall, cpu


def bench(runs: int, only: list[str]) -> tuple[list[dict[str, Any]], dict[str, float]]:
    """Rows per command and the ``cloud2grid warmup`` wall/CPU seconds."""
    rows = []
    with tempfile.TemporaryDirectory(prefix="cloud2grid-coldstart-") as tmp:
        out = Path(tmp) / "maps"
        out.mkdir()
        installed = Path(tmp) / "cache-installed"
        w_wall, w_cpu = warmup(installed)
        print(f"{'cloud2grid warmup (make, once)':40s} {w_wall:5.1f} s (CPU {w_cpu:5.1f} s)", flush=True)
        for name, args in commands(out).items():
            if only and not any(o in name for o in only):
                continue
            cold, cold_cpu, warm, warm_cpu, compiled, compile_s, codes = [], [], [], [], [], [], set()
            inst, inst_cpu, inst_compiled = [], [], []
            for r in range(runs):
                wall, cpu, code, n, _ = run(args, installed)  # after install: the warmup's cache only
                inst.append(wall)
                inst_cpu.append(cpu)
                inst_compiled.append(n)
                codes.add(code)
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
            if codes != {0}:
                raise SystemExit(f"{name}: exit codes {sorted(codes)} (a timed command must make its map)")
            rows.append(
                {
                    "command": name,
                    "args": args,
                    "cold_s": statistics.median(cold),
                    "cold_cpu_s": statistics.median(cold_cpu),
                    "warm_s": statistics.median(warm),
                    "warm_cpu_s": statistics.median(warm_cpu),
                    "installed_s": statistics.median(inst),
                    "installed_cpu_s": statistics.median(inst_cpu),
                    "installed_kernels": max(inst_compiled),
                    "kernels": int(statistics.median(compiled)),
                    "compile_s": statistics.median(compile_s),
                    "runs": runs,
                    "exit_codes": sorted(codes),
                }
            )
            r0 = rows[-1]
            print(
                f"{name:40s} cold {r0['cold_s']:5.1f} s (CPU {r0['cold_cpu_s']:5.1f} s; compiling {r0['kernels']} "
                f"kernels {r0['compile_s']:4.1f} s)  after install {r0['installed_s']:4.1f} s (compiled "
                f"{r0['installed_kernels']})  warm {r0['warm_s']:4.1f} s  exit {sorted(codes)}",
                flush=True,
            )
    return rows, {"warmup_s": w_wall, "warmup_cpu_s": w_cpu}


def markdown(rows: list[dict[str, Any]], runs: int, load: str, warm: dict[str, float] | None = None) -> str:
    lines = [
        f"**First run of a command: one fresh process per run, median of {runs}** (load average at the "
        f"start: {load}). *After install* = on the cache `cloud2grid warmup` left (what `make` does after "
        "installing; target ≤ 5 s); *no warmup* = on an empty numba cache (every kernel the command needs "
        "is compiled); *warm* = on the cache that run left.",
        "",
        "| command | after install: wall, CPU | kernels compiled | ≤ 5 s | no warmup: wall, CPU | kernels compiled "
        "| compiling | ≤ 5 s | warm wall |",
        "|---|---:|---:|---|---:|---:|---:|---|---:|",
    ]
    for r in rows:
        ok_inst = "✓" if r["installed_s"] <= 5.0 else "**✗**"
        ok_cold = "✓" if r["cold_s"] <= 5.0 else "**✗**"
        lines.append(
            f"| `{r['command']}` | {r['installed_s']:.1f} s, {r['installed_cpu_s']:.1f} s | {r['installed_kernels']} | "
            f"{ok_inst} | {r['cold_s']:.1f} s, {r['cold_cpu_s']:.1f} s | {r['kernels']} | {r['compile_s']:.1f} s | "
            f"{ok_cold} | {r['warm_s']:.1f} s |"
        )
    if warm:
        lines += [
            "",
            f"`cloud2grid warmup` itself (once, by `make` after `pip install`): {warm['warmup_s']:.1f} s wall, "
            f"{warm['warmup_cpu_s']:.1f} s CPU.",
        ]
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
    rows, warm = bench(args.runs, args.only)
    text = markdown(rows, args.runs, load, warm)
    print(text)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "bench_coldstart.md").write_text(text)
    (args.out / "bench_coldstart.json").write_text(
        json.dumps({"runs": args.runs, "warmup": warm, "rows": rows}, indent=2)
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
