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

import zipfile
from pathlib import Path
from typing import IO

import numpy as np

from cloud2grid.core.cloud import PointCloud
from cloud2grid.core.errors import CorruptFileError, MissingFieldsError, UnsupportedDtypeError
from cloud2grid.io.readers._common import file_size, native, split_structured, stack_xyz

__all__ = ["cloud_from_array", "read_npy"]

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
    except ValueError as exc:
        raise CorruptFileError(f"bad NPY header in {what}: {exc}") from None
    return tuple(int(s) for s in shape), np.dtype(dtype)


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
    need = int(np.prod(shape, dtype=np.int64)) * dtype.itemsize
    if available < need:
        row = int(np.prod(shape[1:], dtype=np.int64)) * dtype.itemsize or 1
        raise CorruptFileError(
            f"{what} header says shape {shape} of {dtype} ({need} bytes) but the file holds {available} bytes "
            f"({available // row} of {shape[0] if shape else 1} rows): truncated"
        )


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


def _read_npy(path: Path, size: int) -> PointCloud:
    with path.open("rb") as fp:
        shape, dtype = _header(fp, "NPY file")
        _check_dtype(dtype, "NPY array")
        _check_size(shape, dtype, size - fp.tell(), "NPY")
        fp.seek(0)
        arr = np.load(fp, allow_pickle=False)
    return cloud_from_array(arr)


def _member(zf: zipfile.ZipFile, info: zipfile.ZipInfo, name: str) -> tuple[tuple[int, ...], np.dtype]:
    """Shape and dtype of one archive member, after checking it is complete."""
    with zf.open(info) as fp:
        shape, dtype = _header(fp, f"NPZ array {name!r}")
        header_len = fp.tell()
    if not dtype.hasobject:
        _check_size(shape, dtype, info.file_size - header_len, f"NPZ array {name!r}")
    return shape, dtype


def _load_member(zf: zipfile.ZipFile, info: zipfile.ZipInfo, name: str) -> np.ndarray:
    try:
        with zf.open(info) as fp:
            return np.asarray(np.lib.format.read_array(fp, allow_pickle=False))
    except (zipfile.BadZipFile, EOFError, OSError) as exc:  # CRC mismatch, damaged deflate stream
        raise CorruptFileError(f"NPZ array {name!r} is corrupt: {exc}") from None


def _read_npz(path: Path) -> PointCloud:
    try:
        zf = zipfile.ZipFile(path)
    except zipfile.BadZipFile as exc:
        raise CorruptFileError(f"not a valid NPZ archive: {exc}") from None
    with zf:
        infos = {i.filename.removesuffix(".npy"): i for i in zf.infolist() if not i.is_dir()}
        if not infos:
            raise MissingFieldsError("NPZ archive holds no arrays")
        named: list[str] = [k for k in ("xyz", "points") if k in infos] or list(infos)
        if len(named) != 1 and "xyz" not in infos and "points" not in infos:
            raise MissingFieldsError(
                f"NPZ archive has no 'xyz' or 'points' array (arrays found: {', '.join(infos)})"
            )
        main: str = named[0]
        _shape, dtype = _member(zf, infos[main], main)
        _check_dtype(dtype, f"NPZ array {main!r}")
        cloud = cloud_from_array(_load_member(zf, infos[main], main), f"NPZ array {main!r}")
        n = len(cloud)
        grid = cloud.shape
        extra: dict[str, np.ndarray] = {}
        for name, info in infos.items():
            if name == main:
                continue
            shape, dtype = _member(zf, info, name)
            if dtype.hasobject or dtype.names is not None or dtype.kind not in _NUMERIC + "b":
                continue
            if shape[:1] == (n,) or (grid is not None and shape[:2] == grid):
                arr = _load_member(zf, info, name)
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
