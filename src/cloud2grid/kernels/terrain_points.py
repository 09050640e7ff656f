"""Terrain kernels per point: below-terrain outliers, per-cell reductions on the terrain,
bilinear sampling, point labels and the lattice-to-grid transfer."""

from __future__ import annotations

import math

import numba as nb
import numpy as np
import numpy.typing as npt

from cloud2grid.kernels._arrays import (
    _GROUND,
    _IGNORED,
    _INVALID,
    _NEGATIVE,
    _OBSTACLE,
    _OVERHANG,
    F32,
    F64,
    I32,
    B,
)
from cloud2grid.kernels.binning import cell_of
from cloud2grid.kernels.terrain_cells import _cell_of

__all__ = [
    "accumulate_ground_cells",
    "bilinear",
    "binned_outliers",
    "classify_points",
    "lattice_to_grid",
    "point_outliers",
    "reduce_on_terrain",
    "run_outliers",
]


@nb.njit(cache=True, nogil=True)
def _point_outliers(
    xyz: F32, keep: B, t: F32, outlier_cell: B, ox: float, oy: float, inv_s: float, width: int,
    height: int, depth: float,
) -> B:  # fmt: skip
    n = xyz.shape[0]
    out = np.zeros(n, dtype=np.bool_)
    d = np.float32(depth)
    for k in range(n):
        if not keep[k]:
            continue
        c = _cell_of(xyz[k, 0], xyz[k, 1], xyz[k, 2], ox, oy, inv_s, 0, 0, width, height)
        if c >= 0 and outlier_cell[c] and xyz[k, 2] < t[c] - d:
            out[k] = True
    return out


def point_outliers(
    xyz: F32, keep: B, t: F32, outlier_cell: B, lattice: tuple[float, float, float],
    shape: tuple[int, int], depth: float,
) -> B:  # fmt: skip
    """(N,) the kept points that are impossible returns: in a cell flagged by the line-of-sight
    test (``outlier_cell``, ``grow_from_sensor``) and more than ``depth`` m below its terrain
    height ``t`` (float32 arithmetic: ``z < t - float32(depth)``)."""
    ox, oy, s = lattice
    h, w = shape
    return _point_outliers(
        np.ascontiguousarray(xyz, dtype=np.float32), np.ascontiguousarray(keep, dtype=np.bool_),
        np.ascontiguousarray(t, dtype=np.float32).ravel(), np.ascontiguousarray(outlier_cell, np.bool_).ravel(),
        float(ox), float(oy), 1.0 / float(s), int(w), int(h), float(depth),
    )  # fmt: skip


@nb.njit(cache=True, nogil=True)
def _binned_outliers(
    n: int, start: I32, order: I32, xyz: F32, t: F32, outlier_cell: B, depth: float
) -> B:  # fmt: skip
    out = np.zeros(n, dtype=np.bool_)
    d = np.float32(depth)
    for c in range(outlier_cell.shape[0]):
        if not outlier_cell[c]:
            continue
        lim = t[c] - d
        for p in range(start[c], start[c + 1]):
            k = order[p]
            if xyz[k, 2] < lim:
                out[k] = True
    return out


def binned_outliers(
    xyz: F32, start: I32, order: I32, t: F32, outlier_cell: B, depth: float
) -> B:  # fmt: skip
    """``point_outliers`` of the points ``bin_points`` sorted on the whole lattice (``start``,
    ``order``: the kept finite points inside it), visiting only the flagged cells' points:
    (N,) True where a point of a flagged cell lies more than ``depth`` below its height ``t``."""
    return _binned_outliers(
        int(xyz.shape[0]), start, order, xyz, np.ascontiguousarray(t, dtype=np.float32).ravel(),
        np.ascontiguousarray(outlier_cell, np.bool_).ravel(), float(depth),
    )  # fmt: skip


@nb.njit(cache=True, nogil=True)
def _run_outliers(n: int, run: I32, run_cell: I32, xyz: F32, t: F32, outlier_cell: B, depth: float) -> B:
    out = np.zeros(n, dtype=np.bool_)
    d = np.float32(depth)
    for r in range(run_cell.shape[0]):
        c = run_cell[r]
        if c < 0 or not outlier_cell[c]:
            continue
        lim = t[c] - d
        for k in range(run[r], run[r + 1]):
            if xyz[k, 2] < lim:
                out[k] = True
    return out


