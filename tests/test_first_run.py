"""First run on a cold numba cache: a status line while kernels compile, silence once cached."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np

from cloud2grid.cli.app import COMPILING
from cloud2grid.core.cloud import PointCloud


def _cli(args: list[str], cache: Path) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache)}
    code = "import sys; from cloud2grid.cli import main; sys.argv = ['cloud2grid', *sys.argv[1:]]; main()"
    return subprocess.run(
        [sys.executable, "-c", code, *args], capture_output=True, text=True, env=env, timeout=600
    )


def test_compiling_status_on_a_cold_cache_only(tmp_path: Path) -> None:
    """An empty NUMBA_CACHE_DIR is a fresh install: the run says it is compiling (on stderr,
    stdout stays the command's) and how long it took; the next run loads the cache silently."""
    rng = np.random.default_rng(0)
    cloud = np.column_stack([rng.uniform(0, 2, (500, 2)), rng.uniform(0, 0.5, 500)]).astype(np.float32)
    np.save(tmp_path / "c.npy", cloud)
    cache = tmp_path / "numba-cache"
    cache.mkdir()
    args = ["convert", str(tmp_path / "c.npy"), "-o", str(tmp_path / "map.yaml"), "--no-png"]
    first = _cli(args, cache)
    assert first.returncode == 0, first.stderr
    assert COMPILING in first.stderr and "compiling kernels" not in first.stdout
    assert "kernels in" in first.stderr and "later runs load them from the cache" in first.stderr
    assert any(cache.rglob("*.nbi")), "the compiled kernels were cached"
    second = _cli(args, cache)
    assert second.returncode == 0, second.stderr
    assert "compiling kernels" not in second.stderr and "kernels in" not in second.stderr
    # commands that run no kernel never load numba, so they never announce anything
    listing = _cli(["methods"], tmp_path / "other-cache")
    assert listing.returncode == 0 and "compiling kernels" not in listing.stderr


def test_warmup_compiles_what_the_commands_use(tmp_path: Path) -> None:
    """After ``warm_kernels`` nothing compiles for the usual commands — every method on
    organized and unorganized clouds, the floor search, a depth image, a streamed PCD — so
    the cache ``make`` warms holds the very signatures the commands look up."""
    from cloud2grid.cli.warmup import warm_kernels
    from cloud2grid.kernels._compile import compiled, watch
    from cloud2grid.pipelines.convert import convert_file
    from tests.conftest import DATA

    watch()
    warm_kernels()
    before = compiled().kernels
    runs: list[tuple[str, str, dict[str, object], dict[str, object]]] = [
        ("office1_crop.pcd", "height", {"frame": "optical"}, {"ground_z": -1.0}),
        ("office1_crop.pcd", "slope", {"frame": "optical"}, {}),
        (
            "office1_crop.pcd",
            "fogg",
            {"frame": "optical"},
            {"ground_z": -1.0, "depth_max": 6.0, "min_cluster_size": 20},
        ),
        (
            "grabber_depth_crop.png",
            "fogg",
            {"preset": "kinect", "align_ground": False},
            {"ground_z": -0.6, "ground_model": "plane"},
        ),
        ("vlp16_sub.pcd", "height", {"preset": "velodyne_vlp16", "align_ground": False}, {"ground_z": -1.0}),
        ("vlp16_sub.pcd", "slope", {"preset": "velodyne_vlp16", "align_ground": False}, {}),
        ("vlp16_sub.pcd", "fogg", {"preset": "velodyne_vlp16", "align_ground": False}, {"ground_z": -1.0}),
        ("grabber_depth_crop.png", "height", {"preset": "kinect", "align_ground": False}, {"ground_z": -1.0}),
    ]
    for name, method, source, params in runs:
        convert_file(
            DATA / name,
            tmp_path / f"{name}-{method}.yaml",
            method=method,
            source=source,
            params=params,
            png=False,
        )
    # a grid of more than a million cells: the far-outlier check runs first (a LiDAR scan's fogg map)
    from cloud2grid.methods import get_method
    from cloud2grid.methods.base import OUTLIER_CHECK_CELLS

    rng = np.random.default_rng(1)
    wide = np.column_stack([rng.uniform(0, 150, (2000, 2)), rng.uniform(0, 1, 2000)]).astype(np.float32)
    height = get_method("height")
    assert OUTLIER_CHECK_CELLS < (150 / 0.1) ** 2
    height.run(PointCloud(wide), height.make_params({"resolution": 0.1}))
    assert compiled().kernels == before, f"{compiled().kernels - before} kernels compiled after the warmup"
