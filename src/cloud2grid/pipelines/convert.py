"""Ties sources, methods and writers together: file in, map files out.

The core (cloud, grid, methods, kernels) never reads files or prints; this
module does the I/O around it for the CLI and for Python users.

Frames come first: ``prepare_cloud`` turns the cloud as read into the z-up frame
the methods assume — frame convention → body axes (optical: x right, y down,
z forward becomes x forward, y left, z up), then the sensor-to-base extrinsic,
then (``align_ground``) the floor found by ``cloud2grid.frames.floor`` becomes z = 0
with +z up. Methods therefore never see a tilted camera: the height method's
``ground_z`` default of 0 and the slope method's +z ground normal hold as they are.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from cloud2grid.core.cloud import PointCloud
from cloud2grid.core.grid import GridSpec, OccupancyGrid
from cloud2grid.frames.floor import GroundEstimate, GroundParams, estimate_ground
from cloud2grid.frames.presets import Preset
from cloud2grid.frames.transforms import body_frame_id, convention_of, get_frame, to_body, transform_cloud
from cloud2grid.methods import MethodParams, get_method
from cloud2grid.pipelines.config import SourceOptions, resolve_config

__all__ = [
    "ConversionResult",
    "Preparation",
    "convert",
    "convert_file",
    "load_cloud",
    "output_paths",
    "prepare_cloud",
]

#: frame names given to the cloud after an extrinsic / a ground alignment (REP-105)
BASE_FRAME = "base_link"
GROUND_FRAME = "base_footprint"


def convert(
    cloud: PointCloud,
    method: str = "height",
    params: MethodParams | None = None,
    spec: GridSpec | None = None,
    **values: Any,
) -> OccupancyGrid:
    """Run a method on a cloud: ``convert(cloud, "height", ground_z=-1.9, resolution=0.1)``.

    Either pass a validated ``params`` model or parameter values as keywords.
    """
    m = get_method(method)
    if params is None:
        params = m.make_params(values)
    elif values:
        params = m.make_params({**params.model_dump(), **values})
    return m.run(cloud, params, spec)


@dataclass
class Preparation:
    """What ``prepare_cloud`` did to put the cloud into the methods' z-up frame.

    Attributes:
        convention: frame convention the cloud was read in (``optical``, ``body`` …).
        convention_from: where that came from: ``option`` (``--frame`` / config),
            ``frame_id`` (a REP-103 ``*_optical_frame`` name), ``preset``, or ``default``.
        sensor_pose: the extrinsic applied (sensor body frame in the base frame), if any.
        ground: the floor estimate when alignment was asked for.
        aligned: the floor was found and the cloud moved onto it.
        warnings: things the user should know (e.g. no plausible floor).
    """

    convention: str
    convention_from: str
    sensor_pose: npt.NDArray[np.float64] | None = None
    ground: GroundEstimate | None = None
    aligned: bool = False
    warnings: list[str] = field(default_factory=list)


def _convention(cloud: PointCloud, frame: str | None, preset: Preset | None) -> tuple[str, str]:
    if frame is not None:
        return get_frame(frame).name, "option"
    if convention_of(cloud.frame_id):
        return "optical", "frame_id"
    if preset is not None:
        return preset.frame, "preset"
    return "body", "default"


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

    The convention is ``frame`` if given, else ``optical`` for a REP-103 optical frame name,
    else the preset's, else ``body``. ``ground`` defaults to the preset's floor search, or the
    camera / LiDAR profile by convention. Without a plausible floor the cloud stays in the
    frame reached before alignment and a warning says why.
    """
    conv, source = _convention(cloud, frame, preset)
    prep = Preparation(conv, source)
    out = to_body(cloud, conv, body_frame_id(cloud.frame_id) if conv == "optical" else None)
    if sensor_pose is not None:
        pose = np.asarray(sensor_pose, dtype=np.float64)
        out = transform_cloud(out, pose, BASE_FRAME)
        prep.sensor_pose = pose
    if align_ground:
        if ground is None:
            ground = SourceOptions(preset=preset).ground_params(conv)
        est = estimate_ground(out, ground, "body")
        prep.ground = est
        if est.transform is not None:
            out = transform_cloud(out, est.transform, GROUND_FRAME)
            prep.aligned = True
        else:
            prep.warnings.append(
                f"{est.describe()}; the cloud stays in its given frame (body axes), not levelled"
            )
    return out, prep


