"""Terrain kernels, GLOBAL stage before the growth: dips, the slope envelope, pit rims, the
lowest-surface filter, supported and continued candidates, the cells near points and the
evidence gradient."""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from cloud2grid.kernels._arrays import F32, I32, B, _u

__all__ = [
    "continue_planes",
    "envelope_reject",
    "evidence_gradient",
    "lowest_surface",
    "near_cells",
    "pit_rims",
    "remove_dips",
    "slope_envelope",
    "supported_cells",
]


@nb.njit(cache=True, inline="always")
def _bounds(v: float) -> tuple[bool, float, float]:
    """(finite, v or +inf, v or -inf): a low's part in a min / max over neighbours, by selects (NaN
    and ±inf give v - v NaN)."""
    f = v - v == 0.0
    return f, (v if f else np.inf), (v if f else -np.inf)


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
            v = zc[_u(row + ii)]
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
    va = min(t[_u(a)], t[_u(b)] + r, t[_u(b + 1)] + diag)
    t[_u(a)] = va
    ua = min(t[_u(a + 1)], t[_u(b + 1)] + r, t[_u(b)] + diag, t[_u(b + 2)] + diag)
    va = min(ua, va + r)
    t[_u(a + 1)] = va
    vd = min(t[_u(d)], t[_u(a)] + r, t[_u(a + 1)] + diag)
    t[_u(d)] = vd
    for i in range(2, last):
        ua = min(t[_u(a + i)], t[_u(b + i)] + r, t[_u(b + i - 1)] + diag, t[_u(b + i + 1)] + diag)
        va = min(ua, va + r)
        t[_u(a + i)] = va
        k = i - 1
        ud = min(t[_u(d + k)], t[_u(a + k)] + r, t[_u(a + k - 1)] + diag, t[_u(a + k + 1)] + diag)
        vd = min(ud, vd + r)
        t[_u(d + k)] = vd
    t[_u(a + last)] = min(t[_u(a + last)], t[_u(b + last)] + r, t[_u(b + last - 1)] + diag, va + r)
    k = last - 1
    ud = min(t[_u(d + k)], t[_u(a + k)] + r, t[_u(a + k - 1)] + diag, t[_u(a + k + 1)] + diag)
    vd = min(ud, vd + r)
    t[_u(d + k)] = vd
    t[_u(d + last)] = min(t[_u(d + last)], t[_u(a + last)] + r, t[_u(a + last - 1)] + diag, vd + r)


@nb.njit(cache=True, inline="always")
def _chamfer_rows_back(t: F32, a: int, b: int, d: int, width: int, r: np.float32, diag: np.float32) -> None:
    """``_chamfer_rows`` for the backward pass: columns right to left, ``d`` one cell behind ``a``."""
    last = width - 1
    va = min(t[_u(a + last)], t[_u(b + last)] + r, t[_u(b + last - 1)] + diag)
    t[_u(a + last)] = va
    ua = min(t[_u(a + last - 1)], t[_u(b + last - 1)] + r, t[_u(b + last - 2)] + diag, t[_u(b + last)] + diag)
    va = min(ua, va + r)
    t[_u(a + last - 1)] = va
    vd = min(t[_u(d + last)], t[_u(a + last)] + r, t[_u(a + last - 1)] + diag)
    t[_u(d + last)] = vd
    for i in range(last - 2, 0, -1):
        ua = min(t[_u(a + i)], t[_u(b + i)] + r, t[_u(b + i - 1)] + diag, t[_u(b + i + 1)] + diag)
        va = min(ua, va + r)
        t[_u(a + i)] = va
        k = i + 1
        ud = min(t[_u(d + k)], t[_u(a + k)] + r, t[_u(a + k - 1)] + diag, t[_u(a + k + 1)] + diag)
        vd = min(ud, vd + r)
        t[_u(d + k)] = vd
    t[_u(a)] = min(t[_u(a)], t[_u(b)] + r, t[_u(b + 1)] + diag, va + r)
    ud = min(t[_u(d + 1)], t[_u(a + 1)] + r, t[_u(a)] + diag, t[_u(a + 2)] + diag)
    vd = min(ud, vd + r)
    t[_u(d + 1)] = vd
    t[_u(d)] = min(t[_u(d)], t[_u(a)] + r, t[_u(a + 1)] + diag, vd + r)


