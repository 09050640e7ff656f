"""LAS / LAZ reader built on ``laspy`` (LAZ decompressed by the ``lazrs`` backend).

Coordinates are the scaled values ``X * scale + offset`` in the file's CRS
units (often feet for US state-plane data: no unit conversion is done).

Local origin: map coordinates (UTM, state plane) are too large for float32
(at 850 000 its spacing is 0.0625). When an axis holds values beyond
1e5 in magnitude, the reader subtracts, in float64 before the cast, that
axis's bounding-box minimum rounded down to a multiple of 100; axes within
±1e5 are left as they are. The subtracted origin is recorded in
``frame_id`` as ``"las_local(+636000.0,+848900.0,+0.0)"`` (add it back to get
map coordinates); ``frame_id`` is ``""`` when nothing was subtracted.

Fields: ``classification`` (uint8), ``intensity`` (uint16), ``return_number``
and ``number_of_returns`` (uint8), and ``red``/``green``/``blue`` (uint16)
when the point format has colour.
"""

from __future__ import annotations

import struct
from pathlib import Path

import laspy
import numpy as np
import numpy.typing as npt

from cloud2grid.core.cloud import PointCloud
from cloud2grid.core.errors import CorruptFileError
from cloud2grid.io.readers._common import file_size, stack_xyz

__all__ = ["LOCAL_ORIGIN_LIMIT", "LOCAL_ORIGIN_STEP", "local_origin", "read_las"]

#: axes with |coordinate| above this (file units) are shifted to a local origin
LOCAL_ORIGIN_LIMIT = 1e5
#: the local origin is the bounding-box minimum rounded down to a multiple of this
LOCAL_ORIGIN_STEP = 100.0

_FIELDS: tuple[tuple[str, type[np.generic]], ...] = (
    ("classification", np.uint8),
    ("intensity", np.uint16),
    ("return_number", np.uint8),
    ("number_of_returns", np.uint8),
    ("red", np.uint16),
    ("green", np.uint16),
    ("blue", np.uint16),
)
_CHUNKED_LAZ = (2, 3)  # LASzip compressor ids that start the point data with a chunk-table offset


def _backend() -> tuple[laspy.LazBackend, ...]:
    available = [b for b in (laspy.LazBackend.LazrsParallel, laspy.LazBackend.Lazrs) if b.is_available()]
    if not available:
        raise CorruptFileError(
            "cannot decompress LAZ: the lazrs backend is not installed (pip install lazrs)"
        )
    return tuple(available)


def local_origin(x: np.ndarray, y: np.ndarray, z: np.ndarray) -> npt.NDArray[np.float64]:
    """The (3,) float64 origin subtracted from map coordinates (see the module docstring)."""
    origin = np.zeros(3)
    for i, c in enumerate((x, y, z)):
        if len(c) == 0:
            continue
        lo, hi = float(np.min(c)), float(np.max(c))
        if max(abs(lo), abs(hi)) > LOCAL_ORIGIN_LIMIT:
            origin[i] = np.floor(lo / LOCAL_ORIGIN_STEP) * LOCAL_ORIGIN_STEP
    return origin


def _check_size(path: Path, size: int, header: laspy.LasHeader) -> None:
    """Explicit truncation checks before laspy reads the points."""
    n = int(header.point_count)
    rec = int(header.point_format.size)
    start = int(header.offset_to_point_data)
    if n == 0:
        return
    if not header.are_points_compressed:
        evlrs = int(getattr(header, "start_of_first_evlr", 0) or 0)  # LAS 1.4 EVLRs follow the points
        end = min(size, evlrs) if evlrs > start else size
        have = max(end - start, 0)
        if have < n * rec:
            extra = have % rec
            held = f"{have // rec} points" + (f" and {extra} stray bytes" if extra else "")
            raise CorruptFileError(
                f"LAS header says {n} points (point format {header.point_format.id}, {rec} bytes each) "
                f"but the data holds {held}"
            )
        return
    vlrs = header.vlrs.get("LasZipVlr")
    compressor = struct.unpack_from("<H", vlrs[0].record_data, 0)[0] if vlrs else None
    if compressor not in _CHUNKED_LAZ or size < start + 8:
        if size < start + 8:
            raise CorruptFileError(
                f"LAZ header says {n} points but the file ends at byte {size}, before the point data"
            )
        return
    with path.open("rb") as fp:
        fp.seek(start)
        (table,) = struct.unpack("<q", fp.read(8))
    if table != -1 and table + 8 > size:
        raise CorruptFileError(
            f"LAZ file is truncated: header says {n} points and the chunk table should start at byte {table}, "
            f"but the file has {size} bytes"
        )


def read_las(path: Path) -> PointCloud:
    """Read a ``.las`` / ``.laz`` file (see the module docstring for units and the local origin)."""
    size = file_size(path, "LAS")
    try:
        reader = laspy.open(str(path), laz_backend=_backend())
    except laspy.errors.LaspyException as exc:
        raise CorruptFileError(f"bad LAS header: {exc}") from None
    with reader:
        header = reader.header
        _check_size(path, size, header)
        try:
            las = reader.read()
        except Exception as exc:  # lazrs / numpy errors on damaged point data
            kind = "LAZ" if header.are_points_compressed else "LAS"
            raise CorruptFileError(
                f"{kind} point data is truncated or corrupt ({type(exc).__name__}: {exc})"
            ) from None
    n = int(header.point_count)
    if len(las.points) != n:
        raise CorruptFileError(f"LAS header says {n} points but the data holds {len(las.points)}")
    x, y, z = (np.asarray(c, dtype=np.float64) for c in (las.x, las.y, las.z))
    origin = local_origin(x, y, z)
    xyz = stack_xyz(x, y, z, origin)
    dims = set(las.point_format.dimension_names)
    fields = {name: np.array(las[name], dtype=dt) for name, dt in _FIELDS if name in dims}
    frame = "" if not origin.any() else "las_local({:+.1f},{:+.1f},{:+.1f})".format(*origin)
    return PointCloud(xyz, fields, frame_id=frame)
