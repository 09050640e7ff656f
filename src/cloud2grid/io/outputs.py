"""Registry of output writers and ``write_outputs``: every requested output, all or nothing."""

from __future__ import annotations

import json
import sys
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import numpy.typing as npt

from cloud2grid.core.cloud import PointCloud
from cloud2grid.core.errors import ConfigError
from cloud2grid.core.grid import OccupancyGrid
from cloud2grid.io.atomic import AtomicGroup, atomic_group
from cloud2grid.io.mapfile import check_output_target, map_files, write_map
from cloud2grid.io.npz import write_npz
from cloud2grid.io.ply import write_labelled_ply
from cloud2grid.io.preview import auto_scale, write_png

__all__ = ["WRITERS", "WriteFn", "WriterSpec", "write_outputs"]

WriteFn = Callable[[OccupancyGrid, PointCloud | None, Path, AtomicGroup], None]

#: cloud fields copied into the labelled PLY as extra properties when present.
PLY_EXTRA_FIELDS = ("cluster",)


def _single(path: Path) -> list[Path]:
    return [path]


@dataclass(frozen=True)
class WriterSpec:
    """One output kind.

    Attributes:
        name: key in ``WRITERS`` (``map``, ``png``, ``npz``, ``ply``).
        suffix: the file suffix a CLI gives this output by default.
        write: ``write(grid, cloud, path, group)``: add the files to ``group``.
        description: one line for ``--help``.
        files: the paths ``write`` produces for a given ``path``.
        needs_cloud: True when ``write`` needs the input cloud and point labels.
        stdout: the output may go to standard output with the path ``-`` (one text document).
    """

    name: str
    suffix: str
    write: WriteFn
    description: str
    files: Callable[[Path], list[Path]] = field(default=_single)
    needs_cloud: bool = False
    stdout: bool = False


def _write_map(grid: OccupancyGrid, cloud: PointCloud | None, path: Path, group: AtomicGroup) -> None:
    write_map(grid, path, group=group)


def _map_files(path: Path) -> list[Path]:
    return list(map_files(path, "pgm"))


def _write_png(grid: OccupancyGrid, cloud: PointCloud | None, path: Path, group: AtomicGroup) -> None:
    write_png(grid, path, scale=auto_scale(grid.spec), group=group)


def _write_npz(grid: OccupancyGrid, cloud: PointCloud | None, path: Path, group: AtomicGroup) -> None:
    write_npz(grid, path, group=group)


def _check_ply_inputs(
    grid: OccupancyGrid, cloud: PointCloud | None
) -> tuple[PointCloud, npt.NDArray[np.uint8]]:
    labels = grid.point_labels
    if cloud is None:
        raise ConfigError("the 'ply' output (labelled cloud) needs the input cloud")
    if labels is None:
        raise ConfigError(
            f"the 'ply' output needs per-point labels, and method {grid.method or '?'!r} produced none"
        )
    if len(labels) != len(cloud):
        raise ConfigError(
            f"the 'ply' output needs one label per point: {len(labels)} labels, {len(cloud)} points"
        )
    return cloud, labels


def _write_ply(grid: OccupancyGrid, cloud: PointCloud | None, path: Path, group: AtomicGroup) -> None:
    c, labels = _check_ply_inputs(grid, cloud)
    extra = {k: c.fields[k] for k in PLY_EXTRA_FIELDS if k in c.fields and c.fields[k].ndim == 1}
    extra.update({k: v for k, v in grid.point_fields.items() if v.ndim == 1})
    write_labelled_ply(c, labels, path, extra=extra, group=group)


def _write_clusters(grid: OccupancyGrid, cloud: PointCloud | None, path: Path, group: AtomicGroup) -> None:
    if "clusters" not in grid.extras:
        raise ConfigError(
            f"method {grid.method or '?'!r} reports no clusters; --clusters-out needs e.g. fogg"
        )
    group.write_bytes(path, _clusters_json(grid))


def _clusters_json(grid: OccupancyGrid) -> bytes:
    doc = {"method": grid.method, "frame_id": grid.spec.frame_id, "clusters": grid.extras["clusters"]}
    return (json.dumps(doc, indent=2) + "\n").encode()


WRITERS: dict[str, WriterSpec] = {
    w.name: w
    for w in (
        WriterSpec("map", ".yaml", _write_map, "map_server / Nav2 map: YAML + trinary PGM", _map_files),
        WriterSpec("png", ".png", _write_png, "PNG preview (free white, occupied black, unknown grey)"),
        WriterSpec("npz", ".npz", _write_npz, "lossless numpy archive: grid, geometry, layers, labels"),
        WriterSpec(
            "ply", ".ply", _write_ply, "input cloud with per-point labels (binary PLY)", needs_cloud=True
        ),
        WriterSpec(
            "clusters",
            ".json",
            _write_clusters,
            "per-cluster footprints as JSON (methods that cluster)",
            stdout=True,
        ),
    )
}


def write_outputs(
    grid: OccupancyGrid,
    outputs: Mapping[str, str | Path],
    cloud: PointCloud | None = None,
) -> list[Path]:
    """Write every output in ``outputs`` (writer name → path) in one atomic group.

    Either all files appear or none does (existing files are left untouched
    on failure). Returns every path written, e.g. both the map's yaml and pgm.
    The path ``-`` sends an output that allows it (``clusters``) to standard output,
    after the files are in place; other outputs refuse it.

    Raises:
        ConfigError: unknown writer name, two outputs on one path, or a ``ply``
            output without a cloud / labels.
        OutputError: a file cannot be written.
    """
    plan: list[tuple[WriterSpec, Path]] = []
    to_stdout: list[WriterSpec] = []
    for name, path in outputs.items():
        spec = WRITERS.get(name)
        if spec is None:
            raise ConfigError(f"unknown output {name!r} (known: {', '.join(WRITERS)})")
        if str(path) == "-":
            if not spec.stdout:
                raise ConfigError(f"the {name!r} output cannot go to standard output ('-'); give a file path")
            if name == "clusters" and "clusters" not in grid.extras:
                raise ConfigError(
                    f"method {grid.method or '?'!r} reports no clusters; --clusters-out needs e.g. fogg"
                )
            to_stdout.append(spec)
            continue
        if spec.needs_cloud:
            _check_ply_inputs(grid, cloud)
        if name == "clusters" and "clusters" not in grid.extras:
            raise ConfigError(
                f"method {grid.method or '?'!r} reports no clusters; --clusters-out needs e.g. fogg"
            )
        plan.append((spec, Path(path)))
    files: list[Path] = []
    for spec, path in plan:
        files += spec.files(path)
    seen: set[Path] = set()
    for f in files:
        key = Path(f).absolute()
        if key in seen:
            raise ConfigError(f"two outputs would write the same file {f}")
        seen.add(key)
    for f in files:
        check_output_target(f)
    with atomic_group() as group:
        for spec, path in plan:
            spec.write(grid, cloud, path, group)
    if to_stdout:  # only the clusters writer allows "-"
        sys.stdout.buffer.write(_clusters_json(grid))
        sys.stdout.flush()
    return files
