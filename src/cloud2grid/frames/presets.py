"""Sensor presets: frame convention, valid range, intrinsics and depth scale, ground search and
method defaults for common RGB-D cameras and LiDARs (no I/O).

A preset is one layer of configuration: method defaults < preset < config file <
explicit options. Every preset turns ground alignment on (``align_ground``), since
a raw sensor frame is not gravity-aligned; ``--no-align-ground`` turns it off.
Intrinsics are nominal values: real units differ by a few pixels, so a
camera_info file from the device (``--camera``) is better when you have one.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

from cloud2grid.core.errors import ConfigError
from cloud2grid.frames.camera import INTRINSICS_PRESETS, Intrinsics
from cloud2grid.frames.floor import CAMERA_GROUND, LIDAR_GROUND, GroundParams

__all__ = ["PRESETS", "Preset", "get_preset"]


@dataclass(frozen=True)
class Preset:
    """One sensor preset.

    Attributes:
        name: preset name (``--preset NAME``).
        description: the sensor in words.
        kind: ``rgbd`` (depth camera) or ``lidar``.
        frame: frame convention of the sensor's clouds (``optical`` or ``body``).
        min_range, max_range: valid range, m (the methods' ``min_range`` / ``max_range``).
        intrinsics: depth-image intrinsics (cameras only).
        depth_scale: metres per depth-image unit (cameras only).
        ground: floor-search parameters.
        params: parameters every method shares (``resolution`` …).
        method_params: per-method defaults, keyed by method name.
        align_ground: whether the preset turns on ground alignment.
    """

    name: str
    description: str
    kind: Literal["rgbd", "lidar"]
    frame: str
    min_range: float
    max_range: float
    intrinsics: Intrinsics | None = None
    depth_scale: float | None = None
    ground: GroundParams = CAMERA_GROUND
    params: Mapping[str, Any] = field(default_factory=dict)
    method_params: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    align_ground: bool = True

    def method_values(self, method: str, fields: set[str] | frozenset[str]) -> dict[str, Any]:
        """The preset's values for ``method``: range limits, shared params and the method's own,
        restricted to the parameter names in ``fields``."""
        values: dict[str, Any] = {"min_range": self.min_range, "max_range": self.max_range, **self.params}
        values.update(self.method_params.get(method, {}))
        return {k: v for k, v in values.items() if k in fields}

    def settings(self) -> dict[str, str]:
        """What the preset sets, as short human-readable strings keyed by topic."""
        out = {
            "frame": self.frame,
            "range": f"{self.min_range:g}–{self.max_range:g} m",
            "align_ground": "on" if self.align_ground else "off",
            "ground": (
                f"tilt ≤ {self.ground.max_tilt:g}°, band ±{self.ground.distance:g} m, sensor "
                f"{self.ground.min_sensor_height:g}–{self.ground.max_sensor_height:g} m up"
                + (f", within {self.ground.max_range:g} m" if self.ground.max_range else "")
            ),
        }
        if self.intrinsics is not None:
            i = self.intrinsics
            size = f" @ {i.width}x{i.height}" if i.width else ""
            out["intrinsics"] = f"fx {i.fx:g} fy {i.fy:g} cx {i.cx:g} cy {i.cy:g}{size}"
        if self.depth_scale is not None:
            out["depth_scale"] = f"{self.depth_scale:g} m/unit"
        shared = ", ".join(
            f"{k} {v:g}" if isinstance(v, float) else f"{k} {v}" for k, v in self.params.items()
        )
        if shared:
            out["params"] = shared
        for method, values in self.method_params.items():
            out[method] = ", ".join(
                f"{k} {v:g}" if isinstance(v, float) else f"{k} {v}" for k, v in values.items()
            )
        return out


_RGBD_PARAMS = {"resolution": 0.05}
_RGBD_HEIGHT = {"min_obstacle_height": 0.08, "max_obstacle_height": 2.0}
_LIDAR_PARAMS = {"resolution": 0.1}
_LIDAR_HEIGHT = {"min_obstacle_height": 0.25, "max_obstacle_height": 2.0}


def _rgbd(name: str, description: str, lo: float, hi: float, intrinsics: str, scale: float = 0.001) -> Preset:
    return Preset(
        name, description, "rgbd", "optical", lo, hi, INTRINSICS_PRESETS[intrinsics], scale,
        CAMERA_GROUND, _RGBD_PARAMS, {"height": _RGBD_HEIGHT},
    )  # fmt: skip


def _lidar(name: str, description: str, lo: float, hi: float) -> Preset:
    ground = LIDAR_GROUND.model_copy(update={"min_range": max(LIDAR_GROUND.min_range, lo)})
    return Preset(
        name,
        description,
        "lidar",
        "body",
        lo,
        hi,
        None,
        None,
        ground,
        _LIDAR_PARAMS,
        {"height": _LIDAR_HEIGHT},
    )


PRESETS: dict[str, Preset] = {
    p.name: p
    for p in (
        _rgbd("kinect", "Microsoft Kinect v1 (OpenNI, 640x480 depth in mm)", 0.5, 4.5, "primesense"),
        _rgbd(
            "xtion", "ASUS Xtion / PrimeSense Carmine (OpenNI, 640x480 depth in mm)", 0.8, 3.5, "primesense"
        ),
        _rgbd("kinect_v2", "Microsoft Kinect v2 (512x424 time-of-flight depth in mm)", 0.5, 4.5, "kinect_v2"),
        _rgbd(
            "realsense_d435", "Intel RealSense D435 (640x480 stereo depth in mm)", 0.3, 6.0, "realsense_d435"
        ),
        _rgbd(
            "tum_fr1",
            "TUM RGB-D benchmark, Freiburg 1 sequences (depth / 5000)",
            0.5,
            8.0,
            "tum_fr1",
            1 / 5000,
        ),
        _rgbd(
            "tum_fr2",
            "TUM RGB-D benchmark, Freiburg 2 sequences (depth / 5000)",
            0.5,
            8.0,
            "tum_fr2",
            1 / 5000,
        ),
        _rgbd(
            "tum_fr3",
            "TUM RGB-D benchmark, Freiburg 3 sequences (depth / 5000)",
            0.5,
            8.0,
            "tum_fr3",
            1 / 5000,
        ),
        _lidar("velodyne_vlp16", "Velodyne VLP-16 (Puck), 16 beams", 0.5, 100.0),
        _lidar("velodyne_hdl32", "Velodyne HDL-32E, 32 beams", 0.5, 100.0),
        _lidar("velodyne_hdl64", "Velodyne HDL-64E (KITTI), 64 beams; car-roof mount", 2.0, 120.0),
        _lidar("velodyne_vls128", "Velodyne VLS-128 (Alpha Prime), 128 beams", 0.5, 200.0),
        _lidar("ouster_os1", "Ouster OS1 (32/64/128 beams), os_sensor frame", 0.5, 120.0),
        _lidar("hesai_xt32", "Hesai PandarXT-32, 32 beams", 0.3, 120.0),
    )
}


def get_preset(name: str) -> Preset:
    """The named preset (ConfigError listing the known ones otherwise)."""
    try:
        return PRESETS[name.lower()]
    except KeyError:
        raise ConfigError(f"unknown preset {name!r}; known: {', '.join(PRESETS)}") from None
