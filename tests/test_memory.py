"""Memory follows what is processed (issue 13 item 8): slope's extra memory on a large cloud is a
small multiple of the xyz (per-point outputs and the voxel map), not of the hash tables sized by
points it used to allocate. Measured in a fresh process (bench/bench_memory.py has the 20 M run)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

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
