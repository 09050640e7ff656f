"""LAS / LAZ reader: the header checked here, points decoded by numpy (LAS) or lazrs (LAZ).

Hostile headers: every count and offset is checked against the file before anything is
read or allocated — header size, offset to the point data, the number of VLRs and each
VLR's length (walked here; a lying count made laspy loop for gigabytes), the point record
length, the point count against the bytes of point data (LAS) or against the compressed
size (LAZ, at most ``LAZ_MAX_RATIO`` : 1), the EVLRs of LAS 1.4, and the LAZ chunk table's
position and chunk count. LAZ points are then decompressed by lazrs in a child process
(``_isolate``), so a corrupt chunk that makes lazrs abort ends the child, not the caller, and
comes back as a ``CorruptFileError``.

Units: x, y, z are converted to metres from the units of the file's CRS (GeoTIFF keys or
WKT, see ``_crs``): Autzen's international feet, Nebraska's US survey feet. A file without a
CRS is taken as metres (with a note); geographic (degree) coordinates or a unit that cannot
be told are refused unless the ``units`` option says what they are (``m``, ``ft``,
``us-ft``, a number of metres per unit, or ``"h,v"`` for separate horizontal / vertical).

Local origin: map coordinates are too large for float32 (at 850 000 its spacing is 0.0625).
When an axis holds values beyond 1e5 m in magnitude, the reader subtracts, in float64 before
the cast, a local origin from all three axes: the bounding-box minimum of x and y rounded
down to a multiple of 100 m, and the minimum z rounded down to a whole metre (so the lowest
point is within a metre above z = 0). The origin is in ``frame_id`` as
``"las_local(+193852.0,+258700.0,+123.0)"`` (metres; add it back for map coordinates) and,
with the unit scale, in ``PointCloud.file_to_cloud``; ``frame_id`` is ``""`` when nothing was
subtracted.

Fields: ``classification`` (uint8), ``intensity`` (uint16), ``return_number`` and
``number_of_returns`` (uint8), and ``red``/``green``/``blue`` (uint16) when the point format
has colour.
"""

from __future__ import annotations

import io
import math
import struct
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import laspy  # the [las] extra: imported with this module, so a missing laspy is named by the registry
import numpy as np
import numpy.typing as npt

from cloud2grid.core.cloud import PointCloud
from cloud2grid.core.errors import CorruptFileError, UnitsError
from cloud2grid.core.extras import MissingDependencyError
from cloud2grid.io.readers._common import file_size, stack_xyz
from cloud2grid.io.readers._crs import CrsUnits, UnitError, crs_units, parse_units_option
from cloud2grid.io.readers._isolate import IsolatedDecodeError, decode_isolated
from cloud2grid.io.readers.chunked import ChunkedReader, ChunkInfo, record_blocks, scratch_dir

__all__ = [
    "LAZ_MAX_RATIO",
    "LOCAL_ORIGIN_LIMIT",
    "LOCAL_ORIGIN_STEP",
    "LasLayout",
    "check_layout",
    "las_chunks",
    "local_origin",
    "read_las",
]

#: axes with |coordinate| above this (metres) move the cloud to a local origin
LOCAL_ORIGIN_LIMIT = 1e5
#: x and y of the local origin are the bounding-box minimum rounded down to a multiple of this (m)
LOCAL_ORIGIN_STEP = 100.0
#: z of the local origin is the minimum rounded down to a multiple of this (m)
LOCAL_ORIGIN_STEP_Z = 1.0
#: LAZ cannot plausibly store more than this many bytes of points per compressed byte
LAZ_MAX_RATIO = 1000