def run_outliers(xyz: F32, run: I32, run_cell: I32, t: F32, outlier_cell: B, depth: float) -> B:
    """``binned_outliers`` from ``stream_statistics``' runs of points in one cell (``run``,
    ``run_cell``) on the whole lattice, visiting only the flagged cells' runs."""
    return _run_outliers(
        int(xyz.shape[0]), run, run_cell, xyz, np.ascontiguousarray(t, dtype=np.float32).ravel(),
        np.ascontiguousarray(outlier_cell, np.bool_).ravel(), float(depth),
    )  # fmt: skip


@nb.njit(cache=True, inline="always")
def _lower(out: F32, c: int, v: float) -> None:
    cur = out[c]
    if math.isnan(cur) or v < cur:
        out[c] = v


@nb.njit(cache=True, inline="always")
def _higher(out: F32, c: int, v: float) -> None:
    cur = out[c]
    if math.isnan(cur) or v > cur:
        out[c] = v


@nb.njit(cache=True, nogil=True)
def _accumulate_ground_cells(
    idx: npt.NDArray[np.int64], xyz: F32, labels: npt.NDArray[np.uint8], h: F32, sensor: F32,
    hmax_labels: B, obstacle_labels: B, with_points: B, zmin: F32, zmax: F32, gmin: F32, hmax: F32,
    r2max: F32, n_obstacle: I32, n_ground: I32,
) -> None:  # fmt: skip
    ranges = r2max.shape[0] > 0 and sensor.shape[0] == 3
    counts = n_obstacle.shape[0] > 0
    for k in range(idx.shape[0]):
        c = idx[k]
        if c < 0:
            continue
        with_points[c] = True
        lab = labels[k]
        if lab in (_GROUND, _OBSTACLE):  # the points the step test looks at
            z = xyz[k, 2]
            _lower(zmin, c, z)
            _higher(zmax, c, z)
            if lab == _GROUND:
                _lower(gmin, c, z)
            if ranges:
                dx = xyz[k, 0] - sensor[0]
                dy = xyz[k, 1] - sensor[1]
                dz = xyz[k, 2] - sensor[2]
                _higher(r2max, c, dx * dx + dy * dy + dz * dz)
        if hmax_labels[lab] and math.isfinite(h[k]):
            _higher(hmax, c, h[k])
        if counts:
            if obstacle_labels[lab]:
                n_obstacle[c] += 1
            elif lab == _GROUND:
                n_ground[c] += 1


def accumulate_ground_cells(
    idx: npt.NDArray[np.int64], xyz: F32, labels: npt.NDArray[np.uint8], h: F32,
    sensor: tuple[float, float, float] | None, hmax_labels: B, obstacle_labels: B, with_points: B,
    zmin: F32, zmax: F32, gmin: F32, hmax: F32, r2max: F32, n_obstacle: I32, n_ground: I32,
) -> None:  # fmt: skip
    """In place, per map cell ``idx`` (−1 skipped) of labelled points: ``with_points`` (any point),
    ``zmin`` / ``zmax`` (lowest / highest z of ground and obstacle points), ``gmin`` (lowest
    ground point), ``hmax`` (highest finite ``h`` of the points whose label ``hmax_labels``
    flags), ``r2max`` (largest float32 squared distance of a ground / obstacle point from
    ``sensor``; skipped when empty or no sensor) and, when not empty, ``n_obstacle`` (points
    whose label ``obstacle_labels`` flags) and ``n_ground`` (ground points). Extremes are NaN
    until a value arrives. Counts add and extremes keep the first of equal values: chunks
    accumulated in input order give exactly the whole cloud's statistics."""
    _accumulate_ground_cells(
        idx, np.ascontiguousarray(xyz, dtype=np.float32), np.ascontiguousarray(labels, dtype=np.uint8),
        np.ascontiguousarray(h, dtype=np.float32),
        np.empty(0, np.float32) if sensor is None else np.asarray(sensor, dtype=np.float32),
        hmax_labels, obstacle_labels, with_points, zmin, zmax, gmin, hmax, r2max, n_obstacle, n_ground,
    )  # fmt: skip


