"""Synthetic scenes whose correct grid is known cell by cell."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from cloud2grid import FREE, OCCUPIED, UNKNOWN

STEP = 0.01  # m between synthetic samples; offsets keep every sample off cell borders


def plane_xy(x0: float, x1: float, y0: float, y1: float, z: float) -> npt.NDArray[np.float32]:
    """Samples of a horizontal rectangle at height z (m)."""
    xs = np.arange(x0 + STEP / 2, x1, STEP)
    ys = np.arange(y0 + STEP / 2, y1, STEP)
    gx, gy = np.meshgrid(xs, ys)
    return np.stack([gx.ravel(), gy.ravel(), np.full(gx.size, z)], axis=1).astype(np.float32)


def plane_yz(x: float, y0: float, y1: float, z0: float, z1: float) -> npt.NDArray[np.float32]:
    """Samples of a vertical wall x = const."""
    ys = np.arange(y0 + STEP / 2, y1, STEP)
    zs = np.arange(z0 + STEP / 2, z1, STEP)
    gy, gz = np.meshgrid(ys, zs)
    return np.stack([np.full(gy.size, x), gy.ravel(), gz.ravel()], axis=1).astype(np.float32)


def floor_box_wall_overhang() -> tuple[npt.NDArray[np.float32], npt.NDArray[np.int8]]:
    """A 2 x 1 m room at 0.1 m/cell (grid extent [0, 0, 2, 1], 20 x 10 cells), ground at z = 0.

    * floor everywhere except a 0.2 x 0.2 m patch with no returns (cells i 12-13, j 0-1);
    * a 0.3 x 0.3 m box, 0.5 m tall, on cells i 5-7, j 3-5 (top and two sides sampled);
    * a wall at x = 1.85 m, 1.5 m tall (cells i = 18, all j);
    * an overhang (a shelf at z = 2.5 m, above the 2 m clearance band) over i 10-14,
      j 5-9, and over the no-return patch — it must be ignored, not mark anything.

    Returns the points and the expected grid data (height, width) = (10, 20).
    """
    floor = plane_xy(0.0, 2.0, 0.0, 1.0, 0.0)
    hole = (floor[:, 0] >= 1.2) & (floor[:, 0] < 1.4) & (floor[:, 1] < 0.2)
    floor = floor[~hole]
    box_top = plane_xy(0.5, 0.8, 0.3, 0.6, 0.5)
    box_side = plane_yz(0.505, 0.3, 0.6, 0.0, 0.5)
    wall = plane_yz(1.85, 0.0, 1.0, 0.0, 1.5)
    shelf = np.concatenate([plane_xy(1.0, 1.5, 0.5, 1.0, 2.5), plane_xy(1.2, 1.4, 0.0, 0.2, 2.5)])
    pts = np.concatenate([floor, box_top, box_side, wall, shelf])

    expected = np.full((10, 20), FREE, dtype=np.int8)
    expected[0:2, 12:14] = UNKNOWN
    expected[3:6, 5:8] = OCCUPIED
    expected[:, 18] = OCCUPIED
    return pts, expected
