"""PCD reader (PCL's point cloud data format: ascii, binary and binary_compressed).

The header is parsed and checked here so that every problem gets a specific
message (POINTS vs WIDTH x HEIGHT, missing DATA line, unsupported types,
truncated data). Every size in the header is checked against the file
before anything is allocated: POINTS x the record size against the binary
body, against the LZF block (which expands at most 88-fold) and against the
amount of ascii text. The bodies are decoded here with numpy (binary_compressed
with ``lzf``, the codec pypcd4 depends on, in PCL's field-by-field layout);
ascii with ``numpy.loadtxt``.

Coordinates are metres in the file's frame. Organized clouds (HEIGHT > 1)
keep their ``(HEIGHT, WIDTH)`` shape and NaN points. Every other field is
kept with its stored dtype (``rgb`` stored as ``F 4`` stays packed float32;
fields with COUNT > 1 become (N, COUNT) arrays; ``_`` padding is dropped).
VIEWPOINT ``tx ty tz qw qx qy qz`` becomes ``sensor_pose`` (PCL's default,
identity at the origin, means "sensor at the origin").
"""

from __future__ import annotations

import io
import os
import struct
import tempfile
import warnings
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cloud2grid.core.cloud import PointCloud
from cloud2grid.core.errors import CorruptFileError, UnsupportedDtypeError
from cloud2grid.io.readers._common import XYZ, file_size, missing_xyz, native, pose_from_viewpoint, stack_xyz
from cloud2grid.io.readers.chunked import (
    ChunkedReader,
    ChunkInfo,
    column_blocks,
    line_blocks,
    lzf_to_file,
    record_blocks,
    scratch_dir,
)

__all__ = ["pcd_chunks", "read_pcd"]

_ENCODINGS = ("ascii", "binary", "binary_compressed")
_KEYWORDS = (
    "VERSION",
    "FIELDS",
    "COLUMNS",
    "SIZE",
    "TYPE",
    "COUNT",
    "WIDTH",
    "HEIGHT",
    "VIEWPOINT",
    "POINTS",
    "DATA",
)
_TYPES = {("F", 4), ("F", 8), *((t, s) for t in "UI" for s in (1, 2, 4, 8))}
_MAX_HEADER_LINES = 200
#: bytes read for the header by the chunked reader (200 lines of FIELDS/SIZE/TYPE… fit easily)
_HEADER_BYTES = 1 << 20


@dataclass(frozen=True)
class PcdHeader:
    """A checked PCD header; ``data_offset`` is the byte where the body starts."""

    fields: tuple[str, ...]
    size: tuple[int, ...]
    type: tuple[str, ...]
    count: tuple[int, ...]
    width: int
    height: int
    points: int
    viewpoint: tuple[float, ...]
    encoding: str
    data_offset: int

    @property
    def point_size(self) -> int:
        """Bytes per point in the binary layouts."""
        return sum(s * c for s, c in zip(self.size, self.count, strict=True))


def _ints(key: str, tokens: list[str], minimum: int) -> tuple[int, ...]:
    try:
        values = tuple(int(t) for t in tokens)
    except ValueError:
        raise CorruptFileError(f"PCD header {key} must be integers, got {' '.join(tokens)!r}") from None
    if any(v < minimum for v in values):
        raise CorruptFileError(f"PCD header {key} must be >= {minimum}, got {' '.join(tokens)!r}")
    return values


def _one_int(key: str, tokens: list[str]) -> int:
    if len(tokens) != 1:
        raise CorruptFileError(f"PCD header {key} needs one value, got {' '.join(tokens)!r}")
    return _ints(key, tokens, 0)[0]


