"""Euclidean cluster extraction (PCL ``EuclideanClusterExtraction`` semantics), compiled.

Two points belong to one cluster when a chain of points, each within
``tolerance`` of the next (distance ≤ tolerance), joins them: the clusters
are the connected components of the fixed-radius neighbour graph.

Points are bucketed into vertical columns of ``tolerance`` × ``tolerance``
cells and sorted by z inside each column, so that every neighbour of a point
lies in its own or one of the eight surrounding columns within a z window of
± tolerance; columns are found through a dense 2D index (a hashed one when
the cloud's footprint is too large). A union-find with path halving joins
neighbours; whole column pairs whose points already share one root are
skipped, so large connected surfaces cost little more than one pass.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba as nb
import numpy as np
import numpy.typing as npt

from cloud2grid.kernels import KernelLimitError
from cloud2grid.kernels.spatial_hash import _slot_hash

__all__ = ["Components", "cluster_footprints", "convex_hull", "euclidean_clusters", "group_by_label"]

_DENSE_LIMIT = 1 << 22  # dense column index up to this many (i, j) columns
_COORD_LIMIT = 1 << 30


class Components(NamedTuple):
    """Connected components of the neighbour graph.

    Attributes:
        labels: (M,) int32 component of each point, 0..C−1, numbered in order of
            each component's first point.
        sizes: (C,) int64 points per component.
    """

    labels: npt.NDArray[np.int32]
    sizes: npt.NDArray[np.int64]


@nb.njit(cache=True, nogil=True)
def _find(parent: npt.NDArray[np.int32], a: int) -> int:
    while parent[a] != a:
        parent[a] = parent[parent[a]]
        a = parent[a]
    return a


@nb.njit(cache=True, nogil=True)
def _union(parent: npt.NDArray[np.int32], ra: int, b: int) -> int:
    """Join root ``ra`` with ``b``'s tree; returns the new root (the smaller index)."""
    rb = _find(parent, b)
    if rb == ra:
        return ra
    if rb < ra:
        parent[ra] = rb
        return rb
    parent[rb] = ra
    return ra


@nb.njit(cache=True, nogil=True)
def _cells(
    flat: npt.NDArray[np.float32], inv: float
) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.int64], npt.NDArray[np.int64], npt.NDArray[np.int64]]:
    """Column (i, j) and z cell k of every point (``floor(coordinate / tolerance)``), and their
    ranges [imin, imax, jmin, jmax, kmin, kmax]."""
    m = flat.shape[0] // 3
    ci = np.empty(m, dtype=np.int64)
    cj = np.empty(m, dtype=np.int64)
    ck = np.empty(m, dtype=np.int64)
    big = np.int64(1) << 62
    r0 = r2 = r4 = big
    r1 = r3 = r5 = -big
    for p in range(m):
        i = np.int64(math.floor(flat[3 * p] * inv))
        j = np.int64(math.floor(flat[3 * p + 1] * inv))
        k = np.int64(math.floor(flat[3 * p + 2] * inv))
        ci[p] = i
        cj[p] = j
        ck[p] = k
        r0 = min(r0, i)
        r1 = max(r1, i)
        r2 = min(r2, j)
        r3 = max(r3, j)
        r4 = min(r4, k)
        r5 = max(r5, k)
    ranges = np.empty(6, dtype=np.int64)
    ranges[0], ranges[1], ranges[2], ranges[3], ranges[4], ranges[5] = r0, r1, r2, r3, r4, r5
    return ci, cj, ck, ranges


@nb.njit(cache=True, nogil=True)
def _lookup(keys: npt.NDArray[np.int64], vals: npt.NDArray[np.int64], dense: bool, key: int) -> int:
    """Compact id of the column with ``key`` = i · nj + j (offsets from the minima), −1 when empty:
    a dense index (``keys`` holds the ids) or an open-addressing table."""
    if dense:
        return keys[key]  # type: ignore[no-any-return]
    tmask = keys.shape[0] - 1
    s = _slot_hash(key, tmask)
    while True:
        k = keys[s]
        if k == key:
            return vals[s]  # type: ignore[no-any-return]
        if k == -1:
            return -1
        s = (s + 1) & tmask


