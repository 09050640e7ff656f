"""Floor-plane search: strided point sampling and prior-constrained RANSAC (numba, cache=True).

Planes are ``n · p + d = 0`` with ``n`` a unit normal oriented along the up
prior; ``r = n · p + d`` is a point's signed height above the plane (m). All
points are float64 and relative to the sensor origin, so ``d`` is the sensor's
height above the plane.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np
import numpy.typing as npt

__all__ = ["grid_normals", "plane_counts", "polish_plane", "ransac_floor", "sample_points"]

F64 = npt.NDArray[np.float64]


@nb.njit(cache=True, nogil=True)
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
    rstep = step if rows > 1 else 1
    gr = (rows + rstep - 1) // rstep
    gc = (cols + step - 1) // step
    lut = np.full((gr, gc), -1, dtype=np.int32)
    out = np.empty((gr * gc, 3), dtype=np.float64)
    m = 0
    min_r2 = min_r * min_r
    max_r2 = max_r * max_r
    for i in range(gr):
        r = i * rstep
        for j in range(gc):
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
    return out[:m].copy(), lut


@nb.njit(cache=True, nogil=True)
def grid_normals(pts: F64, lut: npt.NDArray[np.int32], up: F64, max_edge: float) -> F64:
    """Unit normals (M, 3) of the sampled points from their look-up-image neighbours
    (central differences along rows and columns), oriented along ``up``; NaN where a
    neighbour is missing or farther than ``max_edge`` × the point's range (a depth edge)."""
    m = pts.shape[0]
    out = np.full((m, 3), np.nan)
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
def _normal_agreement(pts: F64, normals: F64, n: F64, d: float, thr: float, stride: int) -> float:
    """Cosine between (n) and the mean unit normal of the inliers that have one (1 when none do)."""
    s0 = 0.0
    s1 = 0.0
    s2 = 0.0
    for k in range(0, pts.shape[0], stride):
        if math.isnan(normals[k, 0]):
            continue
        r = n[0] * pts[k, 0] + n[1] * pts[k, 1] + n[2] * pts[k, 2] + d
        if abs(r) < thr:
            s0 += normals[k, 0]
            s1 += normals[k, 1]
            s2 += normals[k, 2]
    norm = math.sqrt(s0 * s0 + s1 * s1 + s2 * s2)
    if norm == 0.0:
        return 1.0
    return float((s0 * n[0] + s1 * n[1] + s2 * n[2]) / norm)


@nb.njit(cache=True, nogil=True)
def plane_counts(pts: F64, n: F64, d: float, thr: float, margin: float) -> tuple[int, int]:
    """(points within ``thr`` of the plane, points more than ``margin`` below it)."""
    inl = 0
    below = 0
    for k in range(pts.shape[0]):
        r = n[0] * pts[k, 0] + n[1] * pts[k, 1] + n[2] * pts[k, 2] + d
        if abs(r) < thr:
            inl += 1
        elif r < -margin:
            below += 1
    return inl, below


@nb.njit(cache=True, nogil=True)
def _score(
    pts: F64, n: F64, d: float, thr: float, margin: float, stride: int, max_below: int
) -> tuple[int, int]:
    """Like ``plane_counts`` on every ``stride``-th point; stops once ``below`` exceeds ``max_below``."""
    inl = 0
    below = 0
    for k in range(0, pts.shape[0], stride):
        r = n[0] * pts[k, 0] + n[1] * pts[k, 1] + n[2] * pts[k, 2] + d
        if abs(r) < thr:
            inl += 1
        elif r < -margin:
            below += 1
            if below > max_below:
                return inl, below
    return inl, below


@nb.njit(cache=True, nogil=True)
def _plane3(p: F64, q: F64, s: F64, up: F64) -> tuple[F64, float, bool]:
    """Plane through three points, normal oriented along ``up``; False when degenerate."""
    ax = q[0] - p[0]
    ay = q[1] - p[1]
    az = q[2] - p[2]
    bx = s[0] - p[0]
    by = s[1] - p[1]
    bz = s[2] - p[2]
    n = np.empty(3)
    n[0] = ay * bz - az * by
    n[1] = az * bx - ax * bz
    n[2] = ax * by - ay * bx
    norm = math.sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2])
    la = math.sqrt(ax * ax + ay * ay + az * az)
    lb = math.sqrt(bx * bx + by * by + bz * bz)
    if norm <= 1e-3 * la * lb or norm == 0.0:  # nearly collinear (sin < 1e-3)
        return n, 0.0, False
    if n[0] * up[0] + n[1] * up[1] + n[2] * up[2] < 0:
        norm = -norm
    n /= norm
    return n, -(n[0] * p[0] + n[1] * p[1] + n[2] * p[2]), True