_HEADER_SIZES = {0: 227, 1: 227, 2: 227, 3: 235, 4: 375}
_POINT_SIZES = {0: 20, 1: 28, 2: 26, 3: 34, 4: 57, 5: 63, 6: 30, 7: 36, 8: 38, 9: 59, 10: 67}
_VLR_HEADER = 54
_EVLR_HEADER = 60
_FIELDS: tuple[tuple[str, type[np.generic]], ...] = (
    ("classification", np.uint8),
    ("intensity", np.uint16),
    ("return_number", np.uint8),
    ("number_of_returns", np.uint8),
    ("red", np.uint16),
    ("green", np.uint16),
    ("blue", np.uint16),
)
_LASZIP_USER = "laszip encoded"
_LASZIP_RECORD = 22204
_CHUNKED_LAZ = (2, 3)  # LASzip compressors with a chunk table (pointwise-chunked, layered-chunked)
_VARIABLE_CHUNKS = 0xFFFFFFFF


@dataclass(frozen=True)
class Vlr:
    user_id: str
    record_id: int
    data: bytes


@dataclass(frozen=True)
class LasLayout:
    """What the header says, every count and offset checked against the file size."""

    version: tuple[int, int]
    header_size: int
    offset_to_points: int
    point_format: int
    compressed: bool
    record_length: int
    point_count: int
    vlrs: tuple[Vlr, ...]
    evlrs: tuple[Vlr, ...]
    wkt_bit: bool
    points_end: int  # byte after the point data (the first EVLR, or the file's end)

    def vlr(self, user_id: str, record_id: int) -> Vlr | None:
        for v in (*self.vlrs, *self.evlrs):
            if v.user_id == user_id and v.record_id == record_id:
                return v
        return None


def _u(raw: bytes, offset: int, fmt: str) -> int:
    return int(struct.unpack_from("<" + fmt, raw, offset)[0])


def _walk(fp: io.BufferedIOBase, start: int, count: int, end: int, extended: bool, what: str) -> list[Vlr]:
    """Read ``count`` (E)VLRs from ``start``, each within ``end``."""
    head = _EVLR_HEADER if extended else _VLR_HEADER
    if count * head > end - start:
        raise CorruptFileError(
            f"LAS header says {count} {what}s ({head} bytes each at least) but only {max(end - start, 0)} "
            f"bytes are there for them"
        )
    out = []
    pos = start
    for k in range(count):
        fp.seek(pos)
        h = fp.read(head)
        if len(h) < head or pos + head > end:
            raise CorruptFileError(f"LAS {what} {k + 1} of {count} starts at byte {pos}, past its space")
        length = _u(h, 20, "Q") if extended else _u(h, 20, "H")
        if pos + head + length > end:
            raise CorruptFileError(
                f"LAS {what} {k + 1} of {count} says it holds {length} bytes but runs past byte {end}"
            )
        user = h[2:18].split(b"\x00", 1)[0].decode("ascii", "replace")
        record = _u(h, 18, "H")
        # only the records cloud2grid reads are kept in memory
        keep = (user, record) in (("LASF_Projection", 34735), ("LASF_Projection", 34736),
                                  ("LASF_Projection", 2112), (_LASZIP_USER, _LASZIP_RECORD))  # fmt: skip
        data = fp.read(length) if keep else b""
        out.append(Vlr(user, record, data))
        pos += head + length
    return out


