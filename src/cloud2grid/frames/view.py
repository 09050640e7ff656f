"""The field of view of a scan: the directions its sensor had rays in (numpy + kernels).

A depth camera looks through a frustum, a spinning LiDAR through a band of elevations; ground
outside that was never looked at, so its absence says nothing. ``FieldOfView`` records, per
azimuth bin of the sensor's body axes, the elevations its returns span — a return anywhere in
a direction shows the sensor had rays there, so a no-return pixel or beam inside the span still
counts as looked at (what makes *missing* ground evidence of a drop). Chunks of a cloud merge
exactly (min / max per bin), so a stream gets the one-pass table.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from cloud2grid.kernels.view import view_span

__all__ = ["VIEW_BINS", "FieldOfView"]

F64 = npt.NDArray[np.float64]

#: azimuth bins over the full circle (about 1° each)
VIEW_BINS = 360


@dataclass(frozen=True)
class FieldOfView:
    """Per azimuth bin (``VIEW_BINS`` over 360° of the sensor's body axes), the lowest and highest
    elevation of the returns in it, as tan(elevation); +inf / -inf where none.

    Attributes:
        rotation: (3, 3) the sensor's body axes in the cloud's frame.
        lo, hi: (bins,) tan of the lowest / highest elevation seen per bin.
    """

    rotation: F64
    lo: F64
    hi: F64

    @classmethod
    def start(cls, pose: npt.ArrayLike, bins: int = VIEW_BINS) -> FieldOfView:
        """An empty table for the sensor at ``pose`` ((4, 4) in the cloud's frame)."""
        p = np.asarray(pose, dtype=np.float64)
        return cls(np.ascontiguousarray(p[:3, :3]), np.full(bins, np.inf), np.full(bins, -np.inf))

    @classmethod
    def of(cls, xyz: npt.ArrayLike, pose: npt.ArrayLike) -> FieldOfView:
        """The table of the finite points ``xyz`` ((N, 3), m) seen from ``pose``."""
        out = cls.start(pose)
        out.add(xyz, pose)
        return out

    def add(self, xyz: npt.ArrayLike, pose: npt.ArrayLike) -> None:
        """In place: widen the spans by the finite points of another chunk of the same scan."""
        view_span(np.asarray(xyz, dtype=np.float32), np.asarray(pose, dtype=np.float64), self.lo, self.hi)

    @property
    def margin(self) -> float:
        """Elevation margin inside a bin's span that counts as looked at, rad (half a bin)."""
        return math.pi / len(self.lo)
