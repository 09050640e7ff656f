"""Sensor presets: frame convention, valid range, intrinsics and depth scale, ground search and
method defaults for common RGB-D cameras and LiDARs (no I/O).

A preset is one layer of configuration: method defaults < preset < config file <
explicit options. Every sensor preset but ``als`` (survey tiles are level already) turns
ground alignment on (``align_ground``), since a raw sensor frame is not gravity-aligned;
``--no-align-ground`` turns it off.

Every preset carries working parameters for *every* method (height, slope, fogg) at the
sensor's point spacing: LiDAR presets measure heights against the terrain model
(``ground_model: terrain``) with a slope search radius and FOGG leaves for 0.1–1 m spacing and
an ego radius (``min_range``) inside which the vehicle's own returns neither mark nor block;
camera presets use the floor plane when one fits the frame and the terrain otherwise
(``ground_model: auto``) and mark anything standing ``max_step`` above the ground (desk
tops, box lids) for the slope method too; against the terrain their depth noise
(``range_noise``) decides what counts as evidence far out: steps between drivable surfaces
along the image columns (``image_faces``) and normals precise enough to tell their slope from
the cutoff (slope ``normal_sigmas``). ``als`` is for airborne scans in map coordinates.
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
        kind: ``rgbd`` (depth camera), ``lidar`` or ``als`` (airborne, no sensor pose).
        frame: frame convention of the sensor's clouds (``optical`` or ``body``).
        min_range, max_range: valid range, m (the methods' ``min_range`` / ``max_range``);
            ``min_range`` is the ego radius: the vehicle's own returns. ``max_range`` None = no limit.
        intrinsics: depth-image intrinsics (cameras only).
        depth_scale: metres per depth-image unit (cameras only).
        ground: floor-search parameters.
        params: parameters every method shares (``resolution`` …).
        method_params: per-method defaults, keyed by method name.
        align_ground: whether the preset turns on ground alignment.
    """

    name: str
    description: str
    kind: Literal["rgbd", "lidar", "als"]
    frame: str
    min_range: float
    max_range: float | None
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
            "range": f"{self.min_range:g}–{self.max_range:g} m" if self.max_range else "no limit",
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
            out[method] = ", ".join(_show(k, v) for k, v in values.items())
        return out


def _show(key: str, value: Any) -> str:
    if isinstance(value, float):
        return f"{key} {value:g}"
    if isinstance(value, Mapping):
        return f"{key} {{" + ", ".join(_show(k, v) for k, v in value.items()) + "}"
    return f"{key} {value}"


_RGBD_PARAMS = {"resolution": 0.05}
#: camera terrain: 0.1 m cells, Kinect-class noise, one pixel row ≈ 0.11° apart
_RGBD_TERRAIN = {
    "cell_size": 0.1, "tolerance": 0.03, "gap": 0.03, "max_rms": 0.015, "full_count": 20.0,
    "own_count": 30, "clearance": 1.0, "scan_resolution": 0.11, "range_noise": 0.002,
    "support_confidence": 0.75, "hole_needs_floor": True,
}  # fmt: skip
_RGBD_GROUND = {"ground_model": "auto", "terrain": _RGBD_TERRAIN, "max_step": 0.1, "max_drop": 0.15,
                "image_faces": True}  # fmt: skip


def _rgbd_methods(max_range: float) -> dict[str, Mapping[str, Any]]:
    """Every method at camera spacing; fogg's depth filter spans the camera's whole range."""
    return {
        "height": {"min_obstacle_height": 0.08, "max_obstacle_height": 2.0, **_RGBD_GROUND},
        "slope": {"max_obstacle_height": 2.0, "step_test": True, "normal_sigmas": 2.0, **_RGBD_GROUND},
        "fogg": {"ground_tolerance": 0.03, "depth_max": max_range, **_RGBD_GROUND},
    }


_LIDAR_PARAMS = {"resolution": 0.1}


def _lidar_methods(scan_resolution: float, max_range: float) -> dict[str, Mapping[str, Any]]:
    """Every method on the terrain at LiDAR spacing (0.1–1 m between points)."""
    ground = {
        "ground_model": "terrain", "terrain": {"scan_resolution": scan_resolution}, "max_step": 0.1,
        "scan_faces": True,
    }  # fmt: skip
    return {
        "height": {"min_obstacle_height": 0.1, "max_obstacle_height": 2.0, **ground},
        "slope": {
            "search_radius": 0.5, "deviation": 35.0, "max_obstacle_height": 2.0, "voxel_fraction": 0.4,
            **ground,
        },
        "fogg": {
            "range_mode": "euclidean", "depth_max": max_range, "ground_tolerance": 0.1,
            "leaf_x": 0.1, "leaf_y": 0.1, "leaf_z": 0.1, "cluster_tolerance": 0.3,
            "min_cluster_size": 5, "max_cluster_size": 20000, "footprint": "cells", **ground,
        },
    }  # fmt: skip