def check_layout(fp: io.BufferedIOBase, size: int) -> LasLayout:
    """Parse and check the LAS header, VLRs and EVLRs of the open file ``fp`` of ``size`` bytes."""
    fp.seek(0)
    raw = fp.read(375)
    if raw[:4] != b"LASF":
        raise CorruptFileError(f"not a LAS file: starts with {raw[:4]!r}, expected b'LASF'")
    if len(raw) < 227:
        raise CorruptFileError(f"LAS header is truncated: the file has {size} bytes, a header needs 227")
    major, minor = raw[24], raw[25]
    if major != 1 or minor not in _HEADER_SIZES:
        raise CorruptFileError(f"unsupported LAS version {major}.{minor} (cloud2grid reads 1.0 to 1.4)")
    header_size = _u(raw, 94, "H")
    offset = _u(raw, 96, "I")
    n_vlrs = _u(raw, 100, "I")
    fmt_byte = raw[104]
    record_length = _u(raw, 105, "H")
    count = _u(raw, 107, "I")
    need = _HEADER_SIZES[minor]
    if header_size < need or header_size > size:
        raise CorruptFileError(
            f"LAS {major}.{minor} header size is {header_size} bytes; it must be at least {need} and within "
            f"the file's {size} bytes"
        )
    if not header_size <= offset <= size:
        raise CorruptFileError(
            f"LAS offset to the point data is {offset}, outside the header end {header_size} .. file size {size}"
        )
    compressed = bool(fmt_byte & 0xC0)
    point_format = fmt_byte & 0x3F
    if point_format not in _POINT_SIZES:
        raise CorruptFileError(f"unknown LAS point format {point_format} (known: 0 to 10)")
    if record_length < _POINT_SIZES[point_format]:
        raise CorruptFileError(
            f"LAS point records are {record_length} bytes, but point format {point_format} needs "
            f"{_POINT_SIZES[point_format]}"
        )
    evlr_start = n_evlrs = 0
    wkt_bit = False
    if minor >= 4:
        if len(raw) < 375:
            raise CorruptFileError("LAS 1.4 header is truncated")
        evlr_start = _u(raw, 235, "Q")
        n_evlrs = _u(raw, 243, "I")
        count = _u(raw, 247, "Q") or count
        wkt_bit = bool(_u(raw, 6, "H") & 0x10)
    vlrs = tuple(_walk(fp, header_size, n_vlrs, offset, False, "VLR"))
    points_end = size
    evlrs: tuple[Vlr, ...] = ()
    if n_evlrs:
        if not offset <= evlr_start <= size:
            raise CorruptFileError(
                f"LAS header puts {n_evlrs} EVLRs at byte {evlr_start}, outside the point data end .. file size {size}"
            )
        evlrs = tuple(_walk(fp, evlr_start, n_evlrs, size, True, "EVLR"))
        points_end = evlr_start
    if not compressed and count:
        have = points_end - offset
        if have < count * record_length:
            extra = have % record_length
            held = f"{have // record_length} points" + (f" and {extra} stray bytes" if extra else "")
            raise CorruptFileError(
                f"LAS header says {count} points (point format {point_format}, {record_length} bytes each) "
                f"but the data holds {held}"
            )
    layout = LasLayout(
        (major, minor), header_size, offset, point_format, compressed, record_length, count, vlrs, evlrs,
        wkt_bit, points_end,
    )  # fmt: skip
    if compressed:
        _check_laz(fp, size, layout)
    return layout


