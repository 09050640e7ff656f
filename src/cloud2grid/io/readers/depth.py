"""Depth-image reader: a 16-bit PNG / TIFF (or a 32-bit float TIFF) back-projected through
pinhole intrinsics into an organized cloud in the camera optical frame.

* Depth encodings (``depth_encoding``), 0 (or NaN) always being no return (NaN in the cloud):

  - ``linear`` (default): ``z = value × depth_scale`` metres; default scales 0.001 m per
    unit for integer images (the OpenNI / Kinect / RealSense millimetre convention) and 1.0
    for float images (already metres);
  - ``mm`` / ``tum``: linear with 0.001 / 0.0002 m per unit (TUM RGB-D stores 5000 per metre);
  - ``sunrgbd``: SUN RGB-D PNGs store millimetres rotated left by 3 bits:
    ``mm = ((v >> 3) | (v << 13)) & 0xFFFF``; depths beyond 8 m are invalid (the dataset's limit);
  - ``nyu``: NYU Depth v2 raw Kinect disparity PGMs (little-endian despite the PGM rule):
    ``raw = byteswap(v)``, ``z = 351.3 / (1092.5 − raw)`` m for ``raw < 2047``.

  The decoded depths are checked: when the median lies beyond 10 m or the 99th percentile
  beyond ``PLAUSIBLE_DEPTH`` = 20 m — more than any depth camera measures — the cloud carries a
  warning naming the encoding the values look like (SUN RGB-D's rotation leaves every value
  a multiple of 8; NYU's byte order leaves every low byte below 8; TUM is 5x millimetres).
* ``x = (u − cx) z / fx``, ``y = (v − cy) z / fy``: x right, y down, z forward.
* The cloud keeps the image's H × W shape, its frame is ``camera_optical_frame``
  (REP-103 naming, so ``--frame`` defaults to the optical convention) unless
  ``frame_id`` is given, and its ``sensor_pose`` is the identity (the camera at
  the origin).
* An optional registered colour image (same size, any 8-bit format OpenCV reads)
  becomes an (N, 3) uint8 ``rgb`` field.

Reader options: ``intrinsics`` (required: an ``Intrinsics``, ``"fx,fy,cx,cy"`` or
a preset name), ``depth_scale``, ``depth_encoding``, ``color`` (path), ``frame_id``.
Formats: PNG, TIFF and 16-bit PGM (``.pgm``, big-endian as the format says).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from cloud2grid.core.cloud import PointCloud
from cloud2grid.core.errors import ConfigError, CorruptFileError, InputNotFoundError, UnsupportedDtypeError
from cloud2grid.frames.camera import INTRINSICS_PRESETS, Intrinsics, parse_intrinsics
from cloud2grid.io.imagesize import ImageSizeError, decode_image
from cloud2grid.io.readers._common import file_size
from cloud2grid.kernels.depth import backproject

__all__ = ["DEFAULT_FRAME_ID", "DEPTH_ENCODINGS", "PLAUSIBLE_DEPTH", "decode_depth", "read_depth"]

DEFAULT_FRAME_ID = "camera_optical_frame"
_DTYPES = (np.uint16, np.int16, np.uint32, np.int32, np.float32, np.float64)
#: encoding name → what it means (``cloud2grid formats`` and error messages list these)
DEPTH_ENCODINGS = {
    "linear": "value × depth scale (default 0.001 m for integer images, 1 for float)",
    "mm": "millimetres (OpenNI, Kinect, RealSense, PCL grabber)",
    "tum": "TUM RGB-D: 5000 units per metre",
    "sunrgbd": "SUN RGB-D: millimetres rotated left by 3 bits, 8 m limit",
    "nyu": "NYU Depth v2 raw: little-endian Kinect disparity, z = 351.3 / (1092.5 - raw)",
}
_LINEAR = {"linear": None, "mm": 0.001, "tum": 0.0002}
#: depths (m) no depth camera measures: a 99th percentile beyond this means a wrong encoding
PLAUSIBLE_DEPTH = 20.0
#: a median depth beyond this (m) means a wrong encoding too
PLAUSIBLE_MEDIAN = 10.0
_SUNRGBD_MAX = 8.0


def _imread(path: Path, flags: int, what: str) -> np.ndarray:
    # cv2.imread cannot open non-ASCII paths on some platforms; decode from bytes instead
    try:
        img, printed = decode_image(path.read_bytes(), flags)
    except ImageSizeError as exc:
        raise CorruptFileError(f"cannot decode {what}: {exc}") from None
    if img is None:
        raise CorruptFileError(
            f"cannot decode {what} (corrupt, or not an image OpenCV reads)"
            + (f": {printed}" if printed else "")
        )
    return img


def decode_depth(
    img: np.ndarray, encoding: str | None, depth_scale: float | None
) -> tuple[np.ndarray, float, list[str]]:
    """(depth array, metres per unit of that array, notes) for ``backproject``.

    Linear encodings return the image itself and the scale; the others return float32 metres
    (NaN invalid) and 1.0.
    """
    enc = "linear" if encoding is None else str(encoding).lower()
    if enc not in DEPTH_ENCODINGS:
        raise ConfigError(
            f"unknown depth encoding {encoding!r}; known: "
            + "; ".join(f"{k} ({v})" for k, v in DEPTH_ENCODINGS.items())
        )
    if enc in _LINEAR:
        fixed = _LINEAR[enc]
        if fixed is not None and depth_scale is not None and not math.isclose(depth_scale, fixed):
            raise ConfigError(
                f"depth encoding {enc!r} is {fixed} m per unit; do not also pass depth scale {depth_scale}"
            )
        scale = fixed if fixed is not None else depth_scale
        if scale is None:
            scale = 1.0 if img.dtype.kind == "f" else 0.001
        scale = float(scale)
        if not (math.isfinite(scale) and scale > 0):
            raise ConfigError(
                f"depth scale must be a positive number of metres per unit, got {depth_scale!r}"
            )
        return img, scale, []
    if depth_scale is not None:
        raise ConfigError(f"depth encoding {enc!r} fixes its own units; do not pass a depth scale")
    if img.dtype != np.uint16:
        raise UnsupportedDtypeError(
            f"depth encoding {enc!r} needs a 16-bit unsigned image, this one holds {img.dtype}"
        )
    v = img.astype(np.uint32)
    if enc == "sunrgbd":
        mm = ((v >> 3) | (v << 13)) & 0xFFFF
        z = mm.astype(np.float32) / np.float32(1000.0)
        far = int(np.count_nonzero(z > _SUNRGBD_MAX))
        z[(mm == 0) | (z > _SUNRGBD_MAX)] = np.nan
        notes = [f"{far} pixels beyond SUN RGB-D's {_SUNRGBD_MAX:g} m limit dropped"] if far else []
        return z, 1.0, notes
    raw = ((v & 0xFF) << 8) | (v >> 8)  # nyu: the file's bytes are little-endian
    with np.errstate(divide="ignore", invalid="ignore"):
        z = (351.3 / (1092.5 - raw.astype(np.float64))).astype(np.float32)
    z[(raw >= 2047) | ~(z > 0)] = np.nan
    return z, 1.0, []


def _plausibility(img: np.ndarray, depth: np.ndarray, scale: float, encoding: str | None) -> list[str]:
    """A warning when most decoded depths are beyond a depth camera's reach, naming likely causes."""
    z = np.asarray(depth, dtype=np.float64).reshape(-1) * scale
    z = z[np.isfinite(z) & (z > 0)]
    if len(z) == 0:
        return []
    median, p99 = (float(v) for v in np.percentile(z, [50, 99]))
    if median <= PLAUSIBLE_MEDIAN and p99 <= PLAUSIBLE_DEPTH:
        return []
    hints = []
    if encoding in (None, "linear", "mm") and img.dtype == np.uint16:
        valid = img[img > 0]
        if len(valid) and np.all(valid % 8 == 0):
            hints.append(
                "every value is a multiple of 8, as in SUN RGB-D's bit-rotated depth: --depth-encoding sunrgbd"
            )
        if len(valid) and np.all((valid & 0xFF) < 8):
            hints.append(
                "every low byte is below 8, as in NYU Depth v2's byte-swapped raw disparity: --depth-encoding nyu"
            )
        hints.append("TUM RGB-D stores 5000 units per metre: --depth-encoding tum (or --preset tum_fr1/2/3)")
    hints.append("or give the units with --depth-scale")
    return [
        f"implausible depths: median {median:.1f} m, 99th percentile {p99:.1f} m, beyond what a depth camera "
        f"measures, with encoding {encoding or 'linear'} at {scale:g} m per unit; " + "; ".join(hints)
    ]


