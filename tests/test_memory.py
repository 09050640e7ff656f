"""Memory follows what is processed (issue 13 item 8): slope's extra memory on a large cloud is a
small multiple of the xyz (per-point outputs and the voxel map), not of the hash tables sized by
points it used to allocate. Measured in a fresh process (bench/bench_memory.py has the 20 M run)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))

from bench_memory import METHOD_CHILD, write_cloud  # noqa: E402


def test_slope_memory_follows_the_voxels_not_the_points(tmp_path: Path) -> None:
    path = tmp_path / "tile.pcd"
    write_cloud(path, 3_000_000, 200.0 * (3 / 20) ** 0.5)
    res = subprocess.run(
        [sys.executable, "-c", METHOD_CHILD, str(path)], capture_output=True, text=True, timeout=900
    )
    assert res.returncode == 0, res.stderr[-2000:]
    m = json.loads(res.stdout.splitlines()[-1])
    added = m["peak_mib"] - m["before_mib"]
    # 10 bytes a point of selection, voxel map and outputs, plus centroids and cells: well under 2.5x
    # the 12-byte xyz (the hash table sized by the points alone took 3.8x)
    assert added < 2.5 * m["xyz_mib"], m


TRIM_CHILD = r"""
import json, sys
from cloud2grid.nodes.common import HeapTrimmer

def rss():
    with open("/proc/self/status") as fh:
        return next(int(l.split()[1]) // 1024 for l in fh if l.startswith("VmRSS:"))

trim = HeapTrimmer(every_s=0.0)
# 2000 blocks of 100 KiB (below the mmap threshold: they come from the heap); one in 40 stays, so
# the freed pages lie between live blocks, where freeing alone never hands them back
blocks = [bytearray(100 * 1024) for _ in range(2000)]
keep = blocks[::40]
del blocks
before = rss()
trimmed = trim()
print(json.dumps({"available": trim.available, "trimmed": trimmed, "before": before, "after": rss(),
                  "again": trim.__class__(every_s=60.0)()}))
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc malloc_trim")
def test_the_node_heap_trimmer_hands_freed_pages_back() -> None:
    """The live nodes call HeapTrimmer after frames: with it the soak's RSS stays flat (bench/soak.py)."""
    res = subprocess.run([sys.executable, "-c", TRIM_CHILD], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr[-2000:]
    m = json.loads(res.stdout.splitlines()[-1])
    if not m["available"]:
        pytest.skip("not glibc")
    assert m["trimmed"] and not m["again"], m  # rate-limited: a fresh trimmer waits every_s first
    assert m["before"] - m["after"] > 100, m  # ~190 MiB freed between live blocks
