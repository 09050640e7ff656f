"""PCD reader (PCL's point cloud data format: ascii, binary and binary_compressed).

The header is parsed and checked here so that every problem gets a specific
message (POINTS vs WIDTH x HEIGHT, missing DATA line, unsupported types,
truncated data); the binary and LZF-compressed bodies are decoded by
``pypcd4``, ascii bodies with ``numpy.loadtxt`` (pypcd4's ascii parser
insists on single spaces and returns a 0-d array for one point).

Coordinates are metres in the file's frame. Organized clouds (HEIGHT > 1)
keep their ``(HEIGHT, WIDTH)`` shape and NaN points. Every other field is
kept with its stored dtype (``rgb`` stored as ``F 4`` stays packed float32;
fields with COUNT > 1 become (N, COUNT) arrays; ``_`` padding is dropped).
VIEWPOINT ``tx ty tz qw qx qy qz`` becomes ``sensor_pose`` (PCL's default,
identity at the origin, means "sensor at the origin").
"""

from __future__ import annotations

import io
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Literal, cast

import numpy as np
from pypcd4.pypcd4 import Encoding, MetaData
from pypcd4.pypcd4 import PointCloud as PcdCloud

from cloud2grid.core.cloud import PointCloud
from cloud2grid.core.errors import CorruptFileError, UnsupportedDtypeError
from cloud2grid.io.readers._common import XYZ, file_size, missing_xyz, native, pose_from_viewpoint, stack_xyz

__all__ = ["read_pcd"]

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


def _pypcd4_metadata(h: PcdHeader) -> MetaData:
    # Columns are renamed f0, f1, ... so that any field name (and "_" padding)
    # survives pypcd4's header round trip unchanged.
    return MetaData(
        fields=tuple(f"f{i}" for i in range(len(h.fields))),
        size=h.size,
        type=cast(tuple[Literal["F", "U", "I"], ...], h.type),
        count=h.count,
        points=h.points,
        width=h.width,
        height=h.height,
        viewpoint=cast(tuple[float, float, float, float, float, float, float], h.viewpoint),
        data=Encoding(h.encoding),
    )


def _points_msg(h: PcdHeader, held: str) -> str:
    layout = "ascii" if h.encoding == "ascii" else f"{h.encoding}, {h.point_size} bytes each"
    return f"PCD header says {h.points} points ({layout}) but the data holds {held}"


def _decode(raw: bytes, h: PcdHeader) -> np.ndarray:
    """The body as a structured array with columns f<i> / f<i>__<k> (pypcd4's layout)."""
    meta = _pypcd4_metadata(h)
    dtype = meta.build_dtype()
    body = memoryview(raw)[h.data_offset :]
    if h.points == 0:
        return np.empty(0, dtype)
    if h.encoding == "ascii":
        try:
            text = io.StringIO(bytes(body).decode("ascii"))
            data = np.loadtxt(text, dtype=dtype, comments="#", ndmin=1)
        except (ValueError, UnicodeDecodeError) as exc:
            n_values = sum(h.count)
            raise CorruptFileError(
                f"PCD ascii data does not match the header ({n_values} values per point): {exc}"
            ) from None
        if len(data) != h.points:
            raise CorruptFileError(_points_msg(h, f"{len(data)} points"))
        return data
    need = h.points * h.point_size
    if h.encoding == "binary":
        have = len(body)
        if have < need or have - need >= h.point_size:
            extra = have % h.point_size
            held = f"{have // h.point_size} points" + (f" and {extra} stray bytes" if extra else "")
            raise CorruptFileError(_points_msg(h, held))
    else:
        if len(body) < 8:
            raise CorruptFileError(
                f"PCD binary_compressed data is truncated: {len(body)} bytes where the 8-byte size header belongs"
            )
        compressed, uncompressed = struct.unpack("<II", body[:8])
        if uncompressed != need:
            held = (
                f"{uncompressed // h.point_size} points ({uncompressed} bytes uncompressed, expected {need})"
            )
            raise CorruptFileError(_points_msg(h, held))
        if compressed > len(body) - 8:
            raise CorruptFileError(
                f"PCD binary_compressed data is truncated: the compressed block is {compressed} bytes "
                f"but only {len(body) - 8} bytes follow the header"
            )
    stream = io.BytesIO(b"".join((meta.compose_header().encode("ascii"), body)))
    try:
        cloud = PcdCloud.from_fileobj(cast(io.BufferedReader, stream))
    except Exception as exc:  # lzf reports corrupt blocks as ValueError or returns None (TypeError)
        raise CorruptFileError(f"PCD {h.encoding} data is corrupt: {type(exc).__name__}: {exc}") from None
    data = np.asarray(cloud.pc_data)
    if len(data) != h.points:  # cannot happen after the size checks; kept as a guard on pypcd4
        raise CorruptFileError(_points_msg(h, f"{len(data)} points"))
    return data


def read_pcd(path: Path) -> PointCloud:
    """Read a ``.pcd`` file (coordinates in metres, float32; other fields as stored)."""
    file_size(path, "PCD")
    raw = path.read_bytes()
    h = parse_header(raw)
    data = _decode(raw, h)
    cols = {name: i for i, name in enumerate(h.fields)}
    xyz = stack_xyz(*(data[f"f{cols[c]}"] for c in XYZ))
    fields: dict[str, np.ndarray] = {}
    for i, (name, count) in enumerate(zip(h.fields, h.count, strict=True)):
        if name == "_" or name in XYZ:
            continue
        if count == 1:
            fields[name] = native(data[f"f{i}"])
        else:
            fields[name] = native(np.stack([data[f"f{i}__{k:04d}"] for k in range(count)], axis=1))
    shape = (h.height, h.width) if h.height > 1 else None
    return PointCloud(xyz, fields, shape=shape, sensor_pose=pose_from_viewpoint(h.viewpoint))
