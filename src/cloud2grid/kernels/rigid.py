"""Rigid transform of a point array in one pass (numba, cache=True)."""

from __future__ import annotations

import numba as nb
import numpy as np
import numpy.typing as npt

__all__ = ["transform_points"]

F64 = npt.NDArray[np.float64]


@nb.njit(cache=True, nogil=True)
def _transform_points(
    xyz: npt.NDArray[np.float32], rot: F64, trans: F64, out: npt.NDArray[np.float32]
) -> None:
    r00, r01, r02 = rot[0, 0], rot[0, 1], rot[0, 2]
    r10, r11, r12 = rot[1, 0], rot[1, 1], rot[1, 2]
    r20, r21, r22 = rot[2, 0], rot[2, 1], rot[2, 2]
    t0, t1, t2 = trans[0], trans[1], trans[2]
    for k in range(xyz.shape[0]):
        x = np.float64(xyz[k, 0])
        y = np.float64(xyz[k, 1])
        z = np.float64(xyz[k, 2])
        out[k, 0] = r00 * x + r01 * y + r02 * z + t0
        out[k, 1] = r10 * x + r11 * y + r12 * z + t1
        out[k, 2] = r20 * x + r21 * y + r22 * z + t2


def transform_points(xyz: npt.NDArray[np.float32], matrix: F64) -> npt.NDArray[np.float32]:
    """(N, 3) float32 ``R p + t`` for a 4 × 4 (or 3 × 4) matrix, computed in float64; NaN stays NaN."""
    src = np.ascontiguousarray(xyz, dtype=np.float32)
    out = np.empty_like(src)
    m = np.asarray(matrix, dtype=np.float64)
    _transform_points(src, np.ascontiguousarray(m[:3, :3]), np.ascontiguousarray(m[:3, 3]), out)
    return out
