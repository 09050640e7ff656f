"""Depth-image back-projection in one pass (numba, cache=True)."""

from __future__ import annotations

import math

import numba as nb
import numpy as np
import numpy.typing as npt

__all__ = ["backproject"]


@nb.njit(cache=True, nogil=True)
def _backproject(
    depth: np.ndarray, scale: float, fx: float, fy: float, cx: float, cy: float, out: npt.NDArray[np.float32]
) -> int:
    rows, cols = depth.shape
    ifx = 1.0 / fx
    ify = 1.0 / fy
    valid = 0
    for v in range(rows):
        for u in range(cols):
            k = v * cols + u
            z = np.float64(depth[v, u]) * scale
            if not (z > 0.0 and math.isfinite(z)):
                out[k, 0] = np.nan
                out[k, 1] = np.nan
                out[k, 2] = np.nan
                continue
            out[k, 0] = (u - cx) * z * ifx
            out[k, 1] = (v - cy) * z * ify
            out[k, 2] = z
            valid += 1
    return valid


def backproject(
    depth: np.ndarray, scale: float, fx: float, fy: float, cx: float, cy: float
) -> tuple[npt.NDArray[np.float32], int]:
    """(H·W, 3) float32 optical-frame points of an (H, W) depth image and the valid count.

    ``z = value · scale`` (m); ``x = (u − cx) z / fx``, ``y = (v − cy) z / fy`` with u the
    column and v the row. Pixels whose depth is 0, negative or not finite become NaN.
    """
    img = np.ascontiguousarray(depth)
    out = np.empty((img.shape[0] * img.shape[1], 3), dtype=np.float32)
    n = _backproject(img, float(scale), float(fx), float(fy), float(cx), float(cy), out)
    return out, int(n)
