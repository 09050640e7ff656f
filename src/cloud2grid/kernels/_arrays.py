"""Array type aliases, the robust low's depth, the point-label ints and the unsigned-index
helper shared by the terrain kernels."""

from __future__ import annotations

import numba as nb
import numpy as np
import numpy.typing as npt

__all__ = ["F32", "F64", "I32", "K_LOW", "U8", "B"]


#: lowest heights looked at per cell for the robust low
K_LOW = 6

F32 = npt.NDArray[np.float32]
F64 = npt.NDArray[np.float64]
I32 = npt.NDArray[np.int32]
B = npt.NDArray[np.bool_]
U8 = npt.NDArray[np.uint8]

# point labels, as plain ints for the compiled loops (cloud2grid.core.labels.PointLabel values)
_INVALID, _GROUND, _OBSTACLE, _IGNORED, _OVERHANG, _NEGATIVE = 0, 1, 2, 3, 5, 6


@nb.njit(cache=True, inline="always")
def _u(k: int) -> np.uint64:
    """``k`` (>= 0) as an unsigned index: numba tests a signed index for wraparound at every access."""
    u: np.uint64 = np.uint64(k)
    return u
