"""sensor_msgs/PointCloud2 ↔ ``PointCloud``, vectorized with numpy structured dtypes.

Works on any message object with the PointCloud2 attributes (rospy, rosbags,
rclpy all qualify): ``fields`` (name, offset, datatype, count), ``height``,
``width``, ``point_step``, ``row_step``, ``is_bigendian``, ``is_dense``,
``data`` (bytes or a uint8 array) and ``header`` (``frame_id``, ``stamp``).
No ROS import happens here.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

from cloud2grid.core.cloud import PointCloud
from cloud2grid.core.errors import CorruptFileError, MissingFieldsError, UnsupportedDtypeError

__all__ = ["DATATYPES", "Field", "PointCloud2Data", "decode", "encode", "stamp_ns"]

#: PointField datatype code → numpy dtype (little-endian form; byte order set per message).
DATATYPES: dict[int, np.dtype[Any]] = {
    1: np.dtype("i1"),
    2: np.dtype("u1"),
    3: np.dtype("<i2"),
    4: np.dtype("<u2"),
    5: np.dtype("<i4"),
    6: np.dtype("<u4"),
    7: np.dtype("<f4"),
    8: np.dtype("<f8"),
}
_CODES = {dt.newbyteorder("<"): code for code, dt in DATATYPES.items()}


@dataclass(frozen=True)
class Field:
    """One sensor_msgs/PointField: byte ``offset`` within a point, datatype code 1..8, element count."""

    name: str
    offset: int
    datatype: int
    count: int = 1


@dataclass(frozen=True)
class PointCloud2Data:
    """The payload of a PointCloud2, ready to put into any ROS message class."""

    height: int
    width: int
    fields: tuple[Field, ...]
    is_bigendian: bool
    point_step: int
    row_step: int
    data: bytes
    is_dense: bool


def stamp_ns(header: Any) -> int | None:
    """Nanoseconds of a header stamp (``sec`` + ``nanosec`` (ROS 2, rosbags) or ``nsecs`` (rospy))."""
    stamp = getattr(header, "stamp", None)
    if stamp is None:
        return None
    sec = getattr(stamp, "sec", getattr(stamp, "secs", None))
    nsec = getattr(stamp, "nanosec", getattr(stamp, "nsecs", None))
    if sec is None or nsec is None:
        return None
    return int(sec) * 1_000_000_000 + int(nsec)


def _dtype(msg: Any) -> np.dtype[Any]:
    names, formats, offsets = [], [], []
    order: Literal["<", ">"] = ">" if msg.is_bigendian else "<"
    for f in msg.fields:
        if f.datatype not in DATATYPES:
            raise UnsupportedDtypeError(f"PointCloud2 field {f.name!r} has unknown datatype {f.datatype}")
        if f.name in names or not f.name:
            continue  # duplicate or unnamed (padding) fields are skipped
        base = DATATYPES[f.datatype].newbyteorder(order)
        count = int(f.count)
        if count < 1:
            continue
        names.append(f.name)
        formats.append(base if count == 1 else np.dtype((base, (count,))))
        offsets.append(int(f.offset))
    try:
        return np.dtype(
            {"names": names, "formats": formats, "offsets": offsets, "itemsize": int(msg.point_step)}
        )
    except ValueError as exc:
        raise CorruptFileError(f"PointCloud2 fields do not fit point_step {msg.point_step}: {exc}") from None


def decode(msg: Any, *, keep_fields: Sequence[str] | None = None) -> PointCloud:
    """A ``PointCloud`` from a PointCloud2 message (organized when height > 1, NaNs kept).

    Args:
        msg: the message.
        keep_fields: extra fields to keep (default: all but x, y, z).

    Raises:
        CorruptFileError: data shorter than ``height * row_step``, row_step < width * point_step, bad layout.
        MissingFieldsError: no x, y or z field.
        UnsupportedDtypeError: unknown datatype code.
    """
    height, width, step, row_step = int(msg.height), int(msg.width), int(msg.point_step), int(msg.row_step)
    names = [f.name for f in msg.fields]
    missing = [c for c in "xyz" if c not in names]
    if missing:
        raise MissingFieldsError(
            f"PointCloud2 has no {'/'.join(missing)} field (fields: {', '.join(names) or 'none'})"
        )
    dtype = _dtype(msg)
    if width * height == 0:
        return PointCloud(
            np.empty((0, 3), np.float32), frame_id=str(msg.header.frame_id), stamp_ns=stamp_ns(msg.header)
        )
    if row_step < width * step:
        raise CorruptFileError(f"PointCloud2 row_step {row_step} < width {width} × point_step {step}")
    raw = np.frombuffer(memoryview(msg.data).cast("B"), dtype=np.uint8)
    need = row_step * (height - 1) + width * step
    if raw.size < need:
        raise CorruptFileError(
            f"PointCloud2 data holds {raw.size} bytes but {height} x {width} points of {step} bytes "
            f"(row_step {row_step}) need {need}"
        )
    if row_step == width * step:
        pts = raw[: height * width * step].view(dtype)
    else:  # padded rows: drop each row's tail
        rows = np.lib.stride_tricks.as_strided(raw, shape=(height, width * step), strides=(row_step, 1))
        pts = np.ascontiguousarray(rows).reshape(-1).view(dtype)
    xyz = np.empty((height * width, 3), dtype=np.float32)
    for a, c in enumerate("xyz"):
        if pts.dtype[c].shape:
            raise UnsupportedDtypeError(f"PointCloud2 field {c!r} has count > 1")
        xyz[:, a] = pts[c]
    wanted = [
        n for n in pts.dtype.names or () if n not in "xyz" and (keep_fields is None or n in keep_fields)
    ]
    fields = {
        n: np.ascontiguousarray(pts[n]).astype(pts.dtype[n].base.newbyteorder("="), copy=False)
        for n in wanted
    }
    return PointCloud(
        xyz,
        fields,
        shape=(height, width) if height > 1 else None,
        frame_id=str(msg.header.frame_id),
        stamp_ns=stamp_ns(msg.header),
    )


def encode(
    cloud: PointCloud,
    extra: Mapping[str, npt.ArrayLike] | None = None,
    *,
    include_fields: bool = True,
) -> PointCloud2Data:
    """A little-endian, packed PointCloud2 payload of ``cloud`` (x, y, z float32 first).

    ``extra`` adds per-point arrays (e.g. ``label``, ``cluster``); the cloud's own
    fields follow when ``include_fields``. Organized clouds keep height × width.
    """
    n = len(cloud)
    columns: dict[str, np.ndarray] = {"x": cloud.xyz[:, 0], "y": cloud.xyz[:, 1], "z": cloud.xyz[:, 2]}
    if include_fields:
        columns.update({k: np.asarray(v) for k, v in cloud.fields.items() if k not in columns})
    for k, v in (extra or {}).items():
        columns[k] = np.asarray(v)
    names, formats = [], []
    fields: list[Field] = []
    offset = 0
    for name, values in columns.items():
        if values.shape[:1] != (n,):
            raise ValueError(f"field {name!r} has {values.shape[:1]} rows, cloud has {n}")
        base = values.dtype.newbyteorder("<")
        if base.kind == "b":
            base = np.dtype("u1")
        if base not in _CODES:
            if base.kind in "iu":
                base = np.dtype("<i4") if base.kind == "i" else np.dtype("<u4")
            else:
                base = np.dtype("<f8") if base.itemsize > 4 else np.dtype("<f4")
        count = int(np.prod(values.shape[1:])) if values.ndim > 1 else 1
        fields.append(Field(name, offset, _CODES[base], count))
        names.append(name)
        formats.append(base if count == 1 else np.dtype((base, (count,))))
        offset += base.itemsize * count
    dtype = np.dtype(
        {"names": names, "formats": formats, "offsets": [f.offset for f in fields], "itemsize": offset}
    )
    out = np.empty(n, dtype=dtype)
    for name, values in columns.items():
        out[name] = values.reshape(n, *out.dtype[name].shape)
    height, width = cloud.shape if cloud.shape is not None else (1, n)
    return PointCloud2Data(
        height=height,
        width=width,
        fields=tuple(fields),
        is_bigendian=False,
        point_step=offset,
        row_step=offset * width,
        data=out.tobytes(),
        is_dense=bool(cloud.finite_mask().all()),
    )
