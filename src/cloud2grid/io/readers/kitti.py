"""KITTI Velodyne ``.bin`` reader: little-endian float32 records ``x y z intensity``.

Coordinates are metres in the sensor frame (x forward, y left, z up);
``intensity`` is kept as float32 (KITTI stores reflectance in [0, 1]).
The format has no header, so two checks stand in for one: the size must be
a whole number of 16-byte records, and the values must be plausible as
metres (a file whose points mostly lie beyond 1e8 m is some other binary
data read as floats, e.g. a float64 array or a label file).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from cloud2grid.core.cloud import PointCloud
from cloud2grid.core.errors import CorruptFileError
from cloud2grid.io.readers._common import file_size

__all__ = ["RECORD_BYTES", "read_kitti"]

#: bytes per point: four little-endian float32
RECORD_BYTES = 16
_IMPLAUSIBLE_M = 1e8


def read_kitti(path: Path) -> PointCloud:
    """Read a KITTI ``.bin`` scan (N x 4 float32: x, y, z in metres, intensity)."""
    size = file_size(path, "KITTI", empty_ok=True)
    if size % RECORD_BYTES:
        raise CorruptFileError(
            f"KITTI .bin size {size} bytes is not a multiple of {RECORD_BYTES} "
            f"(float32 x, y, z, intensity records): {size // RECORD_BYTES} records and {size % RECORD_BYTES} stray bytes"
        )
    records = np.fromfile(path, dtype="<f4").reshape(-1, 4)
    xyz = np.ascontiguousarray(records[:, :3], dtype=np.float32)
    if len(xyz):
        with np.errstate(invalid="ignore"):
            far = np.count_nonzero((np.abs(xyz) > _IMPLAUSIBLE_M).any(axis=1))
        if far * 2 > len(xyz):
            raise CorruptFileError(
                f"not KITTI point data: {far} of {len(xyz)} points lie beyond {_IMPLAUSIBLE_M:.0e} m "
                "(the bytes are not float32 x, y, z, intensity records)"
            )
    return PointCloud(xyz, {"intensity": np.ascontiguousarray(records[:, 3], dtype=np.float32)})