@nb.njit(cache=True, nogil=True)
def _reduce_on_terrain(
    xyz: F32, keep: B, t: F32, grad: F32, evidence: B, outlier_cell: B, outlier_depth: float,
    width: int, height: int, ox: float, oy: float, inv_s: float, obstacle0: float, drop: float,
    top: float, require_support: bool, sensor: F64, range_noise: float, negatives: bool,
    geom: F64, gw: int, gh: int, hmax_labels: B, obstacle_labels: B, with_points: B, zmin: F32,
    zmax: F32, gmin: F32, hmax: F32, r2max: F32, n_obstacle: I32, n_ground: I32,
    per_label: npt.NDArray[np.int64], labels: npt.NDArray[np.uint8], heights: F32,
) -> tuple[int, int]:  # fmt: skip
    n = xyz.shape[0]
    s = 1.0 / inv_s
    d = np.float32(outlier_depth)
    every = keep.shape[0] == 0  # no keep mask: every point kept
    dropped = 0
    flagged = outlier_cell.shape[0] > 0
    ranges = r2max.shape[0] > 0 and sensor.shape[0] == 3
    counts = n_obstacle.shape[0] > 0
    out_labels = labels.shape[0] > 0
    out_heights = heights.shape[0] > 0
    sx = np.float32(sensor[0]) if sensor.shape[0] == 3 else np.float32(0.0)
    sy = np.float32(sensor[1]) if sensor.shape[0] == 3 else np.float32(0.0)
    sz = np.float32(sensor[2]) if sensor.shape[0] == 3 else np.float32(0.0)
    outliers = 0
    for k in range(n):
        x = xyz[k, 0]
        y = xyz[k, 1]
        z = xyz[k, 2]
        kept = True if every else keep[k]
        if not kept and math.isfinite(x) and math.isfinite(y) and math.isfinite(z):
            dropped += 1
        if kept and flagged:  # Terrain.outliers_of: an impossible return of a flagged cell
            q = _cell_of(x, y, z, ox, oy, inv_s, 0, 0, width, height)
            if q >= 0 and outlier_cell[q] and z < t[q] - d:
                kept = False
                outliers += 1
        lab, h = _label1(
            x, y, z, kept, t, grad, evidence, width, height, ox, oy, inv_s, s, obstacle0, drop, top,
            require_support, sensor, range_noise,
        )  # fmt: skip
        if lab == _NEGATIVE and not negatives:
            lab = _IGNORED
        c = -1
        if math.isfinite(z):
            c = cell_of(x, y, geom, gw, gh)
        if c < 0 and lab != _INVALID:
            lab = _IGNORED
        per_label[lab] += 1
        if out_labels:
            labels[k] = lab
        if out_heights:
            heights[k] = h
        if c < 0:
            continue
        # kernels.terrain.accumulate_ground_cells on this point
        with_points[c] = True
        if lab in (_GROUND, _OBSTACLE):
            _lower(zmin, c, z)
            _higher(zmax, c, z)
            if lab == _GROUND:
                _lower(gmin, c, z)
            if ranges:
                dx = x - sx
                dy = y - sy
                dz = z - sz
                _higher(r2max, c, dx * dx + dy * dy + dz * dz)
        if hmax_labels[lab] and math.isfinite(h):
            _higher(hmax, c, h)
        if counts:
            if obstacle_labels[lab]:
                n_obstacle[c] += 1
            elif lab == _GROUND:
                n_ground[c] += 1
    return outliers, dropped


