"""PLY reader (ascii, binary_little_endian, binary_big_endian) built on ``plyfile``.

Points are the ``vertex`` element; its x, y, z properties (any numeric type)
become float32 coordinates in metres, every other scalar vertex property
(``red``/``green``/``blue``, ``intensity``, ``label``, normals …) becomes a
field with its stored type in native byte order. List properties of the
vertex element and other elements (faces, edges) are ignored.

plyfile parses ascii bodies line by line in Python (about 5 µs a point), so
an ascii file whose only element is ``vertex`` with scalar properties is
parsed with ``numpy.loadtxt`` instead; any failure there falls back to
plyfile, which then reports the exact row and property.
"""

from __future__ import annotations

import io
import warnings
from pathlib import Path

import numpy as np
import plyfile

from cloud2grid.core.cloud import PointCloud
from cloud2grid.core.errors import CorruptFileError, MissingFieldsError, UnsupportedDtypeError
from cloud2grid.io.readers._common import XYZ, file_size, split_structured

__all__ = ["read_ply"]


_HEADER_SNIFF = 1 << 16
_MAX_FAST_BYTES = 512 << 20  # the ascii fast path holds the file and its text in memory
_PLY_TYPES = {
    **{t: t for t in ("int8", "uint8", "int16", "uint16", "int32", "uint32", "float32", "float64")},
    "char": "int8",
    "uchar": "uint8",
    "short": "int16",
    "ushort": "uint16",
    "int": "int32",
    "uint": "uint32",
    "float": "float32",
    "double": "float64",
}


def _ascii_vertices(raw: bytes) -> np.ndarray | None:
    """Vertices of a vertex-only ascii PLY parsed with numpy, or None to leave it to plyfile."""
    end = raw.find(b"end_header", 0, _HEADER_SNIFF)
    if end < 0 or not raw.startswith(b"ply"):
        return None
    body = raw.find(b"\n", end) + 1
    if body == 0:
        return None
    count = -1
    props: list[tuple[str, str]] = []
    for line in raw[:end].decode("ascii", "replace").splitlines()[1:]:
        words = line.split()
        if not words or words[0] in ("comment", "obj_info"):
            continue
        if words[0] == "format":
            if words[1:2] != ["ascii"]:
                return None
        elif words[0] == "element":
            if count >= 0 or len(words) != 3 or words[1] != "vertex" or not words[2].isdigit():
                return None
            count = int(words[2])
        elif words[0] == "property" and count >= 0 and len(words) == 3 and words[1] in _PLY_TYPES:
            props.append((words[2], _PLY_TYPES[words[1]]))
        else:
            return None
    if count < 0 or not props or len({n for n, _ in props}) != len(props):
        return None
    if count == 0:
        return np.empty(0, dtype=np.dtype(props))
    try:
        text = io.StringIO(raw[body:].decode("ascii"))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # "input line contained no data": we check the count
            data = np.loadtxt(text, dtype=np.dtype(props), comments=None, max_rows=count, ndmin=1)
    except (ValueError, UnicodeDecodeError):
        return None
    return data if len(data) == count else None


_SIZES = {name: np.dtype(t).itemsize for name, t in _PLY_TYPES.items()}


def check_counts(raw: bytes, size: int) -> None:
    """Refuse element counts the file cannot hold, before plyfile or numpy allocate for them.

    Binary rows take at least the bytes of their scalar properties plus one count per list
    property; ascii rows at least two characters per property ("0 "). A header this function
    cannot follow is left to plyfile, which reports it.
    """
    end = raw.find(b"end_header", 0, _HEADER_SNIFF)
    if end < 0 or not raw.startswith(b"ply"):
        return
    nl = raw.find(b"\n", end)
    body = size - (nl + 1 if nl >= 0 else size)
    fmt = None
    elements: list[tuple[str, int, int]] = []  # name, count, minimum bytes per row
    has_list = False
    for line in raw[:end].decode("ascii", "replace").splitlines()[1:]:
        words = line.split()
        if not words or words[0] in ("comment", "obj_info"):
            continue
        if words[0] == "format" and len(words) >= 2:
            fmt = words[1]
        elif words[0] == "element" and len(words) == 3 and words[2].isdigit():
            elements.append((words[1], int(words[2]), 0))
        elif words[0] == "property" and elements:
            name, count, row = elements[-1]
            if len(words) == 5 and words[1] == "list" and words[2] in _SIZES:
                row += 2 if fmt == "ascii" else _SIZES[words[2]]
                has_list = True
            elif len(words) == 3 and words[1] in _SIZES:
                row += 2 if fmt == "ascii" else _SIZES[words[1]]
            else:
                return
            elements[-1] = (name, count, row)
        else:
            return
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        return
    need = sum(count * max(row, 1) for _, count, row in elements) - (1 if fmt == "ascii" else 0)
    if need > body:
        if len(elements) == 1 and fmt != "ascii" and not has_list:
            name, count, row = elements[0]
            raise CorruptFileError(
                f"PLY header says {count} {name} elements ({fmt}, {row} bytes each) but the data holds {body // row}"
            )
        listed = ", ".join(f"{count} {name}" for name, count, _ in elements)
        raise CorruptFileError(
            f"PLY header says {listed} elements, at least {need} bytes of {fmt} data, but the file holds {body}"
        )


