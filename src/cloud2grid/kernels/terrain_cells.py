"""Terrain kernels, LOCAL stage: lattice cells, binning, per-cell statistics (sorted and
streamed), patch planes and the own-cell plane outlier test (arrays in, arrays out; the
lattice is described in ``cloud2grid.kernels.terrain``)."""

from __future__ import annotations

import math

import numba as nb
import numpy as np
import numpy.typing as npt

from cloud2grid.kernels._arrays import F32, F64, I32, K_LOW, B

__all__ = [
    "bin_points",
    "bin_runs",
    "cell_statistics",
    "lattice_bands",
    "lattice_cells",
    "off_plane_cells",
    "patch_planes",
    "plane_outliers",
    "stream_statistics",
]


@nb.njit(cache=True, inline="always")
def _depth_noise(range_noise: float, sensor: F64, x: float, y: float, z: float) -> float:
    """Depth noise at (x, y, z), m: ``range_noise`` × the squared range from ``sensor`` (depth cameras:
    it grows with the square of the range); 0 without a sensor (``sensor`` of shape (0,))."""
    if sensor.shape[0] != 3:
        return 0.0
    d2: float = (x - sensor[0]) ** 2 + (y - sensor[1]) ** 2 + (z - sensor[2]) ** 2
    return range_noise * d2


@nb.njit(cache=True, inline="always")
def _cell_of(
    x: float, y: float, z: float, ox: float, oy: float, inv_s: float, i0: int, j0: int, width: int,
    height: int,
) -> int:  # fmt: skip
    """The flat cell of (x, y) in the lattice window of ``width`` x ``height`` cells at (i0, j0) of
    the lattice at (ox, oy) with step 1 / inv_s; −1 outside it or for a non-finite point. THE
    point → lattice cell arithmetic: a window bins a point exactly as the whole lattice does."""
    gx = (x - ox) * inv_s
    gy = (y - oy) * inv_s
    if not (gx >= 0.0 and gy >= 0.0 and math.isfinite(z)):
        return -1
    if not (gx < i0 + width and gy < j0 + height):
        return -1
    i = int(gx) - i0
    j = int(gy) - j0
    if i < 0 or j < 0:
        return -1
    return j * width + i


@nb.njit(cache=True, nogil=True)
def _cells(
    xyz: F32, keep: B, ox: float, oy: float, inv_s: float, i0: int, j0: int, width: int, height: int
) -> I32:  # fmt: skip
    """``_cell_of`` of every point (−1 where not ``keep``), written without branches so that it
    vectorizes (~3x the scalar loop): the same comparisons — int(gx) >= i0 is gx >= i0 for
    gx >= 0 — and the clamp changes no kept point's int(gx)."""
    n = xyz.shape[0]
    flat = xyz.reshape(-1)
    cell = np.empty(n, dtype=np.int32)
    lo_i = np.float64(i0)
    lo_j = np.float64(j0)
    hi_i = np.float64(i0 + width)
    hi_j = np.float64(j0 + height)
    for k in range(n):
        gx = (np.float64(flat[3 * k]) - ox) * inv_s
        gy = (np.float64(flat[3 * k + 1]) - oy) * inv_s
        z = flat[3 * k + 2]
        ok = keep[k] & (gx >= lo_i) & (gy >= lo_j) & (gx < hi_i) & (gy < hi_j) & (abs(z) < np.inf)
        gx = min(max(gx, lo_i), hi_i - 1.0)
        gy = min(max(gy, lo_j), hi_j - 1.0)
        c = (np.int32(gy) - np.int32(j0)) * np.int32(width) + (np.int32(gx) - np.int32(i0))
        cell[k] = c if ok else np.int32(-1)
    return cell


@nb.njit(cache=True, nogil=True)
def _lattice_cells(
    xyz: F32, keep: B, ox: float, oy: float, inv_s: float, i0: int, j0: int, width: int, height: int
) -> I32:  # fmt: skip
    return _cells(xyz, keep, ox, oy, inv_s, i0, j0, width, height)


def lattice_cells(
    xyz: F32, keep: B, lattice: tuple[float, float, float], shape: tuple[int, int],
    offset: tuple[int, int] = (0, 0),
) -> I32:  # fmt: skip
    """(N,) int32 flat cell of each kept finite point in the lattice window of ``shape`` (rows,
    cols) at ``offset`` (i0, j0) of the lattice (−1: not kept, non-finite or outside) — the
    binning of ``bin_points``."""
    ox, oy, s = lattice
    h, w = shape
    return _lattice_cells(
        np.ascontiguousarray(xyz, dtype=np.float32), np.ascontiguousarray(keep, dtype=np.bool_),
        float(ox), float(oy), 1.0 / float(s), int(offset[0]), int(offset[1]), int(w), int(h),
    )  # fmt: skip


