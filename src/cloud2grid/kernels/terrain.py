"""Terrain kernels: a per-cell ground elevation model on a square lattice (arrays in, arrays out).

The lattice is axis-aligned in the cloud's frame: cell (i, j) covers ``[ox + i s, ox + (i + 1) s)
× [oy + j s, oy + (j + 1) s)``, stored flat at ``j * width + i``; ``lattice`` = (ox, oy, s).
Heights are metres along +z. ``cloud2grid.frames.terrain`` ties the steps together:

1. ``bin_points`` + ``cell_statistics`` — points sorted by cell; per occupied cell the *robust
   low* (the lowest height with ``min_consistent - 1`` more points within ``gap`` above it, so
   an isolated return below the rest does not count), the moments of the *ground band* (the
   points up to ``band`` above the robust low) and the count of points standing above the
   band (up to ``clear``). ``stream_statistics`` gives the same without sorting (lattices of few
   cells for their points).
2. ``patch_planes`` — a plane fitted to the band points of each cell's 3 × 3 patch (or of the
   cell alone when it holds enough points): a cell is a *ground candidate* when the plane
   fits (rms residual), is not too steep and little stands on the patch; its candidate height
   is the plane's height at the cell centre.
3. ``remove_dips`` + ``slope_envelope`` — the highest surface at or below every cell's robust
   low that rises no faster than ``rise`` per cell (two chamfer passes): a candidate standing
   more than a tolerance above it sits on something (a box, a desk, a car roof, a hedge top
   reached over its face) and is rejected. Isolated single-cell dips do not shape it.
4. ``grow_from_sensor`` — square rings outward from the sensor (GroundGrid's order): each cell
   predicts its height from the cells already grown around it (confidence-weighted) and
   accepts its candidate if it does not rise more than the slope allows over the distance
   since the last ground evidence; otherwise it keeps the prediction (the ground in front of
   a shadow continues into it). A candidate far *below* the prediction is tested along the
   line of sight: a return whose ray passed below known ground is impossible (reflection,
   multipath) and its cell is flagged. Only cells near points are visited; predictions cross
   the empty stretches between them along the ray back to the sensor.
   ``fill_outward`` fills the rest (and, without a sensor, everything) breadth-first.
5. ``bilinear`` / ``classify_points`` — terrain height under any point from the four nearest
   cell centres, and the point labels that follow from it.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np
import numpy.typing as npt

from cloud2grid.kernels.binning import cell_of
from cloud2grid.kernels.view import in_view

__all__ = [
    "K_LOW",
    "accumulate_ground_cells",
    "bilinear",
    "bin_points",
    "bin_runs",
    "binned_outliers",
    "cell_statistics",
    "classify_points",
    "continue_planes",
    "envelope_reject",
    "evidence_gradient",
    "fill_outward",
    "grow_from_sensor",
    "lattice_bands",
    "lattice_cells",
    "lattice_to_grid",
    "lowest_surface",
    "near_cells",
    "patch_planes",
    "pit_rims",
    "plane_grade",
    "plane_outliers",
    "point_outliers",
    "pooled_ground",
    "reduce_on_terrain",
    "remove_dips",
    "run_outliers",
    "slope_envelope",
    "step_cells",
    "step_edges",
    "stream_statistics",
    "supported_cells",
    "terrain_drops",
]

#: lowest heights looked at per cell for the robust low
K_LOW = 6
#: points per cell the pooled step test reads at most (a stride through denser cells)
POOL_SAMPLE = 16

F32 = npt.NDArray[np.float32]
F64 = npt.NDArray[np.float64]
I32 = npt.NDArray[np.int32]
B = npt.NDArray[np.bool_]

# point labels, as plain ints for the compiled loops (cloud2grid.core.labels.PointLabel values)
_INVALID, _GROUND, _OBSTACLE, _IGNORED, _OVERHANG, _NEGATIVE = 0, 1, 2, 3, 5, 6


# ---------------------------------------------------------------------------------- statistics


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
            sorted_xyz[p, 0] = xyz[k, 0]
            sorted_xyz[p, 1] = xyz[k, 1]
            sorted_xyz[p, 2] = xyz[k, 2]
            pos[c] = p + 1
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
    slot = np.full(nc, -1, dtype=np.int32)
    m = 0
    for c in range(nc):
        if start[c + 1] > start[c]:
            m += 1
    occ = np.empty(m, dtype=np.int32)
    nband = np.zeros(m, dtype=np.int32)
    nabove = np.zeros(m, dtype=np.int32)
    mom = np.zeros((m, 9), dtype=np.float64)  # Σu Σv Σd Σuu Σuv Σvv Σud Σvd Σdd
    near = np.zeros(m, dtype=np.int32)
    low = np.empty(K_LOW, dtype=np.float32)
    q = 0
    for c in range(nc):
        a = start[c]
        b = start[c + 1]
        if b == a:
            continue
        occ[q] = c
        slot[c] = q
        z0 = pts[a, 2]
        top = z0
        for p in range(a + 1, b):
            z = pts[p, 2]
            z0 = min(z0, z)
            top = max(top, z)
        cx = ox + ((c % width + i0) + 0.5) * s
        cy = oy + ((c // width + j0) + 0.5) * s
        # the band moments above the lowest point: right where it is the robust low (with
        # min_consistent - 1 more within gap above it), else taken again above the robust low
        _run_moments(pts, a, b, z0, cx, cy, gap, band, clear, mom, q, near, nband, nabove)
        if near[q] < min(min_consistent, b - a, K_LOW):
            for r in range(K_LOW):
                low[r] = np.inf
            for p in range(a, b):  # the K_LOW lowest heights, sorted (+inf beyond the cell's points)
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
                _run_moments(pts, a, b, z0, cx, cy, gap, band, clear, mom, q, near, nband, nabove)
        zlow[c] = z0
        zmax[c] = top
        q += 1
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
    nr = 0
    prev = -2
    cell = _cells(xyz, keep, ox, oy, inv_s, i0, j0, width, height)
    for k in range(n):  # pass 1: cell runs, count, lowest and highest point
        c = cell[k]
        run[nr] = k  # committed when a run starts here (no branch)
        run_cell[nr] = c
        nr += c != prev
        prev = c
        if c < 0:
            continue
        z = xyz[k, 2]
        count[c] += 1
        zmin[c] = min(zmin[c], z)
        zmax[c] = max(zmax[c], z)
    run[nr] = n
    slot = np.full(nc, -1, dtype=np.int32)
    m = 0
    for c in range(nc):
        if count[c] > 0:
            m += 1
    occ = np.empty(m, dtype=np.int32)
    cxy = np.empty((m, 2), dtype=np.float64)
    z0s = np.empty(m, dtype=np.float32)
    q = 0
    for c in range(nc):
        if count[c] == 0:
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
    for r in range(nr):  # pass 2: band moments above the lowest point, as if it were the robust low
        c = run_cell[r]
        if c < 0:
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
            for k in range(run[r], run[r + 1]):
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
            )
    return run[: nr + 1], run_cell[:nr], count, zmin, zmax, occ, slot, nband, nabove, mom


@nb.njit(cache=True, inline="always")
def _run_moments(
    xyz: F32, a: int, b: int, z0: float, cx: float, cy: float, gap: float, band: float, clear: float,
    mom: F64, q: int, near: I32, nband: I32, nabove: I32,
) -> None:  # fmt: skip
    """Add points a..b-1 (one cell's, slot q) to the cell's band moments above z0 (float32)."""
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
    for k in range(a, b):
        d = xyz[k, 2] - z0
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


def stream_statistics(
    xyz: F32, keep: B, lattice: tuple[float, float, float], shape: tuple[int, int],
    gap: float, band: float, min_consistent: int, clear: float, offset: tuple[int, int] = (0, 0),
) -> tuple[I32, I32, I32, F32, F32, I32, I32, I32, I32, F64]:  # fmt: skip
    """``cell_statistics`` without sorting the points (for a lattice window small enough that
    per-cell accumulators stay in cache): one pass over the points in input order for the runs
    of consecutive points in one cell, counts and extremes, one over the runs for the band
    moments above each cell's lowest point — taken again, from the cell's own points, for the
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
        for k in range(run[r], run[r + 1]):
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


@nb.njit(cache=True, nogil=True)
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
    for q0 in range(occ.shape[0]):
        if nband[q0] == 0 or nabove[q0] > max_impurity * nband[q0]:
            continue  # nothing to fit, or something stands on the cell itself
        c = occ[q0]
        i = c % width
        j = c // width
        z0 = zlow[c]
        noise = 0.0
        if sensor.shape[0] == 3:  # range noise grows with the square of the range (depth cameras)
            noise = range_noise * (
                (ox + ((i + i0) + 0.5) * s - sensor[0]) ** 2
                + (oy + ((j + j0) + 0.5) * s - sensor[1]) ** 2
                + (z0 - sensor[2]) ** 2
            )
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
                q = slot[jj * width + ii]
                if q < 0 or nband[q] == 0:
                    continue
                m = float(nband[q])
                a = di * s  # neighbour centre from this centre, m
                b = dj * s
                e = float(zlow[jj * width + ii]) - z0  # neighbour's low from this low, m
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
    max_rms0: float, sensor: F64, range_noise: float, cells: I32,
) -> int:  # fmt: skip
    rejected = 0
    acc = np.zeros((1, 10), dtype=np.float64)
    use = np.ones(1, dtype=np.bool_)
    for r in range(cells.shape[0]):  # (each cell on its own points: any order)
        c = cells[r]
        z = zc[c]
        if not math.isfinite(z):
            continue
        cx = ox + ((c % width + i0) + 0.5) * s
        cy = oy + ((c // width + j0) + 0.5) * s
        z0 = zlow[c]
        noise = 0.0
        if sensor.shape[0] == 3:
            noise = range_noise * ((cx - sensor[0]) ** 2 + (cy - sensor[1]) ** 2 + (z0 - sensor[2]) ** 2)
        max_dev = max_dev0 + 3.0 * noise
        max_rms = max_rms0 + noise
        above = 0
        below = 0
        total = 0
        for p in range(start[c], start[c + 1]):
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
            for p in range(start[c], start[c + 1]):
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
    offset: tuple[int, int] = (0, 0), cells: I32 | None = None,
) -> int:  # fmt: skip
    """In place: check each candidate cell's own ground-band points against its plane (``zc`` at
    the centre, gradient ``gx``, ``gy``). Points more than ``max_dev`` m below it (at least
    max(2, 10 %)) mean the surface goes down a face inside the cell — a curb, a pit's rim — and the
    candidate is dropped; points only above it stand on the ground (a rock's edge): the plane is
    refitted without them when the rest are at least half (and three) and fit within ``max_rms``.
    Cells of the lattice window of ``shape`` at ``offset``; ``cells`` (int32 flat cells): the only ones
    that may hold a candidate (e.g. the occupied ones), default all. Returns the number of cells dropped."""
    ox, oy, s = lattice
    h, w = shape
    look = np.arange(h * w, dtype=np.int32) if cells is None else np.ascontiguousarray(cells, np.int32)
    where = np.empty(0) if sensor is None else np.asarray(sensor, dtype=np.float64)
    n: int = _plane_outliers(
        sorted_xyz, start, zc, gx, gy, zlow, float(ox), float(oy), float(s), int(offset[0]), int(offset[1]),
        int(w), int(h), float(band), float(max_dev), float(ridge), float(max_rms), where, float(range_noise),
        look,
    )  # fmt: skip
    return n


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
            cx = ox + ((c % width + i0) + 0.5) * s
            cy = oy + ((c // width + j0) + 0.5) * s
            stride = max((count[c] + POOL_SAMPLE - 1) // POOL_SAMPLE, 1)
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


@nb.njit(cache=True, inline="always")
def _narrow_dip(zlow: F32, zc: F32, i: int, j: int, width: int, height: int, depth: float) -> bool:
    """The cell (i, j)'s low lies more than ``depth`` below at least three quarters (and at least
    three) of the ground candidates ``zc`` in its 5 x 5 window: a few stray returns side by side
    under bare ground — they shield each other from the 3 x 3 dip test, and far below the ground
    they would drag the slope envelope down over tens of metres."""
    z = zlow[j * width + i]
    n = 0
    high = 0
    for jj in range(max(j - 2, 0), min(j + 3, height)):
        row = jj * width
        for ii in range(max(i - 2, 0), min(i + 3, width)):
            v = zc[row + ii]
            if math.isfinite(v) and (ii != i or jj != j):
                n += 1
                high += v > z + depth
    return high >= 3 and 4 * high >= 3 * n


@nb.njit(cache=True, inline="always")
def _neighbour_lows(zlow: F32, i: int, j: int, width: int, height: int) -> tuple[int, float, float]:
    """(count, lowest, highest) of the finite lows among the 8 neighbours of cell (i, j)."""
    lowest = np.inf
    highest = -np.inf
    count = 0
    for dj in range(-1, 2):
        jj = j + dj
        if jj < 0 or jj >= height:
            continue
        for di in range(-1, 2):
            ii = i + di
            if ii < 0 or ii >= width or (di == 0 and dj == 0):
                continue
            v = zlow[jj * width + ii]
            if math.isfinite(v):
                count += 1
                lowest = min(lowest, v)
                highest = max(highest, v)
    return count, lowest, highest


@nb.njit(cache=True, nogil=True)
def _remove_dips(zlow: F32, occ: I32, width: int, height: int, depth: float) -> F32:
    out: F32 = zlow.copy()  # (a slice assignment would compile numba's shape-mismatch error machinery)
    for q in range(occ.shape[0]):
        c = occ[q]
        count, lowest, _highest = _neighbour_lows(zlow, c % width, c // width, width, height)
        if count >= 3 and zlow[c] < lowest - depth:
            out[c] = np.nan
    return out


def remove_dips(zlow: F32, occ: I32, shape: tuple[int, int], depth: float) -> F32:
    """``zlow`` without isolated dips: cells more than ``depth`` m below every one of at least three
    occupied neighbours become NaN (a lone reflection must not shape the envelope)."""
    h, w = shape
    return _remove_dips(zlow, occ, int(w), int(h), float(depth))


@nb.njit(cache=True, inline="always")
def _chamfer_rows(t: F32, a: int, b: int, d: int, width: int, r: np.float32, diag: np.float32) -> None:
    """One chamfer step of two lattice rows at once: row ``a`` from the finished row ``b`` (its
    neighbour row on the side the pass comes from), then row ``d`` (the next row) from row ``a``,
    one cell behind it (it needs ``a``'s cell beyond its own), columns in the direction ``+1`` for the
    forward pass, so that the two serial chains along the rows overlap. Row offsets into ``t``;
    width >= 3. Exactly ``_chamfer_row(a, b)`` then ``_chamfer_row(d, a)``."""
    last = width - 1
    va = min(t[a], t[b] + r, t[b + 1] + diag)
    t[a] = va
    ua = min(t[a + 1], t[b + 1] + r, t[b] + diag, t[b + 2] + diag)
    va = min(ua, va + r)
    t[a + 1] = va
    vd = min(t[d], t[a] + r, t[a + 1] + diag)
    t[d] = vd
    for i in range(2, last):
        ua = min(t[a + i], t[b + i] + r, t[b + i - 1] + diag, t[b + i + 1] + diag)
        va = min(ua, va + r)
        t[a + i] = va
        k = i - 1
        ud = min(t[d + k], t[a + k] + r, t[a + k - 1] + diag, t[a + k + 1] + diag)
        vd = min(ud, vd + r)
        t[d + k] = vd
    t[a + last] = min(t[a + last], t[b + last] + r, t[b + last - 1] + diag, va + r)
    k = last - 1
    ud = min(t[d + k], t[a + k] + r, t[a + k - 1] + diag, t[a + k + 1] + diag)
    vd = min(ud, vd + r)
    t[d + k] = vd
    t[d + last] = min(t[d + last], t[a + last] + r, t[a + last - 1] + diag, vd + r)


@nb.njit(cache=True, inline="always")
def _chamfer_rows_back(t: F32, a: int, b: int, d: int, width: int, r: np.float32, diag: np.float32) -> None:
    """``_chamfer_rows`` for the backward pass: columns right to left, ``d`` one cell behind ``a``."""
    last = width - 1
    va = min(t[a + last], t[b + last] + r, t[b + last - 1] + diag)
    t[a + last] = va
    ua = min(t[a + last - 1], t[b + last - 1] + r, t[b + last - 2] + diag, t[b + last] + diag)
    va = min(ua, va + r)
    t[a + last - 1] = va
    vd = min(t[d + last], t[a + last] + r, t[a + last - 1] + diag)
    t[d + last] = vd
    for i in range(last - 2, 0, -1):
        ua = min(t[a + i], t[b + i] + r, t[b + i - 1] + diag, t[b + i + 1] + diag)
        va = min(ua, va + r)
        t[a + i] = va
        k = i + 1
        ud = min(t[d + k], t[a + k] + r, t[a + k - 1] + diag, t[a + k + 1] + diag)
        vd = min(ud, vd + r)
        t[d + k] = vd
    t[a] = min(t[a], t[b] + r, t[b + 1] + diag, va + r)
    ud = min(t[d + 1], t[a + 1] + r, t[a] + diag, t[a + 2] + diag)
    vd = min(ud, vd + r)
    t[d + 1] = vd
    t[d] = min(t[d], t[a] + r, t[a + 1] + diag, vd + r)


@nb.njit(cache=True, inline="always")
def _chamfer(t: F32, width: int, height: int, rise: float) -> None:
    """In place: the two chamfer passes of ``slope_envelope`` (t: +inf where no height). Each row
    takes the minimum of its own value, the finished row before it (+ rise, + √2 rise diagonally)
    and its left (forward pass; right, backward) neighbour + rise, in one loop (min is exact: the
    order of the candidates does not matter, only the one chain along the row is serial)."""
    diag = np.float32(rise * math.sqrt(2.0))
    r = np.float32(rise)
    last = width - 1
    v = t[0]
    for i in range(1, width):  # the first row: the left neighbour only
        v = min(t[i], v + r)
        t[i] = v
    j2 = 1
    while width >= 3 and j2 + 1 < height:  # forward, two rows at a time (same operations)
        _chamfer_rows(t, j2 * width, (j2 - 1) * width, (j2 + 1) * width, width, r, diag)
        j2 += 2
    for j in range(j2, height):  # forward, the row left
        row = j * width
        b = row - width
        if width == 1:
            t[row] = min(t[row], t[b] + r)
            continue
        v = min(t[row], t[b] + r, t[b + 1] + diag)
        t[row] = v
        for i in range(1, last):
            v = min(t[row + i], t[b + i] + r, t[b + i - 1] + diag, t[b + i + 1] + diag, v + r)
            t[row + i] = v
        t[row + last] = min(t[row + last], t[b + last] + r, t[b + last - 1] + diag, v + r)
    row = (height - 1) * width
    v = t[row + last]
    for i in range(width - 2, -1, -1):  # the last row: the right neighbour only
        v = min(t[row + i], v + r)
        t[row + i] = v
    j2 = height - 2
    while width >= 3 and j2 - 1 >= 0:  # backward, two rows at a time
        _chamfer_rows_back(t, j2 * width, (j2 + 1) * width, (j2 - 1) * width, width, r, diag)
        j2 -= 2
    for j in range(j2, -1, -1):  # backward, the row left
        row = j * width
        a = row + width
        if width == 1:
            t[row] = min(t[row], t[a] + r)
            continue
        v = min(t[row + last], t[a + last] + r, t[a + last - 1] + diag)
        t[row + last] = v
        for i in range(last - 1, 0, -1):
            v = min(t[row + i], t[a + i] + r, t[a + i - 1] + diag, t[a + i + 1] + diag, v + r)
            t[row + i] = v
        t[row] = min(t[row], t[a] + r, t[a + 1] + diag, v + r)


@nb.njit(cache=True, nogil=True)
def _slope_envelope(z: F32, width: int, height: int, rise: float) -> F32:
    inf = np.float32(np.inf)
    t = np.empty(z.shape[0], dtype=np.float32)
    for c in range(z.shape[0]):
        v = z[c]
        t[c] = v if math.isfinite(v) else inf
    _chamfer(t, width, height, rise)
    return t


@nb.njit(cache=True, nogil=True)
def _envelope_reject(
    zc: F32, zlow: F32, occ: I32, width: int, height: int, depth: float, narrow: float, rise: float,
    tol: np.float32,
) -> None:  # fmt: skip
    inf = np.float32(np.inf)
    nc = width * height
    t = np.empty(nc, dtype=np.float32)
    for c in range(nc):
        v = zlow[c]
        t[c] = v if math.isfinite(v) else inf
    for q in range(occ.shape[0]):  # remove_dips, into the envelope's input
        c = occ[q]
        i = c % width
        j = c // width
        lowest = np.inf
        highest = -np.inf
        count = 0
        if 0 < i < width - 1 and 0 < j < height - 1:  # inside: the 8 neighbours, no branch
            for p in (c - width - 1, c - width, c - width + 1, c - 1, c + 1, c + width - 1, c + width,
                      c + width + 1):  # fmt: skip
                v = zlow[p]
                f = math.isfinite(v)
                count += f
                lowest = min(lowest, v) if f else lowest
                highest = max(highest, v) if f else highest
        else:  # at the lattice's border
            count, lowest, highest = _neighbour_lows(zlow, i, j, width, height)
        isolated = count >= 3 and zlow[c] < lowest - depth
        if isolated or (zlow[c] < highest - narrow and _narrow_dip(zlow, zc, i, j, width, height, narrow)):
            t[c] = inf
    _chamfer(t, width, height, rise)
    nan = np.float32(np.nan)
    for c in range(nc):  # numpy's zc[~(zlow - env <= tol)] = nan, in float32
        zc[c] = zc[c] if zlow[c] - t[c] <= tol else nan  # (a select: vectorized)


def slope_envelope(z: F32, shape: tuple[int, int], rise: float) -> F32:
    """(cells,) the highest surface at or below every finite ``z`` that rises at most ``rise`` m per
    cell step (√2 · rise diagonally); +inf everywhere when no cell is finite."""
    h, w = shape
    return _slope_envelope(np.ascontiguousarray(z, dtype=np.float32), int(w), int(h), float(rise))


def envelope_reject(
    zc: F32, zlow: F32, occ: I32, shape: tuple[int, int], depth: float, rise: float, tolerance: float,
    narrow: float = math.inf,
) -> None:  # fmt: skip
    """In place: ``zc[~(zlow - envelope <= tolerance)] = NaN`` (float32) with ``envelope`` =
    ``slope_envelope(remove_dips(zlow, occ, shape, depth), shape, rise)`` — the candidates standing
    on something — in one kernel, without the intermediate lattices. With a finite ``narrow`` (m)
    the envelope also ignores the lows more than ``narrow`` below three quarters of the ground
    candidates of their 5 x 5 window (``_narrow_dip``: stray returns side by side, far under
    bare ground)."""
    h, w = shape
    _envelope_reject(
        zc, zlow, occ, int(w), int(h), float(depth), float(narrow), float(rise), np.float32(tolerance)
    )  # fmt: skip


@nb.njit(cache=True, nogil=True)
def _pit_rims(
    pre: F32, zc: F32, zlow: F32, width: int, height: int, ox: float, oy: float, s: float, sx: float,
    sy: float, sz: float, scan_res: float, rise: float, tol: float, depth: float, radius: int, cells: I32,
) -> F32:  # fmt: skip
    nc = width * height
    rim = np.full(nc, np.nan, dtype=np.float32)
    for r in range(cells.shape[0]):  # (each cell on its own: any order)
        c = cells[r]
        z = pre[c]
        if not math.isfinite(z) or math.isfinite(zc[c]):
            continue  # no candidate, or the envelope kept it
        i = c % width
        j = c // width
        lc = zlow[c]
        dc = (ox + (i + 0.5) * s - sx) ** 2 + (oy + (j + 0.5) * s - sy) ** 2
        if dc * scan_res > s * max(sz - lc, 1e-3):
            continue  # scan lines farther apart than a cell: lower ground beyond is a gap between them
        beyond = False
        before = False
        for jj in range(max(0, j - radius), min(height, j + radius + 1)):
            for ii in range(max(0, i - radius), min(width, i + radius + 1)):
                q = jj * width + ii
                lq = zlow[q]
                if q == c or not math.isfinite(lq):
                    continue
                if lq + rise * math.sqrt((ii - i) ** 2 + (jj - j) ** 2) >= lc - tol:
                    continue  # q does not pull the envelope under this cell's low
                dq = (ox + (ii + 0.5) * s - sx) ** 2 + (oy + (jj + 0.5) * s - sy) ** 2
                if dq <= dc:
                    before = True  # lower ground on the sensor's side: it stands on something
                    break
                if lq < z - depth:
                    beyond = True
            if before:
                break
        if beyond and not before:
            rim[c] = z
    return rim


def pit_rims(
    pre: F32, zc: F32, zlow: F32, lattice: tuple[float, float, float], shape: tuple[int, int],
    sensor: tuple[float, float, float], scan_resolution: float, rise: float, tolerance: float, depth: float,
    radius: int, cells: I32 | None = None,
) -> F32:  # fmt: skip
    """(cells,) the candidate ``pre`` of the cells the slope envelope dropped (``zc`` NaN) only
    because of lower ground BEYOND them seen from the sensor — lows within ``radius`` cells that
    pull the envelope (rising ``rise`` per cell) more than ``tolerance`` under the cell's low, at
    least one more than ``depth`` below its candidate, none on the sensor's side: the rim of a pit
    or a drop edge, not something standing on the ground (whose lower ground lies before it too);
    NaN elsewhere. ``cells`` (int32 flat cells): the only cells with a candidate ``pre`` (e.g. the
    occupied ones); default all."""
    ox, oy, s = lattice
    h, w = shape
    where = np.arange(h * w, dtype=np.int32) if cells is None else np.ascontiguousarray(cells, np.int32)
    return _pit_rims(
        pre, zc, zlow, int(w), int(h), float(ox), float(oy), float(s), float(sensor[0]), float(sensor[1]),
        float(sensor[2]), math.radians(scan_resolution), float(rise), float(tolerance), float(depth), int(radius),
        where,
    )  # fmt: skip


@nb.njit(cache=True, inline="always")
def _slide(src: F32, dst: F32, base: int, stride: int, n: int, r: int, sign: float, buf: I32) -> None:
    """dst[k] = extreme (min for sign 1, max for sign −1) of src over the window k ± r of one lattice
    line (element k at ``base + k * stride``), truncated at the ends: a monotonic queue, O(n)."""
    head = 0
    tail = 0
    nxt = 0
    for k in range(n):
        hi = min(n - 1, k + r)
        while nxt <= hi:
            v = sign * src[base + nxt * stride]
            while tail > head and sign * src[base + buf[tail - 1] * stride] >= v:
                tail -= 1
            buf[tail] = nxt
            tail += 1
            nxt += 1
        while buf[head] < k - r:
            head += 1
        dst[base + k * stride] = src[base + buf[head] * stride]


@nb.njit(cache=True, nogil=True)
def _lowest_surface(
    z: F32, grade: F32, width: int, height: int, s: float, slope_step: float, max_radius: int
) -> tuple[B, F32]:
    nc = width * height
    cur = np.empty(nc, dtype=np.float32)  # the surface opened with the previous window (the lows first)
    a = np.empty(nc, dtype=np.float32)
    b = np.empty(nc, dtype=np.float32)
    buf = np.empty(max(width, height), dtype=np.int32)
    obj = np.zeros(nc, dtype=np.bool_)
    inf = np.float32(np.inf)
    for c in range(nc):
        cur[c] = z[c]
    for r in range(1, max_radius + 1):
        for c in range(nc):  # erosion: the lowest cell in the (2r+1)² window; empty cells do not count
            v = z[c]
            a[c] = v if math.isfinite(v) else inf
        for j in range(height):
            _slide(a, b, j * width, 1, width, r, 1.0, buf)
        for i in range(width):
            _slide(b, a, i, width, height, r, 1.0, buf)
        for c in range(nc):  # dilation of the eroded surface: the highest of it in the window
            if a[c] == inf:
                a[c] = -inf
        for j in range(height):
            _slide(a, b, j * width, 1, width, r, -1.0, buf)
        for i in range(width):
            _slide(b, a, i, width, height, r, -1.0, buf)
        limit = slope_step * r
        for c in range(nc):
            if not math.isfinite(z[c]):
                continue
            i = c % width
            j = c // width
            fit = min(i, j, width - 1 - i, height - 1 - j)  # the largest window inside the lattice
            if fit >= r:
                if cur[c] - a[c] > limit:
                    obj[c] = True
                cur[c] = a[c]
                continue
            # the window reaches past the lattice: cut there, a plane rising towards the edge drops
            # by its grade per step beyond the fitting window (one cell in x and one in y at most);
            # ``cur`` stays the surface opened with the fitting window
            g = grade[c]
            if math.isfinite(g) and cur[c] - a[c] > limit + g * s * (r - fit):
                obj[c] = True
    for c in range(nc):
        if not math.isfinite(z[c]):
            cur[c] = np.nan
    return obj, cur


def lowest_surface(
    z: F32, shape: tuple[int, int], slope_step: float, max_radius: int, grade: F32 | None = None,
    cell_size: float = 1.0,
) -> tuple[B, F32]:  # fmt: skip
    """Progressive morphological filter of the lattice lows ``z`` (NaN = empty cell), as in the
    airborne-LiDAR ground filters (Zhang et al. 2003; Pingel et al. 2013, SMRF).

    ``z`` is opened (erosion, then dilation; empty cells ignored) with square windows of radius
    r = 1 … ``max_radius`` cells. Opening keeps a plane of any slope, so hillsides pass; it cuts
    anything narrower than the window that stands above its surroundings. A cell is an *object*
    (a roof, a canopy, a hedge — no ground) when one step of the window lowers it by more than
    ``slope_step`` × r (m): narrow rises that steep are no terrain. A cell is tested only with the
    windows that fit inside the lattice — a truncated window cuts a plane rising towards the edge by
    its grade per step, so beyond the fitting window the drop since that window may exceed the
    limit by ``grade`` (cells,; |∂z/∂x| + |∂z/∂y| of the cell's own plane, NaN = none: no test
    there) per step (``cell_size`` m).
    Returns the object mask (cells,) and the surface opened with the largest window that fits at
    each cell inside the lattice (cells,; NaN at empty cells): the lows themselves on a plane, below
    the top of anything the window cuts.
    """
    h, w = shape
    g = np.full(h * w, np.nan, np.float32) if grade is None else np.ascontiguousarray(grade, np.float32)
    return _lowest_surface(
        np.ascontiguousarray(z, dtype=np.float32), g, int(w), int(h), float(cell_size), float(slope_step),
        int(max_radius),
    )  # fmt: skip


@nb.njit(cache=True, nogil=True)
def _supported_cells(
    t: F32, evidence: B, conf: F32, gx: F32, gy: F32, nband: I32, width: int, height: int, s: float,
    min_conf: float, tol: float, min_agree: int, sparse: int, cells: I32,
) -> B:  # fmt: skip
    nc = width * height
    out = np.empty(nc, dtype=np.bool_)
    for c in range(nc):
        out[c] = evidence[c]
    if min_agree <= 0:
        return out
    # the neighbours a cell may count (confident evidence with a plane), counted first: a cell is
    # looked at once, when its count reaches min_agree (each cell's test is its own: any order)
    votes = np.zeros(nc, dtype=np.uint8)
    isv = np.zeros(nc, dtype=np.bool_)  # the voters
    look = np.empty(min(nc, 9 * cells.shape[0]), dtype=np.int32)
    nl = 0
    for r in range(cells.shape[0]):
        p = cells[r]
        if not evidence[p] or conf[p] < min_conf or not (math.isfinite(gx[p]) and math.isfinite(gy[p])):
            continue
        isv[p] = True
        i = p % width
        j = p // width
        for jj in range(max(0, j - 1), min(height, j + 2)):
            for ii in range(max(0, i - 1), min(width, i + 2)):
                q = jj * width + ii
                v = votes[q] + 1
                votes[q] = v
                if v == min_agree:
                    look[nl] = q
                    nl += 1
    for r in range(nl):
        c = look[r]  # (an evidence cell counted itself, but is never looked at)
        if evidence[c] or nband[c] >= sparse or not math.isfinite(t[c]):
            continue  # a well-sampled cell that failed on its own points is no ground
        i = c % width
        j = c // width
        lo = math.inf
        hi = -math.inf
        k = 0
        for jj in range(max(0, j - 1), min(height, j + 2)):
            for ii in range(max(0, i - 1), min(width, i + 2)):
                p = jj * width + ii
                if not isv[p]:
                    continue
                a = gx[p]
                b = gy[p]
                z = t[p] + (a * (i - ii) + b * (j - jj)) * s  # the neighbour's plane at this centre
                lo = min(lo, z)
                hi = max(hi, z)
                k += 1
        if k >= min_agree and hi - lo <= tol and abs(t[c] - 0.5 * (hi + lo)) <= tol:
            out[c] = True
    return out


def supported_cells(
    t: F32, evidence: B, conf: F32, gx: F32, gy: F32, nband: I32, shape: tuple[int, int], cell_size: float,
    min_conf: float, tol: float, min_agree: int, sparse: int, cells: I32 | None = None,
) -> B:  # fmt: skip
    """(cells,) the cells whose ground counts as observed: the ground-evidence cells, and a sparse
    cell (fewer than ``sparse`` ground-band points, ``nband``) without evidence of its own where at least ``min_agree`` of its 8 neighbours hold ground
    evidence of confidence ``min_conf`` or more whose planes (``gx``, ``gy``, m/m) predict the
    same height at its centre — within ``tol`` m of each other and of the cell's terrain ``t``:
    sparse ground between well-observed ground (a far road cell whose few returns fit no plane
    alone), but not a cell between two levels (a curb face, where the road's and the sidewalk's
    planes disagree). A cell with ``sparse`` band points or more that failed on its own points is
    no ground (dense data that fits no ground plane). ``min_agree`` 0: the evidence alone.
    ``cells`` (int32 flat cells): the only cells that may hold evidence (e.g. the occupied ones);
    default all."""
    h, w = shape
    ev = np.ascontiguousarray(evidence, np.bool_).ravel()
    where = np.flatnonzero(ev).astype(np.int32) if cells is None else np.ascontiguousarray(cells, np.int32)
    return _supported_cells(
        np.ascontiguousarray(t, np.float32).ravel(), ev,
        np.ascontiguousarray(conf, np.float32).ravel(), np.ascontiguousarray(gx, np.float32).ravel(),
        np.ascontiguousarray(gy, np.float32).ravel(), np.ascontiguousarray(nband, np.int32).ravel(), int(w),
        int(h), float(cell_size), float(min_conf), float(tol), int(min_agree), int(sparse), where,
    )  # fmt: skip


@nb.njit(cache=True, nogil=True)
def _continue_planes(
    t: F32, conf: F32, evidence: B, outlier: B, cand: F32, gx: F32, gy: F32, nband: I32, width: int,
    height: int, s: float, tol: float, rise: float, full_count: float, min_count: float, cells: I32,
) -> int:  # fmt: skip
    accepted = 0
    seen = evidence.copy()  # the neighbours' evidence before this pass: no chain of accepted cells
    for r in range(cells.shape[0]):  # (each cell against ``seen`` only: any order)
        c = cells[r]
        z = cand[c]
        if seen[c] or outlier[c] or nband[c] < min_count or not math.isfinite(z):
            continue
        a = gx[c]
        b = gy[c]
        if (a * a + b * b) * s * s < tol * tol:
            continue  # level: a lid, a shelf, the rim of a pit (the envelope's own cases)
        i = c % width
        j = c // width
        steep = False  # it stands higher above observed ground beside it than the slope allows
        for jj in range(max(0, j - 1), min(height, j + 2)):
            for ii in range(max(0, i - 1), min(width, i + 2)):
                q = jj * width + ii
                if seen[q] and z - t[q] > tol + rise * math.sqrt((ii - i) ** 2 + (jj - j) ** 2):
                    steep = True
        if steep:
            continue
        for k in range(4):
            ii = i + (1 if k == 0 else (-1 if k == 1 else 0))
            jj = j + (1 if k == 2 else (-1 if k == 3 else 0))
            if ii < 0 or jj < 0 or ii >= width or jj >= height:
                continue
            q = jj * width + ii
            if not seen[q] or not (math.isfinite(gx[q]) and math.isfinite(gy[q])):
                continue
            di = (ii - i) * s
            dj = (jj - j) * s
            # each plane at the other's centre: one surface continues (a ramp beside its side
            # face), a lid or a step does not
            if abs(t[q] - di * gx[q] - dj * gy[q] - z) <= tol and abs(z + di * a + dj * b - t[q]) <= tol:
                t[c] = z
                conf[c] = min(1.0, nband[c] / full_count)
                evidence[c] = True
                accepted += 1
                break
    return accepted


def continue_planes(
    t: F32, conf: F32, evidence: B, outlier: B, cand: F32, gx: F32, gy: F32, nband: I32,
    shape: tuple[int, int], cell_size: float, tol: float, rise: float, full_count: float,
    min_count: int, cells: I32 | None = None,
) -> int:  # fmt: skip
    """In place: a sloped candidate (``cand``, plane gradient ``gx``, ``gy``: rising more than ``tol``
    across the cell; the cell's own, before the slope envelope) with at least ``min_count``
    ground-band points (``nband``) of a cell without ground evidence becomes evidence when its
    plane and that of a 4-neighbour with evidence (height ``t``) each pass within ``tol`` m of the
    other's centre — the same surface continues (a ramp's cells beside its side face, which the
    envelope of the ground beside them caps); level cells the envelope rejects (a box lid, a
    step's top, the rim of a pit) stay rejected. A cell standing more than ``tol`` + ``rise`` (m per
    cell step) above a neighbour with evidence stays out (the slope limit), and so do outlier cells.
    Confidence as for evidence (``nband / full_count``). One pass against the evidence before it
    (no chains); returns the number of cells accepted. ``cells`` (int32 flat cells): the only cells
    that may hold a candidate (e.g. the occupied ones); default all."""
    h, w = shape
    where = np.arange(h * w, dtype=np.int32) if cells is None else np.ascontiguousarray(cells, np.int32)
    n: int = _continue_planes(
        t, conf, evidence, outlier, cand, gx, gy, nband, int(w), int(h), float(cell_size), float(tol),
        float(rise), float(full_count), float(min_count), where,
    )  # fmt: skip
    return n


@nb.njit(cache=True, inline="always")
def _mark_rows(near: B, width: int, height: int, j: int, lo: int, hi: int, reach: int) -> None:
    """near[jj, lo:hi + 1] = True for the rows jj within ``reach`` of row j."""
    for jj in range(max(0, j - reach), min(height, j + reach + 1)):
        row = jj * width
        for ii in range(lo, hi + 1):
            near[row + ii] = True


@nb.njit(cache=True, nogil=True)
def _near_cells(occ: I32, width: int, height: int, reach: int) -> B:
    near = np.zeros(width * height, dtype=np.bool_)
    # occ ascending: the windows of the occupied cells of one row that overlap or touch merge into
    # one span of columns, marked once in each of the 2 reach + 1 rows around it
    j = -1
    lo = 0
    hi = -1
    for q in range(occ.shape[0]):
        c = occ[q]
        i = c % width
        jc = c // width
        a = max(0, i - reach)
        b = min(width - 1, i + reach)
        if jc == j and lo <= a <= hi + 1:
            hi = max(hi, b)
            continue
        if j >= 0:
            _mark_rows(near, width, height, j, lo, hi, reach)
        j = jc
        lo = a
        hi = b
    if j >= 0:
        _mark_rows(near, width, height, j, lo, hi, reach)
    return near


def near_cells(occ: I32, shape: tuple[int, int], reach: int) -> B:
    """(cells,) True within ``reach`` cells (Chebyshev) of an occupied cell (``occ``: flat cells, ascending)."""
    h, w = shape
    return _near_cells(occ, int(w), int(h), int(reach))


@nb.njit(cache=True, nogil=True)
def _evidence_gradient(gx: F32, gy: F32, evidence: B) -> F32:
    n = gx.shape[0]
    out = np.empty((2, n), dtype=np.float32)
    nan = np.float32(np.nan)
    for c in range(n):
        e = evidence[c]
        out[0, c] = gx[c] if e else nan
        out[1, c] = gy[c] if e else nan
    return out


def evidence_gradient(gx: F32, gy: F32, evidence: B) -> F32:
    """(2, cells) the patch gradient (∂z/∂x, ∂z/∂y) where the cell has ground ``evidence``, NaN elsewhere."""
    return _evidence_gradient(
        np.ascontiguousarray(gx, np.float32).ravel(), np.ascontiguousarray(gy, np.float32).ravel(),
        np.ascontiguousarray(evidence, np.bool_).ravel(),
    )  # fmt: skip


# ---------------------------------------------------------------------------------- growth


@nb.njit(cache=True, inline="always")
def _ray_blocked(
    t: F32, evidence: B, width: int, height: int, ox: float, oy: float, s: float,
    sx: float, sy: float, sz: float, px: float, py: float, pz: float, ground: float,
    tolerance: float, skip: float,
) -> bool:  # fmt: skip
    """The line of sight sensor → point passes more than ``tolerance`` below observed ground
    (an evidence cell) before reaching the point. Walked back from the point, one cell at a
    time, only as far as the ray can lie below ``ground`` (the height expected there)."""
    dx = px - sx
    dy = py - sy
    dist = math.sqrt(dx * dx + dy * dy)
    if dist <= skip + s or pz >= sz:
        return False
    ux = dx / dist
    uy = dy / dist
    rise = (sz - pz) / dist  # ray height gained per metre back towards the sensor
    back = min((ground - pz) / rise + s, dist - skip)
    d = s
    while d < back:
        fi = math.floor((px - ux * d - ox) / s)
        fj = math.floor((py - uy * d - oy) / s)
        if 0 <= fi < width and 0 <= fj < height:
            q = int(fj) * width + int(fi)
            if evidence[q] and t[q] > pz + rise * d + tolerance:
                return True
        d += s
    return False


@nb.njit(cache=True, nogil=True)
def _grow_from_sensor(
    zc: F32, gx: F32, gy: F32, zlow: F32, nband_cell: I32, near: B, width: int, height: int, ox: float, oy: float,
    s: float, sx: float, sy: float, sz: float, seed: float, seed_radius: int, rise: float,
    gap_rise: float, step: float, tolerance: float, full_count: float, decay: float,
    outlier_depth: float, skip: float, bridge: int, rim: F32,
) -> tuple[F32, F32, B, B]:  # fmt: skip
    nc = width * height
    t = np.full(nc, np.nan, dtype=np.float32)
    conf = np.zeros(nc, dtype=np.float32)
    gap = np.full(nc, np.inf, dtype=np.float32)  # metres since the last ground evidence
    crossed = np.zeros(nc, dtype=np.bool_)  # that stretch holds points of something standing there
    done = np.zeros(nc, dtype=np.bool_)
    evidence = np.zeros(nc, dtype=np.bool_)
    outlier = np.zeros(nc, dtype=np.bool_)
    si = math.floor((sx - ox) / s)
    sj = math.floor((sy - oy) / s)
    if math.isfinite(seed):  # the ground under the sensor, where the vehicle hides it
        for jj in range(max(0, sj - seed_radius), min(height, sj + seed_radius + 1)):
            for ii in range(max(0, si - seed_radius), min(width, si + seed_radius + 1)):
                c = jj * width + ii
                t[c] = seed
                conf[c] = 0.5
                gap[c] = 0.0
                done[c] = True
    diag = s * 1.4142135
    rmax = max(si, width - 1 - si, sj, height - 1 - sj)
    for r in range(0, rmax + 1):
        j0 = sj - r
        j1 = sj + r
        for j in range(max(j0, 0), min(j1, height - 1) + 1):
            full_row = (j == j0) | (j == j1)
            i = max(si - r, 0) if full_row else si - r
            ib = min(si + r, width - 1) if full_row else si + r
            inc = 1 if full_row else max(2 * r, 1)
            while i <= ib:
                if i < 0 or i >= width:
                    i += inc
                    continue
                c = j * width + i
                if done[c] or not near[c]:
                    i += inc
                    continue
                wsum = 0.0
                zsum = 0.0
                csum = 0.0
                g = np.inf
                x = False
                for dj in range(-1, 2):
                    jj = j + dj
                    if jj < 0 or jj >= height:
                        continue
                    row = jj * width
                    for di in range(-1, 2):
                        ii = i + di
                        if ii < 0 or ii >= width:
                            continue
                        q = row + ii
                        if not done[q]:
                            continue
                        if di != 0 and dj != 0:
                            d = diag
                            w = 0.7071 * (conf[q] + 1e-3)
                        else:
                            d = s
                            w = conf[q] + 1e-3
                        wsum += w
                        zsum += w * t[q]
                        csum += w * conf[q]
                        if gap[q] + d < g:
                            g = gap[q] + d
                            x = crossed[q]
                if wsum <= 0.0 and bridge > 0:  # across the empty stretch back towards the sensor
                    cx = ox + (i + 0.5) * s
                    cy = oy + (j + 0.5) * s
                    dx = sx - cx
                    dy = sy - cy
                    dist = math.sqrt(dx * dx + dy * dy)
                    if dist > 0.0:
                        ux = dx / dist * s
                        uy = dy / dist * s
                        for k in range(2, bridge + 1):
                            fi = math.floor((cx + ux * k - ox) / s)
                            fj = math.floor((cy + uy * k - oy) / s)
                            if fi < 0 or fj < 0 or fi >= width or fj >= height:
                                break
                            q = int(fj) * width + int(fi)
                            if done[q]:
                                wsum = conf[q] + 1e-3
                                zsum = wsum * t[q]
                                csum = wsum * conf[q]
                                g = gap[q] + k * s
                                x = crossed[q]
                                break
                z = zc[c]
                if wsum <= 0.0:  # nothing known before this cell: its evidence starts a front
                    if math.isfinite(z):
                        t[c] = z
                        conf[c] = min(1.0, nband_cell[c] / full_count)
                        gap[c] = 0.0
                        evidence[c] = True
                        done[c] = True
                    i += inc
                    continue
                pred = zsum / wsum
                # the ground may rise by the slope over one cell and at gap_rise over unseen
                # stretches — across something standing on it by no more than a step, unless the
                # candidate's own slope carries it up there (a ramp past a rough cell; a box lid
                # or a hedge top is level)
                far = gap_rise * max(g - s, 0.0)
                if x:
                    a = gx[c]
                    b = gy[c]
                    # the candidate plane's grade: float32 hypot, as np.hypot (0 where no plane)
                    gr = np.float32(math.hypot(a, b)) if (math.isfinite(a) and math.isfinite(b)) else 0.0
                    gr = gr if math.isfinite(gr) else 0.0
                    up = tolerance + step + max(far, gr * g)
                else:
                    up = tolerance + rise + far
                ok = math.isfinite(z) and z <= pred + up
                if not ok and rim.shape[0] > 0 and not x and g <= diag + 1e-6 and not math.isfinite(z):
                    # a candidate the slope envelope dropped (lower ground within the slope's reach:
                    # a pit's floor) that continues the ground grown up to it is the pit's rim
                    zr = rim[c]
                    if math.isfinite(zr) and pred - tolerance - rise <= zr <= pred + tolerance:
                        z = zr
                        ok = True
                zl = zlow[c]
                if zl < pred - outlier_depth:
                    # far below the ground grown so far: possible only if the line of sight allows
                    cx = ox + (i + 0.5) * s
                    cy = oy + (j + 0.5) * s
                    if _ray_blocked(
                        t, evidence, width, height, ox, oy, s, sx, sy, sz, cx, cy, zl, pred,
                        tolerance, skip,
                    ):  # fmt: skip
                        outlier[c] = True
                        ok = False
                if ok:
                    t[c] = z
                    conf[c] = min(1.0, nband_cell[c] / full_count)
                    gap[c] = 0.0
                    crossed[c] = False
                    evidence[c] = True
                else:
                    t[c] = pred
                    conf[c] = decay * csum / wsum
                    gap[c] = g
                    crossed[c] = x or (math.isfinite(zl) and not outlier[c])
                done[c] = True
                i += inc
    return t, conf, evidence, outlier


def grow_from_sensor(
    zc: F32, gx: F32, gy: F32, zlow: F32, nband_cell: I32, near: B, lattice: tuple[float, float, float],
    shape: tuple[int, int], sensor: tuple[float, float, float], seed: float, seed_radius: int,
    rise: float, gap_rise: float, step: float, tolerance: float, full_count: float, decay: float,
    outlier_depth: float, skip: float, bridge: int, rim: F32 | None = None,
) -> tuple[F32, F32, B, B]:  # fmt: skip
    """Grow the terrain in square rings outward from the sensor's cell (it may lie off the lattice).

    Only cells flagged ``near`` are visited. Each predicts its height from the confidence-weighted
    mean of the grown cells around it — or, with none, from the first grown cell on the line back
    to the sensor within ``bridge`` cells. Its candidate ``zc`` (NaN = none) is ground evidence
    when it lies at most ``tolerance`` + ``rise`` (m, the slope over one cell) + ``gap_rise``
    (m/m) × the length of the stretch without evidence before it above the prediction — with
    ``step`` (m) instead of ``rise`` when that stretch held points of something standing on the
    ground (a box side, a curb face, a hedge): the terrain climbs no higher than a step across an
    obstacle unless the candidate's own ``grade`` (tan of its plane's slope) times the stretch
    explains the rise (a ramp past a rough cell; ``grade`` = hypot of the cell's plane gradient ``gx``,
    ``gy``, m/m, 0 where it has none). Lower candidates are accepted (the ground may drop) unless the robust low lies more
    than ``outlier_depth`` below the prediction on a line of sight that passes below observed
    ground (from ``skip`` m out): then the cell is an *outlier* cell (reflections, multipath) and
    keeps the prediction. ``rim`` (``pit_rims``; NaN / None = none): the candidates the slope
    envelope dropped at a pit's rim — ground evidence when ``zc`` has none, the cell's grown
    neighbour is evidence, nothing stood between and the rim lies from ``tolerance`` + ``rise``
    below to ``tolerance`` above the prediction (the level ground continues to the edge).
    Evidence confidence is ``min(1, nband_cell / full_count)``; a
    predicted cell gets ``decay`` × its neighbours'. A finite ``seed`` starts the cells within
    ``seed_radius`` of the sensor at that height.

    Returns per cell: height (NaN where not reached), confidence, evidence, outlier flags.
    """
    ox, oy, s = lattice
    h, w = shape
    return _grow_from_sensor(
        zc, gx, gy, zlow, nband_cell, near, int(w), int(h), float(ox), float(oy), float(s),
        float(sensor[0]), float(sensor[1]), float(sensor[2]), float(seed), int(seed_radius),
        float(rise), float(gap_rise), float(step), float(tolerance), float(full_count), float(decay),
        float(outlier_depth), float(skip), int(bridge),
        np.empty(0, dtype=np.float32) if rim is None else rim,
    )  # fmt: skip


@nb.njit(cache=True, nogil=True)
def _plane_grade(gx: F32, gy: F32) -> F32:
    out = np.empty(gx.shape[0], dtype=np.float32)
    for c in range(gx.shape[0]):
        a = gx[c]
        b = gy[c]
        if a != a or b != b:  # hypot of a NaN, without the call (slow): inf if the other is infinite
            out[c] = np.float32(np.inf) if (math.isinf(a) or math.isinf(b)) else np.float32(np.nan)
        else:
            out[c] = math.hypot(a, b)  # float32: libm's hypotf, as np.hypot
    return out


def plane_grade(gx: F32, gy: F32) -> F32:
    """(cells,) float32 ``np.hypot(gx, gy)``: the tangent of each candidate plane's slope (NaN where none)."""
    return _plane_grade(
        np.ascontiguousarray(gx, np.float32).ravel(), np.ascontiguousarray(gy, np.float32).ravel()
    )


@nb.njit(cache=True, nogil=True)
def _fill_outward(
    t: F32, conf: F32, zlow: F32, allowed: B, width: int, height: int, decay: float, clamp: float,
    max_steps: int,
) -> int:  # fmt: skip
    nc = width * height
    done = np.zeros(nc, dtype=np.bool_)
    queued = ~allowed
    frontier = np.empty(nc, dtype=np.int32)
    nxt = np.empty(nc, dtype=np.int32)
    for c in range(nc):
        if math.isfinite(t[c]):
            done[c] = True
    nf = 0
    for c in range(nc):
        if done[c] or queued[c]:
            continue
        i = c % width
        j = c // width
        hit = False
        for jj in range(max(0, j - 1), min(height, j + 2)):
            for ii in range(max(0, i - 1), min(width, i + 2)):
                if done[jj * width + ii]:
                    hit = True
        if hit:
            frontier[nf] = c
            queued[c] = True
            nf += 1
    filled = 0
    steps = 0
    while nf > 0 and steps < max_steps:
        steps += 1
        for q in range(nf):  # a layer sees only the layers before it
            c = frontier[q]
            i = c % width
            j = c // width
            wsum = 0.0
            zsum = 0.0
            csum = 0.0
            for jj in range(max(0, j - 1), min(height, j + 2)):
                for ii in range(max(0, i - 1), min(width, i + 2)):
                    p = jj * width + ii
                    if done[p] and math.isfinite(t[p]):
                        w = conf[p] + 1e-3
                        if ii != i and jj != j:
                            w *= 0.7071
                        wsum += w
                        zsum += w * t[p]
                        csum += w * conf[p]
            if wsum > 0.0:
                v = zsum / wsum
                z0 = zlow[c]
                if math.isfinite(z0) and v > z0 + clamp:  # never above the points seen in the cell
                    v = z0 + clamp
                t[c] = v
                conf[c] = decay * csum / wsum
        for q in range(nf):
            done[frontier[q]] = True
        filled += nf
        nn = 0
        for q in range(nf):
            c = frontier[q]
            i = c % width
            j = c // width
            for jj in range(max(0, j - 1), min(height, j + 2)):
                for ii in range(max(0, i - 1), min(width, i + 2)):
                    p = jj * width + ii
                    if not done[p] and not queued[p]:
                        queued[p] = True
                        nxt[nn] = p
                        nn += 1
        frontier, nxt = nxt, frontier
        nf = nn
    return filled


def fill_outward(
    t: F32, conf: F32, zlow: F32, allowed: B, shape: tuple[int, int], decay: float, clamp: float,
    max_steps: int,
) -> int:  # fmt: skip
    """In place: give every unknown (NaN) ``allowed`` cell of ``t`` a height, breadth-first outward
    from the known cells (at most ``max_steps`` layers), each the confidence-weighted mean of its
    known neighbours, never more than ``clamp`` m above the cell's robust low; confidence ×
    ``decay`` per layer. Returns the number of cells filled."""
    h, w = shape
    return int(
        _fill_outward(t, conf, zlow, allowed, int(w), int(h), float(decay), float(clamp), int(max_steps))
    )


@nb.njit(cache=True, nogil=True)
def _step_edges(t: F32, evidence: B, gx: F32, gy: F32, width: int, height: int, s: float, step: float) -> B:
    out = np.zeros(width * height, dtype=np.bool_)
    h = 0.5 * s
    for c in range(width * height):
        if not evidence[c]:
            continue
        i = c % width
        j = c // width
        for k in range(2):  # the right and the upper neighbour: every pair once
            ii = i + 1 - k
            jj = j + k
            if ii >= width or jj >= height:
                continue
            q = jj * width + ii
            if not evidence[q]:
                continue
            if not (
                math.isfinite(gx[c])
                and math.isfinite(gy[c])
                and math.isfinite(gx[q])
                and math.isfinite(gy[q])
            ):
                continue
            # both planes at the midpoint of the shared edge: a kink meets there, a step does not
            if k == 0:
                a = t[c] + gx[c] * h
                b = t[q] - gx[q] * h
            else:
                a = t[c] + gy[c] * h
                b = t[q] - gy[q] * h
            if b - a >= step:
                out[q] = True  # the upper side of the step
            elif a - b >= step:
                out[c] = True
    return out


def step_edges(
    t: F32, evidence: B, gx: F32, gy: F32, shape: tuple[int, int], cell_size: float, step: float
) -> B:
    """(cells,) evidence cells on the upper side of a step: of two neighbouring ground cells whose
    planes (height ``t`` at the centre, gradient ``gx``, ``gy``: m/m) lie ``step`` m or more apart
    where they meet — a curb, a ledge; a ramp's or a hill's planes meet at their shared edge."""
    h, w = shape
    return _step_edges(t, evidence, gx, gy, int(w), int(h), float(cell_size), float(step))


@nb.njit(cache=True, nogil=True)
def _step_cells(
    zmin: F32, zmax: F32, base: B, grade: F32, width: int, height: int, res: float, step: float
) -> B:  # fmt: skip
    out = np.zeros(width * height, dtype=np.bool_)
    diag = res * 1.4142135
    for c in range(width * height):
        z = zmin[c]
        if not math.isfinite(z):
            continue
        i = c % width
        j = c // width
        g = grade[c] if math.isfinite(grade[c]) else 0.0
        if zmax[c] - z - g * diag >= step:  # a step inside the cell (a curb's face with its top)
            out[c] = True
            continue
        for jj in range(max(0, j - 2), min(height, j + 3)):
            for ii in range(max(0, i - 2), min(width, i + 3)):
                q = jj * width + ii
                if q == c or not base[q]:
                    continue
                d = res * math.sqrt((ii - i) ** 2 + (jj - j) ** 2)
                gq = grade[q] if math.isfinite(grade[q]) else 0.0
                if z - zmin[q] - max(g, gq) * d >= step:
                    out[c] = True
                    break
    return out


def step_cells(
    zmin: F32, zmax: F32, base: B, grade: F32, width: int, height: int, resolution: float, step: float
) -> B:  # fmt: skip
    """(cells,) map cells holding a step: their points span ``step`` m or more (``zmin`` to ``zmax``)
    beyond what the terrain's grade (``grade``: tan of the slope, per cell) explains across the
    cell, or their lowest point stands ``step`` m above the lowest point of a cell up to two cells
    away whose lowest point is ground (``base``), beyond the grade over the distance (a scan may
    leave the cell between empty) —
    a curb, a box lid, a desk edge; not a ramp."""
    return _step_cells(
        np.ascontiguousarray(zmin, dtype=np.float32), np.ascontiguousarray(zmax, dtype=np.float32),
        np.ascontiguousarray(base, dtype=np.bool_),
        np.ascontiguousarray(grade, dtype=np.float32), int(width), int(height), float(resolution),
        float(step),
    )  # fmt: skip


# ---------------------------------------------------------------------------------- drops


@nb.njit(cache=True, nogil=True)
def _terrain_drops(
    t: F32, evidence: B, count: I32, top: F32, low: F32, width: int, height: int, ox: float, oy: float,
    s: float, has_sensor: bool, sx: float, sy: float, sz: float, max_drop: float, slope_step: float,
    scan_res: float, skip: float, max_hole: float, max_range: float, view_rot: F64, view_lo: F64,
    view_hi: F64, view_margin: float, needs_floor: bool,
) -> F32:  # fmt: skip
    nc = width * height
    depth = np.zeros(nc, dtype=np.float32)
    ref = np.full(nc, np.nan, dtype=np.float32)  # height of the edge a negative cell drops from
    # (a) observed ground more than max_drop (and more than the slope allows) below an observed
    # neighbour — seen from the higher side when the sensor is known
    for c in range(nc):
        if not evidence[c]:
            continue
        i = c % width
        j = c // width
        dc = (ox + (i + 0.5) * s - sx) ** 2 + (oy + (j + 0.5) * s - sy) ** 2
        for jj in range(max(0, j - 2), min(height, j + 3)):
            for ii in range(max(0, i - 2), min(width, i + 3)):
                q = jj * width + ii
                if q == c or not evidence[q]:
                    continue
                d = t[q] - t[c]
                allow = slope_step * math.sqrt((ii - i) ** 2 + (jj - j) ** 2)
                if d <= max_drop or d <= allow:
                    continue
                if has_sensor:
                    dq = (ox + (ii + 0.5) * s - sx) ** 2 + (oy + (jj + 0.5) * s - sy) ** 2
                    if dq > dc:
                        continue  # a step up seen from below: the step test's business
                if d > depth[c]:
                    depth[c] = d
                    ref[c] = t[q]
    # (b) missing ground behind a drop edge: from each observed ground cell, outward along the
    # line of sight over cells without points; the ground hidden there must lie below the ray
    # grazing the edge's highest point — a drop deeper than max_drop once that stretch is long
    # enough, provided scan lines lie closer together there than the stretch is long
    if has_sensor and scan_res > 0.0:
        diagonal = s * math.sqrt(2.0)
        for e in range(nc):
            # the edge: ground evidence, or the last few returns at ground level before the edge
            # (a rim cell the pit's border cuts holds too few to be evidence of its own)
            if not (evidence[e] or (count[e] > 0 and abs(low[e] - t[e]) <= slope_step)):
                continue
            i = e % width
            j = e // width
            cx = ox + (i + 0.5) * s
            cy = oy + (j + 0.5) * s
            dx = cx - sx
            dy = cy - sy
            de = math.sqrt(dx * dx + dy * dy)
            above = sz - top[e]
            if de <= skip or above <= 0.0:
                continue
            graze = above / de  # the grazing ray's descent per metre beyond the edge
            # stretch after which the ray, and so the hidden ground, lies max_drop below the edge's
            # ground — from its highest point: behind something standing on the edge cell (a wall,
            # a partition) the ray starts that much higher and the shadow is no evidence of a drop
            need = (max(top[e] - t[e], 0.0) + max_drop) / graze
            # the next scan line's ground point beyond the edge (exact: the first-order
            # de² · scan_res / height falls short by a sixth at 1.33° and 12 m, so the gap between
            # two rings read as a hole)
            lift = max(sz - t[e], 1e-3)
            beyond = math.atan2(lift, de) - scan_res
            spacing = lift / math.tan(beyond) - de if beyond > 0.0 else math.inf
            if spacing >= need or need > max_hole:
                continue
            ux = dx / de
            uy = dy / de
            # only an edge followed by a cell without points starts a stretch
            k0 = 1
            fi0 = math.floor((cx + ux * 0.5 * s - ox) / s)
            fj0 = math.floor((cy + uy * 0.5 * s - oy) / s)
            while k0 < 4 and fj0 * width + fi0 == e:
                k0 += 1
                fi0 = math.floor((cx + ux * k0 * 0.5 * s - ox) / s)
                fj0 = math.floor((cy + uy * k0 * 0.5 * s - oy) / s)
            if fi0 < 0 or fj0 < 0 or fi0 >= width or fj0 >= height or count[fj0 * width + fi0] > 0:
                continue
            # anything standing between the sensor and the edge casts its own shadow beyond it: the
            # ray over its top (at the far side of its cell) must also lie max_drop below the edge's
            # ground at the stretch's end
            drop_z = sz - t[e] + max_drop
            reach = de + need
            m = 1
            while m * 0.5 * s < de - 0.5 * s:
                d = m * 0.5 * s
                fi = math.floor((sx + ux * d - ox) / s)
                fj = math.floor((sy + uy * d - oy) / s)
                m += 1
                if fi < 0 or fj < 0 or fi >= width or fj >= height:
                    continue
                q = int(fj) * width + int(fi)
                if q == e or count[q] == 0:
                    continue
                if top[q] >= sz:
                    reach = math.inf
                    break
                reach = max(reach, (d + 0.71 * s) * drop_z / (sz - top[q]))
            need = reach - de
            if need > max_hole:
                continue
            # the walk measures the stretch between cell centres, the edge's and the next line's
            # returns lie anywhere in theirs: within a cell's diagonal of the line spacing only
            # points deep down at the stretch's end tell a hole from the gap between two lines
            floor_only = needs_floor or spacing + diagonal >= need
            # the next cells outward hold no point — for a stretch long enough that the ground
            # hidden there lies max_drop down, or up to points that lie that deep (a pit's floor
            # or far wall), within max_hole
            steps = math.ceil(need / (0.5 * s))
            longest = math.ceil(max_hole / (0.5 * s))
            # returns beyond max_range are not kept: the walk ends there (ground the sensor
            # cannot report is no evidence of a drop)
            seen = longest
            if max_range < math.inf:
                dz = sz - t[e] + max_drop
                if max_range * max_range <= dz * dz:
                    continue
                seen = min(longest, int((math.sqrt(max_range * max_range - dz * dz) - de) / (0.5 * s)))
                if seen < steps:
                    continue
            ok = False
            first = True
            last = 0
            floor = -1  # the cell where the stretch meets points deep down
            for k in range(1, longest + 1):
                fi = math.floor((cx + ux * k * 0.5 * s - ox) / s)
                fj = math.floor((cy + uy * k * 0.5 * s - oy) / s)
                hx = cx + ux * k * 0.5 * s
                hy = cy + uy * k * 0.5 * s
                if (
                    fi < 0 or fj < 0 or fi >= width or fj >= height or k > seen
                    or not in_view(hx - sx, hy - sy, t[e] - sz, view_rot, view_lo, view_hi, view_margin)
                ):  # fmt: skip
                    ok = k > steps and not floor_only  # beyond: nothing the sensor looked at
                    break
                q = int(fj) * width + int(fi)
                if q == e:
                    continue
                if count[q] > 0:
                    if not first and low[q] < t[e] - max_drop:
                        ok = True
                        floor = q
                    else:
                        ok = k > steps + 1 and not floor_only
                    break
                first = False
                last = k
                if k > steps + 1 and floor < 0 and k == longest and not floor_only:
                    ok = True  # nothing seen up to max_hole
            if not ok or first:
                continue
            last = min(last, steps + 1) if floor < 0 else last
            if floor >= 0 and t[e] - low[floor] > depth[floor]:
                depth[floor] = t[e] - low[floor]
                ref[floor] = t[e]
            for k in range(1, last + 1):
                fi = math.floor((cx + ux * k * 0.5 * s - ox) / s)
                fj = math.floor((cy + uy * k * 0.5 * s - oy) / s)
                q = int(fj) * width + int(fi)
                if q == e:
                    continue
                if depth[q] < max_drop:
                    depth[q] = max_drop
                    ref[q] = t[e]
    # (c) observed ground next to a negative cell and more than max_drop below its edge is part of
    # the same hole (the visible floor of a crater), up to max_hole from where it started
    # — not into ground within max_drop of the ground the sensor stands on (that of the evidence
    # cell nearest to it): the plain below a ramp's or a platform's side face is no hole for a
    # sensor standing on that plain
    level = np.inf
    if has_sensor:
        best = np.inf
        for c in range(nc):
            if evidence[c]:
                d2 = (ox + (c % width + 0.5) * s - sx) ** 2 + (oy + (c // width + 0.5) * s - sy) ** 2
                if d2 < best:
                    best = d2
                    level = t[c] - max_drop
    frontier = np.empty(nc, dtype=np.int32)
    dist = np.full(nc, np.inf, dtype=np.float32)
    nf = 0
    for c in range(nc):
        if depth[c] > 0.0:
            frontier[nf] = c
            dist[c] = 0.0
            nf += 1
    head = 0
    while head < nf:
        c = frontier[head]
        head += 1
        i = c % width
        j = c // width
        for jj in range(max(0, j - 1), min(height, j + 2)):
            for ii in range(max(0, i - 1), min(width, i + 2)):
                q = jj * width + ii
                if q == c or not evidence[q] or depth[q] > 0.0:
                    continue
                nd = dist[c] + s
                if nd > max_hole:
                    continue
                d = ref[c] - t[q]
                if d > max_drop and t[q] < level:
                    depth[q] = d
                    ref[q] = ref[c]
                    dist[q] = nd
                    frontier[nf] = q
                    nf += 1
    return depth


def terrain_drops(
    t: F32, evidence: B, count: I32, top: F32, low: F32, lattice: tuple[float, float, float],
    shape: tuple[int, int], sensor: tuple[float, float, float] | None, max_drop: float,
    slope_step: float, scan_res: float, skip: float, max_hole: float = 3.0, max_range: float = math.inf,
    view: tuple[F64, F64, F64, float] | None = None, needs_floor: bool = False,
) -> F32:  # fmt: skip
    """(cells,) depth of the drop into each lattice cell, m (0 where none): observed ground more
    than ``max_drop`` and ``slope_step`` (m per cell) below observed ground up to two cells away
    (a pit's wall may lie between; seen from the
    higher side when the sensor is known); cells without points behind an observed edge whose
    hidden ground must lie more than ``max_drop`` below the ray grazing the edge — or that end at
    points lying that far below it (``low``: lowest point per cell) — where scan lines
    (``scan_res`` rad apart, seen from the sensor) lie closer than that stretch is long; and the
    observed ground joined to those, more than ``max_drop`` below their edge, within
    ``max_hole`` m. ``skip``: radius around the sensor to leave out, m; ``max_range``: the
    farthest return kept, m (no missing-ground evidence beyond it); ``view``: (rotation, lo, hi,
    margin) of ``frames.view.FieldOfView`` — no missing-ground evidence outside the directions the
    sensor looked in (default: everywhere); ``needs_floor``: a stretch counts only when it ends at
    points more than ``max_drop`` below the edge (depth cameras: no return is no evidence)."""
    ox, oy, s = lattice
    h, w = shape
    has = sensor is not None
    sx, sy, sz = sensor if sensor is not None else (0.0, 0.0, 0.0)
    if view is None:
        view = (np.eye(3), np.zeros(0), np.zeros(0), 0.0)
    rot, lo, hi, margin = view
    return _terrain_drops(
        np.ascontiguousarray(t, dtype=np.float32).ravel(),
        np.ascontiguousarray(evidence, dtype=np.bool_).ravel(),
        np.ascontiguousarray(count, dtype=np.int32).ravel(),
        np.ascontiguousarray(top, dtype=np.float32).ravel(),
        np.ascontiguousarray(low, dtype=np.float32).ravel(), int(w), int(h), float(ox), float(oy),
        float(s), has, float(sx), float(sy), float(sz), float(max_drop), float(slope_step),
        float(scan_res), float(skip), float(max_hole), float(max_range),
        np.ascontiguousarray(rot, dtype=np.float64), np.ascontiguousarray(lo, dtype=np.float64),
        np.ascontiguousarray(hi, dtype=np.float64), float(margin), bool(needs_floor),
    )  # fmt: skip


# ---------------------------------------------------------------------------------- per point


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


# ---------------------------------------------------------------------------------- sampling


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


def bilinear(
    t: F32, lattice: tuple[float, float, float], shape: tuple[int, int], xy: F32, grad: F32 | None = None
) -> F32:
    """(N,) terrain height at the points' (x, y) (columns 0 and 1 of ``xy``): on the cell's own
    plane where ``grad`` ((2, cells) ∂z/∂x, ∂z/∂y, NaN = none) gives one, else bilinear between
    cell centres; NaN off the lattice or where the four nearest cells are unknown."""
    ox, oy, s = lattice
    h, w = shape
    g = (
        np.empty((2, 0), np.float32)
        if grad is None
        else np.ascontiguousarray(grad, np.float32).reshape(2, -1)
    )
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
    g = (
        np.empty((2, 0), np.float32)
        if grad is None
        else np.ascontiguousarray(grad, np.float32).reshape(2, -1)
    )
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
