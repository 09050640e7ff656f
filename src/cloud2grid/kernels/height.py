"""Height-band classification fused with per-cell accumulation (one pass over the points).

The per-cell statistics — obstacle and ground counts, highest and lowest height above
ground — merge associatively (add, add, max, min), so a cloud can be reduced in any number
of chunks into the same arrays: ``accumulate_height`` adds one chunk in place, and the
one-pass ``classify_height`` is the same loop over the whole cloud.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np
import numpy.typing as npt

from cloud2grid.kernels.binning import cell_of

__all__ = ["HEIGHT_LABELS", "accumulate_height", "classify_height"]

# PointLabel values, repeated here as plain ints for the compiled loop
_INVALID, _GROUND, _OBSTACLE, _IGNORED = 0, 1, 2, 3
#: length of the per-label count array (the PointLabel values 0..4)
HEIGHT_LABELS = 5


@nb.njit(cache=True, nogil=True)
def _accumulate(
    xyz: npt.NDArray[np.float32],
    keep: npt.NDArray[np.bool_],
    geom: npt.NDArray[np.float64],
    width: int,
    height: int,
    ground_z: float,
    lo: float,
    hi: float,
    hole_depth: float,
    labels: npt.NDArray[np.uint8],
    want_labels: bool,
    n_obst: npt.NDArray[np.int32],
    n_ground: npt.NDArray[np.int32],
    hmax: npt.NDArray[np.float32],
    hmin: npt.NDArray[np.float32],
    per_label: npt.NDArray[np.int64],
) -> None:
    n = xyz.shape[0]
    c_inv = c_gnd = c_obs = c_ign = 0
    for k in range(n):
        x = xyz[k, 0]
        y = xyz[k, 1]
        z = xyz[k, 2]
        c = -1
        if keep[k] and math.isfinite(z):
            c = cell_of(x, y, geom, width, height)
        if c < 0:
            if math.isfinite(x) and math.isfinite(y) and math.isfinite(z):
                label = _IGNORED
                c_ign += 1
            else:
                label = _INVALID
                c_inv += 1
        else:
            h = z - ground_z
            if h > hi:
                label = _IGNORED
                c_ign += 1
            else:
                if h >= lo or h < -hole_depth:
                    label = _OBSTACLE
                    c_obs += 1
                    n_obst[c] += 1
                else:
                    label = _GROUND
                    c_gnd += 1
                    n_ground[c] += 1
                if math.isnan(hmax[c]) or h > hmax[c]:
                    hmax[c] = h
                if math.isnan(hmin[c]) or h < hmin[c]:
                    hmin[c] = h
        if want_labels:
            labels[k] = label
    per_label[_INVALID] += c_inv
    per_label[_GROUND] += c_gnd
    per_label[_OBSTACLE] += c_obs
    per_label[_IGNORED] += c_ign


def accumulate_height(
    xyz: npt.NDArray[np.float32],
    keep: npt.NDArray[np.bool_],
    geom: npt.NDArray[np.float64],
    width: int,
    height: int,
    ground_z: float,
    min_obstacle_height: float,
    max_obstacle_height: float,
    hole_depth: float,
    n_obstacle: npt.NDArray[np.int32],
    n_ground: npt.NDArray[np.int32],
    hmax: npt.NDArray[np.float32],
    hmin: npt.NDArray[np.float32],
    per_label: npt.NDArray[np.int64],
    labels: npt.NDArray[np.uint8] | None = None,
) -> None:
    """Label each point by its height above ground and add it to the per-cell statistics, in place.

    Args:
        xyz: (N, 3) float32 points in a z-up frame, m.
        keep: (N,) False for points excluded beforehand (range limits): labelled ignored,
            or invalid when non-finite.
        geom, width, height: the grid (``kernels.binning``); points outside are ignored.
        ground_z, min_obstacle_height, max_obstacle_height: the band, m.
        hole_depth: points deeper than this below ground are obstacles, m (inf = off).
        n_obstacle, n_ground: (cells,) int32 counts, incremented.
        hmax, hmin: (cells,) float32 highest / lowest height above ground, NaN = none yet.
        per_label: (HEIGHT_LABELS,) int64 points per PointLabel, incremented.
        labels: (N,) uint8 filled with each point's PointLabel when given.
    """
    want = labels is not None
    out = labels if labels is not None else np.empty(0, dtype=np.uint8)
    _accumulate(
        np.ascontiguousarray(xyz, dtype=np.float32), np.ascontiguousarray(keep, dtype=np.bool_),
        geom, int(width), int(height), float(ground_z), float(min_obstacle_height),
        float(max_obstacle_height), float(hole_depth), out, want,
        n_obstacle, n_ground, hmax, hmin, per_label,
    )  # fmt: skip


def classify_height(
    xyz: npt.NDArray[np.float32],
    keep: npt.NDArray[np.bool_],
    geom: npt.NDArray[np.float64],
    width: int,
    height: int,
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
    """One pass over a whole cloud (``accumulate_height`` into fresh arrays).

    Returns:
        labels (N,) uint8 PointLabel; obstacle and ground counts per cell (int32);
        max and min height above ground per cell (float32, NaN where no point counted).
    """
    n_cells = int(width) * int(height)
    labels = np.empty(len(xyz), dtype=np.uint8)
    n_obst = np.zeros(n_cells, dtype=np.int32)
    n_ground = np.zeros(n_cells, dtype=np.int32)
    hmax = np.full(n_cells, np.nan, dtype=np.float32)
    hmin = np.full(n_cells, np.nan, dtype=np.float32)
    per_label = np.zeros(HEIGHT_LABELS, dtype=np.int64)
    accumulate_height(
        xyz, keep, geom, width, height, ground_z, min_obstacle_height, max_obstacle_height,
        hole_depth, n_obst, n_ground, hmax, hmin, per_label, labels,
    )  # fmt: skip
    return labels, n_obst, n_ground, hmax, hmin