def _rgbd(name: str, description: str, lo: float, hi: float, intrinsics: str, scale: float = 0.001) -> Preset:
    return Preset(
        name, description, "rgbd", "optical", lo, hi, INTRINSICS_PRESETS[intrinsics], scale,
        CAMERA_GROUND, _RGBD_PARAMS, _rgbd_methods(hi),
    )  # fmt: skip


def _lidar(name: str, description: str, lo: float, hi: float, scan_resolution: float) -> Preset:
    """A spinning LiDAR: ``lo`` = ego radius, m; ``scan_resolution`` = degrees between beams."""
    ground = LIDAR_GROUND.model_copy(update={"min_range": max(LIDAR_GROUND.min_range, lo)})
    return Preset(
        name, description, "lidar", "body", lo, hi, None, None, ground, _LIDAR_PARAMS,
        _lidar_methods(scan_resolution, hi),
    )  # fmt: skip


#: airborne scans in map coordinates (metres, z up): 1 m cells, a steep-terrain model, everything
#: standing on the ground (buildings, vegetation) an obstacle, no sensor pose and no range limit
_ALS_TERRAIN = {
    "cell_size": 1.0, "max_slope": 50.0, "gap_slope": 45.0, "tolerance": 0.2, "gap": 0.3, "max_rms": 0.15,
    "full_count": 1.0, "own_count": 4, "clearance": 40.0, "max_step": 0.5, "object_window": 18.0,
    "object_slope": 0.1,
}  # fmt: skip
_ALS_GROUND = {"ground_model": "terrain", "terrain": _ALS_TERRAIN, "max_step": 0.5, "max_drop": 1.0,
               "require_ground_evidence": False}  # fmt: skip
#: what stands on the ground, m, the same for every method (the ISPRS / ASPRS references count low
#: vegetation as object): height's obstacle height, slope's step test, fogg's ground cut
_ALS_OBSTACLE = 0.25
ALS = Preset(
    "als",
    "airborne laser scanning in map coordinates (metres, z up; ISPRS, LAS/LAZ tiles)",
    "als",
    "body",
    0.0,
    None,
    ground=LIDAR_GROUND,
    params={"resolution": 1.0},
    method_params={
        "height": {"min_obstacle_height": _ALS_OBSTACLE, "max_obstacle_height": 200.0, **_ALS_GROUND},
        "slope": {
            "search_radius": 3.0,
            "deviation": 50.0,
            "step_height": _ALS_OBSTACLE,
            "voxel_fraction": 0.0,
            "max_obstacle_height": 200.0,
            **_ALS_GROUND,
        },
        "fogg": {
            "range_mode": "euclidean",
            "depth_max": None,
            "raycast": False,
            "ground_tolerance": _ALS_OBSTACLE,
            "ground_below": _ALS_GROUND["max_drop"],
            "max_obstacle_height": 200.0,
            "leaf_x": 1.0,
            "leaf_y": 1.0,
            "leaf_z": 0.5,
            "cluster_tolerance": 2.0,
            "min_cluster_size": 3,
            "max_cluster_size": 100000,
            "footprint": "cells",
            **_ALS_GROUND,
        },
    },
    align_ground=False,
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
        _lidar("velodyne_vlp16", "Velodyne VLP-16 (Puck), 16 beams", 1.0, 100.0, 2.0),
        _lidar("velodyne_hdl32", "Velodyne HDL-32E, 32 beams", 1.0, 100.0, 1.33),
        _lidar("velodyne_hdl64", "Velodyne HDL-64E (KITTI), 64 beams; car-roof mount", 2.0, 120.0, 0.4),
        _lidar(
            "velodyne_vls128", "Velodyne VLS-128 (Alpha Prime), 128 beams; car-roof mount", 1.5, 200.0, 0.2
        ),
        _lidar("ouster_os1", "Ouster OS1 (32/64/128 beams), os_sensor frame", 1.0, 120.0, 1.4),
        _lidar("hesai_xt32", "Hesai PandarXT-32, 32 beams", 0.5, 120.0, 1.0),
        ALS,
    )
}


def get_preset(name: str) -> Preset:
    """The named preset (ConfigError listing the known ones otherwise)."""
    try:
        return PRESETS[name.lower()]
    except KeyError:
        raise ConfigError(f"unknown preset {name!r}; known: {', '.join(PRESETS)}") from None
