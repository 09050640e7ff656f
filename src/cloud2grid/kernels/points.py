"""Single-pass scans over point arrays.

Points are read raveled (constant stride 3) and the loops are branch-free so that they
vectorize and run at memory speed. Bounds are reduced on the float32 bit patterns mapped to
integers of the same order (``_ordered``): integer min/max vectorize, float min/max (with
their NaN rules) do not.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np
import numpy.typing as npt

__all__ = ["finite_bounds", "finite_rows", "outside_box", "range_bounds", "range_rows"]

_EXP = np.int32(0x7F800000)  # float32 exponent bits: all set = inf or NaN
_LOW31 = np.int32(0x7FFFFFFF)


@nb.njit(cache=True, nogil=True)
def _finite_rows(bits: npt.NDArray[np.int32]) -> npt.NDArray[np.bool_]:
    n = bits.shape[0] // 3
    out = np.empty(n, dtype=np.bool_)
    for k in range(n):
        out[k] = (
            ((bits[3 * k] & _EXP) != _EXP)
            & ((bits[3 * k + 1] & _EXP) != _EXP)
            & ((bits[3 * k + 2] & _EXP) != _EXP)
        )
    return out


def finite_rows(xyz: npt.NDArray[np.float32]) -> npt.NDArray[np.bool_]:
    """(N,) True where all three coordinates of a row are finite."""
    return _finite_rows(np.ascontiguousarray(xyz, dtype=np.float32).reshape(-1).view(np.int32))


@nb.njit(cache=True, nogil=True)
def _bounds(
    flat: npt.NDArray[np.float32],
    bits: npt.NDArray[np.int32],
    mask: npt.NDArray[np.bool_],
    use_mask: bool,
    limits: npt.NDArray[np.float64],
) -> tuple[npt.NDArray[np.int32], int]:
    """x, y bounds of the finite rows (with ``mask`` True if used; within the range limits
    ``limits`` = [ox, oy, oz, range_min², range_max²] of the float32 distance), as the ordered
    integers [xmin, ymin, xmax, ymax] (``bits``: ``flat`` viewed as int32; see ``_float_bounds``)."""
    ox = np.float32(limits[0])
    oy = np.float32(limits[1])
    oz = np.float32(limits[2])
    rmin2 = np.float32(limits[3])
    rmax2 = np.float32(limits[4])
    ranged = rmin2 > 0 or rmax2 < np.inf
    lo0 = lo1 = _LOW31
    hi0 = hi1 = -_LOW31
    count = 0
    for k in range(flat.shape[0] // 3):
        bx = bits[3 * k]
        by = bits[3 * k + 1]
        bz = bits[3 * k + 2]
        ok = ((bx & _EXP) != _EXP) & ((by & _EXP) != _EXP) & ((bz & _EXP) != _EXP)
        if ranged:
            dx = flat[3 * k] - ox
            dy = flat[3 * k + 1] - oy
            dz = flat[3 * k + 2] - oz
            r2 = dx * dx + dy * dy + dz * dz
            ok = ok & (r2 >= rmin2) & (r2 <= rmax2)
        if use_mask:
            ok = ok & mask[k]
        count += np.int64(ok)
        # the float order as integers: negative floats count down from the sign bit
        sx = bx ^ ((bx >> 31) & _LOW31)
        sy = by ^ ((by >> 31) & _LOW31)
        lo0 = min(lo0, sx if ok else _LOW31)
        lo1 = min(lo1, sy if ok else _LOW31)
        hi0 = max(hi0, sx if ok else -_LOW31)
        hi1 = max(hi1, sy if ok else -_LOW31)
    s = np.empty(4, dtype=np.int32)
    s[0], s[1], s[2], s[3] = lo0, lo1, hi0, hi1
    return s, count


def _float_bounds(
    ordered: npt.NDArray[np.int32], count: int
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64], int]:
    """(min (2,), max (2,), count) back from ``_bounds``' ordered integers; inf / −inf when empty."""
    if count == 0:
        return np.full(2, np.inf), np.full(2, -np.inf), 0
    s = ordered ^ ((ordered >> 31) & _LOW31)
    f = s.view(np.float32).astype(np.float64)
    return f[:2].copy(), f[2:].copy(), int(count)


_NO_RANGE = np.array([0.0, 0.0, 0.0, -1.0, np.inf])


def finite_bounds(
    xyz: npt.NDArray[np.float32], mask: npt.NDArray[np.bool_] | None = None
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64], int]:
    """(min (2,), max (2,) of x and y, count) over the rows whose coordinates are all finite
    (and, if given, whose ``mask`` entry is True); inf / −inf bounds when there are none."""
    use = mask is not None
    m = np.ascontiguousarray(mask, dtype=np.bool_) if mask is not None else np.empty(0, np.bool_)
    flat = np.ascontiguousarray(xyz, dtype=np.float32).reshape(-1)
    return _float_bounds(*_bounds(flat, flat.view(np.int32), m, use, _NO_RANGE))