@nb.njit(cache=True, nogil=True)
def _fit_plane(pts: F64, idx: npt.NDArray[np.int64], up: F64) -> tuple[F64, float, bool]:
    """Least-squares plane through ``pts[idx]`` (smallest eigenvector of the scatter)."""
    m = idx.shape[0]
    cx = cy = cz = 0.0
    for k in range(m):
        cx += pts[idx[k], 0]
        cy += pts[idx[k], 1]
        cz += pts[idx[k], 2]
    cx /= m
    cy /= m
    cz /= m
    cov = np.zeros((3, 3))
    for k in range(m):
        vx = pts[idx[k], 0] - cx
        vy = pts[idx[k], 1] - cy
        vz = pts[idx[k], 2] - cz
        cov[0, 0] += vx * vx
        cov[0, 1] += vx * vy
        cov[0, 2] += vx * vz
        cov[1, 1] += vy * vy
        cov[1, 2] += vy * vz
        cov[2, 2] += vz * vz
    cov[1, 0] = cov[0, 1]
    cov[2, 0] = cov[0, 2]
    cov[2, 1] = cov[1, 2]
    _, vecs = np.linalg.eigh(cov)
    n = vecs[:, 0].copy()
    norm = math.sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2])
    if not norm > 0:
        return n, 0.0, False
    if n[0] * up[0] + n[1] * up[1] + n[2] * up[2] < 0:
        norm = -norm
    n /= norm
    return n, -(n[0] * cx + n[1] * cy + n[2] * cz), True


@nb.njit(cache=True, nogil=True)
def _inlier_fit(pts: F64, n: F64, d: float, thr: float, stride: int, up: F64) -> tuple[F64, float, bool]:
    """Least-squares plane through every ``stride``-th point within ``thr`` of the plane (n, d)."""
    return _moments_plane(pts, n, d, thr, stride, False, up)


