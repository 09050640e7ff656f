"""Point → cell binning and per-cell reductions.

A grid reaches the kernels as plain numbers: ``geom`` = (7,) float64 [origin_x, origin_y,
cos yaw, sin yaw, 1 / resolution, i0, j0] and its ``width`` × ``height`` in cells
(``GridSpec.raster()`` gives all three). Cell (i, j) is [i0 + i, i0 + i + 1) × [j0 + j,
j0 + j + 1) in grid units from the origin; flat index ``j * width + i``. i0 = j0 = 0 for a
whole grid; a tile cut from one (``GridSpec.window``) keeps the whole grid's origin and gets
its offset here, so every point falls in the same cell either way (subtracting an integer
from the grid coordinate is exact in float64, the floor commutes with it).
"""

from __future__ import annotations

import math
from typing import Any

import numba as nb
import numpy as np
import numpy.typing as npt

__all__ = ["bucket_sort", "cell_indices", "cell_of", "scatter_max", "scatter_min"]


@nb.njit(cache=True, inline="always")
def cell_of(
    x: float | np.floating[Any],
    y: float | np.floating[Any],
    geom: npt.NDArray[np.float64],
    width: int,
    height: int,
) -> int:
    """Flat cell index of the point (x, y), m; −1 outside the grid or for non-finite input."""
    dx = x - geom[0]
    dy = y - geom[1]
    gx = (geom[2] * dx + geom[3] * dy) * geom[4] - geom[5]
    gy = (-geom[3] * dx + geom[2] * dy) * geom[4] - geom[6]
    if not (gx >= 0.0 and gy >= 0.0 and gx < width and gy < height):  # NaN fails every test
        return -1
    return int(gy) * width + int(gx)  # both >= 0 here: truncation is floor


@nb.njit(cache=True, nogil=True)
def _cell_indices(
    xyz: npt.NDArray[np.float32], geom: npt.NDArray[np.float64], width: int, height: int
) -> npt.NDArray[np.int64]:
    n = xyz.shape[0]
    out = np.empty(n, dtype=np.int64)
    for k in range(n):
        if math.isfinite(xyz[k, 2]):
            out[k] = cell_of(xyz[k, 0], xyz[k, 1], geom, width, height)
        else:
            out[k] = -1
    return out


def cell_indices(
    xyz: npt.NDArray[np.float32], geom: npt.NDArray[np.float64], width: int, height: int
) -> npt.NDArray[np.int64]:
    """(N,) flat cell index ``j * width + i`` of each point; −1 for non-finite or outside the grid."""
    return _cell_indices(np.ascontiguousarray(xyz, dtype=np.float32), geom, width, height)


@nb.njit(cache=True, nogil=True)
def _scatter_extreme(
    idx: npt.NDArray[np.int64], values: npt.NDArray[np.float32], n_cells: int, sign: float
) -> npt.NDArray[np.float32]:
    out = np.full(n_cells, np.nan, dtype=np.float32)
    for k in range(idx.shape[0]):
        c = idx[k]
        if c < 0:
            continue
        v = values[k]
        cur = out[c]
        if math.isnan(cur) or sign * v > sign * cur:
            out[c] = v
    return out


def scatter_max(
    idx: npt.NDArray[np.int64], values: npt.NDArray[np.float32], n_cells: int
) -> npt.NDArray[np.float32]:
    """(n_cells,) maximum of ``values`` per cell, NaN where no index (idx < 0 skipped)."""
    return _scatter_extreme(idx, np.ascontiguousarray(values, dtype=np.float32), n_cells, 1.0)


def scatter_min(
    idx: npt.NDArray[np.int64], values: npt.NDArray[np.float32], n_cells: int
) -> npt.NDArray[np.float32]:
    """(n_cells,) minimum of ``values`` per cell, NaN where no index (idx < 0 skipped)."""
    return _scatter_extreme(idx, np.ascontiguousarray(values, dtype=np.float32), n_cells, -1.0)


@nb.njit(cache=True, nogil=True)
def _bucket_sort(
    rows: npt.NDArray[np.uint8], ids: npt.NDArray[np.int64], n_buckets: int, out: npt.NDArray[np.uint8]
) -> npt.NDArray[np.int64]:
    n = ids.shape[0]
    width = rows.shape[1]
    counts = np.zeros(n_buckets, dtype=np.int64)
    for k in range(n):
        if ids[k] >= 0:
            counts[ids[k]] += 1
    pos = np.empty(n_buckets, dtype=np.int64)
    acc = 0
    for b in range(n_buckets):
        pos[b] = acc
        acc += counts[b]
    for k in range(n):
        b = ids[k]
        if b < 0:
            continue
        p = pos[b]
        pos[b] = p + 1
        for c in range(width):
            out[p, c] = rows[k, c]
    return counts


def bucket_sort(
    rows: npt.NDArray[np.uint8], ids: npt.NDArray[np.int64], n_buckets: int, out: npt.NDArray[np.uint8]
) -> npt.NDArray[np.int64]:
    """Rows (N, width) of bytes (records) grouped by bucket ``ids`` (N,) in [0, n_buckets) into
    ``out`` (at least as many rows, same width), stable (a counting sort: within a bucket the rows
    keep their order); rows of id −1 are dropped. Returns the (n_buckets,) rows per bucket: the
    first ``counts.sum()`` rows of ``out`` are written."""
    if out.shape[0] < rows.shape[0] or out.shape[1] != rows.shape[1] or out.dtype != np.uint8:
        raise ValueError("bucket_sort needs an output of at least as many rows of the same width")
    return _bucket_sort(
        np.ascontiguousarray(rows, dtype=np.uint8),
        np.ascontiguousarray(ids, dtype=np.int64),
        int(n_buckets),
        out,
    )
