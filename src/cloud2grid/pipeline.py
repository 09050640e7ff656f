"""Ties sources, methods and writers together: file in, map files out.

The core (cloud, grid, methods, kernels) never reads files or prints; this
module does the I/O around it for the CLI and for Python users.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from cloud2grid.cloud import PointCloud
from cloud2grid.config import resolve_params
from cloud2grid.grid import GridSpec, OccupancyGrid
from cloud2grid.methods import MethodParams, get_method

__all__ = ["ConversionResult", "convert", "convert_file", "output_paths"]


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
class ConversionResult:
    """What ``convert_file`` did: the cloud read, the grid made, the files written."""

    cloud: PointCloud
    grid: OccupancyGrid
    written: list[Path] = field(default_factory=list)
    timings_ms: dict[str, float] = field(default_factory=dict)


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
) -> ConversionResult:
    """Read a cloud file, run a method, write map.yaml + map.pgm (+ preview, npz, labelled PLY).

    All outputs are written atomically as one group: either all appear or none.
    """
    from cloud2grid.io.readers import read_cloud
    from cloud2grid.io.writers import write_outputs

    t0 = time.perf_counter()
    m, p = resolve_params(method, config, params, option_args)
    t1 = time.perf_counter()
    cloud = read_cloud(input_path, format)
    t2 = time.perf_counter()
    grid = m.run(cloud, p, None)
    t3 = time.perf_counter()
    outs = output_paths(
        Path(output_yaml), png=png, npz=npz, ply=ply, clusters=None if clusters is None else Path(clusters)
    )
    written = write_outputs(grid, outs, cloud=cloud)
    t4 = time.perf_counter()
    timings = {"config": t1 - t0, "read": t2 - t1, "method": t3 - t2, "write": t4 - t3}
    return ConversionResult(cloud, grid, written, {k: v * 1e3 for k, v in timings.items()})