@nb.njit(cache=True, inline="always")
def _chamfer(t: F32, width: int, height: int, rise: float) -> None:
    """In place: the two chamfer passes of ``slope_envelope`` (t: +inf where no height). Each row
    takes the minimum of its own value, the finished row before it (+ rise, + √2 rise diagonally)
    and its left (forward pass; right, backward) neighbour + rise, in one loop (min is exact: the
    order of the candidates does not matter, only the one chain along the row is serial)."""
    diag = np.float32(rise * math.sqrt(2.0))
    r = np.float32(rise)
    last = width - 1
    v = t[_u(0)]
    for i in range(1, width):  # the first row: the left neighbour only
        v = min(t[_u(i)], v + r)
        t[_u(i)] = v
    j2 = 1
    while width >= 3 and j2 + 1 < height:  # forward, two rows at a time (same operations)
        _chamfer_rows(t, j2 * width, (j2 - 1) * width, (j2 + 1) * width, width, r, diag)
        j2 += 2
    for j in range(j2, height):  # forward, the row left
        row = j * width
        b = row - width
        if width == 1:
            t[_u(row)] = min(t[_u(row)], t[_u(b)] + r)
            continue
        v = min(t[_u(row)], t[_u(b)] + r, t[_u(b + 1)] + diag)
        t[_u(row)] = v
        for i in range(1, last):
            v = min(t[_u(row + i)], t[_u(b + i)] + r, t[_u(b + i - 1)] + diag, t[_u(b + i + 1)] + diag, v + r)
            t[_u(row + i)] = v
        t[_u(row + last)] = min(t[_u(row + last)], t[_u(b + last)] + r, t[_u(b + last - 1)] + diag, v + r)
    row = (height - 1) * width
    v = t[_u(row + last)]
    for i in range(width - 2, -1, -1):  # the last row: the right neighbour only
        v = min(t[_u(row + i)], v + r)
        t[_u(row + i)] = v
    j2 = height - 2
    while width >= 3 and j2 - 1 >= 0:  # backward, two rows at a time
        _chamfer_rows_back(t, j2 * width, (j2 + 1) * width, (j2 - 1) * width, width, r, diag)
        j2 -= 2
    for j in range(j2, -1, -1):  # backward, the row left
        row = j * width
        a = row + width
        if width == 1:
            t[_u(row)] = min(t[_u(row)], t[_u(a)] + r)
            continue
        v = min(t[_u(row + last)], t[_u(a + last)] + r, t[_u(a + last - 1)] + diag)
        t[_u(row + last)] = v
        for i in range(last - 1, 0, -1):
            v = min(t[_u(row + i)], t[_u(a + i)] + r, t[_u(a + i - 1)] + diag, t[_u(a + i + 1)] + diag, v + r)
            t[_u(row + i)] = v
        t[_u(row)] = min(t[_u(row)], t[_u(a)] + r, t[_u(a + 1)] + diag, v + r)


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
    j = 0
    row0 = -width  # the first cell of row j
    for q in range(occ.shape[0]):  # remove_dips, into the envelope's input
        c = occ[q]
        if not row0 <= c < row0 + width:  # a new row (occ ascending: once per row, no division per cell)
            j = c // width
            row0 = j * width
        i = c - row0
        lowest = np.inf
        highest = -np.inf
        count = 0
        if 0 < i < width - 1 and 0 < j < height - 1:  # inside: the 8 neighbours, no branch
            fa, la, ua = _bounds(zlow[_u(c - width - 1)])
            fb, lb, ub = _bounds(zlow[_u(c - width)])
            fd, ld, ud = _bounds(zlow[_u(c - width + 1)])
            fe, le, ue = _bounds(zlow[_u(c - 1)])
            fg, lg, ug = _bounds(zlow[_u(c + 1)])
            fh, lh, uh = _bounds(zlow[_u(c + width - 1)])
            fk, lk, uk = _bounds(zlow[_u(c + width)])
            fm, lm, um = _bounds(zlow[_u(c + width + 1)])
            count = fa + fb + fd + fe + fg + fh + fk + fm
            # (a tree of min / max, not a chain through the 8)
            lowest = min(min(min(la, lb), min(ld, le)), min(min(lg, lh), min(lk, lm)))
            highest = max(max(max(ua, ub), max(ud, ue)), max(max(ug, uh), max(uk, um)))
        else:  # at the lattice's border
            count, lowest, highest = _neighbour_lows(zlow, i, j, width, height)
        zl = zlow[_u(c)]
        isolated = count >= 3 and zl < lowest - depth
        if isolated or (zl < highest - narrow and _narrow_dip(zlow, zc, i, j, width, height, narrow)):
            t[_u(c)] = inf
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
        z = pre[_u(c)]
        if not math.isfinite(z) or math.isfinite(zc[_u(c)]):
            continue  # no candidate, or the envelope kept it
        i = c % width
        j = c // width
        lc = zlow[_u(c)]
        dc = (ox + (i + 0.5) * s - sx) ** 2 + (oy + (j + 0.5) * s - sy) ** 2
        if dc * scan_res > s * max(sz - lc, 1e-3):
            continue  # scan lines farther apart than a cell: lower ground beyond is a gap between them
        beyond = False
        before = False
        for jj in range(max(0, j - radius), min(height, j + radius + 1)):
            for ii in range(max(0, i - radius), min(width, i + radius + 1)):
                q = jj * width + ii
                lq = zlow[_u(q)]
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
            rim[_u(c)] = z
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
        out[_u(c)] = evidence[_u(c)]
    if min_agree <= 0:
        return out
    # the neighbours a cell may count (confident evidence with a plane), counted first; then the
    # cells with min_agree votes, row by row (each cell's test is its own: any order)
    votes = np.zeros(nc, dtype=np.uint8)
    isv = np.zeros(nc, dtype=np.bool_)  # the voters
    first = np.full(height, width, dtype=np.int64)  # each row's first and last voter's column
    last = np.full(height, -1, dtype=np.int64)
    j = 0
    row0 = -width  # the first cell of row j
    for r in range(cells.shape[0]):
        p = cells[r]
        if (
            not evidence[_u(p)]
            or conf[_u(p)] < min_conf
            or not (math.isfinite(gx[_u(p)]) and math.isfinite(gy[_u(p)]))
        ):
            continue
        isv[_u(p)] = True
        if not row0 <= p < row0 + width:  # a new row (cells ascending: no division per cell)
            j = p // width
            row0 = j * width
        i = p - row0
        first[j] = min(first[j], i)
        last[j] = max(last[j], i)
        if 0 < i < width - 1 and 0 < j < height - 1:  # inside: the 3 x 3 window unrolled
            for q in (p - width - 1, p - width, p - width + 1, p - 1, p + 0, p + 1, p + width - 1, p + width,
                      p + width + 1):  # fmt: skip
                votes[_u(q)] += 1
            continue
        for jj in range(max(0, j - 1), min(height, j + 2)):
            for ii in range(max(0, i - 1), min(width, i + 2)):
                votes[_u(jj * width + ii)] += 1
    for j in range(height):
        row0 = j * width
        a = width
        b = -1
        for jj in range(max(0, j - 1), min(height, j + 2)):  # the columns with votes: beside voters
            a = min(a, first[jj])
            b = max(b, last[jj])
        for i in range(max(a - 1, 0), min(b + 2, width)):
            c = row0 + i
            # (an evidence cell counted itself, but is never looked at; a well-sampled cell that
            # failed on its own points is no ground)
            if (
                votes[_u(c)] < min_agree
                or evidence[_u(c)]
                or nband[_u(c)] >= sparse
                or not math.isfinite(t[_u(c)])
            ):
                continue
            lo = math.inf
            hi = -math.inf
            k = 0
            if 0 < i < width - 1 and 0 < j < height - 1:  # inside: no bounds per neighbour
                for dj, di in ((-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 0), (0, 1), (1, -1), (1, 0), (1, 1)):
                    p = c + dj * width + di
                    v = isv[_u(p)]
                    # the neighbour's plane at this centre (selects: a non-voter's value is not used)
                    z = t[_u(p)] + (gx[_u(p)] * -di + gy[_u(p)] * -dj) * s
                    lo = min(lo, z) if v else lo
                    hi = max(hi, z) if v else hi
                    k += v
            else:
                for jj in range(max(0, j - 1), min(height, j + 2)):
                    for ii in range(max(0, i - 1), min(width, i + 2)):
                        p = jj * width + ii
                        v = isv[_u(p)]
                        # the neighbour's plane at this centre (selects: a non-voter's value is not used)
                        z = t[_u(p)] + (gx[_u(p)] * (i - ii) + gy[_u(p)] * (j - jj)) * s
                        lo = min(lo, z) if v else lo
                        hi = max(hi, z) if v else hi
                        k += v
            if k >= min_agree and hi - lo <= tol and abs(t[_u(c)] - 0.5 * (hi + lo)) <= tol:
                out[_u(c)] = True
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
        z = cand[_u(c)]
        if seen[_u(c)] or outlier[_u(c)] or nband[_u(c)] < min_count or not math.isfinite(z):
            continue
        a = gx[_u(c)]
        b = gy[_u(c)]
        if (a * a + b * b) * s * s < tol * tol:
            continue  # level: a lid, a shelf, the rim of a pit (the envelope's own cases)
        i = c % width
        j = c // width
        steep = False  # it stands higher above observed ground beside it than the slope allows
        for jj in range(max(0, j - 1), min(height, j + 2)):
            for ii in range(max(0, i - 1), min(width, i + 2)):
                q = jj * width + ii
                if seen[_u(q)] and z - t[_u(q)] > tol + rise * math.sqrt((ii - i) ** 2 + (jj - j) ** 2):
                    steep = True
        if steep:
            continue
        for k in range(4):
            ii = i + (1 if k == 0 else (-1 if k == 1 else 0))
            jj = j + (1 if k == 2 else (-1 if k == 3 else 0))
            if ii < 0 or jj < 0 or ii >= width or jj >= height:
                continue
            q = jj * width + ii
            if not seen[_u(q)] or not (math.isfinite(gx[_u(q)]) and math.isfinite(gy[_u(q)])):
                continue
            di = (ii - i) * s
            dj = (jj - j) * s
            # each plane at the other's centre: one surface continues (a ramp beside its side
            # face), a lid or a step does not
            if (
                abs(t[_u(q)] - di * gx[_u(q)] - dj * gy[_u(q)] - z) <= tol
                and abs(z + di * a + dj * b - t[_u(q)]) <= tol
            ):
                t[_u(c)] = z
                conf[_u(c)] = min(1.0, nband[_u(c)] / full_count)
                evidence[_u(c)] = True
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
            near[_u(row + ii)] = True


@nb.njit(cache=True, nogil=True)
def _near_cells(occ: I32, width: int, height: int, reach: int) -> B:
    near = np.zeros(width * height, dtype=np.bool_)
    # occ ascending: the windows of the occupied cells of one row that overlap or touch merge into
    # one span of columns, marked once in each of the 2 reach + 1 rows around it
    j = -1
    lo = 0
    hi = -1
    jc = 0
    row0 = -width  # the first cell of row jc
    for q in range(occ.shape[0]):
        c = occ[q]
        if not row0 <= c < row0 + width:  # a new row (no division per cell)
            jc = c // width
            row0 = jc * width
        i = c - row0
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