@nb.njit(cache=True, nogil=True)
def _range_rows(
    flat: npt.NDArray[np.float32], bits: npt.NDArray[np.int32], limits: npt.NDArray[np.float64]
) -> npt.NDArray[np.bool_]:
    ox = np.float32(limits[0])
    oy = np.float32(limits[1])
    oz = np.float32(limits[2])
    rmin2 = np.float32(limits[3])
    rmax2 = np.float32(limits[4])
    n = flat.shape[0] // 3
    out = np.empty(n, dtype=np.bool_)
    for k in range(n):
        dx = flat[3 * k] - ox
        dy = flat[3 * k + 1] - oy
        dz = flat[3 * k + 2] - oz
        r2 = dx * dx + dy * dy + dz * dz
        out[k] = (
            ((bits[3 * k] & _EXP) != _EXP)
            & ((bits[3 * k + 1] & _EXP) != _EXP)
            & ((bits[3 * k + 2] & _EXP) != _EXP)
            & (r2 >= rmin2)
            & (r2 <= rmax2)
        )
    return out


def range_rows(
    xyz: npt.NDArray[np.float32], origin: npt.NDArray[np.float64] | None, range_min: float, range_max: float
) -> npt.NDArray[np.bool_]:
    """(N,) True for the finite rows whose float32 distance from ``origin`` (frame origin if None)
    lies in [range_min, range_max] (m; 0 and inf = no limit): the rows ``range_bounds`` bounds,
    in one branch-free pass."""
    flat = np.ascontiguousarray(xyz, dtype=np.float32).reshape(-1)
    return _range_rows(flat, flat.view(np.int32), range_limits(origin, range_min, range_max))


def range_limits(
    origin: npt.NDArray[np.float64] | None, range_min: float, range_max: float
) -> npt.NDArray[np.float64]:
    """[ox, oy, oz, range_min², range_max²] (squares of the float32 limits) for the kernels that
    keep points whose float32 distance from ``origin`` (frame origin if None) lies in
    [range_min, range_max]; range_min 0 and range_max inf are no limit."""
    o = np.zeros(3) if origin is None else np.asarray(origin, dtype=np.float64)
    return np.array(
        [
            o[0], o[1], o[2],
            float(np.float32(range_min) ** 2) if range_min > 0 else -1.0,
            float(np.float32(range_max) ** 2) if math.isfinite(range_max) else math.inf,
        ]
    )  # fmt: skip


def range_bounds(
    xyz: npt.NDArray[np.float32], origin: npt.NDArray[np.float64] | None, range_min: float, range_max: float
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64], int]:
    """``finite_bounds`` of the finite rows whose distance from ``origin`` (frame origin if None)
    lies in [range_min, range_max] (computed in float32, as the points; 0 and inf = no limit)."""
    flat = np.ascontiguousarray(xyz, dtype=np.float32).reshape(-1)
    limits = range_limits(origin, range_min, range_max)
    return _float_bounds(*_bounds(flat, flat.view(np.int32), np.empty(0, np.bool_), False, limits))


@nb.njit(cache=True, nogil=True)
def _outside_box(
    flat: npt.NDArray[np.float32],
    mask: npt.NDArray[np.bool_],
    use_mask: bool,
    box: npt.NDArray[np.float64],
    origin: npt.NDArray[np.float64],
) -> tuple[int, float, int, float]:
    n = flat.shape[0] // 3
    count = 0
    far = 0.0
    far_k = -1
    bulk = 0.0
    for k in range(n):
        if use_mask and not mask[k]:
            continue
        x = float(flat[3 * k])
        y = float(flat[3 * k + 1])
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(flat[3 * k + 2])):
            continue
        dx = max(box[0] - x, 0.0, x - box[2])
        dy = max(box[1] - y, 0.0, y - box[3])
        if dx > 0.0 or dy > 0.0:
            count += 1
            d = math.sqrt(dx * dx + dy * dy)
            if d > far:
                far = d
                far_k = k
        else:
            ox = x - origin[0]
            oy = y - origin[1]
            bulk = max(bulk, ox * ox + oy * oy)
    return count, far, far_k, math.sqrt(bulk)


def outside_box(
    xyz: npt.NDArray[np.float32],
    mask: npt.NDArray[np.bool_] | None,
    box: tuple[float, float, float, float],
    origin: tuple[float, float],
) -> tuple[int, float, int, float]:
    """Points outside the x, y ``box`` [xmin, ymin, xmax, ymax] (finite, selected by ``mask``):
    (how many, the farthest one's distance from the box, its index or -1, and the largest x, y
    distance from ``origin`` of the points inside), in one pass without copies."""
    flat = np.ascontiguousarray(xyz, dtype=np.float32).reshape(-1)
    m = np.empty(0, np.bool_) if mask is None else np.ascontiguousarray(mask, dtype=np.bool_)
    c, far, k, bulk = _outside_box(
        flat, m, mask is not None, np.asarray(box, np.float64), np.asarray(origin, np.float64)
    )
    return int(c), float(far), int(k), float(bulk)