def reduce_on_terrain(
    xyz: F32, keep: B | None, t: F32, grad: F32, evidence: B, outlier_cell: B, outlier_depth: float,
    lattice: tuple[float, float, float], shape: tuple[int, int], obstacle: float, drop: float, top: float,
    require_support: bool, sensor: tuple[float, float, float] | None, range_noise: float, negatives: bool,
    geom: F64, width: int, height: int, hmax_labels: B, obstacle_labels: B, with_points: B, zmin: F32,
    zmax: F32, gmin: F32, hmax: F32, r2max: F32, n_obstacle: I32, n_ground: I32,
    per_label: npt.NDArray[np.int64], labels: npt.NDArray[np.uint8] | None = None,
    heights: F32 | None = None,
) -> tuple[int, int]:  # fmt: skip
    """Label a cloud (or a chunk) on the terrain and accumulate it per map cell, in one pass:
    ``point_outliers`` (the kept points of ``outlier_cell`` more than ``outlier_depth`` below the
    terrain are dropped), ``classify_points`` on the rest, NEGATIVE → IGNORED unless
    ``negatives``, IGNORED outside the map grid (``geom, width, height``), then
    ``accumulate_ground_cells`` into the per-cell arrays and the per-label counts
    (``per_label``). ``labels`` / ``heights`` (N,): the points' labels and heights above the
    terrain, when given. ``keep`` None: every point kept. Returns the number of outliers and of
    finite points not kept. Exactly those functions one after the other; chunks in input order
    give the whole cloud's statistics."""
    ox, oy, s = lattice
    h, w = shape
    g = np.ascontiguousarray(grad, np.float32).reshape(2, -1)
    outliers, dropped = (
        _reduce_on_terrain(
            np.ascontiguousarray(xyz, dtype=np.float32),
            np.empty(0, np.bool_) if keep is None else np.ascontiguousarray(keep, dtype=np.bool_),
            np.ascontiguousarray(t, dtype=np.float32).ravel(), g,
            np.ascontiguousarray(evidence, dtype=np.bool_).ravel(),
            np.ascontiguousarray(outlier_cell, dtype=np.bool_).ravel()
            if np.any(outlier_cell) else np.empty(0, np.bool_),
            float(outlier_depth), int(w), int(h), float(ox), float(oy), 1.0 / float(s), float(obstacle),
            float(drop), float(top), bool(require_support),
            np.empty(0) if sensor is None else np.asarray(sensor, dtype=np.float64), float(range_noise),
            bool(negatives), geom, int(width), int(height), hmax_labels, obstacle_labels, with_points,
            zmin, zmax, gmin, hmax, r2max, n_obstacle, n_ground, per_label,
            np.empty(0, np.uint8) if labels is None else labels,
            np.empty(0, np.float32) if heights is None else heights,
        )
    )  # fmt: skip
    return int(outliers), int(dropped)


@nb.njit(cache=True, inline="always")
def _bilinear1(t: F32, width: int, height: int, gx: float, gy: float) -> float:
    """Bilinear height at lattice coordinates (cell centres at i + 0.5); unknown corners are left
    out (weights renormalized); NaN when all four are unknown."""
    fx = gx - 0.5
    fy = gy - 0.5
    i0 = math.floor(fx)
    j0 = math.floor(fy)
    ax = fx - i0
    ay = fy - j0
    ia = min(max(i0, 0), width - 1)
    ib = min(max(i0 + 1, 0), width - 1)
    ja = min(max(j0, 0), height - 1) * width
    jb = min(max(j0 + 1, 0), height - 1) * width
    v00 = t[ja + ia]
    v10 = t[ja + ib]
    v01 = t[jb + ia]
    v11 = t[jb + ib]
    w00 = (1.0 - ax) * (1.0 - ay)
    w10 = ax * (1.0 - ay)
    w01 = (1.0 - ax) * ay
    w11 = ax * ay
    if math.isfinite(v00) and math.isfinite(v10) and math.isfinite(v01) and math.isfinite(v11):
        return float(w00 * v00 + w10 * v10 + w01 * v01 + w11 * v11)
    wsum = 0.0
    vsum = 0.0
    if math.isfinite(v00):
        wsum += w00
        vsum += w00 * v00
    if math.isfinite(v10):
        wsum += w10
        vsum += w10 * v10
    if math.isfinite(v01):
        wsum += w01
        vsum += w01 * v01
    if math.isfinite(v11):
        wsum += w11
        vsum += w11 * v11
    if wsum <= 1e-6:
        return np.nan
    return vsum / wsum


@nb.njit(cache=True, inline="always")
def _ground1(t: F32, grad: F32, width: int, height: int, gx: float, gy: float, s: float) -> float:
    """Terrain height at lattice coordinates: the cell's own plane where it has one (observed
    ground: a step between two cells stays a step), else bilinear between cell centres."""
    i = min(int(gx), width - 1)
    j = min(int(gy), height - 1)
    c = j * width + i
    if grad.shape[1] == t.shape[0]:
        a = grad[0, c]
        b = grad[1, c]
        if math.isfinite(a) and math.isfinite(b) and math.isfinite(t[c]):
            return float(t[c] + a * (gx - i - 0.5) * s + b * (gy - j - 0.5) * s)
    return _bilinear1(t, width, height, gx, gy)


