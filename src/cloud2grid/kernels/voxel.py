"""Voxel-grid downsampling with PCL ``VoxelGrid`` semantics, as one compiled hash pass.

Voxels are aligned to multiples of the leaf size from the frame origin
(PCL: ``floor(p / leaf)``); each voxel holding at least ``min_points``
points yields the centroid of its points. No np.unique, no sorting.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba as nb
import numpy as np
import numpy.typing as npt

from cloud2grid.errors import ConfigError
from cloud2grid.kernels.spatial_hash import _OFFSET, _slot_hash, pack_key

__all__ = ["Voxels", "voxelize"]


class Voxels(NamedTuple):
    """Result of ``voxelize``.

    Attributes:
        centroids: (M, 3) float32 centroid of each kept voxel, m.
        counts: (M,) int32 points per kept voxel.
        point_voxel: (N,) int64 index into ``centroids`` for every input point,
            −1 for non-finite / masked points and points of dropped voxels.
    """

    centroids: npt.NDArray[np.float32]
    counts: npt.NDArray[np.int32]
    point_voxel: npt.NDArray[np.int64]


@nb.njit(cache=True, nogil=True)
def _voxelize(
    xyz: npt.NDArray[np.float32],
    mask: npt.NDArray[np.bool_],
    use_mask: bool,
    ix: float,
    iy: float,
    iz: float,
    min_points: int,
) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.int32], npt.NDArray[np.int64], bool]:
    n = xyz.shape[0]
    size = 1
    while size < 2 * n + 2:
        size *= 2
    tmask = size - 1
    table = np.full((size, 2), -1, dtype=np.int64)  # (key, voxel) side by side: one cache line
    point_voxel = np.full(n, -1, dtype=np.int64)
    sums = np.zeros((n, 3), dtype=np.float64)
    counts = np.zeros(n, dtype=np.int32)
    n_vox = 0
    overflow = False
    for p in range(n):
        if use_mask and not mask[p]:
            continue
        x = xyz[p, 0]
        y = xyz[p, 1]
        z = xyz[p, 2]
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
            continue
        i = math.floor(x * ix)
        j = math.floor(y * iy)
        k = math.floor(z * iz)
        if i < -_OFFSET or i >= _OFFSET or j < -_OFFSET or j >= _OFFSET or k < -_OFFSET or k >= _OFFSET:
            overflow = True
            continue
        key = pack_key(i, j, k)
        s = _slot_hash(key, tmask)
        v = -1
        while True:
            kk = table[s, 0]
            if kk == key:
                v = table[s, 1]
                break
            if kk == -1:
                table[s, 0] = key
                table[s, 1] = n_vox
                v = n_vox
                n_vox += 1
                break
            s = (s + 1) & tmask
        point_voxel[p] = v
        sums[v, 0] += x
        sums[v, 1] += y
        sums[v, 2] += z
        counts[v] += 1
    remap = np.full(n_vox, -1, dtype=np.int64)
    m = 0
    for v in range(n_vox):
        if counts[v] >= min_points:
            remap[v] = m
            m += 1
    centroids = np.empty((m, 3), dtype=np.float32)
    out_counts = np.empty(m, dtype=np.int32)
    for v in range(n_vox):
        r = remap[v]
        if r >= 0:
            c = counts[v]
            centroids[r, 0] = sums[v, 0] / c
            centroids[r, 1] = sums[v, 1] / c
            centroids[r, 2] = sums[v, 2] / c
            out_counts[r] = c
    for p in range(n):
        v = point_voxel[p]
        if v >= 0:
            point_voxel[p] = remap[v]
    return centroids, out_counts, point_voxel, overflow


def voxelize(
    xyz: npt.NDArray[np.float32],
    leaf: float | tuple[float, float, float],
    *,
    min_points: int = 1,
    mask: npt.NDArray[np.bool_] | None = None,
) -> Voxels:
    """Downsample to voxel centroids.

    Args:
        xyz: (N, 3) points, m; non-finite rows are skipped.
        leaf: voxel edge, m, one value or (x, y, z).
        min_points: voxels with fewer points are dropped (PCL's minimum points per voxel).
        mask: optional (N,) selection of the points to use.
    """
    lx, ly, lz = (leaf, leaf, leaf) if isinstance(leaf, (int, float)) else leaf
    if not all(math.isfinite(v) and v > 0 for v in (lx, ly, lz)):
        raise ConfigError(f"voxel leaf sizes must be positive metres, got {(lx, ly, lz)}")
    if min_points < 1:
        raise ConfigError(f"min_points per voxel must be >= 1, got {min_points}")
    m = np.ascontiguousarray(mask, dtype=np.bool_) if mask is not None else np.empty(0, np.bool_)
    cent, counts, pv, overflow = _voxelize(
        np.ascontiguousarray(xyz, dtype=np.float32),
        m,
        mask is not None,
        1.0 / lx,
        1.0 / ly,
        1.0 / lz,
        min_points,
    )
    if overflow:
        raise ConfigError(
            f"leaf size {(lx, ly, lz)} m is too small for the cloud's extent (integer voxel indices "
            "would overflow); crop the cloud or use larger leaves"
        )
    return Voxels(cent, counts, pv)
