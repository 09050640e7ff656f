"""Getting a cloud into the frame every method assumes: gravity-aligned, z up, body axes.

``prepare_cloud`` is the one place this happens — for files, depth images, bags, live
nodes and the Python API alike:

1. frame convention → body axes (REP-103): an optical cloud (x right, y down, z forward)
   becomes x forward, y left, z up, and so does its sensor pose, so "forward" is the
   sensor pose's x axis after this step whatever the input was;
2. the sensor-to-base extrinsic (``sensor_pose``), if given;
3. with ``align_ground``, the floor found by ``frames.floor`` becomes z = 0 with +z up.

``Preparation.input_to_map`` is the whole chain as one 4 × 4 transform from the input
cloud's frame (as read, before any local-origin shift) to the frame the map lies in.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from cloud2grid.core.cloud import PointCloud
from cloud2grid.frames.floor import CAMERA_GROUND, LIDAR_GROUND, GroundEstimate, GroundParams, estimate_ground
from cloud2grid.frames.presets import Preset
from cloud2grid.frames.transforms import body_frame_id, convention_of, get_frame, transform_cloud

__all__ = [
    "BASE_FRAME",
    "GROUND_FRAME",
    "Preparation",
    "apply_preparation",
    "default_ground_params",
    "frame_convention",
    "prepare_cloud",
]

#: frame names given to the cloud after an extrinsic / a ground alignment (REP-105)
BASE_FRAME = "base_link"
GROUND_FRAME = "base_footprint"

F64 = npt.NDArray[np.float64]


@dataclass
class Preparation:
    """What ``prepare_cloud`` did to put the cloud into the methods' z-up frame.

    Attributes:
        convention: frame convention the cloud was read in (``optical``, ``body`` …).
        convention_from: where that came from: ``option`` (``--frame`` / config),
            ``frame_id`` (a REP-103 ``*_optical_frame`` name), ``preset``, or ``default``.
        input_frame: the input cloud's frame name.
        input_to_map: (4, 4) transform from the coordinates stored in the input file (before
            any local origin or unit conversion of the reader, ``PointCloud.file_to_cloud``)
            to the map's frame.
        sensor_pose: the extrinsic applied (sensor body frame in the base frame), if any.
        ground: the floor estimate when alignment was asked for.
        aligned: the floor was found and the cloud moved onto it.
        warnings: things the user should know (e.g. no plausible floor, implausible depths).
        notes: how the reader read the file (units converted, a local origin, a detected layout).
    """

    convention: str
    convention_from: str
    input_frame: str = ""
    input_to_map: F64 = field(default_factory=lambda: np.eye(4))
    sensor_pose: F64 | None = None
    ground: GroundEstimate | None = None
    aligned: bool = False
    warnings: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    def metadata(self) -> dict[str, object]:
        """What a map file records about its frame (``cloud2grid:`` in the map yaml)."""
        out: dict[str, object] = {
            "input_frame": self.input_frame,
            "input_to_map": [round(float(v), 9) + 0.0 for v in self.input_to_map.ravel()],
            "frame_convention": self.convention,
        }
        if self.ground is not None and self.ground.found:
            out["floor"] = {
                "sensor_height_m": round(float(self.ground.sensor_height), 6),
                "tilt_deg": round(float(self.ground.tilt_deg), 4),
            }
        return out


def frame_convention(cloud: PointCloud, frame: str | None, preset: Preset | None) -> tuple[str, str]:
    """(convention, where it came from): ``frame`` if given, else ``optical`` for a REP-103
    optical frame name, else the preset's, else ``body``."""
    if frame is not None:
        return get_frame(frame).name, "option"
    if convention_of(cloud.frame_id):
        return "optical", "frame_id"
    if preset is not None:
        return preset.frame, "preset"
    return "body", "default"


def default_ground_params(preset: Preset | None, convention: str) -> GroundParams:
    """The floor search of ``preset``, else the camera profile for optical clouds, else LiDAR's."""
    if preset is not None:
        return preset.ground
    return CAMERA_GROUND if convention == "optical" else LIDAR_GROUND


