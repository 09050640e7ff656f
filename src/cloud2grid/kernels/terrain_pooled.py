"""Terrain kernels, LOCAL stage for depth cameras: the pooled step test — a plane fitted to the
depth along the ray over each cell's window, the candidate where depth noise explains it."""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from cloud2grid.kernels._arrays import F32, F64, I32

__all__ = ["pooled_ground"]

#: points per cell the pooled step test reads at most (a stride through denser cells)
POOL_SAMPLE = 16


@nb.njit(cache=True, inline="always")
def _pool_add(
    mom: F64, c: int, x: float, y: float, z: float, cx: float, cy: float, z0: float, clear: float
) -> None:
    d = z - z0
    if d > clear or d < -clear:
        return
    u = x - cx
    v = y - cy
    mom[c, 0] += 1.0
    mom[c, 1] += u
    mom[c, 2] += v
    mom[c, 3] += d
    mom[c, 4] += u * u
    mom[c, 5] += u * v
    mom[c, 6] += v * v
    mom[c, 7] += u * d
    mom[c, 8] += v * d
    mom[c, 9] += d * d


@nb.njit(cache=True, inline="always")
def _pool_window(
    c: int, mom: F64, zlow: F32, ox: float, oy: float, s: float, i0: int, j0: int, width: int, height: int,
    radius: int, ratio: float, min_points: float, min_cells: int, max_grad: float, sensor: F64,
    range_noise: float, wplane: F64, wgx: F64, wgy: F64, wfit: F64,
) -> None:  # fmt: skip
    """The plane of the window of (2 radius + 1)² cells centred on cell ``c`` (``_pooled_ground``), into
    ``wplane`` (its height at the centre, m), ``wgx``, ``wgy`` and ``wfit`` (squared rms residual along the
    rays / the noise's) where it is one surface; unchanged elsewhere."""
    i = c % width
    j = c // width
    z0 = zlow[c]
    n = su = sv = sd = suu = suv = svv = sud = svd = sdd = 0.0
    cells = 0
    for dj in range(-radius, radius + 1):
        jj = j + dj
        if jj < 0 or jj >= height:
            continue
        for di in range(-radius, radius + 1):
            ii = i + di
            if ii < 0 or ii >= width:
                continue
            q = jj * width + ii
            m = mom[q, 0]
            if m == 0.0:
                continue
            a = di * s  # the neighbour's centre and low from this cell's, m
            b = dj * s
            e = float(zlow[q]) - z0
            m0 = mom[q, 1]
            m1 = mom[q, 2]
            m2 = mom[q, 3]
            cells += 1
            n += m
            su += m0 + m * a
            sv += m1 + m * b
            sd += m2 + m * e
            suu += mom[q, 4] + 2.0 * a * m0 + m * a * a
            suv += mom[q, 5] + a * m1 + b * m0 + m * a * b
            svv += mom[q, 6] + 2.0 * b * m1 + m * b * b
            sud += mom[q, 7] + e * m0 + a * m2 + m * a * e
            svd += mom[q, 8] + e * m1 + b * m2 + m * b * e
            sdd += mom[q, 9] + 2.0 * e * m2 + m * e * e
    if n < min_points or cells < min_cells:
        return
    mu = su / n
    mv = sv / n
    md = sd / n
    cuu = suu / n - mu * mu
    cuv = suv / n - mu * mv
    cvv = svv / n - mv * mv
    cud = sud / n - mu * md
    cvd = svd / n - mv * md
    cdd = sdd / n - md * md
    # the ray from the sensor to the window's centroid: depth noise lies along it
    wx = ox + ((i + i0) + 0.5) * s + mu - sensor[0]
    wy = oy + ((j + j0) + 0.5) * s + mv - sensor[1]
    wz = z0 + md - sensor[2]
    rr = math.sqrt(wx * wx + wy * wy + wz * wz)
    if rr <= 0.0:
        return
    tx = wx / rr
    ty = wy / rr
    tz = wz / rr
    hz = math.sqrt(tx * tx + ty * ty)
    if hz > 1e-6:  # e1 level and across the ray, e2 = t x e1
        ax = -ty / hz
        ay = tx / hz
    else:
        ax = 1.0
        ay = 0.0
    bx = -tz * ay
    by = tz * ax
    bz = tx * ay - ty * ax
    # covariance in (e1, e2, t): C' = B C B^T, C over (u, v, d) (e1 has no z part)
    c11 = ax * ax * cuu + 2.0 * ax * ay * cuv + ay * ay * cvv
    c12 = ax * (bx * cuu + by * cuv + bz * cud) + ay * (bx * cuv + by * cvv + bz * cvd)
    c22 = (bx * bx * cuu + by * by * cvv + bz * bz * cdd
           + 2.0 * (bx * by * cuv + bx * bz * cud + by * bz * cvd))  # fmt: skip
    c13 = ax * (tx * cuu + ty * cuv + tz * cud) + ay * (tx * cuv + ty * cvv + tz * cvd)
    c23 = (bx * (tx * cuu + ty * cuv + tz * cud) + by * (tx * cuv + ty * cvv + tz * cvd)
           + bz * (tx * cud + ty * cvd + tz * cdd))  # fmt: skip
    c33 = (tx * tx * cuu + ty * ty * cvv + tz * tz * cdd
           + 2.0 * (tx * ty * cuv + tx * tz * cud + ty * tz * cvd))  # fmt: skip
    det = c11 * c22 - c12 * c12
    if det <= 1e-12:
        return
    beta = (c13 * c22 - c23 * c12) / det  # depth along the ray = beta e1 + gamma e2 + const
    gamma = (c23 * c11 - c13 * c12) / det
    res = (c33 - beta * c13 - gamma * c23) * n / (n - 3.0)
    sigma = range_noise * rr * rr
    if not (res <= ratio * ratio * sigma * sigma):
        return  # more than the depth noise off one plane: a step, a rock, a box
    nx = tx - beta * ax - gamma * bx  # the plane's normal in the world frame
    ny = ty - beta * ay - gamma * by
    nz = tz - gamma * bz
    if abs(nz) < 1e-6:
        return
    px = -nx / nz
    py = -ny / nz
    if px * px + py * py > max_grad * max_grad:
        return
    wplane[c] = z0 + md - px * mu - py * mv  # the window's plane at its centre
    wgx[c] = px
    wgy[c] = py
    wfit[c] = res / (sigma * sigma)


