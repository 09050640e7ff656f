"""Plain-text point reader (``.xyz``, ``.csv``, ``.txt``), parsed with ``numpy.loadtxt``.

One point per line, values separated by whitespace or commas (decided by
the first data line), ``#`` starts a comment. An optional first line of
names (e.g. ``x,y,z,intensity``; CloudCompare's ``//X,Y,Z`` works too) names
the columns: the columns called x, y, z (any case) are the coordinates,
the others become float64 fields under their (lower-cased) names. Without
names, columns 0-2 are x, y, z in metres, column 3 is ``intensity`` and
further columns are ``c4``, ``c5`` … (the same convention as the NPY reader).
"""

from __future__ import annotations

import io
import warnings
from pathlib import Path

import numpy as np

from cloud2grid.core.cloud import PointCloud
from cloud2grid.core.errors import CorruptFileError, MissingFieldsError
from cloud2grid.io.readers._common import XYZ, file_size, stack_xyz

__all__ = ["read_text"]

_SNIFF = 1 << 16


def _is_number(token: str) -> bool:
    try:
        float(token)
    except ValueError:
        return False
    return True


def _tokens(line: str, delimiter: str | None) -> list[str]:
    if delimiter is None:
        return line.split()
    return [t.strip() for t in line.split(delimiter)]


def _first_content_line(text: str) -> tuple[int, str] | None:
    """(0-based index, content without comment) of the first line that is not blank or a comment."""
    start = 0
    index = 0
    while start < len(text):
        end = text.find("\n", start)
        end = len(text) if end < 0 else end
        content = text[start:end].split("#", 1)[0].strip()
        if content:
            return index, content
        start = end + 1
        index += 1
    return None


def _column_names(header: list[str] | None, k: int) -> list[str]:
    if header is None:
        return [*XYZ, *("intensity" if j == 3 else f"c{j}" for j in range(3, k))][:k]
    names = [h.strip().strip("\"'").lower() for h in header]
    if names and names[0].startswith("//"):
        names[0] = names[0][2:]
    out: list[str] = []
    for j, name in enumerate(names):
        name = name or f"c{j}"
        out.append(name if name not in out else f"{name}_{j}")
    return out


def read_text(path: Path) -> PointCloud:
    """Read a whitespace- or comma-separated text file of points (see the module docstring)."""
    file_size(path, "text", empty_ok=True)
    raw = path.read_bytes()
    nul = raw.find(b"\x00", 0, _SNIFF)
    if nul >= 0:
        raise CorruptFileError(f"not a text file: binary data (NUL byte at offset {nul})")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise CorruptFileError(f"not a text file: invalid UTF-8 at byte {exc.start}") from None
    del raw
    first = _first_content_line(text)
    if first is None:
        return PointCloud(np.empty((0, 3), dtype=np.float32))
    index, line = first
    delimiter = "," if "," in line else None
    tokens = _tokens(line, delimiter)
    numeric = [_is_number(t) for t in tokens]
    if all(numeric):
        header, skip = None, index
    elif not any(numeric):
        header, skip = tokens, index + 1
    else:
        raise CorruptFileError(
            f"line {index + 1} mixes numbers and names, so it is neither data nor a header: {line[:80]!r}"
        )
    try:
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message="loadtxt: input contained no data")
            data = np.loadtxt(io.StringIO(text), delimiter=delimiter, comments="#", skiprows=skip, ndmin=2)
    except ValueError as exc:
        msg = str(exc)
        problem = "non-numeric value" if "could not convert" in msg else "malformed rows"
        raise CorruptFileError(f"{problem} in the text data ({msg})") from None
    k = len(header) if header is not None else data.shape[1]
    if data.size == 0:
        data = np.empty((0, k))
    elif header is not None and data.shape[1] != k:
        raise CorruptFileError(f"the header names {k} columns but the data rows have {data.shape[1]}")
    names = _column_names(header, k)
    if k < 3:
        raise MissingFieldsError(f"text data has {k} columns ({', '.join(names)}); need at least 3: x, y, z")
    if all(c in names for c in XYZ):
        cols = [names.index(c) for c in XYZ]
    elif header is not None and any(c in names for c in XYZ):
        missing = "/".join(c for c in XYZ if c not in names)
        raise MissingFieldsError(f"text header has no {missing} column (columns found: {', '.join(names)})")
    else:
        cols = [0, 1, 2]
    xyz = stack_xyz(data[:, cols[0]], data[:, cols[1]], data[:, cols[2]])
    fields = {name: np.ascontiguousarray(data[:, j]) for j, name in enumerate(names) if j not in cols}
    return PointCloud(xyz, fields)