@nb.njit(cache=True, nogil=True)
def _moments_plane(
    pts: F64, n: F64, d: float, thr: float, stride: int, tukey: bool, up: F64
) -> tuple[F64, float, bool]:
    """Plane of the (optionally Tukey-weighted) scatter of every ``stride``-th point within
    ``thr`` of (n, d); its normal is oriented along ``up``. Single pass, no allocation per point."""
    sw = 0.0
    sx = sy = sz = 0.0
    sxx = sxy = sxz = syy = syz = szz = 0.0
    for k in range(0, pts.shape[0], stride):
        x = pts[k, 0]
        y = pts[k, 1]
        z = pts[k, 2]
        r = n[0] * x + n[1] * y + n[2] * z + d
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
        return n, d, False
    cx = sx / sw
    cy = sy / sw
    cz = sz / sw
    cov = np.empty((3, 3))
    cov[0, 0] = sxx / sw - cx * cx
    cov[0, 1] = cov[1, 0] = sxy / sw - cx * cy
    cov[0, 2] = cov[2, 0] = sxz / sw - cx * cz
    cov[1, 1] = syy / sw - cy * cy
    cov[1, 2] = cov[2, 1] = syz / sw - cy * cz
    cov[2, 2] = szz / sw - cz * cz
    _, vecs = np.linalg.eigh(cov)
    f = vecs[:, 0].copy()
    norm = math.sqrt(f[0] * f[0] + f[1] * f[1] + f[2] * f[2])
    if not norm > 0:
        return n, d, False
    if f[0] * up[0] + f[1] * up[1] + f[2] * up[2] < 0:
        norm = -norm
    f /= norm
    return f, -(f[0] * cx + f[1] * cy + f[2] * cz), True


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
    ``eval_stride``-th point, then checked for coherence best first (at most ``max_checks``
    checks: the inliers' least-squares plane within ``cos_coherence`` and their mean sample
    normal within ``cos_normals`` of the hypothesis); the best coherent one is refined by ``refine_iters`` least-squares fits
    to random subsets of its inliers (LO-RANSAC), scored on all points.

    Returns ``planes`` (2, 4): row 0 the best feasible plane (n, d), row 1 the largest
    coherent plane in the bounds regardless of the points below it; and ``counts`` (3, 2):
    (inliers, below) on all points for rows 0 and 1 (-1 when no such plane was found), then
    (hypotheses scored, coherence checks made).
    """
    m = pts.shape[0]
    planes = np.zeros((2, 4))
    counts = np.full((3, 2), -1, dtype=np.int64)
    if m < 3:
        counts[2, 0] = 0
        counts[2, 1] = 0
        return planes, counts
    local = lut.shape[0] >= 3 and lut.shape[1] >= 3
    gr, gc = lut.shape
    # row/col of each point in the look-up image, for local sampling
    pos = np.empty((m, 2), dtype=np.int64)
    for a in range(gr):
        for b in range(gc):
            if lut[a, b] >= 0:
                pos[lut[a, b], 0] = a
                pos[lut[a, b], 1] = b
    n_eval = (m + eval_stride - 1) // eval_stride
    limit_eval = int(max_below_frac * n_eval)
    hyp = np.zeros((n_hyp, 4))
    score = np.zeros(n_hyp, dtype=np.int64)
    feasible = np.zeros(n_hyp, dtype=np.bool_)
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
        n, d, ok = _plane3(pts[i], pts[j], pts[k], up)
        if not ok:
            continue
        if n[0] * up[0] + n[1] * up[1] + n[2] * up[2] < cos_max_tilt or d < min_height or d > max_height:
            continue
        inl, below = _score(pts, n, d, thr, margin, eval_stride, limit_eval)
        hyp[scored, :3] = n
        hyp[scored, 3] = d
        score[scored] = inl
        feasible[scored] = below <= limit_eval
        scored += 1
    # best first; the first hypothesis that is one coherent surface wins: the inliers' own
    # least-squares plane and (organized clouds) their mean normal must agree with it, which
    # rejects planes cutting obliquely through a larger surface (their inliers form a band on it)
    order = np.argsort(-score[:scored])
    best_f = -1
    best_any = -1
    checked = 0
    for q in order:
        need_any = best_any < 0
        need_f = best_f < 0 and feasible[q]
        if not (need_any or need_f):
            if best_f >= 0:
                break
            continue
        if checked >= max_checks:
            break
        checked += 1
        n = hyp[q, :3].copy()
        d = hyp[q, 3]
        f, _, ok = _inlier_fit(pts, n, d, thr, eval_stride, up)
        if not ok or f[0] * n[0] + f[1] * n[1] + f[2] * n[2] < cos_coherence:
            continue
        if _normal_agreement(pts, normals, n, d, thr, eval_stride) < cos_normals:
            continue
        if need_any:
            best_any = q
        if need_f:
            best_f = q
    counts[2, 0] = scored
    counts[2, 1] = checked
    if best_any >= 0:
        na = hyp[best_any, :3].copy()
        da = hyp[best_any, 3]
        planes[1, :3] = na
        planes[1, 3] = da
        inl, below = plane_counts(pts, na, da, thr, margin)
        counts[1, 0] = inl
        counts[1, 1] = below
    if best_f < 0:
        return planes, counts
    nf = hyp[best_f, :3].copy()
    df = hyp[best_f, 3]
    limit = int(max_below_frac * m)
    inl, below = plane_counts(pts, nf, df, thr, margin)
    best_inl = inl
    best_below = below
    sample = np.empty(12, dtype=np.int64)
    inliers = np.empty(m, dtype=np.int64)
    for it in range(refine_iters):
        # inliers of the current best plane
        q = 0
        for k in range(m):
            r = nf[0] * pts[k, 0] + nf[1] * pts[k, 1] + nf[2] * pts[k, 2] + df
            if abs(r) < thr:
                inliers[q] = k
                q += 1
        if q < 3:
            break
        if it == 0:
            n, d, ok = _fit_plane(pts, inliers[:q], up)  # first try: all inliers
        else:
            for s in range(12):
                sample[s] = inliers[rng.integers(0, q)]
            n, d, ok = _fit_plane(pts, sample, up)
        if not ok:
            continue
        if n[0] * up[0] + n[1] * up[1] + n[2] * up[2] < cos_max_tilt or d < min_height or d > max_height:
            continue
        inl, below = plane_counts(pts, n, d, thr, margin)
        if below <= limit and inl > best_inl:
            best_inl = inl
            best_below = below
            nf[:] = n
            df = d
    planes[0, :3] = nf
    planes[0, 3] = df
    counts[0, 0] = best_inl
    counts[0, 1] = best_below
    return planes, counts


@nb.njit(cache=True, nogil=True)
def polish_plane(pts: F64, n: F64, d: float, scale: float, iters: int) -> tuple[F64, float]:
    """Tukey-biweight IRLS refinement of the plane (n, d) with cut-off ``scale`` (m): a few
    weighted least-squares fits that settle on the dense centre of the inlier band."""
    for _ in range(iters):
        f, e, ok = _moments_plane(pts, n, d, scale, 1, True, n)
        if not ok:
            break
        n = f
        d = e
    return n, d
