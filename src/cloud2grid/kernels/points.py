"""Single-pass scans over point arrays."""

from __future__ import annotations

import math

import numba as nb
import numpy as np
import numpy.typing as npt

__all__ = ["finite_bounds", "finite_rows"]


@nb.njit(cache=True, nogil=True)
def _finite_rows(xyz: npt.NDArray[np.float32]) -> npt.NDArray[np.bool_]:
    n = xyz.shape[0]
    out = np.empty(n, dtype=np.bool_)
    for k in range(n):
        out[k] = math.isfinite(xyz[k, 0]) and math.isfinite(xyz[k, 1]) and math.isfinite(xyz[k, 2])
    return out


def finite_rows(xyz: npt.NDArray[np.float32]) -> npt.NDArray[np.bool_]:
    """(N,) True where all three coordinates of a row are finite."""
    return _finite_rows(np.ascontiguousarray(xyz, dtype=np.float32))


@nb.njit(cache=True, nogil=True)
def _finite_bounds(
    xyz: npt.NDArray[np.float32], mask: npt.NDArray[np.bool_], use_mask: bool
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64], int]:
    lo = np.full(3, np.inf)
    hi = np.full(3, -np.inf)
    count = 0
    for k in range(xyz.shape[0]):
        if use_mask and not mask[k]:
            continue
        x = xyz[k, 0]
        y = xyz[k, 1]
        z = xyz[k, 2]
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
            continue
        count += 1
        for a in range(3):
            v = xyz[k, a]
            if v < lo[a]:
                lo[a] = v
            if v > hi[a]:
                hi[a] = v
    return lo, hi, count


def finite_bounds(
    xyz: npt.NDArray[np.float32], mask: npt.NDArray[np.bool_] | None = None
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64], int]:
    """(min (3,), max (3,), count) over the rows whose coordinates are all finite
    (and, if given, whose ``mask`` entry is True)."""
    use = mask is not None
    m = np.ascontiguousarray(mask, dtype=np.bool_) if mask is not None else np.empty(0, np.bool_)
    return _finite_bounds(np.ascontiguousarray(xyz, dtype=np.float32), m, use)
