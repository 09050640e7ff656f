"""``cloud2grid warmup``: compile every kernel once, so that no later command waits for numba.

A fresh install compiles each numba kernel the first time a run needs it and caches it (the
next runs load it in milliseconds). ``make`` runs ``cloud2grid warmup`` after installing; it
runs every method and code path once on tiny synthetic inputs — the same calls the commands
make, so the cached signatures are the ones they look up.
"""

from __future__ import annotations

import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import typer

from cloud2grid.cli.app import app, handle_errors, say

__all__ = ["WARMUP_STEPS", "warm_kernels", "warmup"]


def _frame() -> Any:
    from cloud2grid.synthetic import kinect_frame

    # a small organized camera frame: compiling does not depend on the size
    return kinect_frame(width_px=80, height_px=60, fx=66.0, fy=66.0)


def _optical(cloud: Any) -> Any:
    """``cloud`` (z-up, with its camera pose) in the camera's optical frame, as a camera sends it."""
    from cloud2grid.core.cloud import PointCloud
    from cloud2grid.frames.transforms import FRAMES, invert, transform_cloud

    to_optical = FRAMES["optical"].transform.T @ invert(cloud.sensor_pose)
    opt = transform_cloud(PointCloud(cloud.xyz), to_optical)
    return PointCloud(opt.xyz, shape=cloud.shape, frame_id="camera_optical_frame")


def _run(method: str, cloud: Any, **params: Any) -> None:
    from cloud2grid.methods import get_method

    m = get_method(method)
    m.run(cloud, m.make_params({"resolution": 0.05, **params}))


def _prepare() -> None:
    from cloud2grid.frames.prepare import prepare_cloud

    frame = _frame()
    opt = _optical(frame)
    prepare_cloud(opt, frame="optical", sensor_pose=frame.sensor_pose)
    prepare_cloud(opt, frame="optical", align_ground=True)  # the camera floor search
    lidar = frame.valid()
    prepare_cloud(lidar, frame="body", align_ground=True)  # the LiDAR profile, unorganized


def _height() -> None:
    frame = _frame()
    _run("height", frame)
    _run("height", frame, max_range=3.0, extent=(0.0, -1.0, 3.0, 1.0))


def _slope() -> None:
    frame = _frame()
    _run("slope", frame)  # organized normals
    _run("slope", frame, ground_normal=(0.0, 0.1, 1.0), ground_tolerance=0.05, max_range=4.0)
    unorganized = frame.valid()
    _run("slope", unorganized, search_radius=0.15)  # radius normals on voxels
    _run("slope", unorganized, search_radius=0.15, max_nn=8, voxel_fraction=0.0)


def _fogg() -> None:
    frame = _frame()
    _run("fogg", frame, min_cluster_size=5)  # few obstacle points: keys on the way
    _run("fogg", frame, depth_max=6.0, min_cluster_size=5, footprint="convex_hull")  # mostly obstacles
    _run(
        "fogg", frame, min_cluster_size=5, voxel_frame="cloud", min_points_per_voxel=2, ground_test="normals"
    )
    _run("fogg", frame.valid(), min_cluster_size=5, ground_test="normals", normal_radius=0.15)


def _terrain() -> None:
    frame = _frame()
    lidar = frame.valid()
    for method in ("height", "slope", "fogg"):
        extra: dict[str, Any] = {"min_cluster_size": 5} if method == "fogg" else {}
        _run(method, frame, ground_model="auto", **extra)  # camera presets: the floor plane or the terrain
        _run(method, lidar, ground_model="terrain", scan_faces=True, **extra)  # LiDAR presets
        als = {"object_window": 0.3, "cell_size": 0.05}  # the airborne preset's lowest-surface filter
        _run(method, lidar, ground_model="terrain", terrain=als, require_ground_evidence=False, **extra)
    # the missing-ground test with the scan's field of view (every preset sets scan lines)
    _run("height", frame, ground_model="terrain", terrain={"scan_resolution": 0.11})
    # depth cameras (range_noise): the pooled step test and its repeated plane continuation
    _run("height", frame, ground_model="terrain", terrain={"range_noise": 0.002, "cell_size": 0.1})
    from cloud2grid.frames.terrain import TerrainParams, estimate_terrain
    from cloud2grid.kernels.faces import scan_faces
    from cloud2grid.kernels.terrain import lattice_bands, point_outliers

    scan_faces(lidar.xyz, lidar.finite_mask(), (0.0, 0.0, 1.0), 0.08)  # curbs from the scan's beams
    lattice_bands(lidar.xyz, lidar.finite_mask(), (-5.0, -5.0, 0.4), (25, 25), 8)  # a stream's partition
    for cell in (0.4, 0.02):  # both LOCAL paths: streamed (few cells per point) and sorted (many)
        estimate_terrain(frame.xyz, TerrainParams(cell_size=cell), keep=frame.finite_mask(), sensor=(0, 0, 1))
        noisy = TerrainParams(cell_size=cell, range_noise=0.002)  # the pooled step test on either path
        estimate_terrain(frame.xyz, noisy, keep=frame.finite_mask(), sensor=(0, 0, 1))
    # impossible returns below the terrain (a street scan's reflections: the scenes above have none)
    flagged = np.ones((25, 25), dtype=np.bool_)
    point_outliers(
        lidar.xyz,
        lidar.finite_mask(),
        np.zeros((25, 25), np.float32),
        flagged,
        (-5.0, -5.0, 0.4),
        (25, 25),
        0.3,
    )


