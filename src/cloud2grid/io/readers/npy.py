"""NumPy ``.npy`` / ``.npz`` reader (never unpickles: ``allow_pickle=False``).

Accepted arrays (coordinates in metres):

* plain (N, k) float or integer arrays with k >= 3: columns 0-2 are x, y, z,
  column 3 (if any) is ``intensity``, further columns are ``c4``, ``c5`` …;
  an (H, W, k) array is an organized cloud of shape (H, W);
* structured arrays with ``x``, ``y``, ``z`` fields (other fields are kept);
  a 2-D structured array is organized.

An ``.npz`` archive holds the points in the array named ``xyz`` or
``points``, or in its only array. Other numeric arrays with one row per
point (e.g. ``labels`` of shape (N,) or (N, 1)) become fields under their
names; arrays of other lengths are ignored. The format is detected from the
file's magic bytes, so the suffix may be either.
"""

from __future__ import annotations

import math
import tokenize
import warnings
import zipfile
import zlib
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import IO

import numpy as np

from cloud2grid.core.cloud import PointCloud
from cloud2grid.core.errors import CorruptFileError, MissingFieldsError, UnsupportedDtypeError
from cloud2grid.io.readers._common import file_size, native, split_structured, stack_xyz
from cloud2grid.io.readers.chunked import ChunkedReader, ChunkInfo

__all__ = ["NpzArchive", "cloud_from_array", "load_array", "npy_chunks", "read_npy"]

_NPY_MAGIC = b"\x93NUMPY"
_ZIP_MAGIC = b"PK"  # local file header, or end of central directory for an empty archive
_NUMERIC = "fiu"


#: longest NPY header accepted (numpy's own limit is 10000 bytes; it reads the header first)
MAX_HEADER_BYTES = 1 << 16


def _header(fp: IO[bytes], what: str) -> tuple[tuple[int, ...], np.dtype]:
    """Read an NPY header from ``fp``; returns (shape, dtype) and leaves ``fp`` at the data."""
    shape, dtype, _fortran = _header_order(fp, what)
    return shape, dtype


def _header_order(fp: IO[bytes], what: str) -> tuple[tuple[int, ...], np.dtype, bool]:
    """``_header`` and whether the array is stored in Fortran (column) order."""
    start = fp.tell()
    head = fp.read(12)
    if len(head) >= 10 and head[:6] == _NPY_MAGIC:
        n = int.from_bytes(head[8:10], "little") if head[6] == 1 else int.from_bytes(head[8:12], "little")
        if n > MAX_HEADER_BYTES:  # numpy would allocate and read all of it before its own check
            raise CorruptFileError(f"bad NPY header in {what}: it says it is {n} bytes long")
    fp.seek(start)
    try:
        with warnings.catch_warnings():  # numpy warns about headers it had to repair (Python 2 files)
            warnings.filterwarnings("ignore", "Reading `.npy` or `.npz` file required additional header")
            version = np.lib.format.read_magic(fp)
            if version == (1, 0):
                shape, fortran, dtype = np.lib.format.read_array_header_1_0(fp)
            elif version in ((2, 0), (3, 0)):  # 3.0 differs only in allowing UTF-8 field names
                shape, fortran, dtype = np.lib.format.read_array_header_2_0(fp)
            else:
                raise CorruptFileError(
                    f"bad NPY header in {what}: unknown format version {version[0]}.{version[1]}"
                )
            dtype = np.dtype(dtype)
    except (ValueError, TypeError, SyntaxError, OverflowError, RecursionError, tokenize.TokenError) as exc:
        # numpy parses the header dict with ast / tokenize: any of these means a damaged header
        raise CorruptFileError(f"bad NPY header in {what}: {type(exc).__name__}: {exc}") from None
    except (EOFError, zipfile.BadZipFile, zlib.error) as exc:
        raise CorruptFileError(f"{what} is truncated or corrupt: {exc}") from None
    return tuple(int(s) for s in shape), dtype, bool(fortran)


