"""Fused height-band classification and per-cell accumulation (one pass over the points)."""

from __future__ import annotations

import math

import numba as nb
import numpy as np
import numpy.typing as npt

__all__ = ["classify_height"]

# PointLabel values, repeated here as plain ints for the compiled loop
_INVALID, _GROUND, _OBSTACLE, _IGNORED = 0, 1, 2, 3


@nb.njit(cache=True, nogil=True)
def _classify_height(
    xyz: npt.NDArray[np.float32],
    idx: npt.NDArray[np.int64],
    keep: npt.NDArray[np.bool_],
    n_cells: int,
    ground_z: float,
    lo: float,
    hi: float,
    hole_depth: float,
) -> tuple[
    npt.NDArray[np.uint8],
    npt.NDArray[np.int32],
    npt.NDArray[np.int32],
    npt.NDArray[np.float32],
    npt.NDArray[np.float32],
]:
    n = xyz.shape[0]
    labels = np.empty(n, dtype=np.uint8)
    n_obst = np.zeros(n_cells, dtype=np.int32)
    n_ground = np.zeros(n_cells, dtype=np.int32)
    hmax = np.full(n_cells, np.nan, dtype=np.float32)
    hmin = np.full(n_cells, np.nan, dtype=np.float32)
    for k in range(n):
        c = idx[k]
        if c < 0 or not keep[k]:
            finite = math.isfinite(xyz[k, 0]) and math.isfinite(xyz[k, 1]) and math.isfinite(xyz[k, 2])
            labels[k] = _IGNORED if finite else _INVALID
            continue
        h = xyz[k, 2] - ground_z
        if h > hi:
            labels[k] = _IGNORED
            continue
        if h >= lo or h < -hole_depth:
            labels[k] = _OBSTACLE
            n_obst[c] += 1
        else:
            labels[k] = _GROUND
            n_ground[c] += 1
        if math.isnan(hmax[c]) or h > hmax[c]:
            hmax[c] = h
        if math.isnan(hmin[c]) or h < hmin[c]:
            hmin[c] = h
    return labels, n_obst, n_ground, hmax, hmin


def classify_height(
    xyz: npt.NDArray[np.float32],
    idx: npt.NDArray[np.int64],
    keep: npt.NDArray[np.bool_],
    n_cells: int,
    ground_z: float,
    min_obstacle_height: float,
    max_obstacle_height: float,
    hole_depth: float = math.inf,
) -> tuple[
    npt.NDArray[np.uint8],
    npt.NDArray[np.int32],
    npt.NDArray[np.int32],
    npt.NDArray[np.float32],
    npt.NDArray[np.float32],
]:
    """Label each point by its height above ground and accumulate per cell.

    Args:
        xyz: (N, 3) points in a z-up frame, m.
        idx: (N,) flat cell index, −1 for non-finite points or points outside the grid.
        keep: (N,) False for points excluded beforehand (range limits): labelled
            ignored, or invalid when non-finite.
        n_cells: number of grid cells.
        ground_z, min_obstacle_height, max_obstacle_height: the band, m.
        hole_depth: points deeper than this below ground are obstacles, m (inf = off).

    Returns:
        labels (N,) uint8 PointLabel; obstacle and ground counts per cell (int32);
        max and min height above ground per cell (float32, NaN where no point counted).
    """
    return _classify_height(
        np.ascontiguousarray(xyz, dtype=np.float32),
        idx,
        keep,
        n_cells,
        float(ground_z),
        float(min_obstacle_height),
        float(max_obstacle_height),
        float(hole_depth),
    )