def read_depth(
    path: Path,
    *,
    intrinsics: Intrinsics | str | list[float] | None = None,
    depth_scale: float | None = None,
    depth_encoding: str | None = None,
    color: str | Path | None = None,
    frame_id: str | None = None,
) -> PointCloud:
    """Back-project the depth image at ``path`` (see the module docstring)."""
    import cv2

    if intrinsics is None:
        raise ConfigError(
            "a depth image needs camera intrinsics: pass --intrinsics fx,fy,cx,cy, --camera camera_info.yaml "
            f"or --preset NAME (intrinsics presets: {', '.join(INTRINSICS_PRESETS)})"
        )
    intr = parse_intrinsics(intrinsics)
    file_size(path, "image")
    img = _imread(path, cv2.IMREAD_UNCHANGED, "the depth image")
    if img.ndim == 3 and img.shape[2] == 1:
        img = img[:, :, 0]
    if img.ndim != 2:
        kind = "an 8-bit colour image" if img.dtype == np.uint8 else f"a {img.shape[2]}-channel image"
        raise UnsupportedDtypeError(
            f"is {kind}, not a depth image (need one channel of 16-bit depth units or float metres)"
        )
    if img.dtype not in _DTYPES:
        raise UnsupportedDtypeError(
            f"holds {img.dtype} pixels; a depth image needs 16/32-bit integer depth units or float metres"
            + (" (8-bit images cannot hold depth)" if img.dtype == np.uint8 else "")
        )
    depth, scale, notes = decode_depth(img, depth_encoding, depth_scale)
    warnings = _plausibility(img, depth, scale, depth_encoding)
    h, w = img.shape
    intr = intr.scaled_to(w, h)
    xyz, _ = backproject(depth, scale, intr.fx, intr.fy, intr.cx, intr.cy)
    fields: dict[str, Any] = {}
    if color is not None:
        cpath = Path(color)
        if not cpath.is_file():
            raise InputNotFoundError("colour image not found", cpath)
        try:
            bgr = _imread(cpath, cv2.IMREAD_COLOR, "the colour image")
        except CorruptFileError as exc:
            raise CorruptFileError(exc.problem, cpath) from None
        if bgr.shape[:2] != (h, w):
            raise CorruptFileError(
                f"colour image is {bgr.shape[1]} x {bgr.shape[0]} but the depth image {path.name} is {w} x {h}; "
                "they must be registered (same size)",
                cpath,
            )
        fields["rgb"] = np.ascontiguousarray(bgr[:, :, ::-1].reshape(-1, 3))
    return PointCloud(
        xyz,
        fields,
        shape=(h, w),
        frame_id=DEFAULT_FRAME_ID if frame_id is None else frame_id,
        sensor_pose=np.eye(4),
        notes=tuple(notes),
        warnings=tuple(warnings),
    )