def _field_dtype(dtype: np.dtype) -> bool:
    """Whether an NPZ array of this dtype can be a per-point field beside the points (plain
    numbers or booleans)."""
    return not (dtype.hasobject or dtype.names is not None or dtype.kind not in _NUMERIC + "b")


def _check_dtype(dtype: np.dtype, what: str) -> None:
    if dtype.hasobject:
        raise UnsupportedDtypeError(
            f"{what} holds Python objects (dtype {dtype}); need float or integer numbers"
        )
    if dtype.names is None and dtype.kind not in _NUMERIC:
        kind = {"b": "boolean", "c": "complex", "U": "text", "S": "bytes", "V": "raw bytes"}.get(
            dtype.kind, dtype.kind
        )
        raise UnsupportedDtypeError(f"{what} has dtype {dtype} ({kind}); need float or integer numbers")


def _check_size(shape: tuple[int, ...], dtype: np.dtype, available: int, what: str) -> None:
    need = math.prod(shape) * dtype.itemsize  # Python ints: a lying shape cannot overflow
    if available < need:
        row = math.prod(shape[1:]) * dtype.itemsize or 1
        raise CorruptFileError(
            f"{what} header says shape {shape} of {dtype} ({need} bytes) but the file holds {available} bytes "
            f"({available // row} of {shape[0] if shape else 1} rows): truncated"
        )


#: columns a plain points array may have: x, y, z and per-point values (each becomes a field; an
#: empty array's header can name billions of columns without the file holding a byte of them)
MAX_COLUMNS = 1024


def _check_columns(shape: tuple[int, ...], what: str) -> None:
    if len(shape) not in (2, 3) or shape[-1] < 3:
        raise MissingFieldsError(
            f"{what} has shape {shape}; need (N, k) or (H, W, k) with k >= 3 columns x, y, z[, intensity, ...]"
        )
    if shape[-1] > MAX_COLUMNS:
        raise MissingFieldsError(
            f"{what} has shape {shape}: {shape[-1]} values per point; a points array has x, y, z and at most "
            f"{MAX_COLUMNS - 3} more columns"
        )


#: deflate expands at most 1032-fold (plus a little for headers)
DEFLATE_MAX_RATIO = 1032


