"""Lossless ``.npz`` archive of an ``OccupancyGrid``: data, geometry, layers, point labels, stats.

Layout (no pickled objects, so ``allow_pickle=False`` reads it):

* ``data``: (height, width) int8 grid values.
* ``meta``: 0-d unicode array holding JSON: ``format``, ``version``, ``spec``
  (resolution m, width, height, origin_x m, origin_y m, origin_yaw rad,
  frame_id), ``method``, ``stats`` and the ordered ``layers`` names.
* ``layer_<k>``: (height, width) float32 for the k-th layer name.
* ``point_labels``: (N,) uint8, only when the grid has them.
"""

from __future__ import annotations

import io
import json
import zipfile
import zlib
from pathlib import Path
from typing import Any

import numpy as np

from cloud2grid.core.errors import ConfigError, CorruptFileError, InputNotFoundError
from cloud2grid.core.grid import GridSpec, OccupancyGrid
from cloud2grid.io.atomic import AtomicGroup, atomic_write_bytes
from cloud2grid.io.mapfile import check_output_target

__all__ = ["FORMAT", "VERSION", "grid_to_npz_bytes", "read_npz", "write_npz"]

FORMAT = "cloud2grid.core.grid"
VERSION = 1


def grid_to_npz_bytes(grid: OccupancyGrid) -> bytes:
    """The compressed ``.npz`` bytes of ``grid``."""
    spec = grid.spec
    names = list(grid.layers)
    meta = {
        "format": FORMAT,
        "version": VERSION,
        "spec": {
            "resolution": spec.resolution,
            "width": spec.width,
            "height": spec.height,
            "origin_x": spec.origin_x,
            "origin_y": spec.origin_y,
            "origin_yaw": spec.origin_yaw,
            "frame_id": spec.frame_id,
        },
        "method": grid.method,
        "stats": dict(grid.stats),
        "layers": names,
        "point_fields": list(grid.point_fields),
        "extras": grid.extras,
    }
    arrays: dict[str, Any] = {
        "data": np.ascontiguousarray(grid.data, dtype=np.int8),
        "meta": np.array(json.dumps(meta)),
    }
    for k, name in enumerate(names):
        arrays[f"layer_{k}"] = np.ascontiguousarray(grid.layers[name], dtype=np.float32)
    if grid.point_labels is not None:
        arrays["point_labels"] = np.ascontiguousarray(grid.point_labels, dtype=np.uint8)
    for k, name in enumerate(grid.point_fields):
        arrays[f"point_field_{k}"] = np.ascontiguousarray(grid.point_fields[name])
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    return buf.getvalue()


def write_npz(grid: OccupancyGrid, path: str | Path, group: AtomicGroup | None = None) -> Path:
    """Write ``grid`` to ``path`` as ``.npz`` (atomically, or into ``group``)."""
    target = Path(path)
    check_output_target(target)
    data = grid_to_npz_bytes(grid)
    atomic_write_bytes(target, data, group)
    return target


def read_npz(path: str | Path) -> OccupancyGrid:
    """Read a grid written by ``write_npz``.

    Raises:
        InputNotFoundError: no such file.
        CorruptFileError: not a cloud2grid grid archive, or inconsistent contents.
    """
    p = Path(path)
    if not p.is_file():
        raise InputNotFoundError(
            "grid file does not exist" if not p.exists() else "grid file is not a file", p
        )
    try:
        with np.load(p, allow_pickle=False) as z:
            files = set(z.files)
            for key in ("data", "meta"):
                if key not in files:
                    raise CorruptFileError(f"not a cloud2grid grid archive: no '{key}' array", p)
            meta = json.loads(str(z["meta"][()]))
            if not isinstance(meta, dict) or meta.get("format") != FORMAT:
                raise CorruptFileError("not a cloud2grid grid archive: wrong format tag", p)
            if int(meta.get("version", 0)) > VERSION:
                raise CorruptFileError(f"grid archive version {meta['version']} is newer than {VERSION}", p)
            s = meta["spec"]
            spec = GridSpec(
                float(s["resolution"]), int(s["width"]), int(s["height"]),
                float(s["origin_x"]), float(s["origin_y"]), float(s["origin_yaw"]), str(s["frame_id"]),
            )  # fmt: skip
            data = np.asarray(z["data"])
            if data.dtype != np.int8:
                raise CorruptFileError(f"grid data has dtype {data.dtype}, expected int8", p)
            layers = {}
            for k, name in enumerate(meta["layers"]):
                key = f"layer_{k}"
                if key not in files:
                    raise CorruptFileError(f"layer {name!r} ({key}) is missing", p)
                layers[str(name)] = np.asarray(z[key], dtype=np.float32)
            labels = np.asarray(z["point_labels"], dtype=np.uint8) if "point_labels" in files else None
            point_fields = {}
            for k, name in enumerate(meta.get("point_fields", [])):
                key = f"point_field_{k}"
                if key not in files:
                    raise CorruptFileError(f"point field {name!r} ({key}) is missing", p)
                point_fields[str(name)] = np.asarray(z[key])
            return OccupancyGrid(
                spec, data, layers, labels, str(meta.get("method", "")), dict(meta.get("stats", {})),
                point_fields, dict(meta.get("extras", {})),
            )  # fmt: skip
    except CorruptFileError:
        raise
    except (zipfile.BadZipFile, EOFError, zlib.error) as exc:
        raise CorruptFileError(f"not a readable .npz archive: {exc}", p) from exc
    except OSError as exc:
        raise InputNotFoundError(f"cannot read grid file: {exc.strerror or exc}", p) from exc
    except (ValueError, KeyError, TypeError, ConfigError) as exc:
        raise CorruptFileError(f"inconsistent grid archive: {exc}", p) from exc
