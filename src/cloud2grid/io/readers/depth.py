"""Depth-image reader: a 16-bit PNG / TIFF (or a 32-bit float TIFF) back-projected through
pinhole intrinsics into an organized cloud in the camera optical frame.

* ``z = value × depth_scale`` metres. Default scales: 0.001 m per unit for 16-bit
  images (the OpenNI / Kinect / RealSense millimetre convention; TUM RGB-D needs
  1/5000 = 0.0002), 1.0 for float images (already metres). 0 (or NaN) is no return
  and stays invalid (NaN) in the cloud.
* ``x = (u − cx) z / fx``, ``y = (v − cy) z / fy``: x right, y down, z forward.
* The cloud keeps the image's H × W shape, its frame is ``camera_optical_frame``
  (REP-103 naming, so ``--frame`` defaults to the optical convention) unless
  ``frame_id`` is given, and its ``sensor_pose`` is the identity (the camera at
  the origin).
* An optional registered colour image (same size, any 8-bit format OpenCV reads)
  becomes an (N, 3) uint8 ``rgb`` field.

Reader options: ``intrinsics`` (required: an ``Intrinsics``, ``"fx,fy,cx,cy"`` or
a preset name), ``depth_scale``, ``color`` (path), ``frame_id``.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from cloud2grid.core.cloud import PointCloud
from cloud2grid.core.errors import ConfigError, CorruptFileError, InputNotFoundError, UnsupportedDtypeError
from cloud2grid.frames.camera import INTRINSICS_PRESETS, Intrinsics, parse_intrinsics
from cloud2grid.io.readers._common import file_size
from cloud2grid.kernels.depth import backproject

__all__ = ["DEFAULT_FRAME_ID", "read_depth"]

DEFAULT_FRAME_ID = "camera_optical_frame"
_DTYPES = (np.uint16, np.int16, np.uint32, np.int32, np.float32, np.float64)


def _imread(path: Path, flags: int, what: str) -> np.ndarray:
    import cv2

    # cv2.imread cannot open non-ASCII paths on some platforms; decode from bytes instead
    data = np.frombuffer(path.read_bytes(), dtype=np.uint8)
    img = cv2.imdecode(data, flags)
    if img is None:
        raise CorruptFileError(f"cannot decode {what} (not a PNG/TIFF image OpenCV reads, or corrupt)")
    return np.asarray(img)


def read_depth(
    path: Path,
    *,
    intrinsics: Intrinsics | str | list[float] | None = None,
    depth_scale: float | None = None,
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
    if depth_scale is None:
        depth_scale = 1.0 if img.dtype.kind == "f" else 0.001
    scale = float(depth_scale)
    if not (math.isfinite(scale) and scale > 0):
        raise ConfigError(f"depth scale must be a positive number of metres per unit, got {depth_scale!r}")
    h, w = img.shape
    intr = intr.scaled_to(w, h)
    xyz, _ = backproject(img, scale, intr.fx, intr.fy, intr.cx, intr.cy)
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
    )