@nb.njit(cache=True, nogil=True)
def _dist2(pts: npt.NDArray[np.float32], a: int, b: int) -> float:
    """Squared distance of sorted points a and b (rows of 4 in ``pts``), in float64 (exact for float32 inputs)."""
    dx = np.float64(pts[4 * b]) - np.float64(pts[4 * a])
    dy = np.float64(pts[4 * b + 1]) - np.float64(pts[4 * a + 1])
    dz = np.float64(pts[4 * b + 2]) - np.float64(pts[4 * a + 2])
    return float(dx * dx + dy * dy + dz * dz)


@nb.njit(cache=True, nogil=True)
def _join_segments(
    parent: npt.NDArray[np.int32], s: int, e: int, ds: int, de: int, pts: npt.NDArray[np.float32], tol: float
) -> None:
    """Join two segments (each one tree, both sorted by z) if any pair of their points are
    neighbours; one join suffices."""
    tol2 = tol * tol
    lo = ds
    for a in range(s, e):
        za = np.float64(pts[4 * a + 2])
        while lo < de and np.float64(pts[4 * lo + 2]) < za - tol:
            lo += 1
        if lo == de:
            return
        for b in range(lo, de):
            if np.float64(pts[4 * b + 2]) - za > tol:
                break
            if _dist2(pts, a, b) <= tol2:
                _union(parent, _find(parent, a), b)
                return


