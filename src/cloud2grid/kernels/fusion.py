"""Log-odds occupancy fusion on a 2D grid: ray casting and per-frame updates (arrays in, arrays out).

The map state is four flat arrays over the grid's ``height * width`` cells (row-major,
cell ``(i, j)`` at ``j * width + i``; continuous grid coordinates put cell ``(i, j)`` at
``[i, i + 1) × [j, j + 1)``):

* ``logodds`` float32: the clamped log-odds of occupancy (0 = p 0.5, never observed);
* ``hits`` / ``misses`` uint16: how many frames hit / crossed the cell (saturating);
* ``mark`` uint16: per-frame bookkeeping so that each cell is updated **at most once per frame**
  (OctoMap's discretized scan insertion), whatever the number of rays through it;
* ``void`` uint16 (strict mode only, else empty): frames that saw the cell empty with
  confidence — crossed by a ray that went on at least ``margin`` cells beyond it, and not
  next to one of that frame's hits (the DUFOMap idea).

One frame (``integrate_frame``): first every hit cell gets ``+l_hit`` (once), then every
explicitly free cell and every cell a ray crosses gets ``+l_miss`` (once, and never a
cell hit in the same frame — a frame's hits veto its own misses — nor one within
``protect`` cells of such a hit), all clamped to ``[l_min, l_max]``. Beyond ``miss_reach``
cells from the sensor a miss weighs ``miss_reach / d``: the lateral uncertainty of a ray
grows with its length, so far along it, it no longer tells which cell it crossed.

3D mode (``top`` given, for 3D sensors): rays clear only the part of them that lies in the
obstacle height band, and a ray never clears a cell it passes *above* the highest return
ever hit there (``top``, int16 cm): flying over a parked car says nothing about the car,
while a ray through the space a person stood in clears it. Rays run from the sensor origin to each endpoint with exact
Amanatides–Woo traversal in continuous coordinates and are clipped to the grid; a ray
clears the cells *before* its endpoint cell, and the endpoint cell too when its
``through`` flag is set (no-return beams, returns truncated at the maximum range).

The mark of a cell this frame is ``base + state`` with ``base = 6 * stamp`` (``stamp`` in
1..MARK_STAMPS, cycled by the caller, which zeroes ``mark`` when it wraps); any other value means
"not touched in this frame".
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np
import numpy.typing as npt

from cloud2grid.kernels.traversal import clip_segment, ray_start, ray_step

__all__ = [
    "MARK_STAMPS",
    "classify",
    "height_band_labels",
    "integrate_frame",
    "observed_bounds",
    "ray_consistency",
]

#: number of distinct frame stamps the uint16 ``mark`` array can hold (1..MARK_STAMPS)
MARK_STAMPS = 10_921

_NEAR = 0  # within the strict dilation of a hit of this frame, not updated yet
_HIT = 1  # hit this frame
_MISS = 2  # missed this frame, no void evidence
_VOID = 3  # missed this frame with void evidence counted
_MISS_NEAR = 4  # missed this frame, next to a hit (never void evidence)
_PROTECT = 5  # within ``protect`` cells of a hit of this frame: no miss if occupied
_STATES = 6
_NO_TOP = -32768  # top: no return seen in the cell yet

_U16_MAX = 65535


@nb.njit(cache=True, inline="always")
def _miss_state(m: int, eligible: bool) -> tuple[bool, int, bool]:
    """A frame's miss on a cell in state ``m`` (mark − base): (update the log-odds, new state,
    count void evidence). Scalars only: array arguments would cost reference counting per call."""
    if m in (_HIT, _VOID, _MISS_NEAR):
        return False, m, False
    if m == _PROTECT:  # next to a hit of this frame: updated only if not occupied (checked by the caller)
        return True, _MISS_NEAR, False
    if m == _MISS:  # already missed this frame: only the void count may still rise
        return False, (_VOID if eligible else _MISS), eligible
    if m == _NEAR:
        return True, _MISS_NEAR, False
    return True, (_VOID if eligible else _MISS), eligible


@nb.njit(cache=True, nogil=True)
def _integrate(
    logodds: npt.NDArray[np.float32],
    hits: npt.NDArray[np.uint16],
    misses: npt.NDArray[np.uint16],
    mark: npt.NDArray[np.uint16],
    void: npt.NDArray[np.uint16],
    top: npt.NDArray[np.int16],
    width: int,
    height: int,
    base: int,
    ox: float,
    oy: float,
    oz: float,
    ends: npt.NDArray[np.float64],
    through: npt.NDArray[np.bool_],
    hit_cells: npt.NDArray[np.int64],
    free_cells: npt.NDArray[np.int64],
    points: npt.NDArray[np.float64],
    l_hit: float,
    l_miss: float,
    l_min: float,
    l_max: float,
    margin: float,
    dilation: int,
    protect: int,
    miss_reach: float,
    l_occ: float,
    zmin: float,
    zmax: float,
    z_tol: float,
    early_stop: int,
) -> tuple[int, int, int]:
    n = width * height
    strict = void.shape[0] == n
    three_d = top.shape[0] == n
    n_hit = 0
    n_miss = 0
    steps = 0
    # 1. hits (once per cell), and in 3D the top of what was hit there
    for q in range(hit_cells.shape[0]):
        c = hit_cells[q]
        if c < 0 or c >= n or int(mark[c]) == base + _HIT:
            continue
        v = logodds[c] + l_hit
        logodds[c] = v if v < l_max else l_max
        if hits[c] < _U16_MAX:
            hits[c] += 1
        mark[c] = base + _HIT
        n_hit += 1
    if three_d:
        for q in range(points.shape[0]):
            gi = math.floor(points[q, 0])
            gj = math.floor(points[q, 1])
            if gi < 0 or gj < 0 or gi >= width or gj >= height:
                continue
            c = gj * width + gi
            zc = points[q, 2] * 100.0
            if int(mark[c]) == base + _HIT and zmin * 100.0 <= zc <= zmax * 100.0:
                z16 = np.int16(min(max(zc, -32000.0), 32000.0))
                if top[c] == _NO_TOP or z16 > top[c]:
                    top[c] = z16
        for q in range(hit_cells.shape[0]):
            c = hit_cells[q]
            if 0 <= c < n and top[c] == _NO_TOP:  # a hit with no return in it (e.g. a footprint)
                top[c] = np.int16(min(max(zmax * 100.0, -32000.0), 32000.0))
    # 2. cells near this frame's hits
    reach = max(protect, dilation if strict else 0)
    if reach > 0:
        for q in range(hit_cells.shape[0]):
            c = hit_cells[q]
            if c < 0 or c >= n:
                continue
            ci = c % width
            cj = c // width
            for jj in range(max(cj - reach, 0), min(cj + reach + 1, height)):
                for ii in range(max(ci - reach, 0), min(ci + reach + 1, width)):
                    k = jj * width + ii
                    m = int(mark[k]) - base
                    if m in (_HIT, _PROTECT):
                        continue
                    if abs(ii - ci) <= protect and abs(jj - cj) <= protect:
                        mark[k] = base + _PROTECT
                    elif m < 0 or m >= _STATES:
                        mark[k] = base + _NEAR
    # 3. the method's free cells
    for q in range(free_cells.shape[0]):
        c = free_cells[q]
        if c < 0 or c >= n:
            continue
        m0 = int(mark[c]) - base
        update, state, counted = _miss_state(m0, False)
        if m0 == _PROTECT and logodds[c] >= l_occ:
            update = False
        if state == _MISS:
            state = _MISS_NEAR  # a method's free cell: updated, but never a reason for rays to stop
        mark[c] = base + state
        if update:
            v = logodds[c] + l_miss
            logodds[c] = v if v > l_min else l_min
            if misses[c] < _U16_MAX:
                misses[c] += 1
            n_miss += 1
    # 4. rays, walked from their endpoint back to the sensor
    for q in range(ends.shape[0]):
        ex = ends[q, 0]
        ey = ends[q, 1]
        if not (math.isfinite(ex) and math.isfinite(ey)):
            continue
        thru = through[q]
        # u: 0 at the endpoint, 1 at the sensor; [u0, u1] inside the grid
        u0, u1 = clip_segment(ex, ey, ox, oy, width, height)
        if u0 > u1:
            continue
        # the part of the ray inside the clearing band (3D), as u
        ua = 0.0
        ub = 1.0
        dz = 0.0
        if three_d:
            dz = ends[q, 2] - oz
            if abs(dz) < 1e-12:
                if oz < zmin or oz > zmax:
                    continue
            else:
                a = (zmin - oz) / dz
                b = (zmax - oz) / dz
                ta = max(min(a, b), 0.0)
                tb = min(max(a, b), 1.0)
                if ta > tb:
                    continue
                ua = 1.0 - tb
                ub = 1.0 - ta
        u_start = max(u0, ua)  # skip the part of the ray above / below the band outright
        if u_start > min(u1, ub):
            continue
        dx = ox - ex
        dy = oy - ey
        length = math.sqrt(dx * dx + dy * dy)
        i, j, step_i, step_j, u_max_x, u_max_y, u_dx, u_dy = ray_start(ex, ey, dx, dy, u_start, width, height)
        oi = math.floor(ox)
        oj = math.floor(oy)
        u_enter = u_start
        first = u_start == 0.0  # the walk starts in the endpoint's own cell
        run = 0  # consecutive cells already cleared by earlier rays of this frame
        while True:
            u_exit = min(u_max_x, u_max_y)
            at_origin = i == oi and j == oj
            if u_enter > ub:
                break
            # the endpoint's own cell only for through rays, and only if the ray really enters it
            if (not first or (thru and u_exit > u_start)) and u_exit >= ua:
                steps += 1
                c = j * width + i
                m0 = int(mark[c]) - base
                if m0 in (_MISS, _VOID):
                    run += 1
                    if early_stop > 0 and run >= early_stop:
                        break  # earlier rays of this frame cleared the rest of the way
                else:
                    run = 0
                clear = True
                if three_d and top[c] != _NO_TOP:
                    # a ray passing above what was hit here does not contradict it
                    z_low = oz + dz - (min(u_exit, 1.0) if dz > 0 else u_enter) * dz
                    clear = z_low * 100.0 <= top[c] + z_tol * 100.0
                if clear:
                    eligible = strict and not thru and u_enter * length >= margin
                    update, state, counted = _miss_state(m0, eligible)
                    if m0 == _PROTECT and logodds[c] >= l_occ:
                        update = False
                    mark[c] = base + state
                    if update:
                        dist = (1.0 - u_enter) * length
                        v = logodds[c] + (l_miss if dist <= miss_reach else l_miss * miss_reach / dist)
                        logodds[c] = v if v > l_min else l_min
                        if misses[c] < _U16_MAX:
                            misses[c] += 1
                        n_miss += 1
                    if counted and void[c] < _U16_MAX:
                        void[c] += 1
            first = False
            if at_origin or u_exit >= u1:
                break
            u_enter = u_exit
            i, j, u_max_x, u_max_y, inside = ray_step(
                i, j, step_i, step_j, u_max_x, u_max_y, u_dx, u_dy, width, height
            )
            if not inside:
                break
    return steps, n_hit, n_miss


def integrate_frame(
    logodds: npt.NDArray[np.float32],
    hits: npt.NDArray[np.uint16],
    misses: npt.NDArray[np.uint16],
    mark: npt.NDArray[np.uint16],
    void: npt.NDArray[np.uint16],
    width: int,
    stamp: int,
    origin: tuple[float, float],
    ends: npt.NDArray[np.float64],
    through: npt.NDArray[np.bool_],
    hit_cells: npt.NDArray[np.int64],
    free_cells: npt.NDArray[np.int64],
    log_odds: tuple[float, float, float, float],
    margin: float = 0.0,
    dilation: int = 0,
    protect: int = 0,
    miss_reach: float = math.inf,
    l_occ: float = 0.6190392084062235,
    *,
    top: npt.NDArray[np.int16] | None = None,
    origin_z: float = 0.0,
    points: npt.NDArray[np.float64] | None = None,
    band: tuple[float, float] = (-math.inf, math.inf),
    z_tolerance: float = 0.05,
    early_stop: int = 4,
) -> tuple[int, int, int]:
    """Fuse one frame into the map state (updated in place); see the module docstring.

    Args:
        logodds, hits, misses, mark: flat map state of ``height * width`` cells.
        void: flat uint16 void counts (strict mode), or an empty array (off).
        width: grid width (cells); the height is ``len(logodds) // width``.
        stamp: this frame's stamp in 1..MARK_STAMPS (distinct from the previous frame's).
        origin: sensor position in continuous grid coordinates (cells); may lie outside.
        ends: (N, 2) float64 ray endpoints in grid coordinates (may lie outside: clipped), or
            (N, 3) with the endpoint heights (m) in 3D mode.
        through: (N,) True where the ray also clears its endpoint cell.
        hit_cells: flat indices of this frame's occupied cells (outside ones are ignored).
        free_cells: flat indices of cells this frame's method calls free.
        log_odds: (l_hit, l_miss, l_min, l_max).
        margin: strict mode: a crossed cell is void evidence only if the ray goes on at least
            this many cells beyond it.
        dilation: strict mode: cells within this Chebyshev distance of a hit never get void evidence.
        protect: an occupied cell (log-odds >= ``l_occ``) within this Chebyshev distance of one of
            the frame's hits gets no miss from that frame (grazing rays and pose jitter then
            cannot erode thin walls; free and unknown cells there are cleared as usual).
        miss_reach: a cell crossed ``d`` cells from the sensor, ``d > miss_reach``, gets only
            ``miss_reach / d`` of ``l_miss`` (inf: full misses everywhere).
        l_occ: log-odds from which a cell is occupied, for ``protect`` (default: p = 0.65).
        top: 3D mode: flat int16 height (cm) of the highest return seen in each hit cell
            (−32768 = none yet), updated here; a ray passing more than ``z_tolerance`` above a
            cell's top does not clear it. None = 2D mode.
        origin_z: 3D mode: sensor height, m.
        points: 3D mode: (P, 3) returns (grid x, grid y, height m) for the tops of this frame's hits.
        band: 3D mode: rays clear only where they pass between these heights, m.
        z_tolerance: 3D mode: slack above a cell's top, m.
        early_stop: walk each ray from its endpoint towards the sensor only until it has crossed this
            many consecutive cells earlier rays of this frame already cleared (rays from one origin
            converge: the rest of the way is, up to the odd cell beside it, what those rays
            cleared); 0 = every ray in full.

    Returns:
        (cells traversed by rays, hit updates, miss updates).
    """
    if not 1 <= stamp <= MARK_STAMPS:
        raise ValueError(f"stamp must be in 1..{MARK_STAMPS}, got {stamp}")
    l_hit, l_miss, l_min, l_max = (float(v) for v in log_odds)
    height = logodds.shape[0] // width
    e = np.ascontiguousarray(ends, dtype=np.float64)
    e = e.reshape(-1, e.shape[-1] if e.ndim == 2 else 2)
    t = np.empty(0, dtype=np.int16) if top is None else top
    if top is not None and e.shape[1] != 3:
        raise ValueError("3D mode needs (N, 3) ray endpoints")
    pts = (
        np.empty((0, 3)) if points is None else np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
    )
    steps, n_hit, n_miss = _integrate(
        logodds, hits, misses, mark, void, t, int(width), int(height), _STATES * int(stamp),
        float(origin[0]), float(origin[1]), float(origin_z), e,
        np.ascontiguousarray(through, dtype=np.bool_),
        np.ascontiguousarray(hit_cells, dtype=np.int64),
        np.ascontiguousarray(free_cells, dtype=np.int64), pts,
        l_hit, l_miss, l_min, l_max, float(margin), int(dilation), int(protect), float(miss_reach),
        float(l_occ), float(band[0]), float(band[1]), float(z_tolerance), int(early_stop),
    )  # fmt: skip
    return int(steps), int(n_hit), int(n_miss)


@nb.njit(cache=True, nogil=True)
def _classify(
    logodds: npt.NDArray[np.float32],
    hits: npt.NDArray[np.uint16],
    misses: npt.NDArray[np.uint16],
    void: npt.NDArray[np.uint16],
    l_occ: float,
    l_free: float,
    min_void: int,
    void_ratio: float,
    scale: bool,
    out: npt.NDArray[np.int8],
) -> int:
    strict = void.shape[0] == logodds.shape[0]
    vetoed = 0
    for c in range(logodds.shape[0]):
        if hits[c] == 0 and misses[c] == 0:
            out[c] = -1
            continue
        v = logodds[c]
        if strict and v >= l_occ and void[c] >= min_void and void[c] >= void_ratio * hits[c]:
            out[c] = 0
            vetoed += 1
            continue
        if scale:
            out[c] = np.int8(round(100.0 / (1.0 + math.exp(-v))))
        elif v >= l_occ:
            out[c] = 100
        elif v <= l_free:
            out[c] = 0
        else:
            out[c] = -1
    return vetoed


def classify(
    logodds: npt.NDArray[np.float32],
    hits: npt.NDArray[np.uint16],
    misses: npt.NDArray[np.uint16],
    void: npt.NDArray[np.uint16],
    l_occ: float,
    l_free: float,
    min_void: int = 1,
    void_ratio: float = 0.0,
    *,
    scale: bool = False,
) -> tuple[npt.NDArray[np.int8], int]:
    """Flat int8 grid values of the map state and the number of strict-mode vetoes.

    Never-observed cells are −1. Trinary (``scale=False``): log-odds ≥ ``l_occ`` → 100,
    ≤ ``l_free`` → 0, in between → −1. Scale: ``round(100 p)``. In strict mode (``void``
    non-empty) a cell that would be occupied but has at least ``min_void`` void frames, and at
    least ``void_ratio`` times as many void frames as hits, is
    free (0) instead.
    """
    out = np.empty(logodds.shape[0], dtype=np.int8)
    vetoed = _classify(
        logodds, hits, misses, void, float(l_occ), float(l_free), int(min_void), float(void_ratio), scale, out
    )
    return out, int(vetoed)


@nb.njit(cache=True, nogil=True)
def _observed_bounds(
    hits: npt.NDArray[np.uint16], misses: npt.NDArray[np.uint16], width: int
) -> tuple[int, int, int, int]:
    height = hits.shape[0] // width
    i0, j0, i1, j1 = width, height, -1, -1
    for j in range(height):
        row = j * width
        first = -1
        last = -1
        for i in range(width):
            if hits[row + i] != 0 or misses[row + i] != 0:
                if first < 0:
                    first = i
                last = i
        if first >= 0:
            i0 = min(i0, first)
            i1 = max(i1, last)
            j0 = min(j0, j)
            j1 = j
    return i0, j0, i1, j1


def observed_bounds(
    hits: npt.NDArray[np.uint16], misses: npt.NDArray[np.uint16], width: int
) -> tuple[int, int, int, int] | None:
    """(i0, j0, i1, j1) inclusive cell bounds of every observed cell, or None when none is."""
    i0, j0, i1, j1 = _observed_bounds(hits, misses, int(width))
    return None if i1 < 0 else (int(i0), int(j0), int(i1), int(j1))


@nb.njit(cache=True, nogil=True)
def _ray_consistency(
    data: npt.NDArray[np.int8],
    width: int,
    ox: float,
    oy: float,
    ends: npt.NDArray[np.float64],
    out: npt.NDArray[np.int64],
) -> None:
    height = data.shape[0] // width
    for q in range(ends.shape[0]):
        ex = ends[q, 0]
        ey = ends[q, 1]
        ei = math.floor(ex)
        ej = math.floor(ey)
        if ei < 0 or ej < 0 or ei >= width or ej >= height:
            continue
        out[0] += 1
        near = False
        for jj in range(max(ej - 1, 0), min(ej + 2, height)):
            for ii in range(max(ei - 1, 0), min(ei + 2, width)):
                if data[jj * width + ii] == 100:
                    near = True
        if near:
            out[1] += 1
        t0, t1 = clip_segment(ox, oy, ex, ey, width, height)
        if t0 > t1:
            continue
        i, j, step_i, step_j, t_max_x, t_max_y, t_dx, t_dy = ray_start(
            ox, oy, ex - ox, ey - oy, t0, width, height
        )
        while not (i == ei and j == ej):
            v = data[j * width + i]
            out[2] += 1
            if v >= 0:
                out[3] += 1
            if v == 100:
                out[4] += 1
            if min(t_max_x, t_max_y) >= t1:
                break
            i, j, t_max_x, t_max_y, inside = ray_step(
                i, j, step_i, step_j, t_max_x, t_max_y, t_dx, t_dy, width, height
            )
            if not inside:
                break


def ray_consistency(
    data: npt.NDArray[np.int8], width: int, origin: tuple[float, float], ends: npt.NDArray[np.float64]
) -> tuple[int, int, int, int, int]:
    """How well rays agree with a finished map (flat int8 ``data``: −1 / 0 / 100).

    For each ray from ``origin`` to an endpoint inside the grid (grid coordinates): is an
    occupied cell within one cell (3 × 3) of the endpoint cell, and which cells does the ray
    cross before its endpoint cell.

    Returns:
        (endpoints inside the grid, of them near an occupied cell, cells crossed before the
        endpoints, of them known (free or occupied), of them occupied).
    """
    out = np.zeros(5, dtype=np.int64)
    _ray_consistency(
        np.ascontiguousarray(data, dtype=np.int8).reshape(-1), int(width), float(origin[0]),
        float(origin[1]), np.ascontiguousarray(ends, dtype=np.float64).reshape(-1, 2), out,
    )  # fmt: skip
    a, b, c, d, e = (int(v) for v in out)
    return a, b, c, d, e


@nb.njit(cache=True, nogil=True)
def _height_band_labels(
    xyz: npt.NDArray[np.float32],
    keep: npt.NDArray[np.bool_],
    ground_z: float,
    lo: float,
    hi: float,
    hole_depth: float,
) -> npt.NDArray[np.uint8]:
    n = xyz.shape[0]
    out = np.empty(n, dtype=np.uint8)
    for k in range(n):
        if not keep[k]:
            out[k] = 3
            continue
        h = xyz[k, 2] - ground_z
        if h > hi:
            out[k] = 3
        elif h >= lo or h < -hole_depth:
            out[k] = 2
        else:
            out[k] = 1
    return out


def height_band_labels(
    xyz: npt.NDArray[np.float32],
    keep: npt.NDArray[np.bool_],
    ground_z: float,
    min_height: float,
    max_height: float,
    hole_depth: float = math.inf,
) -> npt.NDArray[np.uint8]:
    """Per-point height-band labels without any grid (1 ground, 2 obstacle, 3 ignored): the rule of
    the height method's ``kernels.height.classify_height``, for the fusion's per-point evidence."""
    return _height_band_labels(
        np.ascontiguousarray(xyz, dtype=np.float32), np.ascontiguousarray(keep, dtype=np.bool_),
        float(ground_z), float(min_height), float(max_height), float(hole_depth),
    )  # fmt: skip
