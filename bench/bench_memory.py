"""Peak memory of the slope method on a large cloud (issue 13 item 8).

Writes a synthetic terrain tile (gentle ground, box obstacles; default 20 M points over
200 x 200 m) as a binary PCD, then measures in fresh processes:

* the method alone: peak resident memory while ``slope`` runs on the cloud already in memory,
  above the process before the call (kernels loaded on a small cloud first);
* the whole ``cloud2grid convert -m slope`` (read, prepare, method, write): the child's
  peak resident set (``ru_maxrss``), and the same for a 20 000-point file (imports and
  compiled kernels: the constant part).

Usage: ``python bench/bench_memory.py [--points 20e6] [--markdown FILE]``.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

PARAMS = ["-r", "0.1", "--search-radius", "0.3"]

METHOD_CHILD = r"""
import json, sys, threading, time
import numpy as np
from cloud2grid.io.readers import read_cloud
from cloud2grid.methods.registry import get_method

def rss():
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS"):
                return int(line.split()[1]) / 1024
cloud = read_cloud(sys.argv[1])
m = get_method("slope")
p = m.make_params({"resolution": 0.1, "search_radius": 0.3})
m.run(cloud.select(np.arange(20000)), p)  # load the kernels
base = rss()
peak = [base]
done = []
def watch():
    while not done:
        peak[0] = max(peak[0], rss())
        time.sleep(0.005)
t = threading.Thread(target=watch)
t.start()
t0 = time.perf_counter()
grid = m.run(cloud, p)
seconds = time.perf_counter() - t0
done.append(1)
t.join()
print(json.dumps({"points": len(cloud), "xyz_mib": cloud.xyz.nbytes / 2**20, "before_mib": base,
                  "peak_mib": peak[0], "seconds": seconds,
                  "representatives": grid.stats["normal_representatives"], "cells": grid.spec.n_cells}))
"""


def write_cloud(path: Path, n: int, side: float) -> None:
    rng = np.random.default_rng(0)
    x = rng.uniform(0, side, n).astype(np.float32)
    y = rng.uniform(0, side, n).astype(np.float32)
    z = (0.3 * np.sin(x / 7) * np.cos(y / 9)).astype(np.float32)
    box = ((x % 10) < 1.5) & ((y % 10) < 1.5)
    z[box] += rng.uniform(0, 1.0, int(box.sum())).astype(np.float32)
    head = (
        "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\n"
        f"WIDTH {n}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\nDATA binary\n"
    )
    with path.open("wb") as fh:
        fh.write(head.encode())
        fh.write(np.column_stack([x, y, z]).astype("<f4").tobytes())


def convert_peak(path: Path, out: Path) -> float:
    """Peak RSS (MiB, the child's own VmHWM) of ``cloud2grid convert -m slope`` in a fresh process."""
    code = (
        "import atexit, sys\n"
        "def hwm():\n"
        "    for line in open('/proc/self/status'):\n"
        "        if line.startswith('VmHWM'):\n"
        "            sys.stderr.write('VMHWM ' + line.split()[1] + '\\n')\n"
        "atexit.register(hwm)\n"
        "from cloud2grid.cli import app\n"
        f"sys.argv = ['cloud2grid', 'convert', {str(path)!r}, '-m', 'slope', *{PARAMS!r}, '--no-stream', "
        f"'--no-png', '-o', {str(out)!r}]\n"
        "app()\n"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    kib = [int(line.split()[1]) for line in res.stderr.splitlines() if line.startswith("VMHWM ")]
    if res.returncode != 0 or not kib:
        raise RuntimeError(f"convert failed ({res.returncode}): {res.stderr[-2000:]}")
    return kib[-1] / 1024


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=float, default=20e6)
    ap.add_argument("--markdown", type=Path)
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    n = int(args.points)
    side = 200.0 * (n / 20e6) ** 0.5
    with tempfile.TemporaryDirectory() as d:
        small, big = Path(d) / "small.pcd", Path(d) / "big.pcd"
        write_cloud(small, 20_000, 20.0)
        write_cloud(big, n, side)
        res = subprocess.run(
            [sys.executable, "-c", METHOD_CHILD, str(big)], check=True, capture_output=True, text=True
        )
        method = json.loads(res.stdout.splitlines()[-1])
        constant = convert_peak(small, Path(d) / "s.yaml")  # children's peak so far: the small run
        whole = convert_peak(big, Path(d) / "b.yaml")
    added = method["peak_mib"] - method["before_mib"]
    row = {
        **method,
        "method_added_mib": added,
        "method_ratio": added / method["xyz_mib"],
        "convert_small_peak_mib": constant,
        "convert_peak_mib": whole,
        "convert_ratio": (whole - constant) / method["xyz_mib"],
    }
    lines = [
        "| points | xyz | voxel centroids | slope: memory added (x xyz) | convert -m slope: peak RSS | of which data (x xyz) |",
        "|---:|---:|---:|---:|---:|---:|",
        f"| {n:,} | {method['xyz_mib']:.0f} MiB | {method['representatives']:,.0f} | {added:.0f} MiB ({row['method_ratio']:.1f}x) | "
        f"{whole:.0f} MiB | {whole - constant:.0f} MiB ({row['convert_ratio']:.1f}x; the rest, {constant:.0f} MiB, is "
        "imports and compiled kernels) |",
    ]
    text = "\n".join(lines)
    print(text)
    print(f"slope on the cloud in memory: {method['seconds']:.1f} s; {method['cells']:,} cells")
    if args.markdown:
        args.markdown.write_text(text + "\n")
    if args.json:
        args.json.write_text(json.dumps(row, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
