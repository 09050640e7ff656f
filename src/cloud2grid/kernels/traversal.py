"""Amanatides–Woo traversal of 2D rays over grid cells (scalars in, scalars out).

Continuous grid coordinates put cell ``(i, j)`` at ``[i, i + 1) × [j, j + 1)`` of a grid
``width × height`` cells. A ray ``a + t d`` is clipped to the grid (``clip_segment``), its
walk starts at some ``t`` (``ray_start``) and goes on one cell border at a time
(``ray_step``); what a walk does in each cell, and when it stops, is the caller's.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

__all__ = ["clip_segment", "ray_start", "ray_step"]


@nb.njit(cache=True, inline="always")
def clip_segment(ax: float, ay: float, bx: float, by: float, width: int, height: int) -> tuple[float, float]:
    """[t0, t1] ⊂ [0, 1] of the segment a → b inside [0, W] × [0, H]; t0 > t1 when it misses."""
    t0 = 0.0
    t1 = 1.0
    for axis in range(2):
        o = ax if axis == 0 else ay
        d = (bx - ax) if axis == 0 else (by - ay)
        hi = float(width) if axis == 0 else float(height)
        if d == 0.0:
            if o < 0.0 or o >= hi:
                return 1.0, 0.0
            continue
        a = (0.0 - o) / d
        b = (hi - o) / d
        if a > b:
            a, b = b, a
        t0 = max(t0, a)
        t1 = min(t1, b)
    return t0, t1


@nb.njit(cache=True, inline="always")
def ray_start(
    ax: float, ay: float, dx: float, dy: float, t: float, width: int, height: int
) -> tuple[int, int, int, int, float, float, float, float]:
    """Where the walk along ``a + t d`` starts at ``t``: (i, j, step_i, step_j, t_max_x, t_max_y,
    t_dx, t_dy) — the cell of that point (clamped into the grid), the direction of a step along
    each axis (±1), the ``t`` of the next vertical / horizontal cell border, and the ``t`` one
    cell spans along x / y (inf where the ray never crosses such a border)."""
    i = min(max(math.floor(ax + t * dx), 0), width - 1)
    j = min(max(math.floor(ay + t * dy), 0), height - 1)
    step_i = 1 if dx > 0 else -1
    step_j = 1 if dy > 0 else -1
    if dx != 0.0:
        t_max_x = ((i + 1.0 if dx > 0 else float(i)) - ax) / dx
        t_dx = abs(1.0 / dx)
    else:
        t_max_x = np.inf
        t_dx = np.inf
    if dy != 0.0:
        t_max_y = ((j + 1.0 if dy > 0 else float(j)) - ay) / dy
        t_dy = abs(1.0 / dy)
    else:
        t_max_y = np.inf
        t_dy = np.inf
    return i, j, step_i, step_j, t_max_x, t_max_y, t_dx, t_dy


@nb.njit(cache=True, inline="always")
def ray_step(
    i: int,
    j: int,
    step_i: int,
    step_j: int,
    t_max_x: float,
    t_max_y: float,
    t_dx: float,
    t_dy: float,
    width: int,
    height: int,
) -> tuple[int, int, float, float, bool]:
    """The walk's next cell across the nearer border: (i, j, t_max_x, t_max_y, inside the grid)."""
    if t_max_x < t_max_y:
        i += step_i
        t_max_x += t_dx
        return i, j, t_max_x, t_max_y, 0 <= i < width
    j += step_j
    t_max_y += t_dy
    return i, j, t_max_x, t_max_y, 0 <= j < height
