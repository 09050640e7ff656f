"""Image-space normals for organized (H × W) clouds with summed-area tables, O(N).

The image is cut into ``block`` × ``block`` pixel blocks. Each block gets one
normal: the smallest-eigenvalue eigenvector of the covariance of the valid
sampled pixels (every ``stride``-th pixel of every ``stride``-th row; stride 1 =
all) in the (2·kv + 1) × (2·ku + 1) blocks around it, read in O(1) from a
summed-area table of the ten moment sums (count, x, y, z, xx, xy, xz, yy, yz,
zz). Every valid pixel takes its block's normal — the image-space counterpart
of the radius path's voxel grid.

* Window: from the search radius at the block's range ρ (distance of its
  centroid from the sensor origin), ``k = ⌊radius / (ρ · pitch · block)⌋`` blocks
  each side, per image axis (pitch = angle between neighbouring pixels' rays,
  rad); or a fixed ``window`` in pixels, ``k = ⌊window / block⌋``.
* Depth discontinuities: consecutive valid sampled pixels of a row or column
  (NaN gaps skipped) whose ranges differ by more than ``max_depth_jump · min(ρa, ρb) · gap``
  (gap = pixels apart) straddle a discontinuity; the blocks of both pixels are
  edge blocks. Edge blocks get no normal, and every other window is shrunk to
  stay clear of them (k ≤ d − 1, d = chessboard distance in blocks to the nearest
  edge block), so no window ever mixes the two sides of a jump.
* Fewer than 3 valid pixels in the window, or a degenerate covariance → NaN.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np
import numpy.typing as npt

from cloud2grid.kernels.normals_pca import centred_moments, normal_from_moments

__all__ = ["estimate_pitch", "organized_normals", "organized_normals_spread", "pixel_blocks"]

_FAR = 1 << 30
_PITCH_SAMPLES = 1024


@nb.njit(cache=True, nogil=True)
def _pitch(
    xyz: npt.NDArray[np.float32],
    valid: npt.NDArray[np.bool_],
    h: int,
    w: int,
    origin: npt.NDArray[np.float64],
    du: int,
    dv: int,
) -> tuple[npt.NDArray[np.float64], int]:
    """Angles (rad) between the rays of up to ~1024 valid pixel pairs (v, u) – (v + dv, u + du):
    (buffer, how many); ``estimate_pitch`` takes their median (numpy's: no sort to compile)."""
    n_pairs = (h - dv) * (w - du)
    if n_pairs <= 0:
        return np.empty(0), 0
    stride = max(1, n_pairs // _PITCH_SAMPLES)
    out = np.empty(n_pairs // stride + 1, dtype=np.float64)
    m = 0
    for k in range(0, n_pairs, stride):
        v = k // (w - du)
        u = k % (w - du)
        a = v * w + u
        b = (v + dv) * w + u + du
        if not (valid[a] and valid[b]):
            continue
        ax = xyz[a, 0] - origin[0]
        ay = xyz[a, 1] - origin[1]
        az = xyz[a, 2] - origin[2]
        bx = xyz[b, 0] - origin[0]
        by = xyz[b, 1] - origin[1]
        bz = xyz[b, 2] - origin[2]
        ra = math.sqrt(ax * ax + ay * ay + az * az)
        rb = math.sqrt(bx * bx + by * by + bz * bz)
        if ra == 0.0 or rb == 0.0:
            continue
        cx = ax / ra - bx / rb
        cy = ay / ra - by / rb
        cz = az / ra - bz / rb
        out[m] = 2.0 * math.asin(min(1.0, 0.5 * math.sqrt(cx * cx + cy * cy + cz * cz)))
        m += 1
    return out, m


def estimate_pitch(
    xyz: npt.NDArray[np.float32],
    valid: npt.NDArray[np.bool_],
    shape: tuple[int, int],
    origin: npt.NDArray[np.float64],
) -> tuple[float, float]:
    """Angular pixel pitch (along a row, along a column) in rad, from the rays of neighbouring
    valid pixels as seen from ``origin`` (the median over up to 1024 pairs each); NaN where no
    neighbouring pair is valid."""
    h, w = shape
    o = np.ascontiguousarray(origin, dtype=np.float64)
    xyz = np.ascontiguousarray(xyz, dtype=np.float32)
    valid = np.ascontiguousarray(valid, dtype=np.bool_)
    pitch = []
    for du, dv in ((1, 0), (0, 1)):
        angles, m = _pitch(xyz, valid, int(h), int(w), o, du, dv)
        pitch.append(float(np.median(angles[:m])) if m else math.nan)
    return pitch[0], pitch[1]


@nb.njit(cache=True, inline="always")
def _box(sat: npt.NDArray[np.float64], i0: int, i1: int, j0: int, j1: int, c: int) -> float:
    """Sum of channel ``c`` over blocks [i0, i1) × [j0, j1) from the summed-area table."""
    return sat[i1, j1, c] - sat[i0, j1, c] - sat[i1, j0, c] + sat[i0, j0, c]  # type: ignore[no-any-return]


@nb.njit(cache=True, inline="always")
def _half_window(radius: float, rho: float, pitch: float, block: int, cap: int) -> int:
    """⌊radius / (rho · pitch · block)⌋ blocks, 0 when the pitch is unknown."""
    if not (pitch > 0.0 and rho > 0.0):
        return 0
    k = radius / (rho * pitch * block)
    return min(int(k), cap)


@nb.njit(cache=True, nogil=True)
def _moments_and_edges(
    xyz: npt.NDArray[np.float32],
    valid: npt.NDArray[np.bool_],
    h: int,
    w: int,
    origin: npt.NDArray[np.float64],
    block: int,
    stride: int,
    jump: float,
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.bool_]]:
    """One pass over the sampled pixels: per-block moment sums (stored at [bv + 1, bu + 1] of a
    future summed-area table, relative to ``origin``) and the edge blocks."""
    hb = (h + block - 1) // block
    wb = (w + block - 1) // block
    ox, oy, oz = origin[0], origin[1], origin[2]
    sat = np.zeros((hb + 1, wb + 1, 10), dtype=np.float64)
    edge = np.zeros((hb, wb), dtype=np.bool_)
    col_v = np.full(w, -1, dtype=np.int64)  # last valid sampled row of each column, and its range
    col_r = np.zeros(w, dtype=np.float64)
    for v in range(0, h, stride):
        bv = v // block
        row_u = -1
        row_r = 0.0
        for u in range(0, w, stride):
            p = v * w + u
            if not valid[p]:
                continue
            bu = u // block
            x = np.float64(xyz[p, 0]) - ox
            y = np.float64(xyz[p, 1]) - oy
            z = np.float64(xyz[p, 2]) - oz
            m = sat[bv + 1, bu + 1]
            m[0] += 1.0
            m[1] += x
            m[2] += y
            m[3] += z
            m[4] += x * x
            m[5] += x * y
            m[6] += x * z
            m[7] += y * y
            m[8] += y * z
            m[9] += z * z
            r = math.sqrt(x * x + y * y + z * z)
            if row_u >= 0 and abs(r - row_r) > jump * min(r, row_r) * (u - row_u):
                edge[bv, bu] = True
                edge[bv, row_u // block] = True
            row_u = u
            row_r = r
            pv = col_v[u]
            if pv >= 0 and abs(r - col_r[u]) > jump * min(r, col_r[u]) * (v - pv):
                edge[bv, bu] = True
                edge[pv // block, bu] = True
            col_v[u] = v
            col_r[u] = r
    return sat, edge


@nb.njit(cache=True, nogil=True)
def _integrate(sat: npt.NDArray[np.float64]) -> None:
    """Per-cell sums at [i, j] (i, j ≥ 1) → summed-area table, in place."""
    for i in range(1, sat.shape[0]):
        for j in range(1, sat.shape[1]):
            for c in range(sat.shape[2]):
                sat[i, j, c] += sat[i - 1, j, c] + sat[i, j - 1, c] - sat[i - 1, j - 1, c]


@nb.njit(cache=True, nogil=True)
def _chessboard(edge: npt.NDArray[np.bool_]) -> npt.NDArray[np.int64]:
    """Chessboard (L∞) distance of every cell to the nearest True cell; 2^30 when there is none."""
    hb, wb = edge.shape
    dist = np.full((hb, wb), _FAR, dtype=np.int64)
    for i in range(hb):
        for j in range(wb):
            if edge[i, j]:
                dist[i, j] = 0
                continue
            d = dist[i, j]
            if i > 0:
                d = min(d, dist[i - 1, j] + 1)
                if j > 0:
                    d = min(d, dist[i - 1, j - 1] + 1)
                if j + 1 < wb:
                    d = min(d, dist[i - 1, j + 1] + 1)
            if j > 0:
                d = min(d, dist[i, j - 1] + 1)
            dist[i, j] = d
    for i in range(hb - 1, -1, -1):
        for j in range(wb - 1, -1, -1):
            d = dist[i, j]
            if i + 1 < hb:
                d = min(d, dist[i + 1, j] + 1)
                if j > 0:
                    d = min(d, dist[i + 1, j - 1] + 1)
                if j + 1 < wb:
                    d = min(d, dist[i + 1, j + 1] + 1)
            if j + 1 < wb:
                d = min(d, dist[i, j + 1] + 1)
            dist[i, j] = d
    return dist


@nb.njit(cache=True, nogil=True)
def _block_normals(
    sat: npt.NDArray[np.float64],
    edge: npt.NDArray[np.bool_],
    dist: npt.NDArray[np.int64],
    block: int,
    radius: float,
    pitch_u: float,
    pitch_v: float,
    window: int,
    range_noise: float,
) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.float32]]:
    hb, wb = edge.shape
    normals = np.full((hb * wb, 3), np.nan, dtype=np.float32)
    spread = np.full(hb * wb if range_noise > 0.0 else 0, np.nan, dtype=np.float32)
    fixed = window // block if window >= 0 else -1
    cap = max(hb, wb)
    for i in range(hb):
        for j in range(wb):
            if edge[i, j]:
                continue
            n = _box(sat, i, i + 1, j, j + 1, 0)
            if n == 0.0:
                continue
            if fixed >= 0:
                ku = fixed
                kv = fixed
            else:
                cx = _box(sat, i, i + 1, j, j + 1, 1) / n
                cy = _box(sat, i, i + 1, j, j + 1, 2) / n
                cz = _box(sat, i, i + 1, j, j + 1, 3) / n
                rho = math.sqrt(cx * cx + cy * cy + cz * cz)
                ku = _half_window(radius, rho, pitch_u, block, cap)
                kv = _half_window(radius, rho, pitch_v, block, cap)
            lim = dist[i, j] - 1
            ku = min(ku, lim)
            kv = min(kv, lim)
            i0 = max(i - kv, 0)
            i1 = min(i + kv + 1, hb)
            j0 = max(j - ku, 0)
            j1 = min(j + ku + 1, wb)
            m0 = _box(sat, i0, i1, j0, j1, 0)
            sx = _box(sat, i0, i1, j0, j1, 1)
            sy = _box(sat, i0, i1, j0, j1, 2)
            sz = _box(sat, i0, i1, j0, j1, 3)
            sxx = _box(sat, i0, i1, j0, j1, 4)
            sxy = _box(sat, i0, i1, j0, j1, 5)
            sxz = _box(sat, i0, i1, j0, j1, 6)
            syy = _box(sat, i0, i1, j0, j1, 7)
            syz = _box(sat, i0, i1, j0, j1, 8)
            szz = _box(sat, i0, i1, j0, j1, 9)
            nx, ny, nz = normal_from_moments(m0, sx, sy, sz, sxx, sxy, sxz, syy, syz, szz)
            q = i * wb + j
            normals[q, 0] = nx
            normals[q, 1] = ny
            normals[q, 2] = nz
            if range_noise > 0.0 and math.isfinite(nx):
                spread[q] = _normal_spread(
                    m0, sx, sy, sz, sxx, sxy, sxz, syy, syz, szz, nx, ny, nz, range_noise
                )
    return normals, spread


@nb.njit(cache=True, inline="always")
def _normal_spread(
    n: float, sx: float, sy: float, sz: float, sxx: float, sxy: float, sxz: float, syy: float, syz: float,
    szz: float, nx: float, ny: float, nz: float, range_noise: float,
) -> float:  # fmt: skip
    """Standard deviation (rad) of the tilt of the normal (nx, ny, nz) of n points (moment sums about the
    sensor) from depth noise range_noise × range² along the rays: the noise across the plane (its component
    on the normal) over the points' spread in the plane's narrower direction, sd ≈ σ⊥ / √(n λ_min)."""
    mx, my, mz, cxx, cxy, cxz, cyy, cyz, czz = centred_moments(n, sx, sy, sz, sxx, sxy, sxz, syy, syz, szz)
    # an orthonormal basis (e1, e2) of the plane
    if abs(nx) < 0.9:
        ax, ay, az = 0.0, -nz, ny  # n x (1, 0, 0)
    else:
        ax, ay, az = nz, 0.0, -nx  # n x (0, 1, 0)
    la = math.sqrt(ax * ax + ay * ay + az * az)
    ax /= la
    ay /= la
    az /= la
    bx = ny * az - nz * ay
    by = nz * ax - nx * az
    bz = nx * ay - ny * ax
    caa = (ax * (cxx * ax + cxy * ay + cxz * az) + ay * (cxy * ax + cyy * ay + cyz * az)
           + az * (cxz * ax + cyz * ay + czz * az))  # fmt: skip
    cbb = (bx * (cxx * bx + cxy * by + cxz * bz) + by * (cxy * bx + cyy * by + cyz * bz)
           + bz * (cxz * bx + cyz * by + czz * bz))  # fmt: skip
    cab = (ax * (cxx * bx + cxy * by + cxz * bz) + ay * (cxy * bx + cyy * by + cyz * bz)
           + az * (cxz * bx + cyz * by + czz * bz))  # fmt: skip
    half = 0.5 * (caa - cbb)
    lmin = 0.5 * (caa + cbb) - math.sqrt(half * half + cab * cab)
    r2 = mx * mx + my * my + mz * mz
    if not (lmin > 0.0 and r2 > 0.0):
        return math.inf
    cos = abs(mx * nx + my * ny + mz * nz) / math.sqrt(r2)  # the ray to the centroid on the normal
    return range_noise * r2 * cos / math.sqrt(n * lmin)


@nb.njit(cache=True, nogil=True)
def _pixel_blocks(valid: npt.NDArray[np.bool_], h: int, w: int, block: int) -> npt.NDArray[np.int64]:
    """Block of every valid pixel, −1 elsewhere."""
    wb = (w + block - 1) // block
    index = np.empty(h * w, dtype=np.int64)
    for v in range(h):
        row = (v // block) * wb
        for u in range(w):
            p = v * w + u
            index[p] = row + u // block if valid[p] else -1
    return index


@nb.njit(cache=True, nogil=True)
def _organized_normals(
    xyz: npt.NDArray[np.float32],
    valid: npt.NDArray[np.bool_],
    h: int,
    w: int,
    origin: npt.NDArray[np.float64],
    block: int,
    stride: int,
    radius: float,
    pitch_u: float,
    pitch_v: float,
    window: int,
    jump: float,
    range_noise: float,
) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.float32]]:
    sat, edge = _moments_and_edges(xyz, valid, h, w, origin, block, stride, jump)
    _integrate(sat)
    dist = _chessboard(edge)
    return _block_normals(sat, edge, dist, block, radius, pitch_u, pitch_v, window, range_noise)


def organized_normals(
    xyz: npt.NDArray[np.float32],
    valid: npt.NDArray[np.bool_],
    shape: tuple[int, int],
    origin: npt.NDArray[np.float64],
    *,
    block: int,
    stride: int = 1,
    radius: float,
    pitch: tuple[float, float],
    window: int | None,
    max_depth_jump: float,
) -> npt.NDArray[np.float32]:
    """Block normals of an organized cloud (see the module docstring); ``organized_normals_spread`` also
    gives each normal's noise.

    Args:
        xyz: (H·W, 3) float32 points in image order, m.
        valid: (H·W,) True for the pixels to use (finite, and selected).
        shape: (H, W).
        origin: (3,) sensor origin in the cloud's frame, m.
        block: block edge, px.
        stride: use every ``stride``-th pixel of every ``stride``-th row for the moments and the
            depth jumps (1 = all pixels); gaps are counted in pixels.
        radius: search radius, m (unused with a fixed ``window``).
        pitch: angular pitch (along a row, along a column), rad per pixel; NaN = unknown.
        window: fixed window half-size, px, or None to derive it from ``radius``.
        max_depth_jump: discontinuity threshold, m of range difference per m of range per pixel.

    Returns:
        (⌈H/block⌉·⌈W/block⌉, 3) float32 block normals, NaN where undefined; pixel (v, u)
        belongs to block ``(v // block) · ⌈W/block⌉ + u // block`` (``pixel_blocks``).
    """
    return organized_normals_spread(
        xyz, valid, shape, origin, block=block, stride=stride, radius=radius, pitch=pitch, window=window,
        max_depth_jump=max_depth_jump,
    )[0]  # fmt: skip


def organized_normals_spread(
    xyz: npt.NDArray[np.float32], valid: npt.NDArray[np.bool_], shape: tuple[int, int],
    origin: npt.NDArray[np.float64], *, block: int, stride: int = 1, radius: float, pitch: tuple[float, float],
    window: int | None, max_depth_jump: float, range_noise: float = 0.0,
) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.float32]]:  # fmt: skip
    """``organized_normals`` and, with ``range_noise`` > 0 (depth noise range_noise × range² along the
    rays, m), (blocks,) float32 the standard deviation of each normal's tilt from that noise, rad (the
    noise across the plane over the window's spread in its narrower direction, √ of the sampled pixels;
    NaN where no normal); empty for range_noise 0."""
    h, w = shape
    normals, spread = _organized_normals(
        np.ascontiguousarray(xyz, dtype=np.float32),
        np.ascontiguousarray(valid, dtype=np.bool_),
        h,
        w,
        np.ascontiguousarray(origin, dtype=np.float64),
        int(block),
        int(stride),
        float(radius),
        float(pitch[0]),
        float(pitch[1]),
        -1 if window is None else int(window),
        float(max_depth_jump),
        float(range_noise),
    )
    return normals, spread


def pixel_blocks(valid: npt.NDArray[np.bool_], h: int, w: int, block: int) -> npt.NDArray[np.int64]:
    """(H·W,) int64 block of every ``valid`` pixel of an H × W image, −1 elsewhere."""
    return _pixel_blocks(np.ascontiguousarray(valid, dtype=np.bool_), int(h), int(w), int(block))