@nb.njit(cache=True, nogil=True, error_model="numpy")
def _components(
    flat: npt.NDArray[np.float32],
    ci: npt.NDArray[np.int64],
    cj: npt.NDArray[np.int64],
    ck: npt.NDArray[np.int64],
    ranges: npt.NDArray[np.int64],
    by_k: npt.NDArray[np.int64],
    use_by_k: bool,
    dense: bool,
    tol: float,
) -> tuple[npt.NDArray[np.int32], npt.NDArray[np.int64], int]:
    """Labels (in order of each component's first point), sizes (the first n_comp entries) and
    the number of components. ``by_k``: the points ordered by z cell when the z spread is too
    wide for the counting sort (``use_by_k``); ``dense``: index the columns densely."""
    m = ci.shape[0]
    imin, jmin, kmin = ranges[0], ranges[2], ranges[4]
    ni = ranges[1] - imin + 1
    nj = ranges[3] - jmin + 1
    # compact column ids, in (i, j) raster order when dense (neighbouring columns close in memory)
    col = np.empty(m, dtype=np.int64)
    n_cols = 0
    if dense:
        keys = np.empty(ni * nj, dtype=np.int64)
        vals = np.empty(0, dtype=np.int64)
        for g in range(ni * nj):
            keys[g] = -1
        for p in range(m):
            keys[(ci[p] - imin) * nj + (cj[p] - jmin)] = 0
        for g in range(ni * nj):
            if keys[g] == 0:
                keys[g] = n_cols
                n_cols += 1
        for p in range(m):
            col[p] = keys[(ci[p] - imin) * nj + (cj[p] - jmin)]
    else:
        size = 64
        while size < 4 * m:
            size *= 2
        tmask = size - 1
        keys = np.empty(size, dtype=np.int64)
        vals = np.empty(size, dtype=np.int64)
        for g in range(size):
            keys[g] = -1
        for p in range(m):
            key = (ci[p] - imin) * nj + (cj[p] - jmin)
            s = _slot_hash(key, tmask)
            while True:
                k = keys[s]
                if k == key:
                    col[p] = vals[s]
                    break
                if k == -1:
                    keys[s] = key
                    vals[s] = n_cols
                    col[p] = n_cols
                    n_cols += 1
                    break
                s = (s + 1) & tmask
    # points by z cell (counting sort, or the order given), then stably by column: each column
    # comes out sorted by z cell, and an insertion sort finishes the short runs of equal cell
    if not use_by_k:
        nk = ranges[5] - kmin + 1
        kstart = np.zeros(nk + 1, dtype=np.int64)
        for p in range(m):
            kstart[ck[p] - kmin + 1] += 1
        for k in range(nk):
            kstart[k + 1] += kstart[k]
        by_k = np.empty(m, dtype=np.int64)
        for p in range(m):
            k = ck[p] - kmin
            by_k[kstart[k]] = p
            kstart[k] += 1
    start = np.zeros(n_cols + 1, dtype=np.int64)
    for p in range(m):
        start[col[p] + 1] += 1
    for c in range(n_cols):
        start[c + 1] += start[c]
    fill = np.empty(n_cols, dtype=np.int64)
    for c in range(n_cols):
        fill[c] = start[c]
    order = np.empty(m, dtype=np.int64)
    for q in range(m):
        p = by_k[q]
        c = col[p]
        order[fill[c]] = p
        fill[c] += 1
    pts = np.zeros(4 * m, dtype=np.float32)  # sorted points as rows of 4 (x, y, z, 0): one cache line
    for c in range(n_cols):
        s, e = start[c], start[c + 1]
        for a in range(s, e):
            p = order[a]
            zp = flat[3 * p + 2]
            b = a
            while b > s and pts[4 * (b - 1) + 2] > zp:
                pts[4 * b + 2] = pts[4 * (b - 1) + 2]
                order[b] = order[b - 1]
                b -= 1
            pts[4 * b + 2] = zp
            order[b] = p
        for a in range(s, e):
            pts[4 * a] = flat[3 * order[a]]
            pts[4 * a + 1] = flat[3 * order[a] + 1]

    # neighbours inside each column (points sorted by z)
    parent = np.empty(m, dtype=np.int32)
    for a in range(m):
        parent[a] = a
    tol2 = tol * tol
    for c in range(n_cols):
        s, e = start[c], start[c + 1]
        for a in range(s, e):
            ra = _find(parent, a)
            za = np.float64(pts[4 * a + 2])
            for b in range(a + 1, e):
                if np.float64(pts[4 * b + 2]) - za > tol:
                    break
                if parent[b] == ra:
                    continue
                if _dist2(pts, a, b) <= tol2:
                    ra = _union(parent, ra, b)

    # segments: maximal z-runs of one root in each column (every parent is its root first)
    for a in range(m):
        parent[a] = _find(parent, a)
    seg_start = np.empty(m + 1, dtype=np.int64)
    col_seg = np.empty(n_cols + 1, dtype=np.int64)
    g = 0
    for c in range(n_cols):
        col_seg[c] = g
        for a in range(start[c], start[c + 1]):
            if a == start[c] or parent[a] != parent[a - 1]:
                seg_start[g] = a
                g += 1
    col_seg[n_cols] = g
    seg_start[g] = m

    # the four forward neighbour columns; the other four see this column as forward. Segments of
    # two columns whose z ranges come within tol and whose roots differ are joined point by point.
    for c in range(n_cols):
        p = order[start[c]]
        i = ci[p] - imin
        j = cj[p] - jmin
        for nbr in range(4):
            di = 0 if nbr == 0 else 1
            dj = 1 if nbr == 0 else nbr - 2
            if i + di >= ni or j + dj < 0 or j + dj >= nj:
                continue
            d = _lookup(keys, vals, dense, (i + di) * nj + (j + dj))
            if d < 0:
                continue
            h0 = col_seg[d]
            h1 = col_seg[d + 1]
            for gg in range(col_seg[c], col_seg[c + 1]):
                s, e = seg_start[gg], seg_start[gg + 1]
                zlo = np.float64(pts[4 * s + 2]) - tol
                zhi = np.float64(pts[4 * (e - 1) + 2]) + tol
                # segments partition the z-sorted column: their z ranges rise monotonically
                while h0 < h1 and np.float64(pts[4 * (seg_start[h0 + 1] - 1) + 2]) < zlo:
                    h0 += 1
                for h in range(h0, h1):
                    ds, de = seg_start[h], seg_start[h + 1]
                    if np.float64(pts[4 * ds + 2]) > zhi:
                        break
                    if _find(parent, s) != _find(parent, ds):
                        _join_segments(parent, s, e, ds, de, pts, tol)

    # compact labels in order of each component's first point (original indexing)
    pos = np.empty(m, dtype=np.int64)
    for a in range(m):
        pos[order[a]] = a
    root_label = np.empty(m, dtype=np.int32)
    for a in range(m):
        root_label[a] = -1
    labels = np.empty(m, dtype=np.int32)
    sizes = np.zeros(m, dtype=np.int64)
    n_comp = 0
    for p in range(m):
        r = _find(parent, pos[p])
        lab = root_label[r]
        if lab < 0:
            lab = n_comp
            root_label[r] = lab
            n_comp += 1
        labels[p] = lab
        sizes[lab] += 1
    return labels, sizes, n_comp