@nb.njit(cache=True, nogil=True)
def _bilinear(t: F32, grad: F32, width: int, height: int, ox: float, oy: float, inv_s: float, xy: F32) -> F32:
    n = xy.shape[0]
    out = np.full(n, np.nan, dtype=np.float32)
    s = 1.0 / inv_s
    for k in range(n):
        gx = (xy[k, 0] - ox) * inv_s
        gy = (xy[k, 1] - oy) * inv_s
        if gx >= 0.0 and gy >= 0.0 and gx < width and gy < height:
            out[k] = _ground1(t, grad, width, height, gx, gy, s)
    return out


def _gradients(grad: F32 | None) -> F32:
    """(2, cells) float32 plane gradients for the kernels, or (2, 0) for none."""
    if grad is None:
        return np.empty((2, 0), np.float32)
    return np.ascontiguousarray(grad, np.float32).reshape(2, -1)


def bilinear(
    t: F32, lattice: tuple[float, float, float], shape: tuple[int, int], xy: F32, grad: F32 | None = None
) -> F32:
    """(N,) terrain height at the points' (x, y) (columns 0 and 1 of ``xy``): on the cell's own
    plane where ``grad`` ((2, cells) ∂z/∂x, ∂z/∂y, NaN = none) gives one, else bilinear between
    cell centres; NaN off the lattice or where the four nearest cells are unknown."""
    ox, oy, s = lattice
    h, w = shape
    g = _gradients(grad)
    return _bilinear(
        np.ascontiguousarray(t, dtype=np.float32).ravel(), g, int(w), int(h), float(ox), float(oy),
        1.0 / float(s), np.ascontiguousarray(xy, dtype=np.float32),
    )  # fmt: skip


@nb.njit(cache=True, inline="always")
def _label1(
    x: float, y: float, z: float, kept: bool, t: F32, grad: F32, evidence: B, width: int, height: int,
    ox: float, oy: float, inv_s: float, s: float, obstacle0: float, drop: float, top: float,
    require_support: bool, sensor: F64, range_noise: float,
) -> tuple[int, float]:  # fmt: skip
    """(label, height above the terrain or NaN) of one point (``classify_points``' rule)."""
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
        return _INVALID, np.nan
    gx = (x - ox) * inv_s
    gy = (y - oy) * inv_s
    if not kept or not (gx >= 0.0 and gy >= 0.0 and gx < width and gy < height):
        return _IGNORED, np.nan
    g = _ground1(t, grad, width, height, gx, gy, s)
    if not math.isfinite(g):
        return _IGNORED, np.nan
    h = z - g
    obstacle = obstacle0
    if sensor.shape[0] == 3:  # three standard deviations of a range-squared noise
        obstacle = max(
            obstacle0,
            3.0 * range_noise * ((x - sensor[0]) ** 2 + (y - sensor[1]) ** 2 + (z - sensor[2]) ** 2),
        )
    if h > top:
        return _OVERHANG, h
    if h > obstacle:
        return _OBSTACLE, h
    if h < -drop:
        return _NEGATIVE, h
    if require_support and not evidence[int(gy) * width + int(gx)]:
        return _OBSTACLE, h
    return _GROUND, h


@nb.njit(cache=True, nogil=True)
def _classify_points(
    xyz: F32, keep: B, t: F32, grad: F32, evidence: B, width: int, height: int, ox: float, oy: float,
    inv_s: float, obstacle0: float, drop: float, top: float, require_support: bool, sensor: F64,
    range_noise: float,
) -> tuple[npt.NDArray[np.uint8], F32]:  # fmt: skip
    n = xyz.shape[0]
    s = 1.0 / inv_s
    labels = np.empty(n, dtype=np.uint8)
    hat = np.full(n, np.nan, dtype=np.float32)
    for k in range(n):
        lab, h = _label1(
            xyz[k, 0], xyz[k, 1], xyz[k, 2], keep[k], t, grad, evidence, width, height, ox, oy, inv_s, s,
            obstacle0, drop, top, require_support, sensor, range_noise,
        )  # fmt: skip
        labels[k] = lab
        if lab != _INVALID and lab != _IGNORED:
            hat[k] = h
    return labels, hat


