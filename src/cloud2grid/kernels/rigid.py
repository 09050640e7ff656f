"""Rigid transform of a point array in one pass (numba, cache=True)."""

from __future__ import annotations

import numba as nb
import numpy as np
import numpy.typing as npt

__all__ = ["transform_points"]

F64 = npt.NDArray[np.float64]


@nb.njit(cache=True, nogil=True)
def _transform_points(src: npt.NDArray[np.float32], m: F64, out: npt.NDArray[np.float32]) -> None:
    """``out = R p + t`` over raveled (N·3,) arrays, ``m`` the (12,) row-major [R | t], in float64.

    Flat indexing (constant stride 3) keeps the loop at memory speed; 2D indexing does not vectorize.
    """
    r00, r01, r02, t0 = m[0], m[1], m[2], m[3]
    r10, r11, r12, t1 = m[4], m[5], m[6], m[7]
    r20, r21, r22, t2 = m[8], m[9], m[10], m[11]
    for k in range(src.shape[0] // 3):
        x = np.float64(src[3 * k])
        y = np.float64(src[3 * k + 1])
        z = np.float64(src[3 * k + 2])
        out[3 * k] = r00 * x + r01 * y + r02 * z + t0
        out[3 * k + 1] = r10 * x + r11 * y + r12 * z + t1
        out[3 * k + 2] = r20 * x + r21 * y + r22 * z + t2


def transform_points(xyz: npt.NDArray[np.float32], matrix: F64) -> npt.NDArray[np.float32]:
    """(N, 3) float32 ``R p + t`` for a 4 × 4 (or 3 × 4) matrix, computed in float64; NaN stays NaN."""
    src = np.ascontiguousarray(xyz, dtype=np.float32).reshape(-1, 3)
    out = np.empty_like(src)
    m = np.ascontiguousarray(np.asarray(matrix, dtype=np.float64)[:3, :4]).reshape(12)
    _transform_points(src.reshape(-1), m, out.reshape(-1))
    return out