def _check_laz(fp: io.BufferedIOBase, size: int, layout: LasLayout) -> None:
    """The LASzip VLR, the chunk table's place and its chunk count, and the compression ratio."""
    vlr = layout.vlr(_LASZIP_USER, _LASZIP_RECORD)
    if vlr is None:
        raise CorruptFileError("LAZ file has no LASzip VLR (the compressed point layout is unknown)")
    d = vlr.data
    if len(d) < 34 or len(d) != 34 + 6 * _u(d, 32, "H"):
        raise CorruptFileError(f"LASzip VLR is malformed ({len(d)} bytes)")
    compressor = _u(d, 0, "H")
    chunk_size = _u(d, 12, "I")
    items = [(_u(d, 34 + 6 * i, "H"), _u(d, 36 + 6 * i, "H")) for i in range(_u(d, 32, "H"))]
    if sum(s for _, s in items) != layout.record_length:
        raise CorruptFileError(
            f"LASzip VLR items add up to {sum(s for _, s in items)} bytes per point, the header says "
            f"{layout.record_length}"
        )
    n = layout.point_count
    start = layout.offset_to_points
    compressed_bytes = layout.points_end - start
    if n and n * layout.record_length > LAZ_MAX_RATIO * max(compressed_bytes, 1):
        raise CorruptFileError(
            f"LAZ header says {n} points ({n * layout.record_length} bytes) in {compressed_bytes} compressed "
            f"bytes, more than {LAZ_MAX_RATIO}:1: the point count is corrupt"
        )
    if compressor not in _CHUNKED_LAZ or n == 0:
        return
    if start + 8 > layout.points_end:
        raise CorruptFileError(
            f"LAZ header says {n} points but the file ends at byte {size}, before the point data"
        )
    fp.seek(start)
    (table,) = struct.unpack("<q", fp.read(8))
    if table == -1:  # written to a stream: the table's offset is in the file's last 8 bytes
        fp.seek(size - 8)
        (table,) = struct.unpack("<q", fp.read(8))
    if not start + 8 <= table <= size - 8:
        raise CorruptFileError(
            f"LAZ file is truncated or corrupt: header says {n} points and the chunk table should start at byte "
            f"{table}, but the point data spans bytes {start + 8} to {layout.points_end} of {size}"
        )
    fp.seek(table)
    version, chunks = struct.unpack("<II", fp.read(8))
    if version != 0:
        raise CorruptFileError(f"LAZ chunk table at byte {table} has version {version}, expected 0 (corrupt)")
    data_bytes = table - start - 8
    if chunk_size != _VARIABLE_CHUNKS:
        expected = -(-n // max(chunk_size, 1))
        if chunk_size == 0 or not expected <= chunks <= expected + 1:
            raise CorruptFileError(
                f"LAZ chunk table lists {chunks} chunks, but {n} points in chunks of {chunk_size} need {expected}"
            )
    elif chunks > n:
        raise CorruptFileError(f"LAZ chunk table lists {chunks} chunks for only {n} points")
    if chunks > data_bytes:
        raise CorruptFileError(
            f"LAZ chunk table lists {chunks} chunks but only {data_bytes} bytes of compressed points precede it"
        )


# --------------------------------------------------------------------------- points


def _laz_points(path: Path, layout: LasLayout) -> memoryview:
    """Decompress the points in a child process (a corrupt chunk cannot abort the caller)."""
    vlr = layout.vlr(_LASZIP_USER, _LASZIP_RECORD)
    assert vlr is not None  # checked in check_layout
    nbytes = layout.point_count * layout.record_length
    try:
        import lazrs  # noqa: F401 - imported here so that a missing backend is named, not a child's error
    except ImportError:
        raise MissingDependencyError(
            "reading LAZ needs the lazrs package; install it with: pip install 'cloud2grid[las]'"
        ) from None

    def fill(out: memoryview) -> None:
        import lazrs

        with path.open("rb") as fp:
            fp.seek(layout.offset_to_points)
            lazrs.LasZipDecompressor(fp, vlr.data).decompress_many(out)

    timeout = 60.0 + layout.point_count / 1e6  # lazrs decodes several million points a second
    try:
        buf = decode_isolated(fill, nbytes, timeout=timeout, what="LAZ decoder")
    except IsolatedDecodeError as exc:
        raise CorruptFileError(f"LAZ point data is truncated or corrupt ({exc})") from None
    return memoryview(buf)[:nbytes]


def _header(path: Path, layout: LasLayout) -> Any:
    """laspy's header object (point format with extra bytes, scales, offsets), after our checks."""

    with path.open("rb") as fp:
        head = fp.read(layout.offset_to_points)
    try:
        header = laspy.LasHeader.read_from(io.BytesIO(head))
    except Exception as exc:  # laspy errors and struct errors on damaged VLR contents
        raise CorruptFileError(f"bad LAS header: {type(exc).__name__}: {exc}") from None
    for name, values in (("scale", header.scales), ("offset", header.offsets)):
        v = np.asarray(values, dtype=np.float64)
        if not np.isfinite(v).all() or (name == "scale" and (v == 0).any()):
            raise CorruptFileError(
                f"LAS {name} factors {v.tolist()} must be finite"
                + (" and non-zero" if name == "scale" else "")
            )
    if header.point_format.size != layout.record_length:
        raise CorruptFileError(
            f"LAS point format {layout.point_format} with its extra bytes is {header.point_format.size} bytes, "
            f"the header says {layout.record_length}"
        )
    return header


# --------------------------------------------------------------------------- units and origin


def _geokeys(layout: LasLayout) -> tuple[dict[int, int] | None, list[float]]:
    keys_vlr = layout.vlr("LASF_Projection", 34735)
    doubles_vlr = layout.vlr("LASF_Projection", 34736)
    doubles: list[float] = []
    if doubles_vlr is not None:
        usable = len(doubles_vlr.data) // 8 * 8
        doubles = [float(v) for v in np.frombuffer(doubles_vlr.data[:usable], dtype="<f8")]
    if keys_vlr is None or len(keys_vlr.data) < 8:
        return None, doubles
    words = np.frombuffer(keys_vlr.data[: len(keys_vlr.data) // 2 * 2], dtype="<u2")
    n = int(words[3])
    keys: dict[int, int] = {}
    for k in range(min(n, (len(words) - 4) // 4)):
        key, location, _count, value = (int(v) for v in words[4 + 4 * k : 8 + 4 * k])
        if location == 0 or (location == 34736 and key == 3077):
            keys[key] = value
    return keys, doubles


def units_of(layout: LasLayout, units: str | float | None) -> CrsUnits:
    """Metres per unit (horizontal, vertical) from the ``units`` option or the file's CRS."""
    if units is not None:
        text = str(units)
        parts = [p.strip() for p in text.split(",")] if isinstance(units, str) else [units]
        if len(parts) not in (1, 2):
            raise UnitsError(f"units {units!r}: give one unit, or horizontal,vertical")
        try:
            (hn, h), (vn, v) = parse_units_option(parts[0]), parse_units_option(parts[-1])
        except UnitError as exc:
            raise UnitsError(str(exc)) from None
        return CrsUnits(h, v, hn, vn, (f"units as given: x, y in {hn}, z in {vn}",))
    keys, doubles = _geokeys(layout)
    wkt_vlr = layout.vlr("LASF_Projection", 2112)
    wkt = wkt_vlr.data.decode("utf-8", "replace").strip("\x00 \n") if wkt_vlr is not None else None
    try:
        found = crs_units(keys, doubles, wkt or None, layout.wkt_bit)
    except UnitError as exc:
        raise UnitsError(
            f"cannot tell the coordinate units: {exc}; cloud2grid maps in metres and will not guess. "
            "If you know them, pass --units (m, ft, us-ft, or metres per unit; 'h,v' for separate "
            "horizontal and vertical units)"
        ) from None
    if found is None:
        return CrsUnits(1.0, 1.0, "metre", "metre", ("the file states no CRS: coordinates taken as metres",))
    return found


def local_origin(x: np.ndarray, y: np.ndarray, z: np.ndarray) -> npt.NDArray[np.float64]:
    """The (3,) float64 origin (metres) subtracted from map coordinates (see the module docstring)."""
    origin = np.zeros(3)
    if len(x) == 0:
        return origin
    lo = [float(np.min(c)) for c in (x, y, z)]
    hi = [float(np.max(c)) for c in (x, y, z)]
    if max(max(abs(a), abs(b)) for a, b in zip(lo, hi, strict=True)) <= LOCAL_ORIGIN_LIMIT:
        return origin
    origin[0] = math.floor(lo[0] / LOCAL_ORIGIN_STEP) * LOCAL_ORIGIN_STEP
    origin[1] = math.floor(lo[1] / LOCAL_ORIGIN_STEP) * LOCAL_ORIGIN_STEP
    origin[2] = math.floor(lo[2] / LOCAL_ORIGIN_STEP_Z) * LOCAL_ORIGIN_STEP_Z
    return origin


def _metres(points: Any, unit: CrsUnits) -> tuple[npt.NDArray[np.float64], ...]:
    """x, y, z of laspy point records in metres (float64)."""
    return (
        np.asarray(points.x, dtype=np.float64) * unit.horizontal,
        np.asarray(points.y, dtype=np.float64) * unit.horizontal,
        np.asarray(points.z, dtype=np.float64) * unit.vertical,
    )


def _notes(
    unit: CrsUnits, origin: npt.NDArray[np.float64]
) -> tuple[tuple[str, ...], str, npt.NDArray[np.float64] | None]:
    """(notes, frame_id, file_to_cloud) of a cloud read in ``unit`` moved to ``origin``."""
    transform = np.diag([unit.horizontal, unit.horizontal, unit.vertical, 1.0])
    transform[:3, 3] = -origin
    notes = list(unit.notes)
    if not unit.is_metric:
        notes.append(
            f"coordinates converted to metres: x, y from {unit.horizontal_name} (x {unit.horizontal:.10g}), "
            f"z from {unit.vertical_name} (x {unit.vertical:.10g})"
        )
    frame = ""
    if origin.any():
        frame = "las_local({:+.1f},{:+.1f},{:+.1f})".format(*origin)
        notes.append("moved to a local origin (x, y, z) = ({:.1f}, {:.1f}, {:.1f}) m".format(*origin))
    return tuple(notes), frame, None if np.array_equal(transform, np.eye(4)) else transform


def _cloud(
    points: Any, unit: CrsUnits, origin: npt.NDArray[np.float64], fields: Sequence[str] | None = None
) -> PointCloud:
    x, y, z = _metres(points, unit)
    xyz = stack_xyz(x, y, z, origin)
    dims = set(points.point_format.dimension_names)
    out = {
        name: np.array(points[name], dtype=dt)
        for name, dt in _FIELDS
        if name in dims and (fields is None or name in fields)
    }
    notes, frame, transform = _notes(unit, origin)
    return PointCloud(xyz, out, frame_id=frame, file_to_cloud=transform, notes=notes)


def _open_checked(path: Path, units: str | float | None) -> tuple[LasLayout, CrsUnits, Any]:
    """A LAS / LAZ file's layout (every count and offset checked against the file), the units
    its coordinates are read in, and laspy's header."""
    size = file_size(path, "LAS")
    with path.open("rb") as fp:
        layout = check_layout(fp, size)
    return layout, units_of(layout, units), _header(path, layout)


def read_las(path: Path, *, units: str | float | None = None) -> PointCloud:
    """Read a ``.las`` / ``.laz`` file in metres (see the module docstring for units and the origin)."""

    layout, unit, header = _open_checked(path, units)
    n = layout.point_count
    if n == 0:
        return PointCloud(np.empty((0, 3), dtype=np.float32))
    if layout.compressed:
        raw: Any = _laz_points(path, layout)
    else:
        with path.open("rb") as fp:
            fp.seek(layout.offset_to_points)
            raw = fp.read(n * layout.record_length)
    arr = np.frombuffer(raw, dtype=header.point_format.dtype(), count=n)
    points = laspy.PackedPointRecord(arr, header.point_format)
    las = laspy.LasData(header=header, points=points)
    origin = local_origin(*_metres(las, unit))
    cloud = _cloud(las, unit, origin)
    del las, arr, raw
    return cloud


# --------------------------------------------------------------------------- chunks

#: the COPC info VLR: a COPC file is a LAZ 1.4 file whose first VLR is this
_COPC_VLR = ("copc", 1)


def las_chunks(path: Path, *, units: str | float | None = None) -> ChunkedReader:
    """Open a ``.las`` / ``.laz`` file for reading in chunks, the header checked by ``check_layout``
    first (every count and offset against the file) and units as ``read_las`` takes them.

    * LAS: blocks of point records read straight from the file;
    * LAZ: decompressed once, in blocks, by lazrs in a child process (a corrupt chunk that
      aborts the decoder ends the child, not the caller) into a scratch file of records;
    * COPC (LAZ with the COPC VLR): laspy's ``CopcReader`` spatial queries, one xy tile of
      the header's bounds after another, each point in exactly one tile (octree order).

    The local origin is the one-pass reader's, from the points' own bounds (a first scan of
    the records; the LAZ decoder keeps them while decoding). COPC takes the header's bounds
    and checks the points against them while streaming: bounds that do not hold the points
    would give another origin and are reported as corrupt.
    """
    layout, unit, header = _open_checked(path, units)
    n = layout.point_count
    dims = set(header.point_format.dimension_names)
    names = tuple(name for name, _ in _FIELDS if name in dims)
    info = ChunkInfo(n, None, names, float(layout.record_length))
    dtype = header.point_format.dtype()
    reader = ChunkedReader(path, info, lambda c, f: iter(()))
    if n == 0:
        return reader
    copc = any((v.user_id, v.record_id) == _COPC_VLR for v in layout.vlrs)
    if copc:
        mins = np.asarray(header.mins, dtype=np.float64)
        maxs = np.asarray(header.maxs, dtype=np.float64)
        scale = np.array([unit.horizontal, unit.horizontal, unit.vertical])
        origin = local_origin(*(np.array([mins[a], maxs[a]]) * scale[a] for a in range(3)))

        def read_copc(chunk: int, fields: Sequence[str] | None) -> Iterator[PointCloud]:
            lo = np.full(3, np.inf)
            hi = np.full(3, -np.inf)
            got = 0
            for points in _copc_tiles(path, mins, maxs, n, chunk):
                if len(points) == 0:
                    continue
                m = _metres(points, unit)
                for a in range(3):
                    lo[a], hi[a] = min(lo[a], float(m[a].min())), max(hi[a], float(m[a].max()))
                both = [
                    np.array([min(lo[a], mins[a] * scale[a]), max(hi[a], maxs[a] * scale[a])])
                    for a in range(3)
                ]
                if not np.array_equal(local_origin(*both), origin):
                    raise CorruptFileError(
                        f"COPC header bounds {mins.tolist()} .. {maxs.tolist()} do not hold the points "
                        f"(found {lo.tolist()} .. {hi.tolist()} m)"
                    )
                got += len(points)
                yield _cloud(points, unit, origin, fields)
            if got != n:
                raise CorruptFileError(f"COPC header says {n} points but the spatial queries found {got}")

        reader.read = read_copc
        return reader
    if layout.compressed:
        source, offset = _laz_to_scratch(path, layout, reader)
    else:
        source, offset = path, layout.offset_to_points
    lo_hi: list[npt.NDArray[np.float64]] = []

    def read(chunk: int, fields: Sequence[str] | None) -> Iterator[PointCloud]:
        if not lo_hi:  # the one-pass origin needs the points' bounds: a scan of x, y, z first
            lo = np.full(3, np.inf)
            hi = np.full(3, -np.inf)
            for block in record_blocks(source, offset, dtype, n, max(chunk, 1 << 20)):
                m = _metres(_scaled(block, header), unit)
                for a in range(3):
                    lo[a], hi[a] = min(lo[a], float(m[a].min())), max(hi[a], float(m[a].max()))
            lo_hi.append(local_origin(*(np.array([lo[a], hi[a]]) for a in range(3))))
        origin = lo_hi[0]
        for block in record_blocks(source, offset, dtype, n, chunk):
            yield _cloud(_scaled(block, header), unit, origin, fields)

    reader.read = read
    return reader


class _Scaled:
    """Point records as laspy scales them (x = X · scale + offset), without copying them."""

    def __init__(self, block: np.ndarray, header: Any) -> None:
        self.record = laspy.PackedPointRecord(block, header.point_format)
        self.header = header
        self.point_format = header.point_format

    def __getattr__(self, name: str) -> Any:
        if name in ("x", "y", "z"):
            a = "xyz".index(name)
            return self.record[name.upper()] * self.header.scales[a] + self.header.offsets[a]
        return getattr(self.record, name)

    def __getitem__(self, name: str) -> Any:
        return self.record[name]

    def __len__(self) -> int:
        return len(self.record)


def _scaled(block: np.ndarray, header: Any) -> _Scaled:
    return _Scaled(block, header)


def _laz_to_scratch(path: Path, layout: LasLayout, reader: ChunkedReader) -> tuple[Path, int]:
    """Decompress the LAZ points into a scratch file of uncompressed records, in blocks, in a
    child process (``_isolate``: a decoder crash is a CorruptFileError here)."""
    import os
    import tempfile

    vlr = layout.vlr(_LASZIP_USER, _LASZIP_RECORD)
    assert vlr is not None  # checked in check_layout
    try:
        import lazrs  # noqa: F401 - a missing backend is named here, not as a child's error
    except ImportError:
        raise MissingDependencyError(
            "reading LAZ needs the lazrs package; install it with: pip install 'cloud2grid[las]'"
        ) from None
    fd, name = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=".las-records", dir=scratch_dir())
    os.close(fd)
    target = Path(name)
    reader.cleanup.append(target)
    n = layout.point_count
    rec = layout.record_length
    block = max(1, (16 << 20) // rec)

    def fill(_out: memoryview) -> None:
        import lazrs

        with path.open("rb") as fp, target.open("wb") as out:
            fp.seek(layout.offset_to_points)
            dec = lazrs.LasZipDecompressor(fp, vlr.data)
            buf = bytearray(block * rec)
            done = 0
            while done < n:
                m = min(block, n - done)
                view = memoryview(buf)[: m * rec]
                dec.decompress_many(view)
                out.write(view)
                done += m

    timeout = 60.0 + n / 1e6
    try:
        decode_isolated(fill, 1, timeout=timeout, what="LAZ decoder").close()
    except IsolatedDecodeError as exc:
        raise CorruptFileError(f"LAZ point data is truncated or corrupt ({exc})") from None
    return target, 0


def _copc_tiles(
    path: Path, mins: npt.NDArray[np.float64], maxs: npt.NDArray[np.float64], n: int, chunk: int
) -> Iterator[Any]:
    """The points of a COPC file by spatial queries over a grid of xy tiles of about ``chunk``
    points each (if spread evenly); half-open tiles in integer file units, so a point on a
    border belongs to one tile only."""
    from laspy import CopcReader
    from laspy.copc import Bounds

    tiles = max(1, math.ceil(n / max(chunk, 1)))
    nx = max(1, math.ceil(math.sqrt(tiles)))
    ny = max(1, math.ceil(tiles / nx))
    with CopcReader.open(str(path)) as copc:
        scales = np.asarray(copc.header.scales, dtype=np.float64)
        offsets = np.asarray(copc.header.offsets, dtype=np.float64)
        # integer bounds of the data, one unit of slack each way (header bounds are rounded)
        imin = np.floor((mins - offsets) / scales).astype(np.int64) - 1
        imax = np.ceil((maxs - offsets) / scales).astype(np.int64) + 1
        xs = np.linspace(imin[0], imax[0] + 1, nx + 1).round().astype(np.int64)
        ys = np.linspace(imin[1], imax[1] + 1, ny + 1).round().astype(np.int64)
        zlo = mins[2] - 2 * scales[2]
        zhi = maxs[2] + 2 * scales[2]
        for j in range(ny):
            for i in range(nx):
                x0, x1, y0, y1 = int(xs[i]), int(xs[i + 1]), int(ys[j]), int(ys[j + 1])
                if x1 <= x0 or y1 <= y0:
                    continue
                lo = np.array([x0 * scales[0] + offsets[0], y0 * scales[1] + offsets[1], zlo])
                hi = np.array([x1 * scales[0] + offsets[0], y1 * scales[1] + offsets[1], zhi])
                points = copc.query(Bounds(lo, hi))
                px, py = np.asarray(points.X), np.asarray(points.Y)
                keep = (px >= x0) & (px < x1) & (py >= y0) & (py < y1)
                if not keep.all():
                    points.array = points.array[keep]
                yield points
