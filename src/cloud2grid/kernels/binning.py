"""Point → cell binning and per-cell reductions."""

from __future__ import annotations

import math

import numba as nb
import numpy as np
import numpy.typing as npt

from cloud2grid.core.grid import GridSpec

__all__ = ["cell_indices", "scatter_max", "scatter_min"]


@nb.njit(cache=True, nogil=True)
def _cell_indices(
    xyz: npt.NDArray[np.float32],
    ox: float,
    oy: float,
    c: float,
    s: float,
    inv_res: float,
    width: int,
    height: int,
) -> npt.NDArray[np.int64]:
    n = xyz.shape[0]
    out = np.empty(n, dtype=np.int64)
    for k in range(n):
        x = xyz[k, 0]
        y = xyz[k, 1]
        z = xyz[k, 2]
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
            out[k] = -1
            continue
        dx = x - ox
        dy = y - oy
        gx = math.floor((c * dx + s * dy) * inv_res)
        gy = math.floor((-s * dx + c * dy) * inv_res)
        if gx < 0 or gy < 0 or gx >= width or gy >= height:
            out[k] = -1
        else:
            out[k] = int(gy) * width + int(gx)
    return out


def cell_indices(xyz: npt.NDArray[np.float32], spec: GridSpec) -> npt.NDArray[np.int64]:
    """(N,) flat cell index ``j * width + i`` of each point; −1 for non-finite or outside the grid."""
    return _cell_indices(
        np.ascontiguousarray(xyz, dtype=np.float32),
        spec.origin_x,
        spec.origin_y,
        math.cos(spec.origin_yaw),
        math.sin(spec.origin_yaw),
        1.0 / spec.resolution,
        spec.width,
        spec.height,
    )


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