def euclidean_clusters(xyz: npt.NDArray[np.float32], tolerance: float) -> Components:
    """Connected components of the graph joining points at most ``tolerance`` m apart.

    Args:
        xyz: (M, 3) finite points, m.
        tolerance: PCL's cluster tolerance, m (> 0).

    Raises:
        KernelLimitError: non-positive tolerance, or a tolerance so small that cell indices
            would overflow.
    """
    if not (math.isfinite(tolerance) and tolerance > 0):
        raise KernelLimitError(f"cluster tolerance must be a positive number of metres, got {tolerance}")
    pts = np.ascontiguousarray(xyz, dtype=np.float32).reshape(-1, 3)
    m = len(pts)
    if m == 0:
        return Components(np.empty(0, dtype=np.int32), np.empty(0, dtype=np.int64))
    if float(np.abs(pts[:, :2]).max()) / tolerance >= _COORD_LIMIT:
        raise KernelLimitError(f"cluster tolerance {tolerance} m is too small for the cloud's extent")
    flat = pts.reshape(-1)
    ci, cj, ck, ranges = _cells(flat, 1.0 / tolerance)
    ni, nj, nk = (int(ranges[2 * a + 1] - ranges[2 * a]) + 1 for a in range(3))
    dense = ni * nj <= max(4 * m, 4096) and ni * nj <= _DENSE_LIMIT
    # the z cells by counting sort in the kernel; a z spread too wide for it is sorted here
    wide = nk > 4 * m + 1024
    by_k = np.argsort(ck, kind="stable") if wide else np.empty(0, dtype=np.int64)
    labels, sizes, n = _components(flat, ci, cj, ck, ranges, by_k, wide, dense, float(tolerance))
    return Components(labels, sizes[:n].copy())


@nb.njit(cache=True, nogil=True)
def _group(labels: npt.NDArray[np.int32], n: int) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.int64]]:
    start = np.zeros(n + 1, dtype=np.int64)
    for v in labels:
        if v >= 0:
            start[v + 1] += 1
    for c in range(n):
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    order = np.empty(start[n], dtype=np.int64)
    for p in range(labels.shape[0]):
        v = labels[p]
        if v >= 0:
            order[fill[v]] = p
            fill[v] += 1
    return order, start


def group_by_label(
    labels: npt.NDArray[np.int32], n: int
) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.int64]]:
    """Counting sort: ``order[start[c]:start[c + 1]]`` are the indices with label c (0 ≤ c < n);
    negative labels are left out."""
    return _group(np.ascontiguousarray(labels, dtype=np.int32), int(n))


# ---------------------------------------------------------------- footprints: hulls and rectangles


@nb.njit(cache=True, nogil=True)
def _merge_order(
    x: npt.NDArray[np.float64], y: npt.NDArray[np.float64], order: npt.NDArray[np.int64]
) -> None:
    """Sort ``order`` by (x, y) in place: bottom-up merge sort (stable, O(n log n))."""
    n = order.shape[0]
    buf = np.empty(n, dtype=np.int64)
    width = 1
    src = order
    dst = buf
    while width < n:
        for lo in range(0, n, 2 * width):
            mid = min(lo + width, n)
            hi = min(lo + 2 * width, n)
            i = lo
            j = mid
            for k in range(lo, hi):
                if j >= hi:
                    take_left = True
                elif i >= mid:
                    take_left = False
                else:
                    a = src[i]
                    b = src[j]
                    take_left = not (x[b] < x[a] or (x[b] == x[a] and y[b] < y[a]))
                if take_left:
                    dst[k] = src[i]
                    i += 1
                else:
                    dst[k] = src[j]
                    j += 1
        src, dst = dst, src
        width *= 2
    if src is not order:
        for k in range(n):
            order[k] = src[k]