class NpzArchive:
    """An ``.npz`` whose member sizes are checked against the archive before anything is read.

    A zip directory can declare a member of any size; numpy allocates the declared array
    before reading it. Here a stored member must be exactly as large as declared, a deflated
    one at most ``DEFLATE_MAX_RATIO`` times its compressed size, every member must lie inside
    the file, and the array header's shape must fit the member. Other compressions (numpy never
    writes them) are refused.
    """

    def __init__(self, path: Path) -> None:
        self.path = path
        self.size = path.stat().st_size
        try:
            self._zf = zipfile.ZipFile(path)
        except Exception as exc:  # zipfile raises a dozen kinds on a damaged directory
            raise CorruptFileError(f"not a valid NPZ archive: {type(exc).__name__}: {exc}") from None
        self.infos: dict[str, zipfile.ZipInfo] = {}
        for i in self._zf.infolist():
            if i.filename and not i.is_dir():
                self.infos[i.filename.removesuffix(".npy")] = i

    def __enter__(self) -> NpzArchive:
        return self

    def __exit__(self, *exc: object) -> None:
        self._zf.close()

    def _check_member(self, name: str) -> zipfile.ZipInfo:
        info = self.infos[name]
        what = f"NPZ array {name!r}"
        if info.header_offset + info.compress_size > self.size:
            raise CorruptFileError(f"{what} claims {info.compress_size} bytes beyond the end of the archive")
        if info.compress_type == zipfile.ZIP_STORED:
            if info.file_size != info.compress_size:
                raise CorruptFileError(
                    f"{what} is stored uncompressed as {info.compress_size} bytes but declares {info.file_size}"
                )
        elif info.compress_type == zipfile.ZIP_DEFLATED:
            if info.file_size > DEFLATE_MAX_RATIO * info.compress_size + 1024:
                raise CorruptFileError(
                    f"{what} declares {info.file_size} bytes from {info.compress_size} deflated bytes, more than "
                    "deflate can expand: the archive is corrupt"
                )
        else:
            raise CorruptFileError(
                f"{what} uses zip compression {info.compress_type}; numpy writes stored or deflated"
            )
        return info

    def header(self, name: str) -> tuple[tuple[int, ...], np.dtype]:
        """Shape and dtype of a member, after checking it is complete."""
        info = self._check_member(name)
        what = f"NPZ array {name!r}"
        try:
            with self._zf.open(info) as fp:
                shape, dtype = _header(fp, what)
                header_len = fp.tell()
        except CorruptFileError:
            raise
        except Exception as exc:  # zipfile / zlib on a damaged member (bad CRC, encrypted, cut short)
            raise CorruptFileError(f"{what} is corrupt: {type(exc).__name__}: {exc}") from None
        if not dtype.hasobject:
            _check_size(shape, dtype, info.file_size - header_len, what)
        return shape, dtype

    def points_member(self) -> tuple[str, tuple[int, ...], np.dtype]:
        """The member holding the points (``xyz``, else ``points``, else the only one), with its
        shape and (checked) dtype."""
        infos = self.infos
        if not infos:
            raise MissingFieldsError("NPZ archive holds no arrays")
        named: list[str] = [k for k in ("xyz", "points") if k in infos] or list(infos)
        if len(named) != 1 and "xyz" not in infos and "points" not in infos:
            raise MissingFieldsError(
                f"NPZ archive has no 'xyz' or 'points' array (arrays found: {', '.join(list(infos)[:20])})"
            )
        main: str = named[0]
        shape, dtype = self.header(main)
        _check_dtype(dtype, f"NPZ array {main!r}")
        return main, shape, dtype

    def load(self, name: str) -> np.ndarray:
        """The member as an array (never unpickled), checked first."""
        _shape, dtype = self.header(name)
        if dtype.hasobject:
            raise UnsupportedDtypeError(f"NPZ array {name!r} holds Python objects; it cannot be read safely")
        try:
            with self._zf.open(self.infos[name]) as fp, warnings.catch_warnings():
                warnings.simplefilter("ignore", UserWarning)  # the header was checked (and warned on) already
                return np.asarray(np.lib.format.read_array(fp, allow_pickle=False))
        except Exception as exc:  # zipfile / zlib / numpy on a damaged member
            raise CorruptFileError(f"NPZ array {name!r} is corrupt: {type(exc).__name__}: {exc}") from None


def cloud_from_array(arr: np.ndarray, what: str = "NPY array") -> PointCloud:
    """A cloud from a plain (N, k>=3) / (H, W, k>=3) array or a structured array with x, y, z."""
    _check_dtype(arr.dtype, what)
    if arr.dtype.names is not None:
        if arr.ndim not in (1, 2):
            raise MissingFieldsError(
                f"{what} is a structured array of shape {arr.shape}; need (N,) or (H, W)"
            )
        shape = (int(arr.shape[0]), int(arr.shape[1])) if arr.ndim == 2 else None
        xyz, fields = split_structured(arr.reshape(-1), what)
        return PointCloud(xyz, fields, shape=shape)
    _check_columns(arr.shape, what)
    shape = (int(arr.shape[0]), int(arr.shape[1])) if arr.ndim == 3 else None
    flat = arr.reshape(-1, arr.shape[-1])
    xyz = stack_xyz(flat[:, 0], flat[:, 1], flat[:, 2])
    fields = {("intensity" if j == 3 else f"c{j}"): native(flat[:, j]) for j in range(3, flat.shape[1])}
    return PointCloud(xyz, fields, shape=shape)


