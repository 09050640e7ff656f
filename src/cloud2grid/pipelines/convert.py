"""Cloud in, grid out — and file in, map files out.

``Converter`` is the one configured conversion every entry point shares (``convert`` and
``evaluate`` on files, ``bag``, the live ROS nodes, the Python API): it holds a resolved
config (method, parameters, input options) and turns any cloud into a grid the same way —
``frames.prepare.prepare_cloud`` first (frame convention, extrinsic, floor), then the
method. The core (cloud, grid, methods, kernels) never reads files or prints; this module
does the I/O around it.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from cloud2grid.core.cloud import PointCloud
from cloud2grid.core.errors import NoFloorError
from cloud2grid.core.grid import GridSpec, OccupancyGrid
from cloud2grid.frames.prepare import Preparation, frame_convention, prepare_cloud
from cloud2grid.methods import Method, MethodParams
from cloud2grid.pipelines.config import SOURCE_KEYS, ResolvedConfig, SourceOptions, resolve_config

__all__ = [
    "Conversion",
    "ConversionResult",
    "Converter",
    "convert",
    "convert_file",
    "load_cloud",
    "output_paths",
]


@dataclass
class Conversion:
    """One cloud converted: the cloud the method ran on (prepared, z up), the grid, and how
    the cloud got into the map's frame."""

    cloud: PointCloud
    grid: OccupancyGrid
    preparation: Preparation


@dataclass(frozen=True)
class Converter:
    """A configured conversion: input handling (frames, floor) plus a method and its parameters."""

    config: ResolvedConfig

    @classmethod
    def from_options(
        cls,
        method: str | None = None,
        config: str | Path | None = None,
        params: Mapping[str, Any] | None = None,
        option_args: tuple[str, ...] = (),
        source: Mapping[str, Any] | None = None,
    ) -> Converter:
        """Resolve defaults < preset < config file < explicit ``params`` / ``option_args`` / ``source``."""
        return cls(resolve_config(method, config, params, option_args, source))

    @property
    def method(self) -> Method[Any]:
        return self.config.method

    @property
    def params(self) -> MethodParams:
        return self.config.params

    @property
    def source(self) -> SourceOptions:
        return self.config.source

    def prepare(
        self, cloud: PointCloud, *, frame: str | None = None, strict: bool = True
    ) -> tuple[PointCloud, Preparation]:
        """``cloud`` in the methods' frame. ``frame`` overrides the configured convention (e.g.
        ``body`` for a cloud already moved into a TF frame).

        Raises:
            NoFloorError: (``strict``) alignment was asked for, no plausible floor was found,
                and neither an explicit ``ground_z`` nor a ``sensor_pose`` places the ground.
        """
        src = self.source
        frame = frame or src.frame
        conv, _ = frame_convention(cloud, frame, src.preset)
        prepared, prep = prepare_cloud(
            cloud,
            frame=frame,
            sensor_pose=src.sensor_pose,
            align_ground=src.align_ground,
            ground=src.ground_params(conv) if src.align_ground else None,
            preset=src.preset,
        )
        if strict and src.align_ground and not prep.aligned:
            self._floor_fallback(prep)
        return prepared, prep

    def _floor_fallback(self, prep: Preparation) -> None:
        est = prep.ground
        why = est.reason if est is not None else "no floor search was made"
        if "ground_z" in self.config.explicit and "ground_z" in type(self.params).model_fields:
            z = float(getattr(self.params, "ground_z", 0.0))
            prep.warnings.append(f"no plausible floor ({why}); using the given ground_z = {z:g} m")
            return
        if self.source.sensor_pose is not None:
            prep.warnings.append(f"no plausible floor ({why}); the sensor pose places the ground")
            return
        raise NoFloorError(
            f"floor alignment found no plausible floor: {why}; pass --ground-z Z (the floor's height "
            "in the cloud's frame, m) or --sensor-pose (the sensor's pose above the floor), "
            "or --no-align-ground if the cloud is already level with the floor at z = 0"
        )

    def run(self, cloud: PointCloud, *, frame: str | None = None, spec: GridSpec | None = None) -> Conversion:
        """Prepare ``cloud`` and run the method; the grid records where it lies (``extras['frame']``)."""
        prepared, prep = self.prepare(cloud, frame=frame)
        grid = self.method.run(prepared, self.params, spec)
        grid.extras["frame"] = prep.metadata()
        return Conversion(prepared, grid, prep)


def convert(
    cloud: PointCloud,
    method: str = "height",
    params: MethodParams | None = None,
    spec: GridSpec | None = None,
    **values: Any,
) -> OccupancyGrid:
    """The grid of a cloud: ``convert(cloud, "height", ground_z=-1.9, resolution=0.1)``.

    Keywords are method parameters, or input keys (``preset``, ``frame``, ``sensor_pose``,
    ``align_ground``, ``ground``); the cloud is prepared exactly as ``cloud2grid convert``
    prepares a file (an ``*_optical_frame`` cloud is turned into body axes, and so on).
    Pass a validated ``params`` model instead of method keywords if you have one.
    """
    source = {k: values.pop(k) for k in list(values) if k in SOURCE_KEYS}
    if params is not None:
        values = {**params.model_dump(exclude_unset=True), **values}
    return Converter.from_options(method, params=values, source=source).run(cloud, spec=spec).grid


def load_cloud(
    input_path: str | Path,
    converter: Converter,
    *,
    format: str | None = None,
    color: str | Path | None = None,
    strict: bool = True,
) -> tuple[PointCloud, PointCloud, Preparation]:
    """Read a cloud with the reader options the converter's input keys imply, and prepare it.

    Returns (cloud as read, cloud prepared for the methods, what was done).
    """
    from cloud2grid.io.readers import read_cloud, reader_options

    source = converter.source
    options: dict[str, Any] = source.reader_options(reader_options(input_path, format))
    if color is not None:
        options["color"] = color
    raw = read_cloud(input_path, format, **options)
    prepared, prep = converter.prepare(raw, strict=strict)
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
    converter = Converter.from_options(method, config, params, option_args, source)
    t1 = time.perf_counter()
    _, cloud, prep = load_cloud(input_path, converter, format=format, color=color)
    t2 = time.perf_counter()
    grid = converter.method.run(cloud, converter.params, None)
    grid.extras["frame"] = prep.metadata()
    t3 = time.perf_counter()
    outs = output_paths(
        Path(output_yaml), png=png, npz=npz, ply=ply, clusters=None if clusters is None else Path(clusters)
    )
    written = write_outputs(grid, outs, cloud=cloud)
    t4 = time.perf_counter()
    timings = {"config": t1 - t0, "read": t2 - t1, "method": t3 - t2, "write": t4 - t3}
    return ConversionResult(cloud, grid, written, {k: v * 1e3 for k, v in timings.items()}, prep)