def _header_lines(raw: bytes) -> tuple[dict[str, list[str]], int]:
    """Keyword -> tokens for the header lines up to DATA, and the byte offset after DATA."""
    found: dict[str, list[str]] = {}
    pos = 0
    for lineno in range(1, _MAX_HEADER_LINES + 1):
        end = raw.find(b"\n", pos)
        stop = len(raw) if end < 0 else end + 1
        chunk = raw[pos:stop]
        try:
            line = chunk.decode("ascii").strip()
        except UnicodeDecodeError:
            line = None
        if line is not None and (not line or line.startswith("#")):
            if end < 0:
                break
            pos = stop
            continue
        key = line.split()[0].upper() if line else ""
        if line is None or key not in _KEYWORDS:
            shown = repr(chunk[:40]) if line is None else repr(line[:40])
            if not found:
                raise CorruptFileError(f"not a PCD file: line {lineno} is {shown}, expected a PCD header")
            raise CorruptFileError(f"PCD header has no DATA line (line {lineno} is {shown})")
        key = "FIELDS" if key == "COLUMNS" else key  # COLUMNS: the PCD v0.5 name
        if key in found:
            raise CorruptFileError(f"PCD header repeats {key} (line {lineno})")
        found[key] = line.split()[1:]
        if key == "DATA":
            return found, stop
        if end < 0:
            break
        pos = stop
    raise CorruptFileError("PCD header has no DATA line" if found else "not a PCD file: no header")


def parse_header(raw: bytes) -> PcdHeader:
    """Parse and check the header at the start of ``raw`` (the whole file)."""
    h, offset = _header_lines(raw)
    if "FIELDS" not in h or not h["FIELDS"]:
        raise CorruptFileError("PCD header has no FIELDS line")
    names = tuple(h["FIELDS"])
    n = len(names)
    for key in ("SIZE", "TYPE"):
        if key not in h:
            raise CorruptFileError(f"PCD header has no {key} line")
    counts = _ints("COUNT", h["COUNT"], 1) if "COUNT" in h else (1,) * n
    sizes = _ints("SIZE", h["SIZE"], 1)
    types = tuple(t.upper() for t in h["TYPE"])
    for key, values in (("SIZE", sizes), ("TYPE", types), ("COUNT", counts)):
        if len(values) != n:
            raise CorruptFileError(f"PCD header lists {n} FIELDS but {len(values)} {key} values")
    real = [f for f in names if f != "_"]
    if len(set(real)) != len(real):
        dupes = sorted({f for f in real if real.count(f) > 1})
        raise CorruptFileError(f"PCD header repeats field names {dupes}")
    if any(c not in names for c in XYZ):
        raise missing_xyz("PCD header", real)
    for name, t, s, c in zip(names, types, sizes, counts, strict=True):
        if (t, s) not in _TYPES:
            raise UnsupportedDtypeError(
                f"PCD field {name!r} has TYPE {t} SIZE {s}; supported are F 4/8 and U/I 1/2/4/8"
            )
        if name in XYZ and c != 1:
            raise UnsupportedDtypeError(f"PCD coordinate {name!r} has COUNT {c}; need 1")

    height = _one_int("HEIGHT", h["HEIGHT"]) if "HEIGHT" in h else 1
    if "POINTS" in h:
        points = _one_int("POINTS", h["POINTS"])
        width = _one_int("WIDTH", h["WIDTH"]) if "WIDTH" in h else points
    elif "WIDTH" in h:
        width = _one_int("WIDTH", h["WIDTH"])
        points = width * height
    else:
        raise CorruptFileError("PCD header has neither POINTS nor WIDTH")
    if width * height != points:
        raise CorruptFileError(
            f"PCD header says POINTS {points} but WIDTH x HEIGHT = {width} x {height} = {width * height}"
        )

    viewpoint: tuple[float, ...] = (0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0)
    if "VIEWPOINT" in h:
        try:
            viewpoint = tuple(float(v) for v in h["VIEWPOINT"])
        except ValueError:
            viewpoint = ()
        if len(viewpoint) != 7:
            raise CorruptFileError(
                f"PCD VIEWPOINT needs 7 numbers (tx ty tz qw qx qy qz), got {' '.join(h['VIEWPOINT'])!r}"
            )
    encoding = h["DATA"][0].lower() if h["DATA"] else ""
    if encoding not in _ENCODINGS:
        raise CorruptFileError(
            f"unknown PCD DATA encoding {encoding!r}; expected ascii, binary or binary_compressed"
        )
    return PcdHeader(names, sizes, types, counts, width, height, points, viewpoint, encoding, offset)