def _element_desc(elt: plyfile.PlyElement, fmt: str) -> str:
    props = list(elt.properties)
    if fmt != "ascii" and all(not isinstance(p, plyfile.PlyListProperty) for p in props):
        size = sum(np.dtype(p.dtype()).itemsize for p in props)
        return f"{fmt}, {size} bytes each"
    return fmt


def _format_name(path: Path) -> str:
    """The ``format`` keyword of the header (plyfile does not keep it on the element)."""
    with path.open("rb") as fp:
        for line in fp.read(4096).split(b"\n")[:8]:
            if line.startswith(b"format ") and len(line.split()) > 1:
                return line.split()[1].decode("ascii", "replace")
    return "ply"


def read_ply(path: Path) -> PointCloud:
    """Read a ``.ply`` file's vertices (coordinates in metres, float32; other properties as stored)."""
    size = file_size(path, "PLY")
    with path.open("rb") as fp:
        check_counts(fp.read(_HEADER_SNIFF), size)
    if size <= _MAX_FAST_BYTES:
        with path.open("rb") as fp:
            start = fp.read(128)
        if start.startswith(b"ply") and b"format ascii" in start:
            fast = _ascii_vertices(path.read_bytes())
            if fast is not None:
                return _vertex_cloud(fast, set())
    try:
        ply = plyfile.PlyData.read(str(path), mmap="c")
    except plyfile.PlyHeaderParseError as exc:
        raise CorruptFileError(f"bad PLY header: {exc}") from None
    except plyfile.PlyElementParseError as exc:
        elt = exc.element
        if elt is None:
            raise CorruptFileError(f"bad PLY data: {exc}") from None
        fmt = _format_name(path)
        if exc.message == "early end-of-file":
            raise CorruptFileError(
                f"PLY header says {elt.count} {elt.name} elements ({_element_desc(elt, fmt)}) "
                f"but the data holds {exc.row}"
            ) from None
        where = f"{elt.name} row {exc.row}" + (
            f", property {exc.prop.name!r}" if exc.prop is not None else ""
        )
        raise CorruptFileError(f"PLY {fmt} data is malformed at {where}: {exc.message}") from None
    names = [e.name for e in ply.elements]
    if "vertex" not in names:
        raise MissingFieldsError(
            f"PLY has no 'vertex' element (elements found: {', '.join(names) or 'none'})"
        )
    vertex = ply["vertex"]
    lists = {p.name for p in vertex.properties if isinstance(p, plyfile.PlyListProperty)}
    data = vertex.data
    if not isinstance(data, np.ndarray) or data.dtype.names is None:
        raise CorruptFileError("PLY vertex element holds no property data")
    cloud = _vertex_cloud(data, lists)
    del data, vertex, ply  # release the memory map (the cloud holds copies)
    return cloud


def _vertex_cloud(data: np.ndarray, lists: set[str]) -> PointCloud:
    """Check the vertex properties and split them into coordinates and fields."""
    for c in XYZ:
        if c in lists:
            raise UnsupportedDtypeError(f"PLY vertex property {c!r} is a list; need a scalar number")
    present = [n for n in data.dtype.names or () if n not in lists]
    if any(c not in present for c in XYZ):
        missing = "/".join(c for c in XYZ if c not in present)
        raise MissingFieldsError(
            f"PLY vertex element has no {missing} properties (properties found: {', '.join(present) or 'none'})"
        )
    xyz, fields = split_structured(data, "PLY", skip=lists)
    return PointCloud(xyz, fields)
