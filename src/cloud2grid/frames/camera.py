"""Pinhole camera intrinsics: the model, named presets and ROS camera_info YAML files.

Back-projection of pixel (u, v) with depth z (m, along the optical axis) into the
camera optical frame (x right, y down, z forward)::

    x = (u - cx) z / fx,   y = (v - cy) z / fy

with u the column and v the row, both counted from 0 at the centre of the top-left
pixel. Lens distortion is not modelled: depth images from RGB-D cameras are
rectified by their drivers, and a camera_info file's distortion coefficients are
ignored (``load_camera_info`` reports non-zero ones in its notes).
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from cloud2grid.core.errors import ConfigError
from cloud2grid.core.safeyaml import load_yaml_file, short_repr

__all__ = [
    "INTRINSICS_PRESETS",
    "CameraInfo",
    "Intrinsics",
    "get_intrinsics",
    "load_camera_info",
    "parse_intrinsics",
]


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics in pixels; ``width`` / ``height`` (pixels) when known."""

    fx: float
    fy: float
    cx: float
    cy: float
    width: int | None = None
    height: int | None = None

    def __post_init__(self) -> None:
        for name in ("fx", "fy", "cx", "cy"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v)):
                raise ConfigError(f"intrinsics {name} must be a finite number of pixels, got {short_repr(v)}")
        if not (self.fx > 0 and self.fy > 0):
            raise ConfigError(f"focal lengths must be positive pixels, got fx={self.fx:g}, fy={self.fy:g}")
        for name in ("width", "height"):
            v = getattr(self, name)
            if v is not None and v < 1:
                raise ConfigError(f"image {name} must be at least 1 pixel, got {v}")

    def scaled_to(self, width: int, height: int) -> Intrinsics:
        """These intrinsics for an image of ``width`` × ``height``.

        Intrinsics given for another size are scaled by the size ratio (e.g. 640 × 480
        values used on a 320 × 240 image), which must be the same along both axes.

        Raises:
            ConfigError: the aspect ratio differs.
        """
        if self.width is None or self.height is None or (self.width, self.height) == (width, height):
            return replace(self, width=width, height=height)
        sx = width / self.width
        sy = height / self.height
        if not math.isclose(sx, sy, rel_tol=1e-3):
            raise ConfigError(
                f"intrinsics are for {self.width} x {self.height} images, the image is {width} x {height} "
                "(a different aspect ratio); give intrinsics for this size"
            )
        # pixel centres: u' + 0.5 = s (u + 0.5)
        return Intrinsics(
            self.fx * sx,
            self.fy * sy,
            (self.cx + 0.5) * sx - 0.5,
            (self.cy + 0.5) * sy - 0.5,
            width,
            height,
        )

    def as_list(self) -> list[float]:
        """[fx, fy, cx, cy]."""
        return [self.fx, self.fy, self.cx, self.cy]


#: Nominal depth-camera intrinsics (640 × 480 unless noted). Real units differ by a few
#: pixels; a camera_info file from the device is better when you have it.
INTRINSICS_PRESETS: dict[str, Intrinsics] = {
    # OpenNI / ROS default for Kinect v1, Xtion and other PrimeSense sensors
    "primesense": Intrinsics(525.0, 525.0, 319.5, 239.5, 640, 480),
    # TUM RGB-D benchmark calibrations (Freiburg 1, 2, 3 sequences)
    "tum_fr1": Intrinsics(517.3, 516.5, 318.6, 255.3, 640, 480),
    "tum_fr2": Intrinsics(520.9, 521.0, 325.1, 249.7, 640, 480),
    "tum_fr3": Intrinsics(535.4, 539.2, 320.1, 247.6, 640, 480),
    # Intel RealSense D435 depth stream at 640 × 480 (nominal; read yours from the device)
    "realsense_d435": Intrinsics(385.0, 385.0, 320.0, 240.0, 640, 480),
    # Kinect v2 (Kinect for Xbox One) depth at 512 × 424 (nominal)
    "kinect_v2": Intrinsics(365.5, 365.5, 255.5, 211.5, 512, 424),
}


def get_intrinsics(name: str) -> Intrinsics:
    """A named intrinsics preset (ConfigError listing the known ones otherwise)."""
    try:
        return INTRINSICS_PRESETS[name]
    except KeyError:
        raise ConfigError(
            f"unknown intrinsics preset {name!r}; known: {', '.join(INTRINSICS_PRESETS)}"
        ) from None


