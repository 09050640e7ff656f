"""2D free-space rays on the grid: from the sensor to observed cells, up to the first blocked cell.

Rays are traversed cell by cell (Amanatides & Woo) in continuous grid
coordinates (cell (i, j) = [i, i + 1) × [j, j + 1)), from the sensor's exact
position to the centre of each target cell. Every cell a ray passes through
before it meets a blocked cell is marked free; the blocked cell and everything
behind it stay untouched. A sensor outside the grid is handled by clipping the
ray to the grid first.
"""

from __future__ import annotations

import numba as nb
import numpy as np
import numpy.typing as npt

from cloud2grid.kernels.traversal import clip_segment, ray_start, ray_step

__all__ = ["cast_free"]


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
        t_in, t_out = clip_segment(ox, oy, tx, ty, width, height)
        if t_in > t_out:
            continue
        i, j, step_i, step_j, t_max_x, t_max_y, t_dx, t_dy = ray_start(
            ox, oy, tx - ox, ty - oy, t_in, width, height
        )
        while True:
            steps += 1
            if blocked[j, i]:
                break
            free[j, i] = True
            if (i == ti and j == tj) or min(t_max_x, t_max_y) > 1.0:
                break  # reached the target (or, by rounding, the segment's end)
            i, j, t_max_x, t_max_y, inside = ray_step(
                i, j, step_i, step_j, t_max_x, t_max_y, t_dx, t_dy, width, height
            )
            if not inside:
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