@nb.njit(cache=True, nogil=True)
def _lattice_bands(
    xyz: F32, keep: B, ox: float, oy: float, inv_s: float, width: int, height: int, band_rows: int
) -> npt.NDArray[np.int64]:  # fmt: skip
    n = xyz.shape[0]
    out = np.empty(n, dtype=np.int64)
    for k in range(n):
        b = -1
        if keep[k]:
            c = _cell_of(xyz[k, 0], xyz[k, 1], xyz[k, 2], ox, oy, inv_s, 0, 0, width, height)
            if c >= 0:
                b = (c // width) // band_rows
        out[k] = b
    return out


def lattice_bands(
    xyz: F32, keep: B, lattice: tuple[float, float, float], shape: tuple[int, int], band_rows: int
) -> npt.NDArray[np.int64]:  # fmt: skip
    """(N,) int64 band of ``band_rows`` whole lattice rows of each kept finite point of the lattice
    (−1: not kept, non-finite or outside): ``lattice_cells``' row // ``band_rows``."""
    ox, oy, s = lattice
    h, w = shape
    return _lattice_bands(
        np.ascontiguousarray(xyz, dtype=np.float32), np.ascontiguousarray(keep, dtype=np.bool_),
        float(ox), float(oy), 1.0 / float(s), int(w), int(h), int(band_rows),
    )  # fmt: skip


@nb.njit(cache=True, nogil=True)
def _bin_points(
    xyz: F32, keep: B, ox: float, oy: float, inv_s: float, i0: int, j0: int, width: int, height: int
) -> tuple[I32, I32, I32, F32]:  # fmt: skip
    n = xyz.shape[0]
    nc = width * height
    cell = _cells(xyz, keep, ox, oy, inv_s, i0, j0, width, height)
    start = np.zeros(nc + 1, dtype=np.int32)
    for k in range(n):
        c = cell[k]
        if c >= 0:
            start[c + 1] += 1
    for c in range(nc):
        start[c + 1] += start[c]
    order = np.empty(start[nc], dtype=np.int32)
    sorted_xyz = np.empty((start[nc], 3), dtype=np.float32)
    pos = start[:nc].copy()
    for k in range(n):
        c = cell[k]
        if c >= 0:
            p = pos[c]
            order[p] = k
            pos[c] = p + 1
    for p in range(order.shape[0]):  # gathered in order: independent reads, no scattered writes
        k = np.uint64(order[p])
        sorted_xyz[p, 0] = xyz[k, 0]
        sorted_xyz[p, 1] = xyz[k, 1]
        sorted_xyz[p, 2] = xyz[k, 2]
    return cell, start, order, sorted_xyz


def bin_points(
    xyz: F32, keep: B, lattice: tuple[float, float, float], shape: tuple[int, int],
    offset: tuple[int, int] = (0, 0),
) -> tuple[I32, I32, I32, F32]:  # fmt: skip
    """Sort the kept finite points by lattice cell (of the window of ``shape`` at ``offset`` (i0,
    j0) of the lattice; the cells are the window's, points outside it are not used).

    Returns ``cell`` (N,) int32 flat cell per point (−1 unused), ``start`` (cells + 1,) int32,
    ``order`` (used points,) int32 — the points of cell c are ``order[start[c]:start[c+1]]`` —
    and those points' coordinates in that order, ``sorted_xyz`` (used points, 3) float32.
    """
    ox, oy, s = lattice
    h, w = shape
    return _bin_points(
        np.ascontiguousarray(xyz, dtype=np.float32), np.ascontiguousarray(keep, dtype=np.bool_),
        float(ox), float(oy), 1.0 / float(s), int(offset[0]), int(offset[1]), int(w), int(h),
    )  # fmt: skip


@nb.njit(cache=True, nogil=True)
def _cell_statistics(
    pts: F32, start: I32, ox: float, oy: float, s: float, i0: int, j0: int, width: int, height: int,
    gap: float, band: float, min_consistent: int, clear: float,
) -> tuple[F32, F32, I32, I32, I32, I32, F64]:  # fmt: skip
    nc = width * height
    zlow = np.full(nc, np.nan, dtype=np.float32)
    zmax = np.full(nc, np.nan, dtype=np.float32)
    slot = np.empty(nc, dtype=np.int32)
    m = 0
    for c in range(nc):  # the occupied cells, ascending, into slot's first m entries (no branch)
        slot[m] = c
        m += start[c + 1] > start[c]
    occ = slot[:m].copy()
    slot[:] = -1
    nband = np.zeros(m, dtype=np.int32)
    nabove = np.zeros(m, dtype=np.int32)
    mom = np.zeros((m, 9), dtype=np.float64)  # Σu Σv Σd Σuu Σuv Σvv Σud Σvd Σdd
    near = np.zeros(m, dtype=np.int32)
    low = np.empty(K_LOW, dtype=np.float32)
    j = 0
    row0 = -width  # the first cell of row j
    for q in range(m):
        c = occ[q]
        a = start[c]
        b = start[c + 1]
        slot[c] = q
        if not row0 <= c < row0 + width:  # a new row (occ ascending: once per row, no division per cell)
            j = c // width
            row0 = j * width
        z0 = pts[a, 2]
        for p in range(np.uint64(a + 1), np.uint64(b)):  # unsigned: no wraparound test per index
            z0 = min(z0, pts[p, 2])
        zmax[c] = pts[a, 2]  # the highest point: _run_moments
        cx = ox + ((c - row0 + i0) + 0.5) * s
        cy = oy + ((j + j0) + 0.5) * s
        # the band moments above the lowest point: right where it is the robust low (with
        # min_consistent - 1 more within gap above it), else taken again above the robust low
        _run_moments(pts, a, b, z0, cx, cy, gap, band, clear, mom, q, near, nband, nabove, zmax, c)
        if near[q] < min(min_consistent, b - a, K_LOW):
            for r in range(K_LOW):
                low[r] = np.inf
            for p in range(np.uint64(a), np.uint64(b)):  # the K_LOW lowest heights, sorted (+inf beyond)
                z = pts[p, 2]
                if z < low[K_LOW - 1]:
                    # insert after the values it equals (stable), the last one falls off: compare
                    # and exchange down the row, no data-dependent branch
                    for r in range(K_LOW):
                        v = low[r]
                        sw = z < v
                        low[r] = z if sw else v
                        z = v if sw else z
            zr = _robust_low(low, min(b - a, K_LOW), gap, min_consistent)
            if zr != z0:
                z0 = zr
                mom[q, :] = 0.0
                nband[q] = 0
                nabove[q] = 0
                _run_moments(pts, a, b, z0, cx, cy, gap, band, clear, mom, q, near, nband, nabove, zmax, c)
        zlow[c] = z0
    return zlow, zmax, occ, slot, nband, nabove, mom


def cell_statistics(
    sorted_xyz: F32, start: I32, lattice: tuple[float, float, float], shape: tuple[int, int],
    gap: float, band: float, min_consistent: int, clear: float, offset: tuple[int, int] = (0, 0),
) -> tuple[F32, F32, I32, I32, I32, I32, F64]:  # fmt: skip
    """Summarize every occupied cell from the points sorted by cell (``bin_points`` output, of the
    lattice window of ``shape`` at ``offset``).

    Returns ``zlow`` (cells,) robust low per cell and ``zmax`` (cells,) highest point (NaN where
    empty); ``occ`` (M,) the occupied
    cells; ``slot`` (cells,) int32 row of each cell in the per-occupied-cell arrays (−1 empty);
    ``nband`` (M,) points in the ground band; ``nabove`` (M,) points above it up to ``clear``;
    ``mom`` (M, 9) float64 band moments Σu Σv Σd Σuu Σuv Σvv Σud Σvd Σdd, with u, v from the
    cell centre and d from the robust low (m).
    """
    ox, oy, s = lattice
    h, w = shape
    return _cell_statistics(
        sorted_xyz, start, float(ox), float(oy), float(s), int(offset[0]), int(offset[1]), int(w), int(h),
        float(gap), float(band), int(min_consistent), float(clear),
    )  # fmt: skip


@nb.njit(cache=True, inline="always")
def _robust_low(low: F32, nlow: int, gap: float, min_consistent: int) -> float:
    """The robust low from a cell's ``nlow`` lowest heights ``low`` (sorted): the lowest with
    ``min_consistent - 1`` more within ``gap`` above it, else the lowest."""
    need = min(min_consistent, nlow)
    z0 = low[0]
    for r in range(nlow - need + 1):
        if low[r + need - 1] - low[r] <= gap:
            z0 = low[r]
            break
    return float(z0)


@nb.njit(cache=True, nogil=True)
def _stream_statistics(
    xyz: F32, keep: B, ox: float, oy: float, s: float, i0: int, j0: int, width: int, height: int,
    gap: float, band: float, min_consistent: int, clear: float,
) -> tuple[I32, I32, I32, F32, F32, I32, I32, I32, I32, F64]:  # fmt: skip
    n = xyz.shape[0]
    nc = width * height
    inv_s = 1.0 / s
    run = np.empty(n + 1, dtype=np.int32)  # first point of each run of points in one cell
    run_cell = np.empty(n + 1, dtype=np.int32)
    count = np.zeros(nc, dtype=np.int32)
    zmin = np.full(nc, np.inf, dtype=np.float32)
    zmax = np.full(nc, -np.inf, dtype=np.float32)
    rlo = np.empty(n + 1, dtype=np.float32)  # lowest and highest point of each run
    rhi = np.empty(n + 1, dtype=np.float32)
    lo = hi = np.float32(0.0)
    nr = 0
    prev = -2
    cell = _cells(xyz, keep, ox, oy, inv_s, i0, j0, width, height)
    for k in range(n):  # pass 1: cell runs, their lowest and highest points, each cell's lowest
        c = cell[k]
        z = xyz[k, 2]
        if c != prev:  # a run starts
            if nr > 0:
                rlo[nr - 1] = lo
                rhi[nr - 1] = hi
            run[nr] = k
            run_cell[nr] = c
            nr += 1
            prev = c
            lo = z
            hi = z
        else:
            lo = min(lo, z)
            hi = max(hi, z)
    if nr > 0:
        rlo[nr - 1] = lo
        rhi[nr - 1] = hi
    run[nr] = n
    for r in range(nr):  # each cell's lowest point, from its runs'
        c = run_cell[r]
        if c >= 0:
            zmin[c] = min(zmin[c], rlo[r])
    slot = np.full(nc, -1, dtype=np.int32)
    m = 0
    for c in range(nc):
        if zmin[c] < np.inf:
            m += 1
    occ = np.empty(m, dtype=np.int32)
    cxy = np.empty((m, 2), dtype=np.float64)
    z0s = np.empty(m, dtype=np.float32)
    q = 0
    for c in range(nc):
        if zmin[c] == np.inf:
            zmin[c] = np.nan
            zmax[c] = np.nan
            continue
        occ[q] = c
        slot[c] = q
        z0s[q] = zmin[c]
        cxy[q, 0] = ox + ((c % width + i0) + 0.5) * s
        cxy[q, 1] = oy + ((c // width + j0) + 0.5) * s
        q += 1
    near = np.zeros(m, dtype=np.int32)
    nband = np.zeros(m, dtype=np.int32)
    nabove = np.zeros(m, dtype=np.int32)
    mom = np.zeros((m, 9), dtype=np.float64)  # Σu Σv Σd Σuu Σuv Σvv Σud Σvd Σdd
    above = max(band, gap)  # a run wholly above this (and at most clear) adds only to nabove
    skip = max(above, clear)  # a run wholly above this adds only its highest point
    for r in range(nr):  # pass 2: counts, highest point, band moments above the lowest point (as if
        c = run_cell[r]  # it were the robust low)
        if c < 0:
            continue
        q = slot[c]
        count[c] += run[r + 1] - run[r]
        # the run's lowest and highest point from the low (float32 rounding is monotonic: every
        # point's d lies between them): a run of points all above the band is not read
        dlo = rlo[r] - z0s[q]
        if dlo > skip or (dlo > above and dlo >= 0.0 and rhi[r] - z0s[q] <= clear):
            if dlo <= skip:
                nabove[q] += run[r + 1] - run[r]
            zmax[c] = max(zmax[c], rhi[r])
            continue
        _run_moments(
            xyz,
            run[r],
            run[r + 1],
            z0s[q],
            cxy[q, 0],
            cxy[q, 1],
            gap,
            band,
            clear,
            mom,
            q,
            near,
            nband,
            nabove,
            zmax,
            c,
        )
    # the lowest point is the robust low where min_consistent - 1 more lie within gap above it
    # (the K_LOW lowest then pass the test at r = 0); the cells where they do not (an isolated
    # return below the rest) get the exact statistics from their own points, in input order
    redo = np.full(nc, -1, dtype=np.int32)
    nredo = 0
    for q in range(m):
        if near[q] < min(min_consistent, count[occ[q]], K_LOW):
            redo[occ[q]] = nredo
            nredo += 1
    if nredo > 0:
        low = np.full((nredo, K_LOW), np.inf, dtype=np.float32)
        for r in range(nr):
            c = run_cell[r]
            if c < 0 or redo[c] < 0:
                continue
            e = redo[c]
            for k in range(np.uint64(run[r]), np.uint64(run[r + 1])):
                z = xyz[k, 2]
                if z < low[e, K_LOW - 1]:
                    for t in range(K_LOW):
                        v = low[e, t]
                        sw = z < v
                        low[e, t] = z if sw else v
                        z = v if sw else z
        for c in range(nc):
            if redo[c] >= 0:
                q = slot[c]
                z0s[q] = _robust_low(low[redo[c]], min(count[c], K_LOW), gap, min_consistent)
                zmin[c] = z0s[q]
                mom[q, :] = 0.0
                nband[q] = 0
                nabove[q] = 0
        for r in range(nr):
            c = run_cell[r]
            if c < 0 or redo[c] < 0:
                continue
            q = slot[c]
            _run_moments(
                xyz,
                run[r],
                run[r + 1],
                z0s[q],
                cxy[q, 0],
                cxy[q, 1],
                gap,
                band,
                clear,
                mom,
                q,
                near,
                nband,
                nabove,
                zmax,
                c,
            )
    return run[: nr + 1], run_cell[:nr], count, zmin, zmax, occ, slot, nband, nabove, mom


@nb.njit(cache=True, inline="always")
def _run_moments(
    xyz: F32, a: int, b: int, z0: float, cx: float, cy: float, gap: float, band: float, clear: float,
    mom: F64, q: int, near: I32, nband: I32, nabove: I32, zmax: F32, c: int,
) -> None:  # fmt: skip
    """Add points a..b-1 (one cell's: c, slot q) to the cell's band moments above z0 (float32)
    and its highest point ``zmax[c]``."""
    m0 = mom[q, 0]
    m1 = mom[q, 1]
    m2 = mom[q, 2]
    m3 = mom[q, 3]
    m4 = mom[q, 4]
    m5 = mom[q, 5]
    m6 = mom[q, 6]
    m7 = mom[q, 7]
    m8 = mom[q, 8]
    nn = 0
    nb_ = 0
    na = 0
    top = zmax[c]
    for k in range(np.uint64(a), np.uint64(b)):  # unsigned: no wraparound test per index
        z = xyz[k, 2]
        top = max(top, z)
        d = z - z0
        if d < 0.0:
            continue
        nn += d <= gap
        if d <= band:
            u = xyz[k, 0] - cx
            v = xyz[k, 1] - cy
            m0 += u
            m1 += v
            m2 += d
            m3 += u * u
            m4 += u * v
            m5 += v * v
            m6 += u * d
            m7 += v * d
            m8 += d * d
            nb_ += 1
        elif d <= clear:
            na += 1
    mom[q, 0] = m0
    mom[q, 1] = m1
    mom[q, 2] = m2
    mom[q, 3] = m3
    mom[q, 4] = m4
    mom[q, 5] = m5
    mom[q, 6] = m6
    mom[q, 7] = m7
    mom[q, 8] = m8
    near[q] += nn
    nband[q] += nb_
    nabove[q] += na
    zmax[c] = top


def stream_statistics(
    xyz: F32, keep: B, lattice: tuple[float, float, float], shape: tuple[int, int],
    gap: float, band: float, min_consistent: int, clear: float, offset: tuple[int, int] = (0, 0),
) -> tuple[I32, I32, I32, F32, F32, I32, I32, I32, I32, F64]:  # fmt: skip
    """``cell_statistics`` without sorting the points (for a lattice window small enough that
    per-cell accumulators stay in cache): one pass over the points in input order for the runs
    of consecutive points in one cell and their lowest and highest points, one over the runs for
    the counts and the band moments above each cell's lowest point (a run wholly above the band
    is not read: its extremes tell what it adds) — taken again, from the cell's own points, for the
    few cells whose robust low is not the lowest point (an isolated return below the rest).
    Every cell's sums run over its points in the same order as on the sorted points (the sort
    is stable): the results are identical. An organized frame (a depth image) has long runs.

    Returns ``run`` (R + 1,) int32: points ``run[r]:run[r + 1]`` (input order) lie in cell
    ``run_cell[r]`` (R,) (−1: unused points), ``count`` (cells,) int32 points per cell, then
    ``cell_statistics``' ``zlow``, ``zmax``, ``occ``, ``slot``, ``nband``, ``nabove``, ``mom``
    (heights and moments in m).
    """
    ox, oy, s = lattice
    h, w = shape
    return _stream_statistics(
        np.ascontiguousarray(xyz, dtype=np.float32), np.ascontiguousarray(keep, dtype=np.bool_),
        float(ox), float(oy), float(s), int(offset[0]), int(offset[1]), int(w), int(h),
        float(gap), float(band), int(min_consistent), float(clear),
    )  # fmt: skip


@nb.njit(cache=True, nogil=True)
def _bin_runs(xyz: F32, run: I32, run_cell: I32, count: I32, want: B) -> tuple[I32, F32]:
    nc = count.shape[0]
    start = np.zeros(nc + 1, dtype=np.int32)
    for c in range(nc):
        start[c + 1] = start[c] + (count[c] if want[c] else 0)
    out = np.empty((start[nc], 3), dtype=np.float32)
    pos = start[:nc].copy()
    for r in range(run_cell.shape[0]):
        c = run_cell[r]
        if c < 0 or not want[c]:
            continue
        p = pos[c]
        for k in range(np.uint64(run[r]), np.uint64(run[r + 1])):
            out[p, 0] = xyz[k, 0]
            out[p, 1] = xyz[k, 1]
            out[p, 2] = xyz[k, 2]
            p += 1
        pos[c] = p
    return start, out


def bin_runs(xyz: F32, run: I32, run_cell: I32, count: I32, want: B) -> tuple[I32, F32]:
    """``bin_points``' ``start`` and ``sorted_xyz`` for only the cells ``want`` (cells,) picks, from
    ``stream_statistics``' runs (``run``, ``run_cell``) and points per cell ``count``: the other
    cells are empty (``start[c] == start[c + 1]``). For a kernel that reads the points of some
    cells only (``plane_outliers``: the candidates')."""
    return _bin_runs(
        np.ascontiguousarray(xyz, dtype=np.float32), run, run_cell, count,
        np.ascontiguousarray(want, dtype=np.bool_),
    )  # fmt: skip


@nb.njit(cache=True, inline="always")
def _on_plane(
    z: float, a: float, b: float, z0: float, top: float, band: float, s: float, max_dev: float
) -> bool:
    """No ground-band point of the cell can lie more than ``max_dev`` off its plane (height ``z`` at
    the centre, gradient ``a``, ``b``): the band's points lie from the low ``z0`` to ``z0 + band``
    and the highest point ``top``, the plane within ±(|a| + |b|) s / 2 of ``z`` over the cell — with
    a millimetre (and a millionth) to spare for the rounding of the exact test, which it spares."""
    tol = 1e-3 + 1e-6 * abs(z0)
    spread = (abs(a) + abs(b)) * (0.5 * s + 1e-3)
    high = min(z0 + band, top) - (z - spread)
    low = z0 - (z + spread)
    return high < max_dev - tol and low > -max_dev + tol


@nb.njit(cache=True, nogil=True)
def _off_plane_cells(
    xyz: F32, run: I32, run_cell: I32, zc: F32, gx: F32, gy: F32, zlow: F32, top: F32, ox: float,
    oy: float, s: float, i0: int, j0: int, width: int, band: float, max_dev0: float, sensor: F64,
    range_noise: float,
) -> B:  # fmt: skip
    nc = zc.shape[0]
    dev = np.full(nc, np.nan)  # max_dev of each candidate cell (NaN: no candidate), as _plane_outliers
    centre = np.empty((nc, 2))
    for c in range(nc):
        if math.isfinite(zc[c]):
            cx = ox + ((c % width + i0) + 0.5) * s
            cy = oy + ((c // width + j0) + 0.5) * s
            centre[c, 0] = cx
            centre[c, 1] = cy
            z0 = zlow[c]
            noise = _depth_noise(range_noise, sensor, cx, cy, z0)
            max_dev = max_dev0 + 3.0 * noise
            if not _on_plane(zc[c], gx[c], gy[c], z0, top[c], band, s, max_dev):  # else: no point to read
                dev[c] = max_dev
    off = np.zeros(nc, dtype=np.bool_)
    for r in range(run_cell.shape[0]):
        c = run_cell[r]
        if c < 0 or off[c]:
            continue
        max_dev = dev[c]
        if not math.isfinite(max_dev):
            continue
        z = zc[c]
        z0 = zlow[c]
        a = gx[c]
        b = gy[c]
        cx = centre[c, 0]
        cy = centre[c, 1]
        for p in range(np.uint64(run[r]), np.uint64(run[r + 1])):
            d = xyz[p, 2] - z0
            if d < 0.0 or d > band:
                continue
            e = xyz[p, 2] - (z + a * (xyz[p, 0] - cx) + b * (xyz[p, 1] - cy))
            if e > max_dev or e < -max_dev:
                off[c] = True
                break
    return off


def off_plane_cells(
    xyz: F32, run: I32, run_cell: I32, zc: F32, gx: F32, gy: F32, zlow: F32, top: F32,
    lattice: tuple[float, float, float], shape: tuple[int, int], band: float, max_dev: float,
    sensor: tuple[float, float, float] | None = None, range_noise: float = 0.0,
    offset: tuple[int, int] = (0, 0),
) -> B:  # fmt: skip
    """(cells,) the candidate cells (finite ``zc``) with a ground-band point more than ``max_dev`` m
    off their plane — the only ones ``plane_outliers`` changes — from the points in input order and
    ``stream_statistics``' runs (``run``, ``run_cell``): one pass, no copy of the points (the
    deviation exactly as ``plane_outliers`` takes it); a cell whose low, highest point ``top`` and
    plane leave no room for such a point (with a margin) is not read."""
    ox, oy, s = lattice
    where = np.empty(0) if sensor is None else np.asarray(sensor, dtype=np.float64)
    return _off_plane_cells(
        np.ascontiguousarray(xyz, dtype=np.float32), run, run_cell, zc, gx, gy, zlow, top, float(ox), float(oy),
        float(s), int(offset[0]), int(offset[1]), int(shape[1]), float(band), float(max_dev), where,
        float(range_noise),
    )  # fmt: skip


@nb.njit(cache=True, inline="always")
def _fit(acc: F64, use: B, k: int, ridge: float) -> tuple[float, float, float, float, float]:
    """(p0, p1, p2, squared residual sum, points) of the ridge-regularized plane d = p0 + p1 u + p2 v
    through the moment sets ``acc[:k]`` (n Σu Σv Σd Σuu Σuv Σvv Σud Σvd Σdd) flagged ``use``."""
    n = sx = sy = sz = sxx = sxy = syy = sxz = syz = szz = 0.0
    for q in range(k):
        if use[q]:
            n += acc[q, 0]
            sx += acc[q, 1]
            sy += acc[q, 2]
            sz += acc[q, 3]
            sxx += acc[q, 4]
            sxy += acc[q, 5]
            syy += acc[q, 6]
            sxz += acc[q, 7]
            syz += acc[q, 8]
            szz += acc[q, 9]
    r = ridge * n
    a11 = sxx + r
    a22 = syy + r
    c00 = a11 * a22 - sxy * sxy
    c01 = -(sx * a22 - sy * sxy)
    c02 = sx * sxy - sy * a11
    c11 = n * a22 - sy * sy
    c12 = -(n * sxy - sx * sy)
    c22 = n * a11 - sx * sx
    det = n * c00 + sx * c01 + sy * c02
    if abs(det) < 1e-18:
        p0 = sz / n
        p1 = 0.0
        p2 = 0.0
    else:
        p0 = (c00 * sz + c01 * sxz + c02 * syz) / det
        p1 = (c01 * sz + c11 * sxz + c12 * syz) / det
        p2 = (c02 * sz + c12 * sxz + c22 * syz) / det
    ssr = (
        szz - 2.0 * (p0 * sz + p1 * sxz + p2 * syz)
        + p0 * p0 * n + p1 * p1 * sxx + p2 * p2 * syy
        + 2.0 * (p0 * p1 * sx + p0 * p2 * sy + p1 * p2 * sxy)
    )  # fmt: skip
    return p0, p1, p2, max(ssr, 0.0), n


@nb.njit(cache=True, nogil=True, error_model="numpy")  # no zero test per division: none is by 0
def _patch_planes(
    zlow: F32, occ: I32, slot: I32, nband: I32, nabove: I32, mom: F64, width: int, height: int,
    s: float, ridge: float, max_rms0: float, max_grad: float, max_impurity: float, own_count: int,
    max_dev0: float, ox: float, oy: float, i0: int, j0: int, sensor: F64, range_noise: float,
) -> tuple[F32, F32, F32]:  # fmt: skip
    nc = width * height
    zc = np.full(nc, np.nan, dtype=np.float32)
    gxo = np.full(nc, np.nan, dtype=np.float32)
    gyo = np.full(nc, np.nan, dtype=np.float32)
    acc = np.zeros((9, 10), dtype=np.float64)
    use = np.zeros(9, dtype=np.bool_)
    j = 0
    row0 = -width  # the first cell of row j
    for q0 in range(occ.shape[0]):
        if nband[q0] == 0 or nabove[q0] > max_impurity * nband[q0]:
            continue  # nothing to fit, or something stands on the cell itself
        c = occ[q0]
        if not row0 <= c < row0 + width:  # a new row (occ ascending: once per row, no division per cell)
            j = c // width
            row0 = j * width
        i = c - row0
        z0 = zlow[c]
        noise = _depth_noise(range_noise, sensor, ox + ((i + i0) + 0.5) * s, oy + ((j + j0) + 0.5) * s, z0)
        max_rms = max_rms0 + noise
        max_dev = max_dev0 + 3.0 * noise
        k = 0
        reach = 0 if nband[q0] >= own_count else 1  # a well-sampled cell is judged on its own
        for dj in range(-reach, reach + 1):
            jj = j + dj
            if jj < 0 or jj >= height:
                continue
            for di in range(-reach, reach + 1):
                ii = i + di
                if ii < 0 or ii >= width:
                    continue
                nbc = np.uint64(jj * width + ii)  # unsigned indices: no wraparound test per index
                q_ = slot[nbc]
                if q_ < 0:
                    continue
                q = np.uint64(q_)
                if nband[q] == 0:
                    continue
                m = float(nband[q])
                a = di * s  # neighbour centre from this centre, m
                b = dj * s
                e = float(zlow[nbc]) - z0  # neighbour's low from this low, m
                m0 = mom[q, 0]
                m1 = mom[q, 1]
                m2 = mom[q, 2]
                acc[k, 0] = m
                acc[k, 1] = m0 + m * a
                acc[k, 2] = m1 + m * b
                acc[k, 3] = m2 + m * e
                acc[k, 4] = mom[q, 3] + 2.0 * a * m0 + m * a * a
                acc[k, 5] = mom[q, 4] + a * m1 + b * m0 + m * a * b
                acc[k, 6] = mom[q, 5] + 2.0 * b * m1 + m * b * b
                acc[k, 7] = mom[q, 6] + e * m0 + a * m2 + m * a * e
                acc[k, 8] = mom[q, 7] + e * m1 + b * m2 + m * b * e
                acc[k, 9] = mom[q, 8] + 2.0 * e * m2 + m * e * e
                use[k] = True
                k += 1
        p0, p1, p2, ssr, n = _fit(acc, use, k, ridge)
        if k > 1 and ssr > max_rms * max_rms * n:
            # refit without the neighbours whose points lie off the plane on average (a rock, a
            # wall foot beside the ground), unless that leaves the cell itself alone and sparse
            dropped = 0
            for q in range(k):
                mean_off = (acc[q, 3] - p0 * acc[q, 0] - p1 * acc[q, 1] - p2 * acc[q, 2]) / acc[q, 0]
                if abs(mean_off) > max_dev:
                    use[q] = False
                    dropped += 1
            if 0 < dropped < k:
                p0, p1, p2, ssr, n = _fit(acc, use, k, ridge)
        for q in range(k):
            use[q] = False
        if ssr <= max_rms * max_rms * n and p1 * p1 + p2 * p2 <= max_grad * max_grad:
            zc[c] = z0 + p0
            gxo[c] = p1
            gyo[c] = p2
    return zc, gxo, gyo


def patch_planes(
    zlow: F32, occ: I32, slot: I32, nband: I32, nabove: I32, mom: F64, shape: tuple[int, int],
    cell_size: float, ridge: float, max_rms: float, max_grad: float, max_impurity: float,
    own_count: int, max_dev: float = np.inf, origin: tuple[float, float] = (0.0, 0.0),
    sensor: tuple[float, float, float] | None = None, range_noise: float = 0.0,
    offset: tuple[int, int] = (0, 0),
) -> tuple[F32, F32, F32]:  # fmt: skip
    """(cells,) ground candidate height per cell, NaN where the cell is not bare ground, and the
    candidate plane's gradient (∂z/∂x, ∂z/∂y; NaN likewise).

    A plane is fitted to the ground-band points of the cell's 3 × 3 patch (of the cell alone when
    it holds ``own_count`` band points or more); the cell is a candidate when the plane's rms
    residual is at most ``max_rms`` m, its gradient at most ``max_grad`` m/m, and at most
    ``max_impurity`` points per band point stand above the band in the cell. When the patch does
    not fit, it is fitted once more without the neighbours whose band points lie more than
    ``max_dev`` m off the plane on average (a rock or a wall foot beside bare ground). ``ridge`` (m², per point)
    regularizes the gradient so that points on one line (one scan ring) still give a height.
    The cells are those of the lattice window of ``shape`` at ``offset`` (i0, j0), ``origin`` the
    whole lattice's corner: a cell's patch needs the statistics of its 8 neighbours (a window's
    border cells lack them).
    """
    h, w = shape
    return _patch_planes(
        zlow, occ, slot, nband, nabove, mom, int(w), int(h), float(cell_size), float(ridge),
        float(max_rms), float(max_grad), float(max_impurity), int(own_count), float(max_dev),
        float(origin[0]), float(origin[1]), int(offset[0]), int(offset[1]),
        np.empty(0) if sensor is None else np.asarray(sensor, dtype=np.float64), float(range_noise),
    )  # fmt: skip


@nb.njit(cache=True, nogil=True)
def _plane_outliers(
    pts: F32, start: I32, zc: F32, gx: F32, gy: F32, zlow: F32, ox: float, oy: float, s: float,
    i0: int, j0: int, width: int, height: int, band: float, max_dev0: float, ridge: float,
    max_rms0: float, sensor: F64, range_noise: float, cells: I32, top: F32,
) -> int:  # fmt: skip
    rejected = 0
    acc = np.zeros((1, 10), dtype=np.float64)
    use = np.ones(1, dtype=np.bool_)
    j = 0
    row0 = -width  # the first cell of row j
    for r in range(cells.shape[0]):  # (each cell on its own points: any order)
        c = cells[r]
        z = zc[c]
        if not math.isfinite(z):
            continue
        if not row0 <= c < row0 + width:  # a new row (ascending cells: a division once per row)
            j = c // width
            row0 = j * width
        cx = ox + ((c - row0 + i0) + 0.5) * s
        cy = oy + ((j + j0) + 0.5) * s
        z0 = zlow[c]
        noise = _depth_noise(range_noise, sensor, cx, cy, z0)
        max_dev = max_dev0 + 3.0 * noise
        max_rms = max_rms0 + noise
        if top.shape[0] > 0 and _on_plane(z, gx[c], gy[c], z0, top[c], band, s, max_dev):
            continue  # no point off the plane (none above, none below): nothing to read
        above = 0
        below = 0
        total = 0
        for p in range(np.uint64(start[c]), np.uint64(start[c + 1])):
            d = pts[p, 2] - z0
            if d < 0.0 or d > band:
                continue
            total += 1
            r = pts[p, 2] - (z + gx[c] * (pts[p, 0] - cx) + gy[c] * (pts[p, 1] - cy))
            if r > max_dev:
                above += 1
            elif r < -max_dev:
                below += 1
        if above == 0 and below == 0:
            continue
        if below >= max(2.0, 0.1 * total) or total - above < max(3.0, 0.5 * total):
            zc[c] = np.nan  # the cell's surface goes down a face (a curb, a pit's rim): no one plane
            rejected += 1
            continue
        # refit the cell's own plane without what stands on it (a rock's edge, a wall's foot, a
        # curb face above the road), a few times: each fit lets the next leave out more of it
        p0 = z - z0
        p1 = gx[c]
        p2 = gy[c]
        ok = True
        for _ in range(3):
            acc[0, :] = 0.0
            for p in range(np.uint64(start[c]), np.uint64(start[c + 1])):
                d = pts[p, 2] - z0
                if d < 0.0 or d > band:
                    continue
                u = pts[p, 0] - cx
                v = pts[p, 1] - cy
                if d - (p0 + p1 * u + p2 * v) > max_dev:
                    continue
                acc[0, 0] += 1.0
                acc[0, 1] += u
                acc[0, 2] += v
                acc[0, 3] += d
                acc[0, 4] += u * u
                acc[0, 5] += u * v
                acc[0, 6] += v * v
                acc[0, 7] += u * d
                acc[0, 8] += v * d
                acc[0, 9] += d * d
            if acc[0, 0] < max(3.0, 0.5 * total):
                ok = False
                break
            p0, p1, p2, ssr, n = _fit(acc, use, 1, ridge)
        if ok and ssr <= max_rms * max_rms * n:
            zc[c] = z0 + p0
            gx[c] = p1
            gy[c] = p2
        else:
            zc[c] = np.nan
            rejected += 1
    return rejected


def plane_outliers(
    sorted_xyz: F32, start: I32, zc: F32, gx: F32, gy: F32, zlow: F32, lattice: tuple[float, float, float],
    shape: tuple[int, int], band: float, max_dev: float, ridge: float, max_rms: float,
    sensor: tuple[float, float, float] | None = None, range_noise: float = 0.0,
    offset: tuple[int, int] = (0, 0), cells: I32 | None = None, top: F32 | None = None,
) -> int:  # fmt: skip
    """In place: check each candidate cell's own ground-band points against its plane (``zc`` at
    the centre, gradient ``gx``, ``gy``). Points more than ``max_dev`` m below it (at least
    max(2, 10 %)) mean the surface goes down a face inside the cell — a curb, a pit's rim — and the
    candidate is dropped; points only above it stand on the ground (a rock's edge): the plane is
    refitted without them when the rest are at least half (and three) and fit within ``max_rms``.
    Cells of the lattice window of ``shape`` at ``offset``; ``cells`` (int32 flat cells): the only ones
    that may hold a candidate (e.g. the occupied ones), default all. ``top`` (cells,): each cell's
    highest point, if known — a cell whose low, top and plane leave no room for a point off the plane
    (with a margin) is not read. Returns the number of cells dropped."""
    ox, oy, s = lattice
    h, w = shape
    look = np.arange(h * w, dtype=np.int32) if cells is None else np.ascontiguousarray(cells, np.int32)
    where = np.empty(0) if sensor is None else np.asarray(sensor, dtype=np.float64)
    n: int = _plane_outliers(
        sorted_xyz, start, zc, gx, gy, zlow, float(ox), float(oy), float(s), int(offset[0]), int(offset[1]),
        int(w), int(h), float(band), float(max_dev), float(ridge), float(max_rms), where, float(range_noise),
        look, np.empty(0, dtype=np.float32) if top is None else np.ascontiguousarray(top, np.float32),
    )  # fmt: skip
    return n