#: LZF expands at most 88-fold: a 3-byte back reference copies at most 264 bytes
LZF_MAX_RATIO = 88


def _record_dtype(h: PcdHeader) -> np.dtype:
    """The packed little-endian record of one point; a field with COUNT k is a (k,) sub-array."""
    kinds = {"F": "f", "U": "u", "I": "i"}
    parts: list[tuple[str, str] | tuple[str, str, tuple[int]]] = []
    for i, (t, s, c) in enumerate(zip(h.type, h.size, h.count, strict=True)):
        code = f"<{kinds[t]}{s}"
        parts.append((f"f{i}", code) if c == 1 else (f"f{i}", code, (c,)))
    return np.dtype(parts)


def _points_msg(h: PcdHeader, held: str) -> str:
    layout = "ascii" if h.encoding == "ascii" else f"{h.encoding}, {h.point_size} bytes each"
    return f"PCD header says {h.points} points ({layout}) but the data holds {held}"


def _decode_ascii(body: memoryview, h: PcdHeader) -> np.ndarray:
    values = sum(h.count)
    # every value takes at least one character and one separator: check before parsing
    room = (len(body) + 1) // 2
    if h.points * values > room:
        raise CorruptFileError(
            _points_msg(
                h, f"{len(body)} bytes of text, room for at most {room // values} points of {values} values"
            )
        )
    try:
        text = io.StringIO(bytes(body).decode("ascii"))
        data = np.loadtxt(text, dtype=_record_dtype(h), comments="#", ndmin=1)
    except (ValueError, UnicodeDecodeError) as exc:
        raise CorruptFileError(
            f"PCD ascii data does not match the header ({values} values per point): {exc}"
        ) from None
    if len(data) != h.points:
        raise CorruptFileError(_points_msg(h, f"{len(data)} points"))
    return data


def _decode_binary(body: memoryview, h: PcdHeader) -> np.ndarray:
    need = h.points * h.point_size
    have = len(body)
    if have < need or have - need >= h.point_size:
        extra = have % h.point_size
        held = f"{have // h.point_size} points" + (f" and {extra} stray bytes" if extra else "")
        raise CorruptFileError(_points_msg(h, held))
    return np.frombuffer(body, dtype=_record_dtype(h), count=h.points)


def _decode_compressed(body: memoryview, h: PcdHeader) -> np.ndarray:
    """LZF-compressed, field by field (PCL's layout: every point's value(s) of field 0, then field 1 …)."""
    import lzf

    need = h.points * h.point_size
    if len(body) < 8:
        raise CorruptFileError(
            f"PCD binary_compressed data is truncated: {len(body)} bytes where the 8-byte size header belongs"
        )
    compressed, uncompressed = struct.unpack("<II", body[:8])
    if uncompressed != need:
        held = f"{uncompressed // h.point_size} points ({uncompressed} bytes uncompressed, expected {need})"
        raise CorruptFileError(_points_msg(h, held))
    if compressed > len(body) - 8:
        raise CorruptFileError(
            f"PCD binary_compressed data is truncated: the compressed block is {compressed} bytes "
            f"but only {len(body) - 8} bytes follow the header"
        )
    if need > LZF_MAX_RATIO * compressed:
        raise CorruptFileError(
            f"PCD binary_compressed header claims {need} bytes from a {compressed}-byte LZF block, more than "
            f"LZF can expand ({LZF_MAX_RATIO}x): the sizes are corrupt"
        )
    try:
        buf = lzf.decompress(bytes(body[8 : 8 + compressed]), need)
    except ValueError as exc:
        raise CorruptFileError(f"PCD binary_compressed data is corrupt: LZF {exc}") from None
    if buf is None or len(buf) != need:
        got = "more" if buf is None else f"{len(buf)}"
        raise CorruptFileError(
            f"PCD binary_compressed data is corrupt: the LZF block expands to {got} bytes, expected {need}"
        )
    dtype = _record_dtype(h)
    out = np.empty(h.points, dtype=dtype)
    offset = 0
    for i in range(len(h.fields)):
        field = dtype.fields[f"f{i}"][0]  # type: ignore[index]
        out[f"f{i}"] = np.frombuffer(buf, dtype=field, count=h.points, offset=offset)
        offset += field.itemsize * h.points
    return out