def depth_plausibility(cloud: PointCloud, preset: Preset | None) -> list[str]:
    """A warning when the cloud of a depth-camera preset lies far beyond the camera's range
    (median depth over twice the preset's ``max_range``): a wrong depth encoding or scale."""
    if preset is None or preset.kind != "rgbd" or preset.max_range is None or not cloud.is_organized:
        return []
    # the median of every 16th pixel: a plausibility check needs no exact median (full: ~4 ms a frame)
    z = cloud.xyz[::16, 2]
    z = z[np.isfinite(z) & (z > 0)]
    if len(z) == 0:
        return []
    median = float(np.median(z))
    if median <= 2.0 * preset.max_range:
        return []
    z = cloud.xyz[:, 2]
    z = z[np.isfinite(z) & (z > 0)]
    return [
        f"implausible depths for preset {preset.name} (range {preset.min_range:g}-{preset.max_range:g} m): "
        f"median {median:.1f} m, up to {float(z.max()):.1f} m; check --depth-encoding / --depth-scale"
    ]


def prepare_cloud(
    cloud: PointCloud,
    *,
    frame: str | None = None,
    sensor_pose: npt.ArrayLike | None = None,
    align_ground: bool = False,
    ground: GroundParams | None = None,
    preset: Preset | None = None,
) -> tuple[PointCloud, Preparation]:
    """``cloud`` in a z-up body frame: convention → body axes, extrinsic, optional floor alignment.

    ``ground`` defaults to ``default_ground_params``. Without a plausible floor the cloud
    stays in the frame reached before alignment, ``Preparation.aligned`` is False and a
    warning says why (the caller decides whether that is acceptable).
    """
    conv, source = frame_convention(cloud, frame, preset)
    prep = Preparation(conv, source, cloud.frame_id, notes=list(cloud.notes), warnings=list(cloud.warnings))
    if not cloud.warnings:
        prep.warnings.extend(depth_plausibility(cloud, preset))
    chain = get_frame(conv).transform
    if sensor_pose is not None:
        prep.sensor_pose = np.asarray(sensor_pose, dtype=np.float64)
        chain = prep.sensor_pose @ chain
    out = _to_base(cloud, prep)
    if align_ground:
        est = estimate_ground(
            out, ground if ground is not None else default_ground_params(preset, conv), "body"
        )
        prep.ground = est
        if est.transform is not None:
            out = transform_cloud(out, est.transform, GROUND_FRAME)
            prep.aligned = True
            chain = est.transform @ chain
        else:
            prep.warnings.append(
                f"{est.describe()}; the cloud stays in its given frame (body axes), not levelled"
            )
    if cloud.file_to_cloud is not None:
        chain = chain @ cloud.file_to_cloud
    prep.input_to_map = chain
    return out, prep


def _to_base(cloud: PointCloud, prep: Preparation) -> PointCloud:
    """Steps 1 and 2 of ``prepare_cloud``: body axes, then the extrinsic — in one pass over the
    points (the convention change C and the extrinsic P composed first, P · C). The sensor pose
    changes convention with the cloud (P · C · S · Cᵀ, see ``to_body``); a cloud that needs
    neither is returned as it is."""
    conv = get_frame(prep.convention)
    c = conv.transform
    if prep.sensor_pose is None:
        if conv.name == "optical":
            frame_id = body_frame_id(cloud.frame_id)
        elif np.array_equal(conv.to_body, np.eye(3)):
            return cloud
        else:
            frame_id = cloud.frame_id
        m = c
    else:
        m = prep.sensor_pose @ c
        frame_id = BASE_FRAME
    out = transform_cloud(cloud, m, frame_id)
    s = cloud.sensor_pose if cloud.sensor_pose is not None else np.eye(4)
    out.sensor_pose = m @ s @ c.T
    return out


def apply_preparation(cloud: PointCloud, prep: Preparation) -> PointCloud:
    """Put another part of the same input through the steps ``prep`` records (convention,
    extrinsic, the floor alignment found), point for point as ``prepare_cloud`` did — a stream
    prepares chunk after chunk this way and gets the very coordinates of the one-pass cloud."""
    out = _to_base(cloud, prep)
    if prep.aligned and prep.ground is not None and prep.ground.transform is not None:
        out = transform_cloud(out, prep.ground.transform, GROUND_FRAME)
    return out
