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
def _vote(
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
) -> tuple[
    npt.NDArray[np.uint8],
    npt.NDArray[np.float32],
    npt.NDArray[np.int32],
    npt.NDArray[np.int32],
    npt.NDArray[np.int32],
    npt.NDArray[np.float64],
    npt.NDArray[np.int64],
]:
    n = xyz.shape[0]
    n_cells = width * height
    n_invalid = n_ground = n_obstacle = n_ignored = 0
    labels = np.empty(n, dtype=np.uint8)
    slope = np.empty(n, dtype=np.float32)
    votes = np.zeros(n_cells, dtype=np.int32)
    n_obst = np.zeros(n_cells, dtype=np.int32)
    n_pts = np.zeros(n_cells, dtype=np.int32)
    slope_sum = np.zeros(n_cells, dtype=np.float64)
    step = tolerance > 0.0
    use_above = above.shape[0] == n
    use_fallback = fallback.shape[0] == n
    low = np.full(n_cells if step else 0, np.inf, dtype=np.float32)
    if step:  # local ground: the lowest eligible point of each cell
        for k in range(n):
            if use[k]:
                x, y, z = _point(xyz, k, mode, perm, signs, rot)
                c = cell_of(x, y, geom, width, height)
                if c >= 0 and z < low[c]:
                    low[c] = z
    by_block = block > 0  # organized: representative = pixel block (row-major), else rep_index
    wb = (cols + block - 1) // block if by_block else 0
    for v in range(rows):
        row = (v // block) * wb if by_block else 0
        bu = 0
        left = block
        for u in range(cols):
            k = v * cols + u
            if by_block:
                rep = row + bu
                left -= 1
                if left == 0:
                    left = block
                    bu += 1
            else:
                rep = rep_index[k]
            s = np.float32(np.nan)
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
                    s = np.float32(np.nan)
                elif use_above and above[k] >= max_step:  # standing on the ground: a step
                    label = _OBSTACLE
                    votes[c] += 1
                    n_obst[c] += 1
                    n_pts[c] += 1
                    if not math.isnan(s):
                        slope_sum[c] += s
                elif math.isnan(s):
                    label = _NO_NORMAL
                else:
                    n_pts[c] += 1
                    slope_sum[c] += s
                    if s > deviation and not (step and z - low[c] < tolerance):
                        label = _OBSTACLE
                        votes[c] += 1
                        n_obst[c] += 1
                    else:
                        label = _GROUND
                        votes[c] -= 1
            labels[k] = label
            slope[k] = s
            n_invalid += label == _INVALID
            n_ground += label == _GROUND
            n_obstacle += label == _OBSTACLE
            n_ignored += label == _IGNORED
    per_label = np.array(
        [n_invalid, n_ground, n_obstacle, n_ignored, n - n_invalid - n_ground - n_obstacle - n_ignored]
    )
    return labels, slope, votes, n_obst, n_pts, slope_sum, per_label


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
    return Votes(
        *_vote(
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
    )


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
    return _select(np.ascontiguousarray(xyz, dtype=np.float32), *_level(rot), k, use_keep, float(zmax))
