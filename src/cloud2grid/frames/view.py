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
from dataclasses import dataclass, field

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
    elevation of the returns in it (as ``kernels.view`` measures it); +inf / -inf where none.

    Attributes:
        rotation: (3, 3) the sensor's body axes in the cloud's frame.
        lo, hi: (bins,) the lowest / highest elevation seen per bin — read them through ``spans``,
            which first adds the points of ``deferred``.
        deferred: (xyz, pose) chunks not yet added (``of(..., lazy=True)``: only the missing-ground
            test needs the table, so a method that never gets there never pays for the pass).
    """

    rotation: F64
    lo: F64
    hi: F64
    deferred: list[tuple[npt.NDArray[np.float32], F64]] = field(default_factory=list)

    @classmethod
    def start(cls, pose: npt.ArrayLike, bins: int = VIEW_BINS) -> FieldOfView:
        """An empty table for the sensor at ``pose`` ((4, 4) in the cloud's frame)."""
        p = np.asarray(pose, dtype=np.float64)
        return cls(np.ascontiguousarray(p[:3, :3]), np.full(bins, np.inf), np.full(bins, -np.inf))

    @classmethod
    def of(cls, xyz: npt.ArrayLike, pose: npt.ArrayLike, *, lazy: bool = False) -> FieldOfView:
        """The table of the finite points ``xyz`` ((N, 3), m) seen from ``pose``; ``lazy``: taken on
        first use of ``spans``."""
        out = cls.start(pose)
        if lazy:
            out.deferred.append((np.asarray(xyz, dtype=np.float32), np.asarray(pose, dtype=np.float64)))
        else:
            out.add(xyz, pose)
        return out

    def add(self, xyz: npt.ArrayLike, pose: npt.ArrayLike) -> None:
        """In place: widen the spans by the finite points of another chunk of the same scan."""
        view_span(np.asarray(xyz, dtype=np.float32), np.asarray(pose, dtype=np.float64), self.lo, self.hi)

    def spans(self) -> tuple[F64, F64]:
        """(lo, hi) with every deferred chunk added."""
        while self.deferred:
            self.add(*self.deferred.pop(0))
        return self.lo, self.hi

    @property
    def margin(self) -> float:
        """Elevation margin inside a bin's span that counts as looked at, rad (half a bin)."""
        return math.pi / len(self.lo)
