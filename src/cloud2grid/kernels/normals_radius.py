"""Radius-search normals with PCL ``NormalEstimation`` semantics.

For every point, the neighbours are the points within ``radius`` (distance
≤ radius, the point itself included); its normal is the smallest-eigenvalue
eigenvector of their covariance (``normals_pca``). Fewer than 3 neighbours or a
degenerate neighbourhood give NaN. Optionally only the ``max_nn`` nearest
neighbours within the radius count.

Neighbours come from a uniform grid of cell edge ``radius``: points are
bucketed by cell and copied into bucket order; a cell's buckets are found in a
dense array when the cloud's extent allows (≤ 32 cells per point, at most 2^22
cells), else in an open-addressing hash whose slots hold (key, bucket) side by
side. The candidates of a cell (its 27 neighbour cells) are gathered once,
coordinates side by side, for all of its points; each point's moments are
summed relative to it in one branch-free, vectorized float32 pass.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba as nb
import numpy as np
import numpy.typing as npt

from cloud2grid.kernels import KernelLimitError
from cloud2grid.kernels.normals_pca import normal_from_moments

__all__ = ["radius_normals"]

_BITS = 21
_OFF = 1 << (_BITS - 1)  # cell coordinates must lie in (-2^20, 2^20 - 1)
_DENSE_MAX = 1 << 22
_DENSE_PER_POINT = 32

# --------------------------------------------------------------------------- hashing


@nb.njit(cache=True, inline="always")
def _key(i: int, j: int, k: int) -> int:
    return ((i + _OFF) << (2 * _BITS)) | ((j + _OFF) << _BITS) | (k + _OFF)


@nb.njit(cache=True, inline="always")
def _slot(key: int, mask: int) -> int:
    h = np.uint64(key)
    h ^= h >> np.uint64(33)
    h *= np.uint64(0xFF51AFD7ED558CCD)
    h ^= h >> np.uint64(33)
    return np.int64(h & np.uint64(mask))  # type: ignore[no-any-return]


@nb.njit(cache=True, inline="always")
def _probe(table: npt.NDArray[np.int64], key: int) -> int:
    """Slot holding ``key``, or the empty slot where it belongs."""
    mask = table.shape[0] - 1
    s = _slot(key, mask)
    while table[s, 0] != key and table[s, 0] != -1:
        s = (s + 1) & mask
    return s


@nb.njit(cache=True, inline="always")
def _in_range(i: int, j: int, k: int) -> bool:
    return -_OFF < i < _OFF - 1 and -_OFF < j < _OFF - 1 and -_OFF < k < _OFF - 1


# --------------------------------------------------------------------------- neighbour grid


class _Grid(NamedTuple):
    table: npt.NDArray[np.int64]  # (T, 2) [key, bucket] (hash mode) or (1, 2)
    dense: npt.NDArray[np.int32]  # (nx·ny·nz,) bucket per cell (dense mode) or (0,)
    lo: npt.NDArray[np.int64]  # (3,) dense: lowest cell − 1
    dims: npt.NDArray[np.int64]  # (3,) dense: cells per axis, padded
    cells: npt.NDArray[np.int64]  # (B, 3) cell of every bucket
    starts: npt.NDArray[np.int64]  # (B + 1,)
    order: npt.NDArray[np.int64]  # (M,) input index of every sorted slot
    sorted_pts: npt.NDArray[np.float32]  # (M, 3) points in bucket order


@nb.njit(cache=True, inline="always")
def _bucket(grid: _Grid, i: int, j: int, k: int) -> int:
    """Bucket of cell (i, j, k), −1 when empty."""
    if grid.dense.shape[0] > 0:
        a = i - grid.lo[0]
        b = j - grid.lo[1]
        c = k - grid.lo[2]
        return grid.dense[(a * grid.dims[1] + b) * grid.dims[2] + c]  # type: ignore[no-any-return]
    s = _probe(grid.table, _key(i, j, k))
    return int(grid.table[s, 1]) if grid.table[s, 0] != -1 else -1


@nb.njit(cache=True, nogil=True)
def _build_grid(pts: npt.NDArray[np.float32], inv: float) -> tuple[_Grid, bool]:
    m = pts.shape[0]
    ijk = np.empty((m, 3), dtype=np.int64)
    lo = np.full(3, np.iinfo(np.int64).max, dtype=np.int64)
    hi = np.full(3, np.iinfo(np.int64).min, dtype=np.int64)
    for p in range(m):
        for a in range(3):
            c = math.floor(pts[p, a] * inv)
            ijk[p, a] = c
            lo[a] = min(lo[a], c)
            hi[a] = max(hi[a], c)
        if not _in_range(ijk[p, 0], ijk[p, 1], ijk[p, 2]):
            return _empty_grid(pts), True
    lo -= 1  # one empty cell of padding on each side: neighbours never fall outside
    dims = hi - lo + 2
    n_dense = dims[0] * dims[1] * dims[2]
    use_dense = n_dense <= min(_DENSE_MAX, max(_DENSE_PER_POINT * m, 1 << 16))
    dense = np.full(n_dense if use_dense else 0, -1, dtype=np.int32)
    size = 4
    if not use_dense:
        while size < 2 * m:
            size *= 2
    table = np.full((size, 2), -1, dtype=np.int64)
    cells = np.empty((m, 3), dtype=np.int64)
    bucket = np.empty(m, dtype=np.int64)
    counts = np.zeros(m + 1, dtype=np.int64)
    n_b = 0
    for p in range(m):
        i, j, k = ijk[p, 0], ijk[p, 1], ijk[p, 2]
        if use_dense:
            cell = ((i - lo[0]) * dims[1] + (j - lo[1])) * dims[2] + (k - lo[2])
            b = dense[cell]
            if b < 0:
                b = n_b
                dense[cell] = b
        else:
            key = _key(i, j, k)
            s = _probe(table, key)
            if table[s, 0] == -1:
                table[s, 0] = key
                table[s, 1] = n_b
            b = table[s, 1]
        if b == n_b:
            cells[n_b, 0], cells[n_b, 1], cells[n_b, 2] = i, j, k
            n_b += 1
        bucket[p] = b
        counts[b + 1] += 1
    starts = np.cumsum(counts[: n_b + 1])
    fill = starts[:-1].copy()
    order = np.empty(m, dtype=np.int64)
    sorted_pts = np.empty((m, 3), dtype=np.float32)
    for p in range(m):
        q = fill[bucket[p]]
        fill[bucket[p]] += 1
        order[q] = p
        sorted_pts[q, 0] = pts[p, 0]
        sorted_pts[q, 1] = pts[p, 1]
        sorted_pts[q, 2] = pts[p, 2]
    return _Grid(table, dense, lo, dims, cells[:n_b], starts, order, sorted_pts), False


@nb.njit(cache=True)
def _empty_grid(pts: npt.NDArray[np.float32]) -> _Grid:
    z = np.zeros(1, dtype=np.int64)
    return _Grid(
        np.full((1, 2), -1, dtype=np.int64), np.empty(0, dtype=np.int32), np.zeros(3, dtype=np.int64),
        np.ones(3, dtype=np.int64), np.empty((0, 3), dtype=np.int64), z, z[:0], pts[:0],
    )  # fmt: skip


# --------------------------------------------------------------------------- radius normals


@nb.njit(cache=True, nogil=True, fastmath={"reassoc", "contract"})
def _masked_moments(
    gx: npt.NDArray[np.float32],
    gy: npt.NDArray[np.float32],
    gz: npt.NDArray[np.float32],
    g: int,
    qx: np.float32,
    qy: np.float32,
    qz: np.float32,
    r2: np.float32,
) -> tuple[float, float, float, float, float, float, float, float, float, float]:
    """Moment sums of the candidates within the radius of q, relative to q: a branch-free
    float32 loop the compiler vectorizes (differences of nearby float32 values are exact;
    the sums of ≤ a few hundred terms of size ≤ r² keep ~1e-7 relative precision)."""
    n = sx = sy = sz = sxx = sxy = sxz = syy = syz = szz = np.float32(0.0)
    for t in range(g):
        dx = gx[t] - qx
        dy = gy[t] - qy
        dz = gz[t] - qz
        w = np.float32(1.0) if dx * dx + dy * dy + dz * dz <= r2 else np.float32(0.0)
        wx = w * dx
        wy = w * dy
        wz = w * dz
        n += w
        sx += wx
        sy += wy
        sz += wz
        sxx += wx * dx
        sxy += wx * dy
        sxz += wx * dz
        syy += wy * dy
        syz += wy * dz
        szz += wz * dz
    return n, sx, sy, sz, sxx, sxy, sxz, syy, syz, szz


@nb.njit(cache=True, inline="always")
def _neighbour_cells(grid: _Grid, b: int, nbr: npt.NDArray[np.int64]) -> tuple[int, int]:
    """Fill ``nbr`` with the occupied buckets among the 27 cells around bucket b; (count, points)."""
    ci, cj, ck = grid.cells[b, 0], grid.cells[b, 1], grid.cells[b, 2]
    n_cells = 0
    total = 0
    for di in range(-1, 2):
        for dj in range(-1, 2):
            for dk in range(-1, 2):
                nb_ = _bucket(grid, ci + di, cj + dj, ck + dk)
                if nb_ >= 0:
                    nbr[n_cells] = nb_
                    n_cells += 1
                    total += grid.starts[nb_ + 1] - grid.starts[nb_]
    return n_cells, total


@nb.njit(cache=True, nogil=True)
def _normals_within(
    grid: _Grid, r2: np.float32, normals: npt.NDArray[np.float32], counts: npt.NDArray[np.int32]
) -> None:
    """Normal and neighbour count of every point (input order) from all its neighbours within
    the radius; the candidates of a cell are gathered once for all of its points.

    (Written out rather than through small inlined helpers: those cost 25 % here.)"""
    sp = grid.sorted_pts
    starts = grid.starts
    nbr = np.empty(27, dtype=np.int64)
    cap = 64
    gx = np.empty(cap, dtype=np.float32)
    gy = np.empty(cap, dtype=np.float32)
    gz = np.empty(cap, dtype=np.float32)
    for b in range(grid.cells.shape[0]):
        n_cells, total = _neighbour_cells(grid, b, nbr)
        if total > cap:
            while cap < total:
                cap *= 2
            gx = np.empty(cap, dtype=np.float32)
            gy = np.empty(cap, dtype=np.float32)
            gz = np.empty(cap, dtype=np.float32)
        g = np.int64(0)  # typed: a literal 0 would compile the moment kernels twice
        for c in range(n_cells):
            for t in range(starts[nbr[c]], starts[nbr[c] + 1]):
                gx[g] = sp[t, 0]
                gy[g] = sp[t, 1]
                gz[g] = sp[t, 2]
                g += 1
        for q in range(starts[b], starts[b + 1]):
            n, sx, sy, sz, sxx, sxy, sxz, syy, syz, szz = _masked_moments(
                gx, gy, gz, g, sp[q, 0], sp[q, 1], sp[q, 2], r2
            )
            nx, ny, nz = normal_from_moments(
                np.float64(n), np.float64(sx), np.float64(sy), np.float64(sz), np.float64(sxx),
                np.float64(sxy), np.float64(sxz), np.float64(syy), np.float64(syz), np.float64(szz),
            )  # fmt: skip
            p = grid.order[q]
            counts[p] = np.int32(n)
            normals[p, 0] = nx
            normals[p, 1] = ny
            normals[p, 2] = nz


@nb.njit(cache=True, nogil=True)
def _normals_nearest(
    grid: _Grid, r2: np.float32, max_nn: int, normals: npt.NDArray[np.float32], counts: npt.NDArray[np.int32]
) -> None:
    """Like ``_normals_within``, over only the ``max_nn`` nearest neighbours within the radius
    (the point itself included; ties by storage order)."""
    sp = grid.sorted_pts
    starts = grid.starts
    nbr = np.empty(27, dtype=np.int64)
    cap = 64
    gx = np.empty(cap, dtype=np.float32)
    gy = np.empty(cap, dtype=np.float32)
    gz = np.empty(cap, dtype=np.float32)
    dd = np.empty(cap, dtype=np.float32)
    for b in range(grid.cells.shape[0]):
        n_cells, total = _neighbour_cells(grid, b, nbr)
        if total > cap:
            while cap < total:
                cap *= 2
            gx = np.empty(cap, dtype=np.float32)
            gy = np.empty(cap, dtype=np.float32)
            gz = np.empty(cap, dtype=np.float32)
            dd = np.empty(cap, dtype=np.float32)
        g = np.int64(0)  # typed: a literal 0 would compile the moment kernels twice
        for c in range(n_cells):
            for t in range(starts[nbr[c]], starts[nbr[c] + 1]):
                gx[g] = sp[t, 0]
                gy[g] = sp[t, 1]
                gz[g] = sp[t, 2]
                g += 1
        for q in range(starts[b], starts[b + 1]):
            n, sx, sy, sz, sxx, sxy, sxz, syy, syz, szz = _nearest_moments(
                gx, gy, gz, dd, g, sp[q, 0], sp[q, 1], sp[q, 2], r2, max_nn
            )
            nx, ny, nz = normal_from_moments(n, sx, sy, sz, sxx, sxy, sxz, syy, syz, szz)
            p = grid.order[q]
            counts[p] = np.int32(n)
            normals[p, 0] = nx
            normals[p, 1] = ny
            normals[p, 2] = nz


@nb.njit(cache=True, nogil=True)
def _nearest_moments(
    gx: npt.NDArray[np.float32],
    gy: npt.NDArray[np.float32],
    gz: npt.NDArray[np.float32],
    dd: npt.NDArray[np.float32],
    g: int,
    qx: np.float32,
    qy: np.float32,
    qz: np.float32,
    r2: np.float32,
    max_nn: int,
) -> tuple[float, float, float, float, float, float, float, float, float, float]:
    """Moment sums of the ``max_nn`` candidates nearest q within the radius, relative to q."""
    for t in range(g):
        dx = gx[t] - qx
        dy = gy[t] - qy
        dz = gz[t] - qz
        dd[t] = dx * dx + dy * dy + dz * dz
    # the max_nn nearest within the radius in ascending distance, ties in storage order (a stable
    # sort's first max_nn), kept in a small sorted buffer: no sort to compile, O(g) for most candidates
    k = min(max_nn, g)
    best = np.empty(k, dtype=np.int64)
    m = 0
    for t in range(g):
        d = dd[t]
        if d > r2 or (m == k and not d < dd[best[k - 1]]):
            continue
        pos = m if m < k else k - 1
        while pos > 0 and dd[best[pos - 1]] > d:
            if pos < k:
                best[pos] = best[pos - 1]
            pos -= 1
        best[pos] = t
        if m < k:
            m += 1
    n = sx = sy = sz = sxx = sxy = sxz = syy = syz = szz = 0.0
    for w in range(m):
        t = best[w]
        dx = np.float64(gx[t] - qx)
        dy = np.float64(gy[t] - qy)
        dz = np.float64(gz[t] - qz)
        n += 1.0
        sx += dx
        sy += dy
        sz += dz
        sxx += dx * dx
        sxy += dx * dy
        sxz += dx * dz
        syy += dy * dy
        syz += dy * dz
        szz += dz * dz
    return n, sx, sy, sz, sxx, sxy, sxz, syy, syz, szz


@nb.njit(cache=True, nogil=True)
def _radius_normals(
    pts: npt.NDArray[np.float32], radius: float
) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.int32], bool]:
    m = pts.shape[0]
    normals = np.full((m, 3), np.nan, dtype=np.float32)
    counts = np.zeros(m, dtype=np.int32)
    grid, overflow = _build_grid(pts, 1.0 / radius)
    if not overflow and m > 0:
        _normals_within(grid, np.float32(radius * radius), normals, counts)
    return normals, counts, overflow


@nb.njit(cache=True, nogil=True)
def _radius_normals_nearest(
    pts: npt.NDArray[np.float32], radius: float, max_nn: int
) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.int32], bool]:
    m = pts.shape[0]
    normals = np.full((m, 3), np.nan, dtype=np.float32)
    counts = np.zeros(m, dtype=np.int32)
    grid, overflow = _build_grid(pts, 1.0 / radius)
    if not overflow and m > 0:
        _normals_nearest(grid, np.float32(radius * radius), max_nn, normals, counts)
    return normals, counts, overflow


def radius_normals(
    pts: npt.NDArray[np.float32], radius: float, max_nn: int | None = None
) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.int32]]:
    """Normals of finite points from their neighbours within ``radius`` m.

    Args:
        pts: (M, 3) float32 finite points, m.
        radius: search radius, m.
        max_nn: use at most this many nearest neighbours within the radius (None = all).

    Returns:
        (M, 3) float32 unit normals (arbitrary sign, NaN where undefined) and (M,) int32
        neighbour counts (the point itself included).
    """
    if not (math.isfinite(radius) and radius > 0) or (max_nn is not None and max_nn < 3):
        raise KernelLimitError(f"need a positive search radius and max_nn >= 3, got {radius} m, {max_nn}")
    p = np.ascontiguousarray(pts, dtype=np.float32)
    if max_nn is None:  # two kernels: the sorting path compiles only when used
        normals, counts, overflow = _radius_normals(p, float(radius))
    else:
        normals, counts, overflow = _radius_normals_nearest(p, float(radius), int(max_nn))
    if overflow:
        raise KernelLimitError(
            f"search radius {radius} m is too small for the cloud's extent (more than 2^20 cells from "
            "the origin); crop the cloud or use a larger radius"
        )
    return normals, counts
