"""Helpers shared by the built-in readers (no I/O of their own beyond size checks)."""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

import numpy as np
import numpy.typing as npt

from cloud2grid.core.errors import CorruptFileError, MissingFieldsError, UnsupportedDtypeError

__all__ = [
    "XYZ",
    "check_coordinate_dtype",
    "file_size",
    "missing_xyz",
    "native",
    "pose_from_viewpoint",
    "split_structured",
    "stack_xyz",
]

XYZ = ("x", "y", "z")

#: dtype kinds usable as coordinates: float, signed and unsigned integer
_COORD_KINDS = "fiu"


def file_size(path: Path, fmt: str, *, empty_ok: bool = False) -> int:
    """Size of ``path`` in bytes; a zero-byte file is corrupt unless ``empty_ok``."""
    size = path.stat().st_size
    if size == 0 and not empty_ok:
        raise CorruptFileError(f"empty file (0 bytes): no {fmt} header")
    return size


def native(arr: np.ndarray) -> np.ndarray:
    """A contiguous copy of ``arr`` in native byte order (never a view of a file buffer)."""
    dt = arr.dtype
    if dt.byteorder not in ("=", "|"):
        dt = dt.newbyteorder("=")
    return np.array(arr, dtype=dt, order="C", copy=True)


def check_coordinate_dtype(fmt: str, name: str, dtype: np.dtype) -> None:
    """Raise UnsupportedDtypeError unless ``dtype`` is a real number type (float or integer)."""
    if dtype.kind not in _COORD_KINDS or dtype.shape != ():
        raise UnsupportedDtypeError(
            f"{fmt} coordinate {name!r} has dtype {dtype} ({_kind_name(dtype)}); need float or integer"
        )


def _kind_name(dtype: np.dtype) -> str:
    if dtype.shape != ():
        return f"a sub-array of shape {dtype.shape}"
    return {
        "b": "boolean",
        "c": "complex",
        "O": "Python objects",
        "U": "text",
        "S": "bytes",
        "V": "raw/structured",
        "M": "datetime",
        "m": "timedelta",
    }.get(dtype.kind, "number")


def missing_xyz(fmt: str, found: Iterable[str], what: str = "fields") -> MissingFieldsError:
    """The error for a cloud without x/y/z, naming what is missing and what was found."""
    found = list(found)
    missing = [c for c in XYZ if c not in found]
    listed = ", ".join(found) if found else "none"
    return MissingFieldsError(f"{fmt} has no {'/'.join(missing)} {what} ({what} found: {listed})")


def stack_xyz(
    x: npt.ArrayLike, y: npt.ArrayLike, z: npt.ArrayLike, origin: npt.ArrayLike | None = None
) -> npt.NDArray[np.float32]:
    """(N, 3) float32 from three columns; ``origin`` (3,) is subtracted in float64 first.

    Values too large for float32 become inf (non-finite, so the registry drops them and
    counts them) without a numpy overflow warning.
    """
    cols = [np.asarray(c) for c in (x, y, z)]
    out = np.empty((len(cols[0]), 3), dtype=np.float32)
    # values beyond float32 become inf (then dropped as non-finite), without a numpy warning
    with np.errstate(over="ignore", invalid="ignore"):
        if origin is None:
            for i, c in enumerate(cols):
                out[:, i] = c
        else:
            o = np.asarray(origin, dtype=np.float64)
            for i, c in enumerate(cols):
                out[:, i] = c.astype(np.float64, copy=False) - o[i]
    return out


def split_structured(
    data: np.ndarray, fmt: str, *, skip: Iterable[str] = ()
) -> tuple[npt.NDArray[np.float32], dict[str, np.ndarray]]:
    """Split a structured array into (N, 3) float32 xyz and per-point fields.

    Names in ``skip`` are dropped. Fields keep their dtype (in native byte
    order, as copies); x, y and z must be real numbers.
    """
    names = list(data.dtype.names or ())
    if any(c not in names for c in XYZ):
        raise missing_xyz(fmt, names)
    for c in XYZ:
        check_coordinate_dtype(fmt, c, data.dtype.fields[c][0])  # type: ignore[index]
    xyz = stack_xyz(data["x"], data["y"], data["z"])
    skipped = set(skip) | set(XYZ)
    fields = {n: native(data[n]) for n in names if n not in skipped}
    return xyz, fields


def pose_from_viewpoint(viewpoint: Iterable[float]) -> npt.NDArray[np.float64]:
    """4x4 float64 pose from a PCD VIEWPOINT ``tx ty tz qw qx qy qz`` (metres, unit quaternion).

    The quaternion is normalised; a zero-norm quaternion is a corrupt header.
    """
    tx, ty, tz, qw, qx, qy, qz = (float(v) for v in viewpoint)
    q = np.array([qw, qx, qy, qz], dtype=np.float64)
    norm = float(np.linalg.norm(q))
    if not np.isfinite(norm) or norm == 0.0 or not np.isfinite([tx, ty, tz]).all():
        raise CorruptFileError(
            f"VIEWPOINT {tx:g} {ty:g} {tz:g} {qw:g} {qx:g} {qy:g} {qz:g} is not a valid pose"
        )
    w, x, y, z = q / norm
    pose = np.eye(4)
    pose[:3, :3] = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ]
    pose[:3, 3] = [tx, ty, tz]
    return pose