def load_cloud(
    input_path: str | Path,
    source: SourceOptions,
    *,
    format: str | None = None,
    color: str | Path | None = None,
) -> tuple[PointCloud, PointCloud, Preparation]:
    """Read a cloud with the reader options ``source`` implies and prepare it.

    Returns (cloud as read, cloud prepared for the methods, what was done).
    """
    from cloud2grid.io.readers import read_cloud, reader_options

    options: dict[str, Any] = source.reader_options(reader_options(input_path, format))
    if color is not None:
        options["color"] = color
    raw = read_cloud(input_path, format, **options)
    convention, _ = _convention(raw, source.frame, source.preset)
    prepared, prep = prepare_cloud(
        raw,
        frame=source.frame,
        sensor_pose=source.sensor_pose,
        align_ground=source.align_ground,
        ground=source.ground_params(convention) if source.align_ground else None,
        preset=source.preset,
    )
    if source.camera is not None and "intrinsics" in options:
        prep.warnings.extend(f"camera file: {note}" for note in source.camera.notes)
    return raw, prepared, prep


@dataclass
class ConversionResult:
    """What ``convert_file`` did: the cloud read, the grid made, the files written.

    ``cloud`` is the cloud the method ran on (in the prepared z-up frame); ``preparation``
    says how it got there.
    """

    cloud: PointCloud
    grid: OccupancyGrid
    written: list[Path] = field(default_factory=list)
    timings_ms: dict[str, float] = field(default_factory=dict)
    preparation: Preparation | None = None


def output_paths(
    yaml_path: Path,
    *,
    png: bool = True,
    npz: bool = False,
    ply: bool = False,
    clusters: Path | None = None,
) -> dict[str, Path]:
    """Writer name → path for the outputs beside ``map.yaml`` (map.pgm is implied by the map writer)."""
    outs = {"map": yaml_path}
    if clusters is not None:
        outs["clusters"] = clusters
    if png:
        outs["png"] = yaml_path.with_suffix(".png")
    if npz:
        outs["npz"] = yaml_path.with_suffix(".npz")
    if ply:
        outs["ply"] = yaml_path.with_name(yaml_path.stem + "_labelled.ply")
    return outs


def convert_file(
    input_path: str | Path,
    output_yaml: str | Path,
    *,
    method: str | None = None,
    config: str | Path | None = None,
    params: dict[str, Any] | None = None,
    option_args: tuple[str, ...] = (),
    format: str | None = None,
    png: bool = True,
    npz: bool = False,
    ply: bool = False,
    clusters: str | Path | None = None,
    source: Mapping[str, Any] | None = None,
    color: str | Path | None = None,
) -> ConversionResult:
    """Read a cloud file, put it in a z-up frame, run a method, write map.yaml + map.pgm
    (+ preview, npz, labelled PLY).

    ``source`` holds the input keys (``preset``, ``frame``, ``sensor_pose``, ``align_ground``,
    ``ground``, ``intrinsics``, ``camera_info``, ``depth_scale``; None = not given) over the
    config file's; ``color`` is a registered colour image for a depth image.
    All outputs are written atomically as one group: either all appear or none.
    """
    from cloud2grid.io.outputs import write_outputs

    t0 = time.perf_counter()
    cfg = resolve_config(method, config, params, option_args, source)
    m, p = cfg.method, cfg.params
    t1 = time.perf_counter()
    _, cloud, prep = load_cloud(input_path, cfg.source, format=format, color=color)
    t2 = time.perf_counter()
    grid = m.run(cloud, p, None)
    t3 = time.perf_counter()
    outs = output_paths(
        Path(output_yaml), png=png, npz=npz, ply=ply, clusters=None if clusters is None else Path(clusters)
    )
    written = write_outputs(grid, outs, cloud=cloud)
    t4 = time.perf_counter()
    timings = {"config": t1 - t0, "read": t2 - t1, "method": t3 - t2, "write": t4 - t3}
    return ConversionResult(cloud, grid, written, {k: v * 1e3 for k, v in timings.items()}, prep)