@nb.njit(cache=True, nogil=True)
def _lex_order(x: npt.NDArray[np.float64], y: npt.NDArray[np.float64]) -> npt.NDArray[np.int64]:
    """Indices sorting the points by (x, y): buckets along x, then an insertion sort of the
    nearly sorted result; a merge sort when a bucket gets crowded (O(n log n) worst case)."""
    n = x.shape[0]
    xmin = np.inf
    xmax = -np.inf
    for p in range(n):
        xmin = min(xmin, x[p])
        xmax = max(xmax, x[p])
    nb_ = max(1, n // 2)
    scale = nb_ / (xmax - xmin) if xmax > xmin else 0.0
    bstart = np.zeros(nb_ + 1, dtype=np.int64)
    bucket = np.empty(n, dtype=np.int64)
    for p in range(n):
        b = min(int((x[p] - xmin) * scale), nb_ - 1)
        bucket[p] = b
        bstart[b + 1] += 1
    crowded = False
    for b in range(nb_):
        crowded |= bstart[b + 1] > 128
        bstart[b + 1] += bstart[b]
    order = np.empty(n, dtype=np.int64)
    if crowded:
        for p in range(n):
            order[p] = p
        _merge_order(x, y, order)
        return order
    for p in range(n):
        order[bstart[bucket[p]]] = p
        bstart[bucket[p]] += 1
    for a in range(1, n):
        q = order[a]
        xq, yq = x[q], y[q]
        b = a
        while b > 0:
            r = order[b - 1]
            if not (xq < x[r] or (xq == x[r] and yq < y[r])):
                break
            order[b] = r
            b -= 1
        order[b] = q
    return order


@nb.njit(cache=True, nogil=True)
def _candidates(x: npt.NDArray[np.float64], y: npt.NDArray[np.float64]) -> npt.NDArray[np.int64]:
    """Indices of the points that may be hull vertices (Akl–Toussaint): the points strictly
    inside the polygon of the extreme points along x, y, x + y and x − y (hull vertices
    themselves, in order around it) are inside the hull and dropped. A margin of 1e-9 of the
    extent keeps every point that rounding could put on the hull."""
    n = x.shape[0]
    ext = np.zeros(8, dtype=np.int64)  # max x, max x+y, max y, max y−x, min x, min x+y, min y, max x−y
    for p in range(1, n):
        if x[p] > x[ext[0]]:
            ext[0] = p
        if x[p] + y[p] > x[ext[1]] + y[ext[1]]:
            ext[1] = p
        if y[p] > y[ext[2]]:
            ext[2] = p
        if y[p] - x[p] > y[ext[3]] - x[ext[3]]:
            ext[3] = p
        if x[p] < x[ext[4]]:
            ext[4] = p
        if x[p] + y[p] < x[ext[5]] + y[ext[5]]:
            ext[5] = p
        if y[p] < y[ext[6]]:
            ext[6] = p
        if x[p] - y[p] > x[ext[7]] - y[ext[7]]:
            ext[7] = p
    span = max(x[ext[0]] - x[ext[4]], y[ext[2]] - y[ext[6]])
    margin = 1e-9 * span * span
    # the polygon's edges; a repeated extreme point gives no edge (never excludes a point)
    ax = np.empty(8)
    ay = np.empty(8)
    ex = np.zeros(8)
    ey = np.zeros(8)
    off = np.zeros(8)
    for e in range(8):
        a = ext[e]
        b = ext[(e + 1) % 8]
        ax[e] = x[a]
        ay[e] = y[a]
        ex[e] = x[b] - x[a]
        ey[e] = y[b] - y[a]
        if ex[e] == 0.0 and ey[e] == 0.0:
            off[e] = np.inf
    inside = np.empty(n, dtype=np.bool_)
    for p in range(n):  # branch-free: it vectorizes
        lowest = np.inf
        for e in range(8):
            lowest = min(lowest, ex[e] * (y[p] - ay[e]) - ey[e] * (x[p] - ax[e]) + off[e])
        inside[p] = lowest > margin
    if not span > 0.0:
        every = np.empty(n, dtype=np.int64)
        for p in range(n):
            every[p] = p
        return every
    m = 0
    for p in range(n):
        m += not inside[p]
    out = np.empty(m, dtype=np.int64)
    m = 0
    for p in range(n):
        if not inside[p]:
            out[m] = p
            m += 1
    return out


@nb.njit(cache=True, nogil=True)
def _chain(x: npt.NDArray[np.float64], y: npt.NDArray[np.float64]) -> npt.NDArray[np.int64]:
    """Andrew's monotone chain over all the points: hull vertex indices in order around it
    (either orientation), collinear points dropped."""
    n = x.shape[0]
    xmin = xmax = x[0]
    ymin = ymax = y[0]
    for p in range(1, n):
        xmin = min(xmin, x[p])
        xmax = max(xmax, x[p])
        ymin = min(ymin, y[p])
        ymax = max(ymax, y[p])
    # sort along the longer extent (a wall seen face-on is thin in one axis); sweeping along y
    # instead of x only mirrors the chain's orientation
    order = _lex_order(y, x) if ymax - ymin > xmax - xmin else _lex_order(x, y)
    # lower hull left to right, then upper hull right to left
    out = np.empty(2 * n + 1, dtype=np.int64)
    k = 0
    for a in range(n):
        p = order[a]
        xp, yp = x[p], y[p]
        while k >= 2:
            o, q = out[k - 2], out[k - 1]
            if (x[q] - x[o]) * (yp - y[o]) - (y[q] - y[o]) * (xp - x[o]) > 0:
                break
            k -= 1
        out[k] = p
        k += 1
    lower = k + 1
    for a in range(n - 2, -1, -1):
        p = order[a]
        xp, yp = x[p], y[p]
        while k >= lower:
            o, q = out[k - 2], out[k - 1]
            if (x[q] - x[o]) * (yp - y[o]) - (y[q] - y[o]) * (xp - x[o]) > 0:
                break
            k -= 1
        out[k] = p
        k += 1
    k = max(k - 1, 1)  # the last point repeats the first
    if k == 2 and x[out[0]] == x[out[1]] and y[out[0]] == y[out[1]]:
        k = 1
    chain: npt.NDArray[np.int64] = out[:k].copy()
    return chain


@nb.njit(cache=True, nogil=True)
def _hull(x: npt.NDArray[np.float64], y: npt.NDArray[np.float64]) -> npt.NDArray[np.int64]:
    """Indices of the convex hull vertices in order around it (either orientation), collinear
    points dropped (one index for coincident points, two for collinear ones)."""
    n = x.shape[0]
    if n == 0:
        return np.empty(0, dtype=np.int64)
    cand = _candidates(x, y)
    m = cand.shape[0]
    cx = np.empty(m)
    cy = np.empty(m)
    for i in range(m):
        cx[i] = x[cand[i]]
        cy[i] = y[cand[i]]
    local = _chain(cx, cy)
    out = np.empty(local.shape[0], dtype=np.int64)
    for i in range(local.shape[0]):
        out[i] = cand[local[i]]
    return out


@nb.njit(cache=True, nogil=True)
def _min_rect(
    hx: npt.NDArray[np.float64], hy: npt.NDArray[np.float64]
) -> tuple[float, float, float, float, float, float, float]:
    """Minimum-area enclosing rectangle of a convex polygon (its sides include one polygon edge):
    (centre x, centre y, extent along u, extent along v, ux, uy, area)."""
    h = hx.shape[0]
    best = (hx[0], hy[0], 0.0, 0.0, 1.0, 0.0, np.inf)
    for e in range(h):
        f = (e + 1) % h
        ux = hx[f] - hx[e]
        uy = hy[f] - hy[e]
        norm = math.hypot(ux, uy)
        if norm == 0.0:
            if h > 1:
                continue
            ux, uy, norm = 1.0, 0.0, 1.0
        ux /= norm
        uy /= norm
        lo_u = np.inf
        hi_u = -np.inf
        lo_v = np.inf
        hi_v = -np.inf
        for p in range(h):
            pu = hx[p] * ux + hy[p] * uy
            pv = -hx[p] * uy + hy[p] * ux
            lo_u = min(lo_u, pu)
            hi_u = max(hi_u, pu)
            lo_v = min(lo_v, pv)
            hi_v = max(hi_v, pv)
        area = (hi_u - lo_u) * (hi_v - lo_v)
        if area < best[6] or (h <= 2 and e == 0):
            cu = 0.5 * (lo_u + hi_u)
            cv = 0.5 * (lo_v + hi_v)
            best = (cu * ux - cv * uy, cu * uy + cv * ux, hi_u - lo_u, hi_v - lo_v, ux, uy, area)
    return best


@nb.njit(cache=True, nogil=True)
def _footprints(
    xyz: npt.NDArray[np.float32],
    weights: npt.NDArray[np.int32],
    z0: float,
    order: npt.NDArray[np.int64],
    starts: npt.NDArray[np.int64],
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.int64], npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    n = starts.shape[0] - 1
    hull_start = np.zeros(n + 1, dtype=np.int64)
    hulls = np.empty((order.shape[0], 2), dtype=np.float64)
    rects = np.empty((n, 6), dtype=np.float64)
    stats = np.empty((n, 3), dtype=np.float64)
    k = 0
    for c in range(n):
        s0 = starts[c]
        m = starts[c + 1] - s0
        x = np.empty(m)
        y = np.empty(m)
        total = 0.0
        zlo = np.inf
        zhi = -np.inf
        for i in range(m):
            q = order[s0 + i]
            x[i] = xyz[q, 0]
            y[i] = xyz[q, 1]
            total += weights[q]
            z = np.float64(xyz[q, 2]) - z0
            zlo = min(zlo, z)
            zhi = max(zhi, z)
        stats[c, 0] = total
        stats[c, 1] = zlo
        stats[c, 2] = zhi
        hi = _hull(x, y)
        h = hi.shape[0]
        hx = np.empty(h)
        hy = np.empty(h)
        for i in range(h):
            hx[i] = x[hi[i]]
            hy[i] = y[hi[i]]
            hulls[k + i, 0] = hx[i]
            hulls[k + i, 1] = hy[i]
        k += h
        hull_start[c + 1] = k
        cx, cy, lu, lv, ux, uy, _ = _min_rect(hx, hy)
        rects[c, 0] = cx
        rects[c, 1] = cy
        rects[c, 2] = lu
        rects[c, 3] = lv
        rects[c, 4] = ux
        rects[c, 5] = uy
    return hulls[:k].copy(), hull_start, rects, stats


def convex_hull(xy: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """(H, 2) convex hull vertices of (N, 2) points in order around it (H = 1 or 2 when degenerate)."""
    p = np.ascontiguousarray(np.asarray(xy, dtype=np.float64).reshape(-1, 2))
    idx = _hull(p[:, 0].copy(), p[:, 1].copy())
    return p[idx]


def cluster_footprints(
    xyz: npt.NDArray[np.float32],
    order: npt.NDArray[np.int64],
    starts: npt.NDArray[np.int64],
    weights: npt.NDArray[np.int32] | None = None,
    z0: float = 0.0,
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.int64], npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """Convex hull and minimum-area rectangle (cv2.minAreaRect's definition) of every group, on
    the x, y of the points.

    Args:
        xyz: (M, 3) points, m (z only for the height range).
        order, starts: the groups, as ``group_by_label`` returns them.
        weights: (M,) int32 weight of every point (e.g. raw points per voxel); 1 if None.
        z0: heights are given as ``z − z0`` (e.g. the ground height), m.

    Returns:
        hulls (H, 2) float64, hull of group c = ``hulls[hull_start[c]:hull_start[c + 1]]``
        (in order around it; 1 or 2 vertices when degenerate); ``hull_start`` (C + 1,);
        rects (C, 6): centre x, centre y, side along u, side across u, unit u (x, y);
        stats (C, 3): sum of the weights, lowest and highest ``z − z0``.
    """
    p = np.ascontiguousarray(xyz, dtype=np.float32).reshape(-1, 3)
    w = np.ones(len(p), np.int32) if weights is None else np.ascontiguousarray(weights, dtype=np.int32)
    return _footprints(
        p, w, float(z0), np.ascontiguousarray(order, np.int64), np.ascontiguousarray(starts, np.int64)
    )
