"""Maps beyond one image: tiled maps (a map_server map per tile plus an index) and one PGM
written band by band.

``TiledMapWriter`` writes each tile as soon as it is computed — ``<stem>_tiles/<stem>_<row>_<col>
.yaml`` + ``.pgm``, each a complete map_server / Nav2 map whose origin is the tile's own corner —
and, last, the index ``<stem>_index.yaml``: the whole grid's geometry and one entry per tile
(file, first cell, size, origin). Tiles with no observed cell (all unknown) are not written and
not listed. ``StripMapWriter`` writes one ``<stem>.pgm`` + ``<stem>.yaml`` (the ordinary map)
from bands of rows handed to it top band first, so the whole image is never in memory.

Both write into one ``AtomicGroup``: every file appears at the end, or none does.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, BinaryIO

import yaml

from cloud2grid.core.errors import ConfigError, OutputError
from cloud2grid.core.grid import UNKNOWN, GridSpec, OccupancyGrid
from cloud2grid.io.atomic import AtomicGroup
from cloud2grid.io.mapfile import (
    DEFAULT_FREE_THRESH,
    DEFAULT_OCCUPIED_THRESH,
    check_output_target,
    encode_pixels,
    map_yaml_text,
    metadata_text,
    write_map,
)

__all__ = ["INDEX_KEY", "StripMapWriter", "TiledMapWriter", "index_path", "read_tile_index", "tile_grid"]

#: the key that marks a tiled-map index (its value is the index format version)
INDEX_KEY = "cloud2grid_tiled_map"


def index_path(yaml_path: Path) -> Path:
    """``<stem>_index.yaml`` beside ``yaml_path``: the index of a tiled map."""
    return yaml_path.with_name(yaml_path.stem + "_index.yaml")


def tile_grid(spec: GridSpec, tile_cells: int) -> tuple[int, int]:
    """(columns, rows) of tiles of ``tile_cells`` × ``tile_cells`` covering ``spec``."""
    if tile_cells < 1:
        raise ConfigError(f"tile size must be at least 1 cell, got {tile_cells}")
    return math.ceil(spec.width / tile_cells), math.ceil(spec.height / tile_cells)


class TiledMapWriter:
    """Writes a tiled map tile by tile into ``group`` (see the module docstring)."""

    def __init__(
        self, yaml_path: Path, spec: GridSpec, tile_cells: int, group: AtomicGroup, method: str = ""
    ) -> None:
        self.yaml_path = Path(yaml_path)
        self.index = index_path(self.yaml_path)
        self.dir = self.yaml_path.with_name(self.yaml_path.stem + "_tiles")
        check_output_target(self.index)
        if self.dir.exists() and not self.dir.is_dir():
            raise OutputError("cannot write the map tiles: the path exists and is not a directory", self.dir)
        self.spec = spec
        self.tile_cells = tile_cells
        self.group = group
        self.method = method
        self.entries: list[dict[str, Any]] = []
        self.written: list[Path] = []

    def add(self, tile: OccupancyGrid, row: int, col: int) -> None:
        """Write one tile (a ``GridSpec.window`` grid) unless every cell is unknown."""
        if not (tile.data != UNKNOWN).any():
            return
        name = f"{self.yaml_path.stem}_{row}_{col}"
        files = write_map(tile, self.dir / f"{name}.yaml", group=self.group)
        self.written += files
        i0, j0 = tile.spec.offset
        self.entries.append(
            {
                "yaml": f"{self.dir.name}/{name}.yaml",
                "row": row,
                "col": col,
                "i0": i0,
                "j0": j0,
                "width": tile.spec.width,
                "height": tile.spec.height,
                "origin": [tile.spec.origin_x, tile.spec.origin_y, tile.spec.origin_yaw],
            }
        )

    def finish(self, frame: dict[str, Any] | None = None) -> list[Path]:
        """Write the index last; returns every file of the map."""
        s = self.spec
        doc: dict[str, Any] = {
            INDEX_KEY: 1,
            "resolution": s.resolution,
            "origin": [s.origin_x, s.origin_y, s.origin_yaw],
            "width": s.width,
            "height": s.height,
            "tile_cells": self.tile_cells,
            "method": self.method,
        }
        if frame:
            doc["frame"] = frame
        doc["tiles"] = self.entries
        self.group.write_bytes(
            self.index, yaml.safe_dump(doc, sort_keys=False, default_flow_style=None).encode()
        )
        return [*self.written, self.index]


def read_tile_index(path: Path) -> dict[str, Any]:
    """The parsed index of a tiled map (ConfigError when ``path`` is not one)."""
    doc = yaml.safe_load(Path(path).read_text(encoding="utf-8"))
    if not isinstance(doc, dict) or INDEX_KEY not in doc:
        raise ConfigError(f"{path} is not a cloud2grid tiled-map index")
    return doc


class StripMapWriter:
    """One map (``<stem>.yaml`` + ``<stem>.pgm``) written band by band, top band first.

    ``add(band)``: the int8 rows ``j0 .. j0 + h`` of the grid (row 0 = lowest y) as a
    ``GridSpec.window`` grid spanning the full width; bands must arrive from the highest j
    down, each ending where the previous one began. ``finish()`` checks that every row came.
    """

    def __init__(
        self, yaml_path: Path, spec: GridSpec, group: AtomicGroup, grid_meta: OccupancyGrid | None = None
    ) -> None:
        self.yaml_path = Path(yaml_path)
        self.image = self.yaml_path.with_suffix(".pgm")
        check_output_target(self.image)
        check_output_target(self.yaml_path)
        self.spec = spec
        self.group = group
        self.meta = grid_meta
        self.next_top = spec.height  # rows [next_top, height) are written
        self.fh: BinaryIO = group.open(self.image)
        header = f"P5\n# CREATOR: cloud2grid {spec.resolution:.3f} m/pix\n{spec.width} {spec.height}\n255\n"
        self.fh.write(header.encode("ascii"))

    def add(self, band: OccupancyGrid) -> None:
        i0, j0 = band.spec.offset
        h = band.spec.height
        if i0 != 0 or band.spec.width != self.spec.width:
            raise ConfigError("a map band must span the whole grid width")
        if j0 + h != self.next_top:
            raise ConfigError(f"map bands out of order: rows {j0}..{j0 + h} after row {self.next_top}")
        try:
            self.fh.write(encode_pixels(band.data).tobytes())
        except OSError as exc:
            raise OutputError(f"cannot write: {exc.strerror or exc}", self.image) from exc
        self.next_top = j0

    def finish(self) -> list[Path]:
        if self.next_top != 0:
            raise ConfigError(f"map bands missing: rows 0..{self.next_top} never came")
        self.group.close_file(self.fh, self.image)
        text = map_yaml_text(
            self.image.name, "trinary", self.spec, DEFAULT_OCCUPIED_THRESH, DEFAULT_FREE_THRESH
        )
        if self.meta is not None:
            text += metadata_text(self.meta)
        self.group.write_bytes(self.yaml_path, text.encode("utf-8"))
        return [self.image, self.yaml_path]