def _readers() -> None:
    import cv2
    import pypcd4

    from cloud2grid.io.readers import open_chunks, read_chunks, read_cloud

    with tempfile.TemporaryDirectory(prefix="cloud2grid-warmup-") as tmp:
        png = Path(tmp) / "depth.png"
        cv2.imwrite(str(png), np.full((24, 32), 1500, np.uint16))
        read_cloud(png, intrinsics="primesense")  # depth image back-projection
        pcd = Path(tmp) / "c.pcd"
        xyz = _frame().valid().xyz
        pypcd4.PointCloud.from_xyz_points(xyz).save(pcd, encoding=pypcd4.Encoding.BINARY_COMPRESSED)  # type: ignore[attr-defined]
        with open_chunks(pcd) as chunked:  # streamed PCD
            for _ in read_chunks(chunked, 1000):
                pass
        from cloud2grid.io.pointstore import PointStore

        with PointStore(np.dtype([("xyz", np.float32, (3,))]), 1, 2, Path(tmp)) as store:  # stream partitions
            store.add(xyz[:10].copy().view(store.dtype).reshape(-1), np.arange(10, dtype=np.int64) % 2)
            store.finish()
    from cloud2grid.kernels.lzf import LZF_HISTORY, LZF_MAX_INSTRUCTION, lzf_decode_step

    # the bounded-memory LZF decoder of large binary_compressed PCDs: one literal run of 4 bytes
    src = np.zeros(64 + LZF_MAX_INSTRUCTION, dtype=np.uint8)
    src[:5] = [3, 1, 2, 3, 4]
    lzf_decode_step(src, 0, 5, True, np.empty(LZF_HISTORY + 4096, dtype=np.uint8), 0, 0)


def _fusion() -> None:
    from cloud2grid.fusion import Fuser

    frame = _frame()
    for method in ("height", "slope", "fogg"):
        fuser = Fuser({"resolution": 0.1}, method=method)
        fuser.insert(frame, np.eye(4))
        fuser.grid()
    from cloud2grid.kernels.fusion import ray_consistency

    # `fuse --holdout`: held-out rays scored against the finished map
    ray_consistency(np.zeros(16, np.int8), 4, (0.5, 0.5), np.array([[3.5, 2.5]]))


def _outliers() -> None:
    from cloud2grid.kernels.points import outside_box

    # the far-outlier check of a grid fitted over more than a million cells (LiDAR scans, big maps)
    outside_box(_frame().xyz, None, (-1.0, -1.0, 1.0, 1.0), (0.0, 0.0))


def _scoring() -> None:
    from cloud2grid.kernels.binning import cell_indices

    frame = _frame()
    cell_indices(frame.xyz, np.array([0.0, -2.0, 1.0, 0.0, 10.0, 0.0, 0.0]), 40, 40)


#: (what, how): the groups of kernels ``warmup`` compiles, in the order a user meets them
WARMUP_STEPS: tuple[tuple[str, Callable[[], None]], ...] = (
    ("frames and floor search", _prepare),
    ("height", _height),
    ("far-outlier check", _outliers),
    ("slope", _slope),
    ("fogg", _fogg),
    ("terrain ground model", _terrain),
    ("readers", _readers),
    ("fusion", _fusion),
    ("scoring", _scoring),
)


def warm_kernels(progress: Callable[[str, float], None] | None = None) -> float:
    """Run every step of ``WARMUP_STEPS`` (compiling what is not cached yet); ``progress(step,
    seconds)`` after each. Returns the total seconds."""
    t0 = time.perf_counter()
    for name, step in WARMUP_STEPS:
        t = time.perf_counter()
        step()
        if progress is not None:
            progress(name, time.perf_counter() - t)
    return time.perf_counter() - t0


@app.command()
@handle_errors
def warmup(
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="Print only the total.")] = False,
) -> None:
    """Compile every numba kernel now (make runs this after installing), so that no later
    command waits for compilation; a warm cache makes this a fraction of a second."""
    from cloud2grid.kernels._cache import cache_mode

    def show(name: str, seconds: float) -> None:
        if not quiet:
            say(f"  {name}: {seconds:.1f} s")

    total = warm_kernels(show)
    where = cache_mode() or "default"
    say(f"kernels ready in {total:.1f} s (numba cache: {where})")
