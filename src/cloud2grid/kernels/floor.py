"""Floor-plane search: strided point sampling and prior-constrained RANSAC (numba, cache=True).

Planes are ``n · p + d = 0`` with ``n`` a unit normal oriented along the up
prior; ``r = n · p + d`` is a point's signed height above the plane (m). All
points are float64 and relative to the sensor origin, so ``d`` is the sensor's
height above the plane.

The compiled parts are plain loops over scalars (a first run compiles them in a few seconds):
least-squares planes come from ``normals_pca.smallest_eigenvector`` (no LAPACK), and the
hypotheses are ranked by numpy between the scoring and the coherence kernels.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np
import numpy.typing as npt

from cloud2grid.kernels.normals_pca import smallest_eigenvector

__all__ = ["grid_normals", "plane_counts", "polish_plane", "ransac_floor", "sample_points"]

F64 = npt.NDArray[np.float64]


@nb.njit(cache=True, nogil=True)
def _sample(
    xyz: npt.NDArray[np.float32],
    rows: int,
    cols: int,
    step: int,
    origin: F64,
    min_r: float,
    max_r: float,
) -> tuple[F64, npt.NDArray[np.int32], int]:
    rstep = step if rows > 1 else 1
    gr = (rows + rstep - 1) // rstep
    gc = (cols + step - 1) // step
    lut = np.empty((gr, gc), dtype=np.int32)
    out = np.empty((gr * gc, 3), dtype=np.float64)
    m = 0
    min_r2 = min_r * min_r
    max_r2 = max_r * max_r
    for i in range(gr):
        r = i * rstep
        for j in range(gc):
            lut[i, j] = -1
            k = r * cols + j * step
            x = xyz[k, 0] - origin[0]
            y = xyz[k, 1] - origin[1]
            z = xyz[k, 2] - origin[2]
            if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
                continue
            d2 = x * x + y * y + z * z
            if d2 < min_r2 or d2 > max_r2:
                continue
            out[m, 0] = x
            out[m, 1] = y
            out[m, 2] = z
            lut[i, j] = m
            m += 1
    return out, lut, m


def sample_points(
    xyz: npt.NDArray[np.float32],
    rows: int,
    cols: int,
    step: int,
    origin: F64,
    min_r: float,
    max_r: float,
) -> tuple[F64, npt.NDArray[np.int32]]:
    """Every ``step``-th row and column of a rows × cols point image (``rows = 1`` for an
    unorganized cloud), keeping finite points within [min_r, max_r] m of ``origin``.

    Returns the points relative to ``origin`` (M, 3) and a (ceil(rows/step'), ceil(cols/step))
    look-up image of their indices (-1 where no point was kept); ``step'`` is 1 when rows = 1.
    """
    pts, lut, m = _sample(
        np.ascontiguousarray(xyz, dtype=np.float32), int(rows), int(cols), int(step),
        np.ascontiguousarray(origin, dtype=np.float64), float(min_r), float(max_r),
    )  # fmt: skip
    return pts[:m].copy(), lut


@nb.njit(cache=True, nogil=True)
def grid_normals(pts: F64, lut: npt.NDArray[np.int32], up: F64, max_edge: float) -> F64:
    """Unit normals (M, 3) of the sampled points from their look-up-image neighbours
    (central differences along rows and columns), oriented along ``up``; NaN where a
    neighbour is missing or farther than ``max_edge`` × the point's range (a depth edge)."""
    m = pts.shape[0]
    out = np.empty((m, 3))
    for k in range(m):
        out[k, 0] = np.nan
        out[k, 1] = np.nan
        out[k, 2] = np.nan
    gr, gc = lut.shape
    if gr < 3 or gc < 3:
        return out
    for i in range(gr):
        for j in range(gc):
            k = lut[i, j]
            if k < 0:
                continue
            rng = math.sqrt(pts[k, 0] ** 2 + pts[k, 1] ** 2 + pts[k, 2] ** 2)
            lim2 = (max_edge * rng) ** 2
            a = lut[i, j - 1] if j > 0 else -1
            b = lut[i, j + 1] if j + 1 < gc else -1
            c = lut[i - 1, j] if i > 0 else -1
            e = lut[i + 1, j] if i + 1 < gr else -1
            if a < 0:
                a = k
            if b < 0:
                b = k
            if c < 0:
                c = k
            if e < 0:
                e = k
            if a == b or c == e:
                continue
            ax = pts[b, 0] - pts[a, 0]
            ay = pts[b, 1] - pts[a, 1]
            az = pts[b, 2] - pts[a, 2]
            bx = pts[e, 0] - pts[c, 0]
            by = pts[e, 1] - pts[c, 1]
            bz = pts[e, 2] - pts[c, 2]
            if ax * ax + ay * ay + az * az > lim2 or bx * bx + by * by + bz * bz > lim2:
                continue
            nx = ay * bz - az * by
            ny = az * bx - ax * bz
            nz = ax * by - ay * bx
            norm = math.sqrt(nx * nx + ny * ny + nz * nz)
            if norm == 0.0:
                continue
            if nx * up[0] + ny * up[1] + nz * up[2] < 0:
                norm = -norm
            out[k, 0] = nx / norm
            out[k, 1] = ny / norm
            out[k, 2] = nz / norm
    return out


@nb.njit(cache=True, nogil=True)
def _counts(
    pts: F64,
    nx: float,
    ny: float,
    nz: float,
    d: float,
    thr: float,
    margin: float,
    stride: int,
    max_below: int,
) -> tuple[int, int]:
    """(points within ``thr`` of the plane, points more than ``margin`` below it) over every
    ``stride``-th point; stops once ``below`` exceeds ``max_below``."""
    inl = 0
    below = 0
    for k in range(0, pts.shape[0], stride):
        r = nx * pts[k, 0] + ny * pts[k, 1] + nz * pts[k, 2] + d
        if abs(r) < thr:
            inl += 1
        elif r < -margin:
            below += 1
            if below > max_below:
                return inl, below
    return inl, below


def plane_counts(pts: F64, n: F64, d: float, thr: float, margin: float) -> tuple[int, int]:
    """(points within ``thr`` of the plane, points more than ``margin`` below it)."""
    return _counts(
        pts, float(n[0]), float(n[1]), float(n[2]), float(d), float(thr), float(margin), 1, 1 << 62
    )


@nb.njit(cache=True, nogil=True)
def _normal_agreement(
    pts: F64, normals: F64, nx: float, ny: float, nz: float, d: float, thr: float, stride: int
) -> float:
    """Cosine between (n) and the mean unit normal of the inliers that have one (1 when none do)."""
    s0 = 0.0
    s1 = 0.0
    s2 = 0.0
    for k in range(0, pts.shape[0], stride):
        if math.isnan(normals[k, 0]):
            continue
        r = nx * pts[k, 0] + ny * pts[k, 1] + nz * pts[k, 2] + d
        if abs(r) < thr:
            s0 += normals[k, 0]
            s1 += normals[k, 1]
            s2 += normals[k, 2]
    norm = math.sqrt(s0 * s0 + s1 * s1 + s2 * s2)
    if norm == 0.0:
        return 1.0
    return (s0 * nx + s1 * ny + s2 * nz) / norm


@nb.njit(cache=True, nogil=True)
def _oriented(
    nx: float, ny: float, nz: float, cx: float, cy: float, cz: float, up: F64
) -> tuple[float, float, float, float, bool]:
    """The unit plane normal turned along ``up``, the plane's offset through (cx, cy, cz), and
    False when the normal is undefined (NaN: a degenerate scatter)."""
    norm = math.sqrt(nx * nx + ny * ny + nz * nz)
    if not norm > 0:
        return nx, ny, nz, 0.0, False
    if nx * up[0] + ny * up[1] + nz * up[2] < 0:
        norm = -norm
    nx /= norm
    ny /= norm
    nz /= norm
    return nx, ny, nz, -(nx * cx + ny * cy + nz * cz), True


@nb.njit(cache=True, nogil=True)
def _plane3(
    pts: F64, i: int | np.int64, j: int | np.int64, k: int | np.int64, up: F64
) -> tuple[float, float, float, float, bool]:
    """Plane through points i, j, k, normal oriented along ``up``; False when degenerate."""
    ax = pts[j, 0] - pts[i, 0]
    ay = pts[j, 1] - pts[i, 1]
    az = pts[j, 2] - pts[i, 2]
    bx = pts[k, 0] - pts[i, 0]
    by = pts[k, 1] - pts[i, 1]
    bz = pts[k, 2] - pts[i, 2]
    nx = ay * bz - az * by
    ny = az * bx - ax * bz
    nz = ax * by - ay * bx
    norm = math.sqrt(nx * nx + ny * ny + nz * nz)
    la = math.sqrt(ax * ax + ay * ay + az * az)
    lb = math.sqrt(bx * bx + by * by + bz * bz)
    if norm <= 1e-3 * la * lb or norm == 0.0:  # nearly collinear (sin < 1e-3)
        return nx, ny, nz, 0.0, False
    return _oriented(nx, ny, nz, pts[i, 0], pts[i, 1], pts[i, 2], up)


@nb.njit(cache=True, nogil=True)
def _fit_plane(
    pts: F64, idx: npt.NDArray[np.int64], m: int, up: F64
) -> tuple[float, float, float, float, bool]:
    """Least-squares plane through ``pts[idx[:m]]`` (smallest eigenvector of the scatter)."""
    cx = cy = cz = 0.0
    for k in range(m):
        cx += pts[idx[k], 0]
        cy += pts[idx[k], 1]
        cz += pts[idx[k], 2]
    cx /= m
    cy /= m
    cz /= m
    sxx = sxy = sxz = syy = syz = szz = 0.0
    for k in range(m):
        vx = pts[idx[k], 0] - cx
        vy = pts[idx[k], 1] - cy
        vz = pts[idx[k], 2] - cz
        sxx += vx * vx
        sxy += vx * vy
        sxz += vx * vz
        syy += vy * vy
        syz += vy * vz
        szz += vz * vz
    nx, ny, nz = smallest_eigenvector(sxx, sxy, sxz, syy, syz, szz)
    return _oriented(nx, ny, nz, cx, cy, cz, up)


@nb.njit(cache=True, nogil=True)
def _moments_plane(
    pts: F64,
    nx: float,
    ny: float,
    nz: float,
    d: float,
    thr: float,
    stride: int | np.int64,
    tukey: bool | np.bool_,
    up: F64,
) -> tuple[float, float, float, float, bool]:
    """Plane of the (optionally Tukey-weighted) scatter of every ``stride``-th point within
    ``thr`` of (n, d); its normal is oriented along ``up``. Single pass, no allocation per point."""
    sw = 0.0
    sx = sy = sz = 0.0
    sxx = sxy = sxz = syy = syz = szz = 0.0
    for k in range(0, pts.shape[0], stride):
        x = pts[k, 0]
        y = pts[k, 1]
        z = pts[k, 2]
        r = nx * x + ny * y + nz * z + d
        if abs(r) >= thr:
            continue
        w = 1.0
        if tukey:
            u = 1.0 - (r / thr) ** 2
            w = u * u
        sw += w
        sx += w * x
        sy += w * y
        sz += w * z
        sxx += w * x * x
        sxy += w * x * y
        sxz += w * x * z
        syy += w * y * y
        syz += w * y * z
        szz += w * z * z
    if sw <= 0.0:
        return nx, ny, nz, d, False
    cx = sx / sw
    cy = sy / sw
    cz = sz / sw
    fx, fy, fz = smallest_eigenvector(
        sxx / sw - cx * cx, sxy / sw - cx * cy, sxz / sw - cx * cz,
        syy / sw - cy * cy, syz / sw - cy * cz, szz / sw - cz * cz,
    )  # fmt: skip
    return _oriented(fx, fy, fz, cx, cy, cz, up)


@nb.njit(cache=True, nogil=True)
def _pick_local(lut: npt.NDArray[np.int32], i: int, j: int, window: int, rng: np.random.Generator) -> int:
    """A random kept point within ``window`` look-up cells of (i, j), or -1."""
    gr, gc = lut.shape
    for _ in range(8):
        a = i + rng.integers(-window, window + 1)
        b = j + rng.integers(-window, window + 1)
        if 0 <= a < gr and 0 <= b < gc and lut[a, b] >= 0 and (a != i or b != j):
            return int(lut[a, b])
    return -1


@nb.njit(cache=True, nogil=True)
def _hypotheses(
    pts: F64,
    lut: npt.NDArray[np.int32],
    up: F64,
    limits: F64,
    n_hyp: int,
    max_tries: int,
    window: int,
    eval_stride: int,
    rng: np.random.Generator,
) -> tuple[F64, npt.NDArray[np.int64], npt.NDArray[np.bool_], int]:
    """Up to ``n_hyp`` random planes within the tilt and height bounds (``limits`` =
    [cos_max_tilt, min_height, max_height, thr, margin, max_below_frac]), each (n, d) scored on
    every ``eval_stride``-th point: (planes, inlier scores, feasible, how many)."""
    m = pts.shape[0]
    cos_max_tilt, min_height, max_height = limits[0], limits[1], limits[2]
    thr, margin, max_below_frac = limits[3], limits[4], limits[5]
    local = lut.shape[0] >= 3 and lut.shape[1] >= 3
    gr, gc = lut.shape
    # row/col of each point in the look-up image, for local sampling
    pos = np.empty((m, 2), dtype=np.int64)
    for a in range(gr):
        for b in range(gc):
            q = lut[a, b]
            if q >= 0:
                pos[q, 0] = a
                pos[q, 1] = b
    n_eval = (m + eval_stride - 1) // eval_stride
    limit_eval = int(max_below_frac * n_eval)
    hyp = np.empty((n_hyp, 4))
    score = np.empty(n_hyp, dtype=np.int64)
    feasible = np.empty(n_hyp, dtype=np.bool_)
    scored = 0
    for _ in range(max_tries):
        if scored >= n_hyp:
            break
        i = rng.integers(0, m)
        if local:
            j = _pick_local(lut, pos[i, 0], pos[i, 1], window, rng)
            k = _pick_local(lut, pos[i, 0], pos[i, 1], window, rng)
            if j < 0 or k < 0 or j == k:
                continue
        else:
            j = int(rng.integers(0, m))
            k = int(rng.integers(0, m))
            if i in (j, k) or j == k:
                continue
        nx, ny, nz, d, ok = _plane3(pts, i, j, k, up)
        if not ok:
            continue
        if nx * up[0] + ny * up[1] + nz * up[2] < cos_max_tilt or d < min_height or d > max_height:
            continue
        inl, below = _counts(pts, nx, ny, nz, d, thr, margin, eval_stride, limit_eval)
        hyp[scored, 0] = nx
        hyp[scored, 1] = ny
        hyp[scored, 2] = nz
        hyp[scored, 3] = d
        score[scored] = inl
        feasible[scored] = below <= limit_eval
        scored += 1
    return hyp, score, feasible, scored


@nb.njit(cache=True, nogil=True)
def _coherent(
    pts: F64,
    normals: F64,
    up: F64,
    hyp: F64,
    feasible: npt.NDArray[np.bool_],
    order: npt.NDArray[np.int64],
    thr: float,
    eval_stride: int,
    cos_coherence: float,
    cos_normals: float,
    max_checks: int,
) -> tuple[int, int, int]:
    """Best first (``order``), the first hypothesis that is one coherent surface wins: the
    inliers' own least-squares plane and (organized clouds) their mean normal must agree with
    it, which rejects planes cutting obliquely through a larger surface (their inliers form a
    band on it). Returns (best feasible, best of any, checks made); −1 when none."""
    best_f = -1
    best_any = -1
    checked = 0
    for t in range(order.shape[0]):
        q = order[t]
        need_any = best_any < 0
        need_f = best_f < 0 and feasible[q]
        if not (need_any or need_f):
            if best_f >= 0:
                break
            continue
        if checked >= max_checks:
            break
        checked += 1
        nx, ny, nz, d = hyp[q, 0], hyp[q, 1], hyp[q, 2], hyp[q, 3]
        fx, fy, fz, _, ok = _moments_plane(pts, nx, ny, nz, d, thr, eval_stride, np.bool_(False), up)
        if not ok or fx * nx + fy * ny + fz * nz < cos_coherence:
            continue
        if _normal_agreement(pts, normals, nx, ny, nz, d, thr, eval_stride) < cos_normals:
            continue
        if need_any:
            best_any = q
        if need_f:
            best_f = q
    return best_f, best_any, checked


@nb.njit(cache=True, nogil=True)
def _refine(
    pts: F64, up: F64, plane: F64, limits: F64, refine_iters: int, rng: np.random.Generator
) -> tuple[int, int]:
    """LO-RANSAC: ``refine_iters`` least-squares fits to (the first time all, then 12 random) inliers
    of the best plane, scored on all points; ``plane`` (4,) is updated in place. Returns the
    (inliers, below) of the result."""
    m = pts.shape[0]
    cos_max_tilt, min_height, max_height = limits[0], limits[1], limits[2]
    thr, margin, max_below_frac = limits[3], limits[4], limits[5]
    limit = int(max_below_frac * m)
    nx, ny, nz, df = plane[0], plane[1], plane[2], plane[3]
    one = np.int64(1)
    everything = np.int64(1 << 62)
    best_inl, best_below = _counts(pts, nx, ny, nz, df, thr, margin, one, everything)
    sample = np.empty(12, dtype=np.int64)
    inliers = np.empty(m, dtype=np.int64)
    for it in range(refine_iters):
        q = np.int64(0)  # inliers of the current best plane (typed: literal arguments compile twice)
        for k in range(m):
            r = nx * pts[k, 0] + ny * pts[k, 1] + nz * pts[k, 2] + df
            if abs(r) < thr:
                inliers[q] = k
                q += 1
        if q < 3:
            break
        if it == 0:
            ax, ay, az, d, ok = _fit_plane(pts, inliers, q, up)  # first try: all inliers
        else:
            for s in range(12):
                sample[s] = inliers[rng.integers(0, q)]
            ax, ay, az, d, ok = _fit_plane(pts, sample, sample.shape[0], up)
        if not ok:
            continue
        if ax * up[0] + ay * up[1] + az * up[2] < cos_max_tilt or d < min_height or d > max_height:
            continue
        inl, below = _counts(pts, ax, ay, az, d, thr, margin, one, everything)
        if below <= limit and inl > best_inl:
            best_inl = inl
            best_below = below
            nx, ny, nz, df = ax, ay, az, d
    plane[0], plane[1], plane[2], plane[3] = nx, ny, nz, df
    return best_inl, best_below


def ransac_floor(
    pts: F64,
    normals: F64,
    lut: npt.NDArray[np.int32],
    up: F64,
    cos_max_tilt: float,
    min_height: float,
    max_height: float,
    thr: float,
    margin: float,
    max_below_frac: float,
    n_hyp: int,
    max_tries: int,
    window: int,
    eval_stride: int,
    refine_iters: int,
    cos_coherence: float,
    cos_normals: float,
    max_checks: int,
    rng: np.random.Generator,
) -> tuple[F64, npt.NDArray[np.int64]]:
    """The largest plane within the tilt and height bounds with at most ``max_below_frac`` of
    the points more than ``margin`` below it (the lowest large plane), by RANSAC.

    ``lut`` (from ``sample_points``) lets the 2nd and 3rd points of a hypothesis be drawn
    within ``window`` cells of the 1st when it has more than one row (organized clouds);
    otherwise all three are drawn at random. Hypotheses are scored on every
    ``eval_stride``-th point, then checked for coherence best first (ties in the order they
    were drawn; at most ``max_checks`` checks: the inliers' least-squares plane within
    ``cos_coherence`` and their mean sample normal within ``cos_normals`` of the hypothesis);
    the best coherent one is refined by ``refine_iters`` least-squares fits to random subsets of
    its inliers (LO-RANSAC), scored on all points.

    Returns ``planes`` (2, 4): row 0 the best feasible plane (n, d), row 1 the largest
    coherent plane in the bounds regardless of the points below it; and ``counts`` (3, 2):
    (inliers, below) on all points for rows 0 and 1 (-1 when no such plane was found), then
    (hypotheses scored, coherence checks made).
    """
    planes = np.zeros((2, 4))
    counts = np.full((3, 2), -1, dtype=np.int64)
    m = pts.shape[0]
    if m < 3:
        counts[2] = 0
        return planes, counts
    up = np.ascontiguousarray(up, dtype=np.float64)
    limits = np.array([cos_max_tilt, min_height, max_height, thr, margin, max_below_frac], dtype=np.float64)
    hyp, score, feasible, scored = _hypotheses(
        pts, lut, up, limits, int(n_hyp), int(max_tries), int(window), int(eval_stride), rng
    )
    order = np.argsort(-score[:scored], kind="stable")
    best_f, best_any, checked = _coherent(
        pts, normals, up, hyp, feasible, order, float(thr), int(eval_stride),
        float(cos_coherence), float(cos_normals), int(max_checks),
    )  # fmt: skip
    counts[2] = (scored, checked)
    if best_any >= 0:
        planes[1] = hyp[best_any]
        counts[1] = plane_counts(pts, hyp[best_any, :3], float(hyp[best_any, 3]), thr, margin)
    if best_f < 0:
        return planes, counts
    plane = hyp[best_f].copy()
    counts[0] = _refine(pts, up, plane, limits, int(refine_iters), rng)
    planes[0] = plane
    return planes, counts


@nb.njit(cache=True, nogil=True)
def _polish(pts: F64, nx: float, ny: float, nz: float, d: float, scale: float, iters: int) -> F64:
    out = np.empty(4)
    for _ in range(iters):
        up = np.empty(3)
        up[0], up[1], up[2] = nx, ny, nz
        fx, fy, fz, e, ok = _moments_plane(pts, nx, ny, nz, d, scale, np.int64(1), np.bool_(True), up)
        if not ok:
            break
        nx, ny, nz, d = fx, fy, fz, e
    out[0], out[1], out[2], out[3] = nx, ny, nz, d
    return out


def polish_plane(pts: F64, n: F64, d: float, scale: float, iters: int) -> tuple[F64, float]:
    """Tukey-biweight IRLS refinement of the plane (n, d) with cut-off ``scale`` (m): a few
    weighted least-squares fits that settle on the dense centre of the inlier band."""
    out = _polish(pts, float(n[0]), float(n[1]), float(n[2]), float(d), float(scale), int(iters))
    return out[:3].copy(), float(out[3])
