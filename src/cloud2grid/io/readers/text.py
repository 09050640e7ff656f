"""Plain-text point reader (``.xyz``, ``.csv``, ``.txt``), parsed with ``numpy.loadtxt``.

One point per line, values separated by whitespace or commas (decided by
the first data line), ``#`` starts a comment. An optional first line of
names (e.g. ``x,y,z,intensity``; CloudCompare's ``//X,Y,Z`` works too) names
the columns: the columns called x, y, z (any case) are the coordinates,
the others become float64 fields under their (lower-cased) names. Without
names, columns 0-2 are x, y, z in metres, column 3 is ``intensity`` and
further columns are ``c4``, ``c5`` … (the same convention as the NPY reader).
A header whose names include none of x, y, z (``a,b,c``) is refused rather than
taken as coordinates; the ``fields`` option (``--fields x,y,z,_``) names the
columns instead of, or over, a header line.
"""

from __future__ import annotations

import io
import warnings
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cloud2grid.core.cloud import PointCloud
from cloud2grid.core.errors import ConfigError, CorruptFileError, MissingFieldsError
from cloud2grid.io.readers._common import XYZ, file_size, stack_xyz
from cloud2grid.io.readers.chunked import ChunkedReader, ChunkInfo, line_blocks

__all__ = ["read_text", "text_chunks"]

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


@dataclass(frozen=True)
class _Layout:
    """How the text is laid out: delimiter, lines to skip, column names and the x, y, z columns."""

    delimiter: str | None
    skip: int
    header: list[str] | None
    names: list[str]
    cols: list[int]


def _layout(text: str, fields: str | Sequence[str] | None = None) -> _Layout | None:
    """The layout from the start of the text (None: no content line); ``fields`` names the columns."""
    first = _first_content_line(text)
    if first is None:
        return None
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
    k = len(header) if header is not None else len(tokens)
    if fields is not None:
        from cloud2grid.io.readers.kitti import parse_fields

        given = list(parse_fields(fields))
        if len(given) != k:
            raise ConfigError(
                f"fields {','.join(given)} names {len(given)} columns but the text rows have {k}"
            )
        names = [n if n != "_" else f"_{j}" for j, n in enumerate(given)]
    else:
        names = _column_names(header, k)
    if k < 3:
        raise MissingFieldsError(f"text data has {k} columns ({', '.join(names)}); need at least 3: x, y, z")
    if all(c in names for c in XYZ):
        cols = [names.index(c) for c in XYZ]
    elif header is not None and any(c in names for c in XYZ):
        missing = "/".join(c for c in XYZ if c not in names)
        raise MissingFieldsError(f"text header has no {missing} column (columns found: {', '.join(names)})")
    elif header is not None:  # names, but none of them x, y, z: guessing would be silent
        raise MissingFieldsError(
            f"the text header names the columns {', '.join(names)}, none of them x, y or z; name them in the "
            "header, drop the header line (columns 1-3 are then x, y, z) or pass --fields x,y,z,..."
        )
    else:
        cols = [0, 1, 2]
    return _Layout(delimiter, skip, header, names, cols)


def _parse(text: str, lay: _Layout, skip: int) -> np.ndarray:
    try:
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message="loadtxt: input contained no data")
            data = np.loadtxt(
                io.StringIO(text), delimiter=lay.delimiter, comments="#", skiprows=skip, ndmin=2
            )
    except ValueError as exc:
        msg = str(exc)
        problem = "non-numeric value" if "could not convert" in msg else "malformed rows"
        raise CorruptFileError(f"{problem} in the text data ({msg})") from None
    k = len(lay.names)
    if data.size == 0:
        return np.empty((0, k))
    if data.shape[1] != k:
        if lay.header is not None:
            raise CorruptFileError(f"the header names {k} columns but the data rows have {data.shape[1]}")
        raise CorruptFileError(f"malformed rows in the text data (rows of {k} and {data.shape[1]} values)")
    return data


def _cloud(data: np.ndarray, lay: _Layout, fields: Sequence[str] | None = None) -> PointCloud:
    c = lay.cols
    xyz = stack_xyz(data[:, c[0]], data[:, c[1]], data[:, c[2]])
    out = {
        name: np.ascontiguousarray(data[:, j])
        for j, name in enumerate(lay.names)
        if j not in c and not name.startswith("_") and (fields is None or name in fields)
    }
    return PointCloud(xyz, out)


def read_text(path: Path, *, fields: str | Sequence[str] | None = None) -> PointCloud:
    """Read a whitespace- or comma-separated text file of points (see the module docstring).

    ``fields`` names the columns (``x,y,z,intensity``; ``_`` skips one), over a header line.
    """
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
    lay = _layout(text, fields)
    if lay is None:
        return PointCloud(np.empty((0, 3), dtype=np.float32))
    return _cloud(_parse(text, lay, lay.skip), lay)


def text_chunks(path: Path, *, fields: str | Sequence[str] | None = None) -> ChunkedReader:
    """Open a text file of points for reading in blocks of whole lines; the layout (delimiter,
    header line, columns) comes from its first content line (or ``fields``), as for ``read_text``."""
    size = file_size(path, "text", empty_ok=True)
    with path.open("rb") as fp:
        head = fp.read(_SNIFF)
    nul = head.find(b"\x00")
    if nul >= 0:
        raise CorruptFileError(f"not a text file: binary data (NUL byte at offset {nul})")
    cut = head.rfind(b"\n") if len(head) == _SNIFF else len(head)
    lay = _layout(head[: max(cut, 0)].decode("utf-8", errors="replace"), fields)
    others = () if lay is None else tuple(n for j, n in enumerate(lay.names) if j not in lay.cols)
    info = ChunkInfo(None, None, others, 0.0 if size == 0 else 30.0)

    def read(n: int, keep: Sequence[str] | None) -> Iterator[PointCloud]:
        layout = lay
        skip = 0 if layout is None else layout.skip
        for _line, text in line_blocks(path):
            if layout is None:
                layout = _layout(text, fields)
                if layout is None:
                    continue
                skip = layout.skip
            data = _parse(text, layout, skip)
            skip = 0
            for a in range(0, len(data), n):
                yield _cloud(data[a : a + n], layout, keep)

    return ChunkedReader(path, info, read)
