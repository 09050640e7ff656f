"""2D free-space rays on the grid: from the sensor to observed cells, up to the first blocked cell.

Rays are traversed cell by cell (Amanatides & Woo) in continuous grid
coordinates (cell (i, j) = [i, i + 1) × [j, j + 1)), from the sensor's exact
position to the centre of each target cell. Every cell a ray passes through
before it meets a blocked cell is marked free; the blocked cell and everything
behind it stay untouched. A sensor outside the grid is handled by clipping the
ray to the grid first.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np
import numpy.typing as npt

__all__ = ["cast_free"]


@nb.njit(cache=True, inline="always")
def _clip(ox: float, oy: float, tx: float, ty: float, width: int, height: int) -> float:
    """Smallest t in [0, 1] with o + t (t − o) inside [0, W] × [0, H]; 2.0 if the segment misses it."""
    t0 = 0.0
    t1 = 1.0
    dx = tx - ox
    dy = ty - oy
    for axis in range(2):
        d = dx if axis == 0 else dy
        o = ox if axis == 0 else oy
        hi = float(width) if axis == 0 else float(height)
        if d == 0.0:
            if o < 0.0 or o > hi:
                return 2.0
            continue
        a = (0.0 - o) / d
        b = (hi - o) / d
        if a > b:
            a, b = b, a
        t0 = max(t0, a)
        t1 = min(t1, b)
        if t0 > t1:
            return 2.0
    return t0


@nb.njit(cache=True, nogil=True)
def _cast(
    blocked: npt.NDArray[np.bool_],
    targets: npt.NDArray[np.int64],
    ox: float,
    oy: float,
    free: npt.NDArray[np.bool_],
) -> int:
    height, width = blocked.shape
    steps = 0
    for q in range(targets.shape[0]):
        t = targets[q]
        ti = t % width
        tj = t // width
        tx = ti + 0.5
        ty = tj + 0.5
        t_in = _clip(ox, oy, tx, ty, width, height)
        if t_in > 1.0:
            continue
        dx = tx - ox
        dy = ty - oy
        sx = ox + t_in * dx
        sy = oy + t_in * dy
        i = min(max(math.floor(sx), 0), width - 1)
        j = min(max(math.floor(sy), 0), height - 1)
        step_i = 1 if dx > 0 else -1
        step_j = 1 if dy > 0 else -1
        # parameter t (along o → target) at the next vertical / horizontal cell border
        if dx != 0.0:
            nx = i + 1.0 if dx > 0 else float(i)
            t_max_x = (nx - ox) / dx
            t_dx = abs(1.0 / dx)
        else:
            t_max_x = np.inf
            t_dx = np.inf
        if dy != 0.0:
            ny = j + 1.0 if dy > 0 else float(j)
            t_max_y = (ny - oy) / dy
            t_dy = abs(1.0 / dy)
        else:
            t_max_y = np.inf
            t_dy = np.inf
        while True:
            steps += 1
            if blocked[j, i]:
                break
            free[j, i] = True
            if (i == ti and j == tj) or min(t_max_x, t_max_y) > 1.0:
                break  # reached the target (or, by rounding, the segment's end)
            if t_max_x < t_max_y:
                i += step_i
                t_max_x += t_dx
            else:
                j += step_j
                t_max_y += t_dy
            if i < 0 or j < 0 or i >= width or j >= height:
                break
    return steps


def cast_free(
    blocked: npt.NDArray[np.bool_], targets: npt.NDArray[np.int64], origin: tuple[float, float]
) -> tuple[npt.NDArray[np.bool_], int]:
    """Cells crossed by the rays from ``origin`` to the target cells, each up to its first blocked cell.

    Args:
        blocked: (height, width) True where rays stop (occupied, or obstacle evidence).
        targets: flat indices ``j * width + i`` of the cells to cast to.
        origin: sensor position in continuous grid coordinates (cells), may lie outside.

    Returns:
        (height, width) bool, True for every cell a ray passed before any blocked cell
        (targets included when reached); and the number of cells visited.
    """
    free = np.zeros(blocked.shape, dtype=np.bool_)
    steps = _cast(
        np.ascontiguousarray(blocked, dtype=np.bool_),
        np.ascontiguousarray(targets, dtype=np.int64),
        float(origin[0]),
        float(origin[1]),
        free,
    )
    return free, int(steps)
