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
import struct
import tokenize
import zipfile
import zlib
from pathlib import Path
from typing import IO

import numpy as np

from cloud2grid.core.cloud import PointCloud
from cloud2grid.core.errors import CorruptFileError, MissingFieldsError, UnsupportedDtypeError
from cloud2grid.io.readers._common import file_size, native, split_structured, stack_xyz

__all__ = ["NpzArchive", "cloud_from_array", "load_array", "read_npy"]

_NPY_MAGIC = b"\x93NUMPY"
_ZIP_MAGIC = b"PK"  # local file header, or end of central directory for an empty archive
_NUMERIC = "fiu"


def _header(fp: IO[bytes], what: str) -> tuple[tuple[int, ...], np.dtype]:
    """Read an NPY header from ``fp``; returns (shape, dtype) and leaves ``fp`` at the data."""
    try:
        version = np.lib.format.read_magic(fp)
        if version == (1, 0):
            shape, _fortran, dtype = np.lib.format.read_array_header_1_0(fp)
        else:
            shape, _fortran, dtype = np.lib.format.read_array_header_2_0(fp)
        dtype = np.dtype(dtype)
    except (ValueError, TypeError, SyntaxError, OverflowError, RecursionError, tokenize.TokenError) as exc:
        # numpy parses the header dict with ast / tokenize: any of these means a damaged header
        raise CorruptFileError(f"bad NPY header in {what}: {type(exc).__name__}: {exc}") from None
    except (EOFError, zipfile.BadZipFile, zlib.error) as exc:
        raise CorruptFileError(f"{what} is truncated or corrupt: {exc}") from None
    return tuple(int(s) for s in shape), dtype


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
        except (
            zipfile.BadZipFile,
            zipfile.LargeZipFile,
            EOFError,
            ValueError,
            OverflowError,
            struct.error,
        ) as exc:
            raise CorruptFileError(f"not a valid NPZ archive: {exc}") from None
        self.infos: dict[str, zipfile.ZipInfo] = {}
        for i in self._zf.infolist():
            if not i.is_dir():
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
        except (zipfile.BadZipFile, EOFError, OSError, zlib.error, NotImplementedError, RuntimeError) as exc:
            raise CorruptFileError(f"{what} is corrupt: {exc}") from None
        if not dtype.hasobject:
            _check_size(shape, dtype, info.file_size - header_len, what)
        return shape, dtype

    def load(self, name: str) -> np.ndarray:
        """The member as an array (never unpickled), checked first."""
        _shape, dtype = self.header(name)
        if dtype.hasobject:
            raise UnsupportedDtypeError(f"NPZ array {name!r} holds Python objects; it cannot be read safely")
        try:
            with self._zf.open(self.infos[name]) as fp:
                return np.asarray(np.lib.format.read_array(fp, allow_pickle=False))
        except (zipfile.BadZipFile, EOFError, OSError, zlib.error, ValueError, RuntimeError) as exc:
            raise CorruptFileError(f"NPZ array {name!r} is corrupt: {exc}") from None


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
    if arr.ndim not in (2, 3) or arr.shape[-1] < 3:
        raise MissingFieldsError(
            f"{what} has shape {arr.shape}; need (N, k) or (H, W, k) with k >= 3 columns x, y, z[, intensity, ...]"
        )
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
            return np.asarray(np.load(fp, allow_pickle=False))
        except (ValueError, EOFError, OSError) as exc:
            raise CorruptFileError(f"NPY data is corrupt: {exc}") from None


def _read_npy(path: Path, size: int) -> PointCloud:
    return cloud_from_array(load_array(path))


def _read_npz(path: Path) -> PointCloud:
    with NpzArchive(path) as archive:
        infos = archive.infos
        if not infos:
            raise MissingFieldsError("NPZ archive holds no arrays")
        named: list[str] = [k for k in ("xyz", "points") if k in infos] or list(infos)
        if len(named) != 1 and "xyz" not in infos and "points" not in infos:
            raise MissingFieldsError(
                f"NPZ archive has no 'xyz' or 'points' array (arrays found: {', '.join(list(infos)[:20])})"
            )
        main: str = named[0]
        _shape, dtype = archive.header(main)
        _check_dtype(dtype, f"NPZ array {main!r}")
        cloud = cloud_from_array(archive.load(main), f"NPZ array {main!r}")
        n = len(cloud)
        grid = cloud.shape
        extra: dict[str, np.ndarray] = {}
        for name in infos:
            if name == main:
                continue
            shape, dtype = archive.header(name)
            if dtype.hasobject or dtype.names is not None or dtype.kind not in _NUMERIC + "b":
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