@nb.njit(cache=True, nogil=True)
def _pooled_ground(
    pts: F32, start: I32, run: I32, run_cell: I32, count: I32, zlow: F32, zc: F32, gx: F32, gy: F32,
    ox: float, oy: float, s: float, i0: int, j0: int, width: int, height: int, clear: float, radius: int,
    ratio: float, min_points: float, min_cells: int, max_grad: float, sensor: F64, range_noise: float,
    min_noise: float, shift: int, shift_ratio: float, own_sigmas: float,
) -> F32:  # fmt: skip
    nc = width * height
    level = np.full(nc, np.nan, dtype=np.float32)
    # the cells to test: where the depth noise exceeds min_noise (nearer, the cell's own tests see
    # through it), and the cells of their windows, whose moments they need
    test = np.zeros(nc, dtype=np.bool_)
    need = np.zeros(nc, dtype=np.bool_)
    for c in range(nc):
        z0 = zlow[c]
        if not math.isfinite(z0):
            continue
        i = c % width
        j = c // width
        dx = ox + ((i + i0) + 0.5) * s - sensor[0]
        dy = oy + ((j + j0) + 0.5) * s - sensor[1]
        dz = z0 - sensor[2]
        if range_noise * (dx * dx + dy * dy + dz * dz) < min_noise:
            continue
        test[c] = True
        for jj in range(max(0, j - radius), min(height, j + radius + 1)):
            for ii in range(max(0, i - radius), min(width, i + radius + 1)):
                need[jj * width + ii] = True
    # n Σu Σv Σd Σuu Σuv Σvv Σud Σvd Σdd of the points near each needed cell's low; a dense cell is
    # read at a stride (its k-th point in input order for k = 0, stride, 2 stride, ...): POOL_SAMPLE
    # points of a cell are plenty for a window
    mom = np.zeros((nc, 10), dtype=np.float64)
    if run.shape[0] == 0:  # points sorted by cell (bin_points)
        for c in range(nc):
            z0 = zlow[c]
            if not need[c] or not math.isfinite(z0):
                continue
            cx = ox + ((c % width + i0) + 0.5) * s
            cy = oy + ((c // width + j0) + 0.5) * s
            stride = max((start[c + 1] - start[c] + POOL_SAMPLE - 1) // POOL_SAMPLE, 1)
            for p in range(start[c], start[c + 1], stride):
                _pool_add(mom, c, pts[p, 0], pts[p, 1], pts[p, 2], cx, cy, z0, clear)
    else:  # the points in input order, in runs of one cell (stream_statistics): the same points
        ahead = np.zeros(nc, dtype=np.int32)  # points of the cell before its next sample
        centre = np.empty((nc, 2))  # each needed cell's centre and stride, once (not per run)
        strides = np.ones(nc, dtype=np.int32)
        for c in range(nc):
            if need[c]:
                centre[c, 0] = ox + ((c % width + i0) + 0.5) * s
                centre[c, 1] = oy + ((c // width + j0) + 0.5) * s
                strides[c] = max((count[c] + POOL_SAMPLE - 1) // POOL_SAMPLE, 1)
        for r in range(run_cell.shape[0]):
            c = run_cell[r]
            if c < 0 or not need[c]:
                continue
            a = run[r] + ahead[c]
            b = run[r + 1]
            if a >= b:
                ahead[c] = a - b
                continue
            z0 = zlow[c]
            cx = centre[c, 0]
            cy = centre[c, 1]
            stride = strides[c]
            p = a
            while p < b:
                _pool_add(mom, c, pts[p, 0], pts[p, 1], pts[p, 2], cx, cy, z0, clear)
                p += stride
            ahead[c] = p - b
    wplane = np.full(nc, np.nan, dtype=np.float64)  # the window's plane at its centre cell's centre, m
    wgx = np.zeros(nc, dtype=np.float64)
    wgy = np.zeros(nc, dtype=np.float64)
    wfit = np.full(nc, np.inf, dtype=np.float64)  # its squared rms residual / the noise's
    for c in range(nc):  # the tested cells' windows
        if test[c] and mom[c, 0] > 0.0:
            _pool_window(c, mom, zlow, ox, oy, s, i0, j0, width, height, radius, ratio, min_points,
                         min_cells, max_grad, sensor, range_noise, wplane, wgx, wgy, wfit)  # fmt: skip
    # a tested cell's candidate: its own window's plane if that is one surface, else (a rock or a box
    # beside it) the best-fitting one surface among the windows of the tested cells up to shift cells
    # away (each holds the cell) that fits within shift_ratio x the noise (the best of (2 shift + 1)²
    # windows: a stricter bound, lest a window across a step pass by chance) and on whose plane the
    # cell's own points lie within own_sigmas x their height noise (rms)
    shift_fit = shift_ratio * shift_ratio
    for c in range(nc):
        if not test[c] or mom[c, 0] == 0.0:
            continue
        if math.isfinite(wplane[c]):  # its own window is one surface
            level[c] = wplane[c]
            zc[c] = wplane[c]
            gx[c] = wgx[c]
            gy[c] = wgy[c]
            continue
        if shift == 0:
            continue
        i = c % width
        j = c // width
        m = mom[c, 0]
        z0 = float(zlow[c])
        rx = ox + ((i + i0) + 0.5) * s + mom[c, 1] / m - sensor[0]  # the ray to the cell's centroid
        ry = oy + ((j + j0) + 0.5) * s + mom[c, 2] / m - sensor[1]
        rz = z0 + mom[c, 3] / m - sensor[2]
        r2 = rx * rx + ry * ry + rz * rz
        rn = math.sqrt(r2)
        best = -1
        fit = np.inf
        for jj in range(max(0, j - shift), min(height, j + shift + 1)):
            for ii in range(max(0, i - shift), min(width, i + shift + 1)):
                q = jj * width + ii
                if not (math.isfinite(wplane[q]) and wfit[q] <= shift_fit and wfit[q] < fit):
                    continue
                pa = wgx[q]
                pb = wgy[q]
                # the window's plane at this cell's centre, from its low; the squared offsets of the
                # cell's points off it (moments) against their noise off the plane: the range noise's
                # component along the plane's normal, in height
                e = wplane[q] - pa * ((ii - i) * s) - pb * ((jj - j) * s) - z0
                ss = (mom[c, 9] + m * e * e + pa * pa * mom[c, 4] + pb * pb * mom[c, 6]
                      - 2.0 * e * mom[c, 3] - 2.0 * pa * mom[c, 7] - 2.0 * pb * mom[c, 8]
                      + 2.0 * e * pa * mom[c, 1] + 2.0 * e * pb * mom[c, 2]
                      + 2.0 * pa * pb * mom[c, 5])  # fmt: skip
                sz = range_noise * r2 * abs(rz - pa * rx - pb * ry) / rn
                if ss <= own_sigmas * own_sigmas * sz * sz * m:
                    fit = wfit[q]
                    best = q
        if best < 0:
            continue
        a = ((best % width) - i) * s  # the window's centre from this cell's, m
        b = ((best // width) - j) * s
        zp = wplane[best] - wgx[best] * a - wgy[best] * b
        level[c] = zp
        zc[c] = zp
        gx[c] = wgx[best]
        gy[c] = wgy[best]
    return level


def pooled_ground(
    zlow: F32, zc: F32, gx: F32, gy: F32, lattice: tuple[float, float, float], shape: tuple[int, int],
    clear: float, radius: int, ratio: float, min_points: float, min_cells: int, max_grad: float,
    sensor: tuple[float, float, float], range_noise: float, min_noise: float = 0.0,
    offset: tuple[int, int] = (0, 0), shift: int = 0, shift_ratio: float = 1.0, own_sigmas: float = 2.0,
    *, sorted_xyz: F32 | None = None, start: I32 | None = None,
    xyz: F32 | None = None, runs: tuple[I32, I32] | None = None, count: I32 | None = None,
) -> F32:  # fmt: skip
    """In place: the ground candidate (``zc``, gradient ``gx``, ``gy``) of each cell whose window of
    (2 ``radius`` + 1)² cells holds points that lie on one plane within the depth noise becomes that
    plane — the pooled step test for sensors whose noise lies along the ray and grows with the
    square of the range (depth cameras: ``range_noise`` m per m²).

    Per cell window: the points within ``clear`` m of their cell's robust low (at least
    ``min_points``, in at least ``min_cells`` cells; at most POOL_SAMPLE per cell, at a stride), a
    plane fitted to their depth along the ray from ``sensor`` to the window's centroid (the noise's
    direction: no regression dilution); the window is one surface when the rms residual is at most
    ``ratio`` × range_noise × range² — pooled over some 50 points the noise averages out, while a
    curb, a rock or a box leaves a systematic residual of its own size (the per-cell tests on 2
    points per cell cannot tell them from noise). The candidate is the plane's height at the cell
    centre, its gradient at most ``max_grad``. Only cells whose noise (at the centre, at the robust
    low) is at least ``min_noise`` m are tested: nearer, the cell's own tests see through the noise.
    A cell whose own window is not one surface (a rock, a box beside it) takes the best-fitting one
    among the windows of the tested cells up to ``shift`` cells away (they hold it too) that fit within
    ``shift_ratio`` × the noise (stricter: the best of (2 shift + 1)² windows) and on whose plane the
    cell's own points lie within ``own_sigmas`` × their height noise (rms; the range noise along the
    ray projected on the plane's normal, m); 0 = own windows only.

    The points come in input order with ``stream_statistics``' ``runs`` and points per cell
    ``count`` (``xyz``; when ``runs`` is given) or sorted by cell (``sorted_xyz``, ``start``:
    ``bin_points``): the same points are read either way. Returns (cells,) the plane's height at the centre of every cell whose
    window is one surface (NaN elsewhere): its ground level, which the noise of its robust low hides."""
    ox, oy, s = lattice
    h, w = shape
    i32 = np.empty(0, dtype=np.int32)
    if runs is not None:
        assert xyz is not None and count is not None
        pts, st, run, run_cell, cnt = xyz, i32, runs[0], runs[1], count
    else:
        assert sorted_xyz is not None and start is not None
        pts, st, run, run_cell, cnt = sorted_xyz, start, i32, i32, i32
    level: F32 = _pooled_ground(
        np.ascontiguousarray(pts, dtype=np.float32), st, run, run_cell, cnt, zlow, zc, gx, gy, float(ox),
        float(oy), float(s), int(offset[0]), int(offset[1]), int(w), int(h), float(clear), int(radius),
        float(ratio), float(min_points), int(min_cells), float(max_grad), np.asarray(sensor, dtype=np.float64),
        float(range_noise), float(min_noise), int(shift), float(shift_ratio), float(own_sigmas),
    )  # fmt: skip
    return level
