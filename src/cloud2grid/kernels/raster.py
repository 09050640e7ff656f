"""Rasterization onto the 2D grid: labelled points into per-cell counts, convex polygons
into cells (conservatively).

Grid coordinates are continuous cell units: cell (i, j) is the half-open square
[i, i + 1) × [j, j + 1); ``GridSpec.world_to_grid`` gives them for world points. Grids come
as ``geom, width, height`` (see ``cloud2grid.kernels.binning``).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba as nb
import numpy as np
import numpy.typing as npt

from cloud2grid.kernels.binning import cell_of

__all__ = ["CellCounts", "bin_labelled_points", "fill_convex", "fill_convex_polygons"]

_GROUND, _OBSTACLE, _IGNORED = 1, 2, 3


class CellCounts(NamedTuple):
    """Result of ``bin_labelled_points`` (flat arrays of width × height cells, row-major).

    Attributes:
        ground: ground points per cell.
        obstacle: obstacle points of clusters (cluster id ≥ 0) per cell.
        noise: obstacle points without a cluster (small clusters, dropped voxels) per cell.
        cluster: (N,) int32 cluster id of every point, −1 for ground, noise and the rest.
        n_outside: ground and obstacle points that fell outside the grid (relabelled IGNORED).
    """

    ground: npt.NDArray[np.int32]
    obstacle: npt.NDArray[np.int32]
    noise: npt.NDArray[np.int32]
    cluster: npt.NDArray[np.int32]
    n_outside: int


@nb.njit(cache=True, nogil=True)
def _bin(
    xyz: npt.NDArray[np.float32],
    labels: npt.NDArray[np.uint8],
    point_voxel: npt.NDArray[np.int32],
    voxel_cluster: npt.NDArray[np.int32],
    band: npt.NDArray[np.int32],
    use_band: bool,
    g: npt.NDArray[np.float64],
    width: int,
    height: int,
) -> tuple[npt.NDArray[np.int32], npt.NDArray[np.int32], npt.NDArray[np.int32], npt.NDArray[np.int32], int]:
    n = xyz.shape[0]
    ground = np.zeros(width * height, dtype=np.int32)
    obstacle = np.zeros(width * height, dtype=np.int32)
    noise = np.zeros(width * height, dtype=np.int32)
    cluster = np.full(n, -1, dtype=np.int32)
    outside = 0
    for q in range(band.shape[0] if use_band else n):
        p = band[q] if use_band else q
        lab = labels[p]
        if lab != _GROUND and lab != _OBSTACLE:
            continue
        cl = np.int32(-1)
        if lab == _OBSTACLE:
            cl = voxel_cluster[point_voxel[p]]
        cluster[p] = cl
        k = cell_of(xyz[p, 0], xyz[p, 1], g, width, height)
        if k < 0:
            labels[p] = _IGNORED
            outside += 1
            continue
        if lab == _GROUND:
            ground[k] += 1
        elif cl >= 0:
            obstacle[k] += 1
        else:
            noise[k] += 1
    return ground, obstacle, noise, cluster, outside


def bin_labelled_points(
    xyz: npt.NDArray[np.float32],
    labels: npt.NDArray[np.uint8],
    point_voxel: npt.NDArray[np.int32],
    voxel_cluster: npt.NDArray[np.int32],
    geom: npt.NDArray[np.float64],
    width: int,
    height: int,
    band: npt.NDArray[np.int32] | None = None,
) -> CellCounts:
    """Count ground, clustered-obstacle and noise points per cell, and give every point its cluster.

    Args:
        xyz: (N, 3) points, m.
        labels: (N,) uint8 ``PointLabel``; GROUND and OBSTACLE points outside the grid are
            relabelled IGNORED in place.
        point_voxel: (N,) voxel id of each OBSTACLE point (indexes ``voxel_cluster``).
        voxel_cluster: (V,) cluster id per voxel, −1 for voxels that belong to no cluster.
        geom, width, height: the grid (``GridSpec.raster()``).
        band: indices of every GROUND and OBSTACLE point (e.g. ``BandVoxels.band``), so that
            only those are visited; None = look at every point.
    """
    ground, obstacle, noise, cluster, outside = _bin(
        np.ascontiguousarray(xyz, dtype=np.float32),
        labels,
        point_voxel,
        voxel_cluster,
        np.empty(0, np.int32) if band is None else np.ascontiguousarray(band, dtype=np.int32),
        band is not None,
        geom,
        width,
        height,
    )
    return CellCounts(ground, obstacle, noise, cluster, int(outside))


@nb.njit(cache=True, nogil=True)
def fill_convex(mask: npt.NDArray[np.bool_], poly: npt.NDArray[np.float64]) -> None:
    """Set every cell of ``mask`` (height, width) that the closed convex polygon touches.

    ``poly`` is (K, 2) vertices in grid coordinates, in order (either orientation); K = 1
    (a point) and K = 2 or collinear vertices (a segment) work too. A cell (i, j) is set
    when the polygon meets [i, i + 1) × [j, j + 1) — or only touches its upper or right
    border (conservative): rows from floor(ymin) to floor(ymax), and in each row the
    columns from floor(xmin) to floor(xmax) of the polygon's part within that row's closed
    strip. O(rows × K + cells), no per-cell inside test.
    """
    height, width = mask.shape
    k = poly.shape[0]
    if k == 0:
        return
    ymin = poly[0, 1]
    ymax = poly[0, 1]
    for v in range(1, k):
        ymin = min(ymin, poly[v, 1])
        ymax = max(ymax, poly[v, 1])
    if not (math.isfinite(ymin) and math.isfinite(ymax)):
        return
    j0 = max(math.floor(ymin), 0)
    j1 = min(math.floor(ymax), height - 1)
    for j in range(j0, j1 + 1):
        lo = max(ymin, float(j))
        hi = min(ymax, float(j + 1))
        xl = np.inf
        xr = -np.inf
        for v in range(k):
            ax, ay = poly[v, 0], poly[v, 1]
            w = (v + 1) % k
            bx, by = poly[w, 0], poly[w, 1]
            if k == 1:
                bx, by = ax, ay
            # the part of edge a-b with lo <= y <= hi
            if ay == by:
                if lo <= ay <= hi:
                    xl = min(xl, ax, bx)
                    xr = max(xr, ax, bx)
                continue
            t0 = (lo - ay) / (by - ay)
            t1 = (hi - ay) / (by - ay)
            if t0 > t1:
                t0, t1 = t1, t0
            t0 = max(t0, 0.0)
            t1 = min(t1, 1.0)
            if t0 > t1:
                continue
            xa = ax + t0 * (bx - ax)
            xb = ax + t1 * (bx - ax)
            xl = min(xl, xa, xb)
            xr = max(xr, xa, xb)
        if xl > xr:
            continue
        i0 = max(math.floor(xl), 0)
        i1 = min(math.floor(xr), width - 1)
        for i in range(i0, i1 + 1):
            mask[j, i] = True


@nb.njit(cache=True, nogil=True)
def fill_convex_polygons(
    mask: npt.NDArray[np.bool_], vertices: npt.NDArray[np.float64], starts: npt.NDArray[np.int64]
) -> None:
    """``fill_convex`` for polygon p = ``vertices[starts[p]:starts[p + 1]]``, every p."""
    for p in range(starts.shape[0] - 1):
        fill_convex(mask, vertices[starts[p] : starts[p + 1]])