def load_array(path: Path, what: str = "NPY array") -> np.ndarray:
    """A numeric ``.npy`` array, its header checked against the file size first (never unpickled).

    Raises:
        CorruptFileError: bad header, truncated data.
        UnsupportedDtypeError: not float / integer (structured arrays of them are fine).
    """
    size = file_size(path, "NPY")
    with path.open("rb") as fp:
        shape, dtype = _header(fp, "NPY file")
        _check_dtype(dtype, what)
        _check_size(shape, dtype, size - fp.tell(), "NPY")
        fp.seek(0)
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UserWarning)  # the header was checked already
                return np.asarray(np.load(fp, allow_pickle=False))
        except (ValueError, EOFError, OSError) as exc:
            raise CorruptFileError(f"NPY data is corrupt: {exc}") from None


def _read_npy(path: Path, size: int) -> PointCloud:
    return cloud_from_array(load_array(path))


def _read_npz(path: Path) -> PointCloud:
    with NpzArchive(path) as archive:
        infos = archive.infos
        main, _shape, _dtype = archive.points_member()
        cloud = cloud_from_array(archive.load(main), f"NPZ array {main!r}")
        n = len(cloud)
        grid = cloud.shape
        extra: dict[str, np.ndarray] = {}
        for name in infos:
            if name == main:
                continue
            shape, dtype = archive.header(name)
            if not _field_dtype(dtype):
                continue
            if shape[:1] == (n,) or (grid is not None and shape[:2] == grid):
                arr = archive.load(name)
                arr = arr.reshape((n, *arr.shape[2:])) if grid is not None and shape[:2] == grid else arr
                extra[name] = native(arr[:, 0] if arr.ndim == 2 and arr.shape[1] == 1 else arr)
    return cloud.with_fields(**extra) if extra else cloud


def read_npy(path: Path) -> PointCloud:
    """Read a ``.npy`` array or ``.npz`` archive (detected from the magic bytes)."""
    size = file_size(path, "NPY")
    with path.open("rb") as fp:
        magic = fp.read(6)
    if magic.startswith(_ZIP_MAGIC):
        return _read_npz(path)
    if magic == _NPY_MAGIC:
        return _read_npy(path, size)
    raise CorruptFileError(
        f"not an NPY or NPZ file: starts with {magic!r}, expected {_NPY_MAGIC!r} or a zip archive"
    )


# --------------------------------------------------------------------------- chunks


def _row_shape(shape: tuple[int, ...], dtype: np.dtype, what: str) -> tuple[int, int, tuple[int, int] | None]:
    """(rows, values per row, organized shape) of a points array streamed row by row."""
    if dtype.names is not None:
        if len(shape) not in (1, 2):
            raise MissingFieldsError(f"{what} is a structured array of shape {shape}; need (N,) or (H, W)")
        return math.prod(shape), 1, (int(shape[0]), int(shape[1])) if len(shape) == 2 else None
    _check_columns(shape, what)
    return math.prod(shape[:-1]), int(shape[-1]), (int(shape[0]), int(shape[1])) if len(shape) == 3 else None


def _row_dtype(dtype: np.dtype, k: int) -> np.dtype:
    return np.dtype((dtype, (k,))) if dtype.names is None else dtype


def _names_of(dtype: np.dtype, k: int) -> tuple[str, ...]:
    if dtype.names is not None:
        return tuple(n for n in dtype.names if n not in ("x", "y", "z"))
    return tuple("intensity" if j == 3 else f"c{j}" for j in range(3, k))


def _fields_of(cloud: PointCloud, fields: Sequence[str] | None) -> PointCloud:
    if fields is None:
        return cloud
    return PointCloud(cloud.xyz, {k: v for k, v in cloud.fields.items() if k in fields})


def _blocks(fp: IO[bytes], row: np.dtype, rows: int, n: int, what: str) -> Iterator[np.ndarray]:
    """(m, k) plain or (m,) structured blocks of at most ``n`` rows from ``fp``."""
    done = 0
    while done < rows:
        m = min(n, rows - done)
        try:
            raw = fp.read(m * row.itemsize)
        except (zipfile.BadZipFile, EOFError, OSError, zlib.error) as exc:
            raise CorruptFileError(f"{what} is corrupt: {exc}") from None
        if len(raw) != m * row.itemsize:
            raise CorruptFileError(f"{what} ends after {done + len(raw) // row.itemsize} of {rows} rows")
        if row.names is None and row.subdtype is not None:
            base, sub = row.subdtype
            yield np.frombuffer(raw, dtype=base).reshape(m, *sub)
        else:
            yield np.frombuffer(raw, dtype=row)
        done += m


