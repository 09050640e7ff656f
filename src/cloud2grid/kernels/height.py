"""Height-band classification and per-cell accumulation, in two streaming passes.

``_labels`` is branch-free over the points (it vectorizes: labels and cell indices at memory
speed); ``_scatter`` adds the labelled points to the (small) per-cell arrays. The per-cell
statistics — obstacle and ground counts, highest and lowest height above ground — merge
associatively (add, add, max, min), so a cloud can be reduced in any number of chunks into
the same arrays: ``accumulate_height`` adds one chunk in place; ``height_grid`` is one pass
over a whole cloud into fresh arrays.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba as nb
import numpy as np
import numpy.typing as npt

from cloud2grid.kernels.points import range_limits

__all__ = ["HEIGHT_LABELS", "HeightCells", "accumulate_height", "height_grid"]

# PointLabel values, repeated here as plain ints for the compiled loops
_INVALID, _GROUND, _OBSTACLE, _IGNORED = 0, 1, 2, 3
#: length of the per-label count array (the PointLabel values 0..4)
HEIGHT_LABELS = 5


@nb.njit(cache=True, nogil=True, error_model="numpy")
def _labels(
    flat: npt.NDArray[np.float32],
    geom: npt.NDArray[np.float64],
    width: int,
    height: int,
    limits: npt.NDArray[np.float64],
    band: npt.NDArray[np.float64],
    labels: npt.NDArray[np.uint8],
) -> npt.NDArray[np.int32]:
    """Label (into ``labels``) and flat cell of every point, branch-free (counters would stop it
    vectorizing: points not counted in a cell get a negative code instead). ``limits``: see
    ``points.range_limits``; ``band`` = [ground_z, lo, hi, hole_depth]."""
    ox = np.float32(limits[0])
    oy = np.float32(limits[1])
    oz = np.float32(limits[2])
    rmin2 = np.float32(limits[3])
    rmax2 = np.float32(limits[4])
    ranged = rmin2 > 0 or rmax2 < np.inf
    ground_z, lo, hi, hole = band[0], band[1], band[2], band[3]
    gx0, gy0, gc, gs, ginv, gi0, gj0 = geom[0], geom[1], geom[2], geom[3], geom[4], geom[5], geom[6]
    wmax = float(width - 1)
    hmax = float(height - 1)
    w32 = np.int32(width)
    n = flat.shape[0] // 3
    cells = np.empty(n, dtype=np.int32)
    for k in range(n):
        x = flat[3 * k]
        y = flat[3 * k + 1]
        z = flat[3 * k + 2]
        finite = math.isfinite(x) & math.isfinite(y) & math.isfinite(z)
        in_range = finite
        if ranged:  # loop-invariant: the compiler keeps two loops
            dx = x - ox
            dy = y - oy
            dz = z - oz
            r2 = dx * dx + dy * dy + dz * dz
            in_range = finite & (r2 >= rmin2) & (r2 <= rmax2)
        # kernels.binning.cell_of, written out branch-free
        ddx = x - gx0
        ddy = y - gy0
        fx = (gc * ddx + gs * ddy) * ginv - gi0
        fy = (-gs * ddx + gc * ddy) * ginv - gj0
        inside = (fx >= 0.0) & (fy >= 0.0) & (fx < width) & (fy < height)
        h = z - ground_z
        counted = in_range & inside & (h <= hi)
        obstacle = counted & ((h >= lo) | (h < -hole))
        ground = counted & ~obstacle
        # INVALID 0, GROUND 1, OBSTACLE 2, IGNORED 3
        labels[k] = np.uint8(finite) * (np.uint8(3) - np.uint8(2) * np.uint8(ground) - np.uint8(obstacle))
        c = np.int32(min(max(fy, 0.0), hmax)) * w32 + np.int32(min(max(fx, 0.0), wmax))
        # not counted: −1 non-finite, −2 out of range, −3 in range (outside the grid or the band)
        cells[k] = c if counted else np.int32(-1) - np.int32(finite) - np.int32(in_range)
    return cells


@nb.njit(cache=True, nogil=True, error_model="numpy")
def _scatter(
    flat: npt.NDArray[np.float32],
    labels: npt.NDArray[np.uint8],
    cells: npt.NDArray[np.int32],
    ground_z: float,
    n_obst: npt.NDArray[np.int32],
    n_ground: npt.NDArray[np.int32],
    top: npt.NDArray[np.float32],
    bottom: npt.NDArray[np.float32],
) -> npt.NDArray[np.int64]:
    """Add the counted points to the per-cell counts and height extremes (NaN = none yet), in
    place; returns [ground, obstacle, non-finite, out of range, in range not counted] points."""
    out = np.zeros(5, dtype=np.int64)
    for k in range(cells.shape[0]):
        c = cells[k]
        if c < 0:
            out[1 - c] += 1
            continue
        if labels[k] == _OBSTACLE:
            n_obst[c] += 1
            out[1] += 1
        else:
            n_ground[c] += 1
            out[0] += 1
        h = np.float32(flat[3 * k + 2] - ground_z)
        # selects, not branches (the heights in a cell come in random order); NaN (none yet) → h
        t = top[c]
        b = bottom[c]
        top[c] = t if t >= h else h
        bottom[c] = b if b <= h else h
    return out


def accumulate_height(
    xyz: npt.NDArray[np.float32],
    geom: npt.NDArray[np.float64],
    width: int,
    height: int,
    *,
    origin: npt.NDArray[np.float64] | None,
    range_min: float,
    range_max: float,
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
) -> int:
    """Label each point by its height above ground and add it to the per-cell statistics, in place.

    Args:
        xyz: (N, 3) float32 points in a z-up frame, m.
        geom, width, height: the grid (``kernels.binning``); points outside are ignored.
        origin: (3,) sensor origin the range limits are measured from (frame origin if None).
        range_min, range_max: finite points whose distance from ``origin`` (float32, as the
            points) lies outside [range_min, range_max] are ignored (0, inf = no limit).
        ground_z, min_obstacle_height, max_obstacle_height: the band, m: ``h = z − ground_z``;
            ``h > max`` ignored, ``h ≥ min`` obstacle, else ground.
        hole_depth: points deeper than this below ground are obstacles, m (inf = off).
        n_obstacle, n_ground: (cells,) int32 counts, incremented.
        hmax, hmin: (cells,) float32 highest / lowest height above ground, NaN = none yet.
        per_label: (HEIGHT_LABELS,) int64 points per PointLabel, incremented.
        labels: (N,) uint8 filled with each point's PointLabel when given.

    Returns:
        the number of finite points within the range limits.
    """
    pts = np.ascontiguousarray(xyz, dtype=np.float32).reshape(-1)
    band = np.array([ground_z, min_obstacle_height, max_obstacle_height, hole_depth], dtype=np.float64)
    # the labels go straight into the caller's array (no copy of N bytes afterwards)
    n = len(pts) // 3
    direct = (
        labels is not None
        and labels.dtype == np.uint8
        and labels.shape == (n,)
        and labels.flags.c_contiguous
        and labels.flags.writeable
    )
    lab = labels if direct and labels is not None else np.empty(n, dtype=np.uint8)
    cells = _labels(pts, geom, int(width), int(height), range_limits(origin, range_min, range_max), band, lab)
    c = _scatter(pts, lab, cells, float(ground_z), n_obstacle, n_ground, hmax, hmin)
    n_ground_pts, n_obst_pts, n_invalid = int(c[0]), int(c[1]), int(c[2])
    per_label[_INVALID] += n_invalid
    per_label[_GROUND] += n_ground_pts
    per_label[_OBSTACLE] += n_obst_pts
    per_label[_IGNORED] += len(lab) - n_invalid - n_ground_pts - n_obst_pts
    if labels is not None and lab is not labels:
        labels[:] = lab
    return n_ground_pts + n_obst_pts + int(c[4])


class HeightCells(NamedTuple):
    """Result of ``height_grid`` (per-cell arrays flat, row-major).

    Attributes:
        labels: (N,) uint8 PointLabel of every point.
        obstacle: (cells,) int32 obstacle points per cell.
        ground: (cells,) int32 ground points per cell.
        max_height, min_height: (cells,) float32 extremes of the counted points' height above
            ground, NaN where none counted.
        per_label: (HEIGHT_LABELS,) int64 points per label.
        in_range: finite points within the range limits.
    """

    labels: npt.NDArray[np.uint8]
    obstacle: npt.NDArray[np.int32]
    ground: npt.NDArray[np.int32]
    max_height: npt.NDArray[np.float32]
    min_height: npt.NDArray[np.float32]
    per_label: npt.NDArray[np.int64]
    in_range: int


def height_grid(
    xyz: npt.NDArray[np.float32],
    geom: npt.NDArray[np.float64],
    width: int,
    height: int,
    *,
    origin: npt.NDArray[np.float64] | None,
    range_min: float,
    range_max: float,
    ground_z: float,
    min_obstacle_height: float,
    max_obstacle_height: float,
    hole_depth: float = math.inf,
) -> HeightCells:
    """One pass over a whole cloud (``accumulate_height`` into fresh arrays)."""
    n_cells = int(width) * int(height)
    n_obst = np.zeros(n_cells, dtype=np.int32)
    n_ground = np.zeros(n_cells, dtype=np.int32)
    hmax = np.full(n_cells, np.nan, dtype=np.float32)
    hmin = np.full(n_cells, np.nan, dtype=np.float32)
    per_label = np.zeros(HEIGHT_LABELS, dtype=np.int64)
    labels = np.empty(len(xyz), dtype=np.uint8)
    in_range = accumulate_height(
        xyz, geom, width, height, origin=origin, range_min=range_min, range_max=range_max,
        ground_z=ground_z, min_obstacle_height=min_obstacle_height,
        max_obstacle_height=max_obstacle_height, hole_depth=hole_depth, n_obstacle=n_obst,
        n_ground=n_ground, hmax=hmax, hmin=hmin, per_label=per_label, labels=labels,
    )  # fmt: skip
    return HeightCells(labels, n_obst, n_ground, hmax, hmin, per_label, in_range)
