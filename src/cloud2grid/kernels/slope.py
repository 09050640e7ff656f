"""Slope votes (the ``slope`` method's loops): levelling, point labels, per-cell vote sums."""

from __future__ import annotations

import math
from typing import NamedTuple

import numba as nb
import numpy as np
import numpy.typing as npt

from cloud2grid.kernels import KernelLimitError
from cloud2grid.kernels.binning import cell_of

__all__ = ["Votes", "select_levelled", "vote_slopes"]


# PointLabel values as plain ints for the compiled loops
_INVALID, _GROUND, _OBSTACLE, _IGNORED, _NO_NORMAL = 0, 1, 2, 3, 4


Rot9 = tuple[float, float, float, float, float, float, float, float, float]
Perm = tuple[int, int, int]
Signs = tuple[float, float, float]


def _level(rot: npt.NDArray[np.float64] | None) -> tuple[int, Perm, Signs, Rot9]:
    """How the kernels level points, as scalars (kept in registers, where array elements would be
    reloaded for every point): mode 0 = as is (g = +z); 1 = signed axis permutation (axis-aligned
    g, e.g. an optical frame: ``p'[i] = sign[i] · p[perm[i]]``, exact); 2 = ``rot @ p``."""
    if rot is None:
        return 0, (0, 1, 2), (1.0, 1.0, 1.0), (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
    perm = np.argmax(np.abs(rot), axis=1)
    signs = np.sign(rot[np.arange(3), perm])
    mode = 1 if np.array_equal(np.abs(rot), np.eye(3)[perm]) else 2
    p0, p1, p2 = (int(v) for v in perm)
    s0, s1, s2 = (float(v) for v in signs)
    r = tuple(float(v) for v in rot.ravel())
    return mode, (p0, p1, p2), (s0, s1, s2), r  # type: ignore[return-value]


@nb.njit(cache=True, inline="always")
def _point(
    xyz: npt.NDArray[np.float32], k: int, mode: int, perm: Perm, signs: Signs, r: Rot9
) -> tuple[np.float32, np.float32, np.float32]:
    """Point k in the levelled frame, float32 like the cloud (see ``_level``)."""
    if mode == 0:
        return xyz[k, 0], xyz[k, 1], xyz[k, 2]
    if mode == 1:
        return (
            np.float32(signs[0]) * xyz[k, perm[0]],
            np.float32(signs[1]) * xyz[k, perm[1]],
            np.float32(signs[2]) * xyz[k, perm[2]],
        )
    x = xyz[k, 0]
    y = xyz[k, 1]
    z = xyz[k, 2]
    return (
        np.float32(r[0] * x + r[1] * y + r[2] * z),
        np.float32(r[3] * x + r[4] * y + r[5] * z),
        np.float32(r[6] * x + r[7] * y + r[8] * z),
    )


@nb.njit(cache=True, nogil=True)
def _select(
    xyz: npt.NDArray[np.float32],
    mode: int,
    perm: Perm,
    signs: Signs,
    rot: Rot9,
    keep: npt.NDArray[np.bool_],
    use_keep: bool,
    zmax: float,
) -> tuple[npt.NDArray[np.bool_], npt.NDArray[np.float32], int]:
    """One pass: (N,) finite points (within ``keep`` if used) whose levelled z ≤ zmax, and the
    levelled x, y bounds of those as a (2, 3) array [min, max] (z = 0): fits the grid the
    points would."""
    n = xyz.shape[0]
    use = np.empty(n, dtype=np.bool_)
    inf = np.float32(np.inf)
    x0 = y0 = inf
    x1 = y1 = -inf
    count = 0
    for k in range(n):  # branch-free: NaN holes in camera frames would defeat the predictor
        x, y, z = _point(xyz, k, mode, perm, signs, rot)
        ok = bool(math.isfinite(x) & math.isfinite(y) & math.isfinite(z) & (z <= zmax))
        if use_keep:
            ok = ok and bool(keep[k])
        use[k] = ok
        count += 1 if ok else 0
        x0 = min(x0, x if ok else inf)
        y0 = min(y0, y if ok else inf)
        x1 = max(x1, x if ok else -inf)
        y1 = max(y1, y if ok else -inf)
    box = np.array([[x0, y0, 0.0], [x1, y1, 0.0]], dtype=np.float32)
    return use, box, count


@nb.njit(cache=True, nogil=True)
def _vote_labels(
    xyz: npt.NDArray[np.float32],
    mode: int,
    perm: Perm,
    signs: Signs,
    rot: Rot9,
    use: npt.NDArray[np.bool_],
    geom: npt.NDArray[np.float64],
    width: int,
    height: int,
    rep_index: npt.NDArray[np.int32],
    rows: int,
    cols: int,
    block: int,
    rep_slope: npt.NDArray[np.float32],
    deviation: float,
    tolerance: float,
    above: npt.NDArray[np.float32],
    max_step: float,
    fallback: npt.NDArray[np.float32],
) -> tuple[npt.NDArray[np.uint8], npt.NDArray[np.float32], npt.NDArray[np.int32]]:
    """Per point: its label, its slope (NaN when it casts no slope vote) and the cell it votes
    in, or −(1 + label) when it votes nowhere (no per-cell work here: ``_vote_cells`` does that)."""
    n = xyz.shape[0]
    n_cells = width * height
    labels = np.empty(n, dtype=np.uint8)
    slope = np.empty(n, dtype=np.float32)
    cells = np.empty(n, dtype=np.int32)
    step = tolerance > 0.0
    use_above = above.shape[0] == n
    use_fallback = fallback.shape[0] == n
    low = np.empty(n_cells if step else 0, dtype=np.float32)
    if step:  # local ground: the lowest eligible point of each cell
        for c in range(n_cells):
            low[c] = np.inf
        for k in range(n):
            if use[k]:
                x, y, z = _point(xyz, k, mode, perm, signs, rot)
                c = cell_of(x, y, geom, width, height)
                if c >= 0 and z < low[c]:
                    low[c] = z
    nan = np.float32(np.nan)
    by_block = block > 0  # organized: representative = pixel block (row-major), else rep_index
    wb = (cols + block - 1) // block if by_block else 0
    for v in range(rows):
        row = (v // block) * wb if by_block else 0
        for u in range(cols):
            k = v * cols + u
            rep = row + u // block if by_block else rep_index[k]
            s = nan
            c = -1
            if not use[k]:
                finite = math.isfinite(xyz[k, 0]) and math.isfinite(xyz[k, 1]) and math.isfinite(xyz[k, 2])
                label = _IGNORED if finite else _INVALID
            else:
                x, y, z = _point(xyz, k, mode, perm, signs, rot)
                c = cell_of(x, y, geom, width, height)
                if rep >= 0:
                    s = rep_slope[rep]
                if use_fallback and math.isnan(s):
                    s = fallback[k]
                if c < 0:
                    label = _IGNORED
                    s = nan
                elif use_above and above[k] >= max_step:  # standing on the ground: a step
                    label = _OBSTACLE
                elif math.isnan(s):
                    label = _NO_NORMAL
                    c = -1
                elif s > deviation and not (step and z - low[c] < tolerance):
                    label = _OBSTACLE
                else:
                    label = _GROUND
            labels[k] = label
            slope[k] = s
            cells[k] = c if c >= 0 else -1 - label
    return labels, slope, cells


@nb.njit(cache=True, nogil=True, error_model="numpy")
def _vote_labels_image(
    flat: npt.NDArray[np.float32],
    use: npt.NDArray[np.bool_],
    geom: npt.NDArray[np.float64],
    width: int,
    height: int,
    rows: int,
    cols: int,
    block: int,
    rep_slope: npt.NDArray[np.float32],
    deviation: float,
) -> tuple[npt.NDArray[np.uint8], npt.NDArray[np.float32], npt.NDArray[np.int32]]:
    """``_vote_labels`` for the common case — a z-up organized cloud, no step test, no fallback
    slope — branch-free over each image row so that it vectorizes."""
    n = flat.shape[0] // 3
    labels = np.empty(n, dtype=np.uint8)
    slope = np.empty(n, dtype=np.float32)
    cells = np.empty(n, dtype=np.int32)
    gx0, gy0, gc, gs, ginv, gi0, gj0 = geom[0], geom[1], geom[2], geom[3], geom[4], geom[5], geom[6]
    wmax = float(width - 1)
    hmax = float(height - 1)
    w32 = np.int32(width)
    dev = np.float32(deviation)
    nan = np.float32(np.nan)
    wb = (cols + block - 1) // block
    srow = np.empty(cols, dtype=np.float32)  # the slope of every pixel of a block row, contiguous
    for v in range(rows):
        if v % block == 0:  # a gather in the pixel loop would keep it from vectorizing
            row = (v // block) * wb
            for u in range(cols):
                srow[u] = rep_slope[row + u // block]
        for u in range(cols):
            k = v * cols + u
            x = flat[3 * k]
            y = flat[3 * k + 1]
            z = flat[3 * k + 2]
            finite = math.isfinite(x) & math.isfinite(y) & math.isfinite(z)
            ok = use[k]
            ddx = x - gx0
            ddy = y - gy0
            fx = (gc * ddx + gs * ddy) * ginv - gi0
            fy = (-gs * ddx + gc * ddy) * ginv - gj0
            inside = ok & (fx >= 0.0) & (fy >= 0.0) & (fx < width) & (fy < height)
            sv = srow[u]
            has = ~np.isnan(sv)
            voting = inside & has
            obstacle = voting & (sv > dev)
            # INVALID 0, GROUND 1, OBSTACLE 2, IGNORED 3, NO_NORMAL 4
            label = np.uint8(finite) * (
                np.uint8(3)
                + np.uint8(inside) * (np.uint8(1) - np.uint8(3) * np.uint8(voting) + np.uint8(obstacle))
            )
            labels[k] = label
            slope[k] = sv if inside else nan
            c = np.int32(min(max(fy, 0.0), hmax)) * w32 + np.int32(min(max(fx, 0.0), wmax))
            cells[k] = c if voting else np.int32(-1) - np.int32(label)
    return labels, slope, cells


@nb.njit(cache=True, nogil=True)
def _vote_cells(
    labels: npt.NDArray[np.uint8], slope: npt.NDArray[np.float32], cells: npt.NDArray[np.int32], n_cells: int
) -> tuple[
    npt.NDArray[np.int32],
    npt.NDArray[np.int32],
    npt.NDArray[np.int32],
    npt.NDArray[np.float64],
    npt.NDArray[np.int64],
]:
    """Vote sums, obstacle votes, votes and slope sums per cell; points per label."""
    votes = np.zeros(n_cells, dtype=np.int32)
    n_obst = np.zeros(n_cells, dtype=np.int32)
    n_pts = np.zeros(n_cells, dtype=np.int32)
    slope_sum = np.zeros(n_cells, dtype=np.float64)
    per_label = np.zeros(5, dtype=np.int64)
    for k in range(cells.shape[0]):
        c = cells[k]
        if c < 0:
            per_label[-1 - c] += 1
            continue
        obstacle = labels[k] == _OBSTACLE
        votes[c] += 1 if obstacle else -1
        n_obst[c] += obstacle
        n_pts[c] += 1
        s = slope[k]
        if not math.isnan(s):  # a step obstacle may have no slope
            slope_sum[c] += s
    total = 0
    obst = 0
    for c in range(n_cells):
        total += n_pts[c]
        obst += n_obst[c]
    per_label[_GROUND] += total - obst
    per_label[_OBSTACLE] += obst
    return votes, n_obst, n_pts, slope_sum, per_label


class Votes(NamedTuple):
    """What ``vote_slopes`` found: per point and per cell (flat, row-major)."""

    labels: npt.NDArray[np.uint8]  #: (N,) PointLabel
    slope_deg: npt.NDArray[np.float32]  #: (N,) slope of each voting point, NaN for the others
    votes: npt.NDArray[np.int32]  #: (cells,) +1 per obstacle point, −1 per traversable point
    obstacle_points: npt.NDArray[np.int32]  #: (cells,) obstacle votes
    points: npt.NDArray[np.int32]  #: (cells,) votes cast
    slope_sum: npt.NDArray[np.float64]  #: (cells,) sum of the voters' slopes, degrees
    per_label: npt.NDArray[np.int64]  #: (5,) points per PointLabel


def vote_slopes(
    xyz: npt.NDArray[np.float32],
    use: npt.NDArray[np.bool_],
    geom: npt.NDArray[np.float64],
    width: int,
    height: int,
    rep_index: npt.NDArray[np.int32] | npt.NDArray[np.int64] | None,
    layout: tuple[int, int, int] | None,
    rep_slope: npt.NDArray[np.float32],
    deviation: float,
    tolerance: float = 0.0,
    rot: npt.NDArray[np.float64] | None = None,
    above: npt.NDArray[np.float32] | None = None,
    max_step: float = math.inf,
    fallback: npt.NDArray[np.float32] | None = None,
) -> Votes:
    """Label every point and sum the votes per cell of the grid ``geom, width, height``.

    Args:
        xyz: (N, 3) points, m; ``rot @ p`` is their levelled position (z along the ground
            normal; ``rot`` None = already levelled).
        use: (N,) True for the points that may vote (finite, in range, in the band).
        geom, width, height: the grid (``kernels.binning``); points outside it are ignored.
        rep_index: (N,) representative (normal) of each point, −1 none — unorganized input.
        layout: (rows, cols, block) — organized input, one representative per pixel block.
        rep_slope: (M,) float32 slope per representative, degrees, NaN where no normal.
        deviation: slope cutoff, degrees (strictly steeper = obstacle).
        tolerance: step height, m: points lower than this above their cell's lowest
            eligible point are traversable whatever their slope (0 = off).
        rot: (3, 3) levelling rotation.
        above: (N,) height of each point above the ground (NaN = unknown): a point at least
            ``max_step`` above it votes obstacle whatever its slope (the step test).
        fallback: (N,) slope, degrees, for points whose representative has no normal (e.g.
            the terrain's own slope under them); NaN = none.
    """
    if layout is not None:
        rows, cols, block = layout
        index = np.empty(0, dtype=np.int32)
    elif rep_index is not None:
        rows, cols, block = 1, len(xyz), 0
        index = np.ascontiguousarray(rep_index, dtype=np.int32)  # one compiled signature
    else:
        raise KernelLimitError("vote_slopes needs rep_index (unorganized) or layout (organized)")
    plain = layout is not None and rot is None and tolerance <= 0.0 and above is None and fallback is None
    if plain:  # the common case: branch-free
        labels, slope, cells = _vote_labels_image(
            np.ascontiguousarray(xyz, dtype=np.float32).reshape(-1), np.ascontiguousarray(use, dtype=np.bool_),
            geom, int(width), int(height), int(rows), int(cols), int(block),
            np.ascontiguousarray(rep_slope, dtype=np.float32), float(deviation),
        )  # fmt: skip
        votes, n_obst, n_pts, slope_sum, per_label = _vote_cells(
            labels, slope, cells, int(width) * int(height)
        )
        return Votes(labels, slope, votes, n_obst, n_pts, slope_sum, per_label)
    labels, slope, cells = _vote_labels(
        np.ascontiguousarray(xyz, dtype=np.float32),
        *_level(rot),
        use,
        geom,
        width,
        height,
        index,
        rows,
        cols,
        block,
        np.ascontiguousarray(rep_slope, dtype=np.float32),
        float(deviation),
        float(tolerance),
        np.empty(0, np.float32) if above is None else np.ascontiguousarray(above, dtype=np.float32),
        float(max_step),
        np.empty(0, np.float32) if fallback is None else np.ascontiguousarray(fallback, dtype=np.float32),
    )
    votes, n_obst, n_pts, slope_sum, per_label = _vote_cells(labels, slope, cells, int(width) * int(height))
    return Votes(labels, slope, votes, n_obst, n_pts, slope_sum, per_label)


_EXP = np.int32(0x7F800000)  # float32 exponent bits: all set = inf or NaN
_LOW31 = np.int32(0x7FFFFFFF)


@nb.njit(cache=True, nogil=True)
def _select_plain(
    flat: npt.NDArray[np.float32],
    bits: npt.NDArray[np.int32],
    keep: npt.NDArray[np.bool_],
    use_keep: bool,
    zmax: float,
) -> tuple[npt.NDArray[np.bool_], npt.NDArray[np.int32], int]:
    """``_select`` for a cloud already levelled (g = +z), branch-free: the bounds are reduced on
    the float bit patterns as ordered integers (``kernels.points``), which vectorizes."""
    n = flat.shape[0] // 3
    use = np.empty(n, dtype=np.bool_)
    lo0 = lo1 = _LOW31
    hi0 = hi1 = -_LOW31
    count = 0
    for k in range(n):
        bx = bits[3 * k]
        by = bits[3 * k + 1]
        bz = bits[3 * k + 2]
        ok = (
            ((bx & _EXP) != _EXP)
            & ((by & _EXP) != _EXP)
            & ((bz & _EXP) != _EXP)
            & (np.float64(flat[3 * k + 2]) <= zmax)
        )
        if use_keep:
            ok = ok & keep[k]
        use[k] = ok
        count += np.int64(ok)
        sx = bx ^ ((bx >> 31) & _LOW31)
        sy = by ^ ((by >> 31) & _LOW31)
        lo0 = min(lo0, sx if ok else _LOW31)
        lo1 = min(lo1, sy if ok else _LOW31)
        hi0 = max(hi0, sx if ok else -_LOW31)
        hi1 = max(hi1, sy if ok else -_LOW31)
    box = np.empty(4, dtype=np.int32)
    box[0], box[1], box[2], box[3] = lo0, lo1, hi0, hi1
    return use, box, count


def select_levelled(
    xyz: npt.NDArray[np.float32],
    rot: npt.NDArray[np.float64] | None,
    keep: npt.NDArray[np.bool_] | None,
    zmax: float,
) -> tuple[npt.NDArray[np.bool_], npt.NDArray[np.float32], int]:
    """(N,) finite points (within ``keep``) whose levelled z ≤ zmax, their levelled x, y bounds
    as (2, 3) [min, max] (z = 0), and their count — one pass."""
    use_keep = keep is not None
    k = keep if keep is not None else np.empty(0, dtype=np.bool_)
    if rot is None:  # already levelled: the branch-free pass
        flat = np.ascontiguousarray(xyz, dtype=np.float32).reshape(-1)
        use, ordered, count = _select_plain(flat, flat.view(np.int32), k, use_keep, float(zmax))
        box = np.zeros((2, 3), dtype=np.float32)
        if count:
            xy = (ordered ^ ((ordered >> 31) & _LOW31)).view(np.float32)
            box[0, :2] = xy[:2]
            box[1, :2] = xy[2:]
        else:
            box[0, :2] = np.inf
            box[1, :2] = -np.inf
        return use, box, int(count)
    return _select(np.ascontiguousarray(xyz, dtype=np.float32), *_level(rot), k, use_keep, float(zmax))