def parse_intrinsics(value: Intrinsics | str | Sequence[Any] | Mapping[str, Any]) -> Intrinsics:
    """Intrinsics from ``"fx,fy,cx,cy"`` (commas or spaces), a list of 4 numbers, a mapping
    with keys fx, fy, cx, cy (and optional width, height), or an intrinsics preset name."""
    if isinstance(value, Intrinsics):
        return value
    if isinstance(value, Mapping):
        extra = set(value) - {"fx", "fy", "cx", "cy", "width", "height"}
        missing = {"fx", "fy", "cx", "cy"} - set(value)
        if extra or missing:
            raise ConfigError(
                f"intrinsics mapping needs fx, fy, cx, cy (and optionally width, height); "
                f"{'unknown ' + str(sorted(extra)) if extra else 'missing ' + str(sorted(missing))}"
            )
        try:
            return Intrinsics(
                float(value["fx"]),
                float(value["fy"]),
                float(value["cx"]),
                float(value["cy"]),
                None if value.get("width") is None else int(value["width"]),
                None if value.get("height") is None else int(value["height"]),
            )
        except (TypeError, ValueError, OverflowError):
            raise ConfigError(f"intrinsics {short_repr(dict(value))} must be numbers") from None
    if isinstance(value, str):
        text = value.strip()
        if text in INTRINSICS_PRESETS:
            return INTRINSICS_PRESETS[text]
        tokens = [t for t in re.split(r"[\s,;\[\]]+", text) if t]
    else:
        tokens = list(value)
    try:
        nums = [float(t) for t in tokens]
    except (TypeError, ValueError, OverflowError):
        nums = []
    if len(nums) != 4:
        raise ConfigError(
            f"intrinsics {short_repr(value)}: expected four numbers fx,fy,cx,cy (pixels) or a preset name "
            f"({', '.join(INTRINSICS_PRESETS)})"
        )
    return Intrinsics(nums[0], nums[1], nums[2], nums[3])


@dataclass(frozen=True)
class CameraInfo:
    """What a camera_info YAML file holds that cloud2grid uses."""

    intrinsics: Intrinsics
    depth_scale: float | None = None
    name: str = ""
    notes: tuple[str, ...] = field(default_factory=tuple)


def _matrix(data: Any, key: str, path: Path) -> list[float]:
    """The numbers of a ``{rows, cols, data}`` matrix or a plain list."""
    if isinstance(data, Mapping):
        rows, cols, values = data.get("rows"), data.get("cols"), data.get("data")
        if not isinstance(values, list):
            raise ConfigError(f"camera_info {key} has no data list", path)
        if isinstance(rows, int) and isinstance(cols, int) and rows * cols != len(values):
            raise ConfigError(f"camera_info {key} is {rows} x {cols} but holds {len(values)} numbers", path)
    else:
        values = data
    if not isinstance(values, list):
        raise ConfigError(f"camera_info {key} must be a list of numbers", path)
    try:
        return [float(v) for v in values]
    except (TypeError, ValueError, OverflowError):
        raise ConfigError(f"camera_info {key} must hold numbers", path) from None


def load_camera_info(path: str | Path) -> CameraInfo:
    """Read intrinsics from a ROS camera_info YAML file.

    Accepts the camera_calibration layout (``image_width``, ``image_height``,
    ``camera_matrix: {rows: 3, cols: 3, data: [fx, 0, cx, 0, fy, cy, 0, 0, 1]}``,
    ``distortion_coefficients`` …) and a ``sensor_msgs/CameraInfo`` message dump
    (``width``, ``height``, ``K`` or ``k``: the same 9 numbers). An optional
    ``depth_scale`` key (m per depth unit) is a cloud2grid extension. Non-zero
    distortion coefficients are ignored, with a note.

    Raises:
        ConfigError: unreadable file, or no usable camera matrix.
    """
    p = Path(path)
    data = load_yaml_file(p, "camera file")
    if not isinstance(data, Mapping):
        raise ConfigError("camera file must be a YAML mapping (ROS camera_info layout)", p)
    key = next((k for k in ("camera_matrix", "K", "k") if k in data), None)
    if key is None:
        raise ConfigError("camera file has no camera_matrix (or K) entry", p)
    k = _matrix(data[key], key, p)
    if len(k) != 9:
        raise ConfigError(f"camera_info {key} must have 9 numbers (3 x 3), got {len(k)}", p)
    width = data.get("image_width", data.get("width"))
    height = data.get("image_height", data.get("height"))
    try:
        intr = Intrinsics(
            k[0],
            k[4],
            k[2],
            k[5],
            None if width in (None, 0) else int(width),
            None if height in (None, 0) else int(height),
        )
    except ConfigError as exc:
        raise ConfigError(exc.problem, p) from None
    except (TypeError, ValueError, OverflowError):
        raise ConfigError(
            f"camera file image size must be whole pixels, got {short_repr(width)} x {short_repr(height)}", p
        ) from None
    notes: list[str] = []
    if abs(k[1]) > 1e-9:
        notes.append(f"camera matrix skew {k[1]:g} ignored")
    dist_key = next((d for d in ("distortion_coefficients", "D", "d") if d in data), None)
    if dist_key is not None and data[dist_key] is not None:
        dist = _matrix(data[dist_key], dist_key, p)
        if any(abs(v) > 1e-12 for v in dist):
            notes.append(
                f"distortion ({data.get('distortion_model', 'unknown model')}) ignored: "
                "cloud2grid expects a rectified (undistorted) depth image"
            )
    scale = data.get("depth_scale")
    if scale is not None:
        try:
            scale = float(scale)
        except (TypeError, ValueError, OverflowError):
            raise ConfigError(
                f"camera file depth_scale must be a number, got {short_repr(scale)}", p
            ) from None
        if not (math.isfinite(scale) and scale > 0):
            raise ConfigError(f"camera file depth_scale must be positive (m per unit), got {scale}", p)
    return CameraInfo(intr, scale, str(data.get("camera_name", "")), tuple(notes))