def classify_points(
    xyz: F32, keep: B, t: F32, evidence: B, lattice: tuple[float, float, float],
    shape: tuple[int, int], obstacle: float, drop: float, top: float, require_support: bool,
    grad: F32 | None = None, sensor: tuple[float, float, float] | None = None, range_noise: float = 0.0,
) -> tuple[npt.NDArray[np.uint8], F32]:  # fmt: skip
    """Label points by their height h above the terrain (``bilinear``: the cell's own plane where
    ``grad`` gives one, else bilinear between cell centres).

    ``h > top`` → overhang (above the clearance band); ``h > obstacle`` → obstacle; ``h < −drop``
    → negative (below the ground: a hole); otherwise ground — or, with ``require_support``,
    obstacle when the point's cell holds no ground evidence (the ground there was not seen, so
    the point cannot be shown to be ground). Points not kept, off the lattice or over unknown
    terrain are ignored; non-finite ones invalid.

    With a ``sensor`` position the obstacle height is at least 3 × ``range_noise`` × range² (m):
    a depth camera's noise grows with the square of the range.

    Returns labels (N,) uint8 (PointLabel values) and h (N,) float32 (NaN where not computed).
    """
    ox, oy, s = lattice
    h, w = shape
    g = _gradients(grad)
    return _classify_points(
        np.ascontiguousarray(xyz, dtype=np.float32), np.ascontiguousarray(keep, dtype=np.bool_),
        np.ascontiguousarray(t, dtype=np.float32).ravel(), g,
        np.ascontiguousarray(evidence, dtype=np.bool_).ravel(), int(w), int(h), float(ox), float(oy),
        1.0 / float(s), float(obstacle), float(drop), float(top), bool(require_support),
        np.empty(0) if sensor is None else np.asarray(sensor, dtype=np.float64), float(range_noise),
    )  # fmt: skip


@nb.njit(cache=True, nogil=True)
def _to_grid(
    t: F32, lw: int, lh: int, ox: float, oy: float, inv_s: float, geom: F64, width: int, height: int,
    mode: int,
) -> F32:  # fmt: skip
    out = np.full(width * height, np.nan, dtype=np.float32)
    c = geom[2]
    sn = geom[3]
    res = 1.0 / geom[4]
    for j in range(height):
        for i in range(width):
            u = (i + 0.5) * res
            v = (j + 0.5) * res
            x = geom[0] + c * u - sn * v
            y = geom[1] + sn * u + c * v
            gx = (x - ox) * inv_s
            gy = (y - oy) * inv_s
            if not (gx >= 0.0 and gy >= 0.0 and gx < lw and gy < lh):
                continue
            if mode == 1:
                out[j * width + i] = _bilinear1(t, lw, lh, gx, gy)
            elif mode == 0:
                out[j * width + i] = t[int(gy) * lw + int(gx)]
            else:  # the largest of the four cells whose centres surround the point
                i0 = math.floor(gx - 0.5)
                j0 = math.floor(gy - 0.5)
                v = -np.inf
                for jj in range(max(j0, 0), min(j0 + 2, lh)):
                    for ii in range(max(i0, 0), min(i0 + 2, lw)):
                        w = t[jj * lw + ii]
                        if w > v:
                            v = w
                if v > -np.inf:
                    out[j * width + i] = v
    return out


def lattice_to_grid(
    values: F32, lattice: tuple[float, float, float], shape: tuple[int, int], geom: F64, width: int,
    height: int, mode: int,
) -> F32:  # fmt: skip
    """(height * width,) a lattice layer at the centres of a grid's cells (``geom, width, height``,
    ``kernels.binning``): mode 0 = the lattice cell the centre falls in, 1 = bilinear between
    lattice cell centres, 2 = the largest of the four lattice cells around the centre; NaN off the
    lattice."""
    ox, oy, s = lattice
    lh, lw = shape
    return _to_grid(
        np.ascontiguousarray(values, dtype=np.float32).ravel(), int(lw), int(lh), float(ox), float(oy),
        1.0 / float(s), geom, int(width), int(height), int(mode),
    )  # fmt: skip