def _decode(raw: bytes, h: PcdHeader) -> np.ndarray:
    """The body as a structured array with one column f<i> per header field (sizes checked first)."""
    body = memoryview(raw)[h.data_offset :]
    if h.encoding == "ascii":
        return _decode_ascii(body, h)
    if h.encoding == "binary":
        return _decode_binary(body, h)
    return _decode_compressed(body, h)


#: PCL's OpenNI grabbers write VIEWPOINT 0 0 0 0 1 0 0 (a half turn about x) into camera clouds
#: so that pcl_viewer shows them upright; the points are in the camera optical frame itself
_OPENNI_DISPLAY_FLIP = (0.0, 1.0, 0.0, 0.0)


def _viewpoint_pose(h: PcdHeader) -> tuple[np.ndarray, tuple[str, ...]]:
    """The sensor pose the VIEWPOINT gives, and a note when its orientation is PCL's display flip
    (then only its position is used: the camera looks along the cloud's +z, not away from it)."""
    pose = pose_from_viewpoint(h.viewpoint)
    if tuple(float(v) for v in h.viewpoint[3:]) == _OPENNI_DISPLAY_FLIP:
        pose[:3, :3] = np.eye(3)
        note = "VIEWPOINT orientation 0 1 0 0 is PCL's viewer flip, not the camera's pose: only its position is used"
        return pose, (note,)
    return pose, ()


def _cloud_of(
    data: np.ndarray | dict[str, np.ndarray],
    h: PcdHeader,
    fields: Sequence[str] | None = None,
    shape: tuple[int, int] | None = None,
) -> PointCloud:
    """The cloud of decoded records (one column f<i> per header field): x, y, z and the
    ``fields`` asked for (None = all)."""
    cols = {name: i for i, name in enumerate(h.fields)}
    xyz = stack_xyz(*(data[f"f{cols[c]}"] for c in XYZ))
    out = {
        name: native(data[f"f{i}"])
        for i, name in enumerate(h.fields)
        if name != "_" and name not in XYZ and (fields is None or name in fields)
    }
    pose, notes = _viewpoint_pose(h)
    return PointCloud(xyz, out, shape=shape, sensor_pose=pose, notes=notes)


def read_pcd(path: Path) -> PointCloud:
    """Read a ``.pcd`` file (coordinates in metres, float32; other fields as stored)."""
    file_size(path, "PCD")
    raw = path.read_bytes()
    h = parse_header(raw)
    if h.points == 0:
        return PointCloud(np.empty((0, 3), dtype=np.float32))
    data = _decode(raw, h)
    shape = (h.height, h.width) if h.height > 1 else None
    return _cloud_of(data, h, shape=shape)