def npy_chunks(path: Path) -> ChunkedReader:
    """Open a ``.npy`` array (C order) or an ``.npz`` archive for reading in blocks of rows; the
    header and every size are checked as by ``read_npy``. An .npz archive's other per-point
    arrays are read alongside, block for block."""
    size = file_size(path, "NPY")
    with path.open("rb") as fp:
        magic = fp.read(6)
    if magic.startswith(_ZIP_MAGIC):
        return _npz_chunks(path)
    if magic != _NPY_MAGIC:
        raise CorruptFileError(
            f"not an NPY or NPZ file: starts with {magic!r}, expected {_NPY_MAGIC!r} or a zip archive"
        )
    with path.open("rb") as fp:
        shape, dtype, fortran = _header_order(fp, "NPY file")
        offset = fp.tell()
    _check_dtype(dtype, "NPY array")
    _check_size(shape, dtype, size - offset, "NPY")
    rows, k, organized = _row_shape(shape, dtype, "NPY array")
    if fortran and len(shape) > 1:
        raise UnsupportedDtypeError(
            "NPY array is stored in Fortran (column) order; streaming reads rows: save it in C order"
        )
    row = _row_dtype(dtype, k)
    info = ChunkInfo(rows, organized, _names_of(dtype, k), float(row.itemsize))

    def read(n: int, fields: Sequence[str] | None) -> Iterator[PointCloud]:
        with path.open("rb") as fp:
            fp.seek(offset)
            for block in _blocks(fp, row, rows, n, "NPY data"):
                yield _fields_of(cloud_from_array(block, "NPY array"), fields)

    return ChunkedReader(path, info, read)


def _npz_chunks(path: Path) -> ChunkedReader:
    with NpzArchive(path) as archive:
        infos = archive.infos
        main, shape, dtype = archive.points_member()
        rows, k, organized = _row_shape(shape, dtype, f"NPZ array {main!r}")
        extra: dict[str, tuple[np.dtype, int]] = {}
        for name in infos:
            if name == main:
                continue
            eshape, edtype = archive.header(name)
            if not _field_dtype(edtype):
                continue
            if eshape[:1] == (rows,):
                extra[name] = (edtype, math.prod(eshape[1:]))
            elif organized is not None and eshape[:2] == organized:
                extra[name] = (edtype, math.prod(eshape[2:]))
    row = _row_dtype(dtype, k)
    chunk_info = ChunkInfo(rows, organized, (*_names_of(dtype, k), *extra), float(row.itemsize))

    def read(n: int, fields: Sequence[str] | None) -> Iterator[PointCloud]:
        with NpzArchive(path) as z:
            fp = z._zf.open(z.infos[main])
            _header(fp, f"NPZ array {main!r}")
            streams = {}
            for name, (edtype, per) in extra.items():
                if fields is not None and name not in fields:
                    continue
                efp = z._zf.open(z.infos[name])
                _header(efp, f"NPZ array {name!r}")
                streams[name] = (efp, edtype, per)
            for block in _blocks(fp, row, rows, n, f"NPZ array {main!r}"):
                cloud = _fields_of(cloud_from_array(block, f"NPZ array {main!r}"), fields)
                more = {}
                for name, (efp, edtype, per) in streams.items():
                    (arr,) = _blocks(
                        efp,
                        _row_dtype(edtype, per) if per > 1 else edtype,
                        len(cloud),
                        len(cloud),
                        f"NPZ array {name!r}",
                    )
                    arr = arr.reshape(len(cloud), per)
                    more[name] = native(arr[:, 0] if per == 1 else arr)
                yield cloud.with_fields(**more) if more else cloud

    return ChunkedReader(path, chunk_info, read)
