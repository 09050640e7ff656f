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

from cloud2grid.kernels.normals_pca import normal_from_moments

__all__ = ["estimate_pitch", "organized_normals", "pixel_blocks"]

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
) -> npt.NDArray[np.float32]:
    hb, wb = edge.shape
    normals = np.full((hb * wb, 3), np.nan, dtype=np.float32)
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
            nx, ny, nz = normal_from_moments(
                _box(sat, i0, i1, j0, j1, 0),
                _box(sat, i0, i1, j0, j1, 1),
                _box(sat, i0, i1, j0, j1, 2),
                _box(sat, i0, i1, j0, j1, 3),
                _box(sat, i0, i1, j0, j1, 4),
                _box(sat, i0, i1, j0, j1, 5),
                _box(sat, i0, i1, j0, j1, 6),
                _box(sat, i0, i1, j0, j1, 7),
                _box(sat, i0, i1, j0, j1, 8),
                _box(sat, i0, i1, j0, j1, 9),
            )
            q = i * wb + j
            normals[q, 0] = nx
            normals[q, 1] = ny
            normals[q, 2] = nz
    return normals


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
) -> npt.NDArray[np.float32]:
    sat, edge = _moments_and_edges(xyz, valid, h, w, origin, block, stride, jump)
    _integrate(sat)
    dist = _chessboard(edge)
    return _block_normals(sat, edge, dist, block, radius, pitch_u, pitch_v, window)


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
    """Block normals of an organized cloud (see the module docstring).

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
    h, w = shape
    return _organized_normals(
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
    )


def pixel_blocks(valid: npt.NDArray[np.bool_], h: int, w: int, block: int) -> npt.NDArray[np.int64]:
    """(H·W,) int64 block of every ``valid`` pixel of an H × W image, −1 elsewhere."""
    return _pixel_blocks(np.ascontiguousarray(valid, dtype=np.bool_), int(h), int(w), int(block))