def pcd_chunks(path: Path) -> ChunkedReader:
    """Open a ``.pcd`` file for reading in chunks: binary bodies in blocks of records,
    binary_compressed ones decompressed (bounded memory) into a scratch file of PCL's field
    planes read in blocks, ascii ones in blocks of lines. The header and every size in it are
    checked as by ``read_pcd`` before anything is read."""
    size = file_size(path, "PCD")
    with path.open("rb") as fp:
        head = fp.read(_HEADER_BYTES)
    h = parse_header(head)
    dtype = _record_dtype(h)
    _viewpoint_pose(h)  # a bad VIEWPOINT fails before anything is read
    body = size - h.data_offset
    need = h.points * h.point_size
    organized = (h.height, h.width) if h.height > 1 else None
    names = tuple(f for f in h.fields if f not in XYZ and f != "_")
    reader = ChunkedReader(path, ChunkInfo(h.points, organized, names, h.point_size), lambda n, f: iter(()))
    if h.points == 0:
        return reader

    def wanted(fields: Sequence[str] | None) -> list[str]:
        return [
            f"f{i}"
            for i, name in enumerate(h.fields)
            if name in XYZ or (name != "_" and (fields is None or name in fields))
        ]

    if h.encoding == "binary":
        if body < need or body - need >= h.point_size:
            extra = body % h.point_size
            held = f"{body // h.point_size} points" + (f" and {extra} stray bytes" if extra else "")
            raise CorruptFileError(_points_msg(h, held))

        def read_binary(n: int, fields: Sequence[str] | None) -> Iterator[PointCloud]:
            for block in record_blocks(path, h.data_offset, dtype, h.points, n):
                yield _cloud_of(block, h, fields)

        reader.read = read_binary
        return reader
    if h.encoding == "binary_compressed":
        with path.open("rb") as fp:
            fp.seek(h.data_offset)
            sizes = fp.read(8)
        if len(sizes) < 8:
            raise CorruptFileError(
                f"PCD binary_compressed data is truncated: {len(sizes)} bytes where the 8-byte size header belongs"
            )
        compressed, uncompressed = struct.unpack("<II", sizes)
        if uncompressed != need:
            held = (
                f"{uncompressed // h.point_size} points ({uncompressed} bytes uncompressed, expected {need})"
            )
            raise CorruptFileError(_points_msg(h, held))
        if compressed > body - 8:
            raise CorruptFileError(
                f"PCD binary_compressed data is truncated: the compressed block is {compressed} bytes "
                f"but only {body - 8} bytes follow the header"
            )
        if need > LZF_MAX_RATIO * compressed:
            raise CorruptFileError(
                f"PCD binary_compressed header claims {need} bytes from a {compressed}-byte LZF block, more than "
                f"LZF can expand ({LZF_MAX_RATIO}x): the sizes are corrupt"
            )
        planes: list[Path] = []

        def read_compressed(n: int, fields: Sequence[str] | None) -> Iterator[PointCloud]:
            if not planes:
                fd, name = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=".planes", dir=scratch_dir())
                os.close(fd)
                target = Path(name)
                reader.cleanup.append(target)
                with path.open("rb") as src:
                    src.seek(h.data_offset + 8)
                    lzf_to_file(src, compressed, uncompressed, target)
                planes.append(target)
            for block in column_blocks(planes[0], dtype, h.points, n, wanted(fields)):
                yield _cloud_of(block, h, fields)

        reader.read = read_compressed
        return reader

    def read_ascii(n: int, fields: Sequence[str] | None) -> Iterator[PointCloud]:
        got = 0
        for _line, text in line_blocks(path, h.data_offset):
            try:
                with warnings.catch_warnings():
                    warnings.filterwarnings("ignore", message="loadtxt: input contained no data")
                    data = np.loadtxt(io.StringIO(text), dtype=dtype, comments="#", ndmin=1)
            except ValueError as exc:
                raise CorruptFileError(
                    f"PCD ascii data does not match the header ({sum(h.count)} values per point): {exc}"
                ) from None
            got += len(data)
            if got > h.points:
                raise CorruptFileError(_points_msg(h, f"more than {h.points} points"))
            for a in range(0, len(data), n):
                yield _cloud_of(data[a : a + n], h, fields)
        if got != h.points:
            raise CorruptFileError(_points_msg(h, f"{got} points"))

    reader.read = read_ascii
    return reader
