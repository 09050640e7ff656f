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
from pathlib import Path
from typing import Any

import numpy as np

from cloud2grid.core.errors import ConfigError, CorruptFileError, InputNotFoundError, UnsupportedDtypeError
from cloud2grid.core.grid import GridSpec, OccupancyGrid
from cloud2grid.core.safeyaml import short_repr
from cloud2grid.io.atomic import AtomicGroup, atomic_write_bytes
from cloud2grid.io.mapfile import check_output_target
from cloud2grid.io.readers.npy import NpzArchive

__all__ = ["FORMAT", "VERSION", "grid_to_npz_bytes", "read_npz", "write_npz"]

FORMAT = "cloud2grid.grid"  # the archive's format tag (not a module path: it never changes)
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
    """Read a grid written by ``write_npz`` (member sizes checked first, never unpickled).

    Raises:
        InputNotFoundError: no such file, or unreadable.
        CorruptFileError: not a cloud2grid grid archive, or inconsistent contents.
    """
    p = Path(path)
    try:
        if not p.is_file():
            raise InputNotFoundError(
                "grid file does not exist" if not p.exists() else "grid file is not a regular file", p
            )
        with NpzArchive(p) as z:
            files = set(z.infos)
            for key in ("data", "meta"):
                if key not in files:
                    raise CorruptFileError(f"not a cloud2grid grid archive: no '{key}' array", p)
            meta_arr = z.load("meta")
            if meta_arr.dtype.kind != "U" or meta_arr.shape != ():
                raise CorruptFileError("not a cloud2grid grid archive: 'meta' is not a JSON string", p)
            meta = json.loads(str(meta_arr[()]))
            if not isinstance(meta, dict) or meta.get("format") != FORMAT:
                raise CorruptFileError("not a cloud2grid grid archive: wrong format tag", p)
            if int(meta.get("version", 0)) > VERSION:
                raise CorruptFileError(
                    f"grid archive version {short_repr(meta['version'])} is newer than {VERSION}", p
                )
            s = meta["spec"]
            spec = GridSpec(
                float(s["resolution"]), int(s["width"]), int(s["height"]),
                float(s["origin_x"]), float(s["origin_y"]), float(s["origin_yaw"]), str(s["frame_id"]),
            )  # fmt: skip
            shape, dtype = z.header("data")
            if dtype != np.int8 or shape != spec.shape:
                raise CorruptFileError(
                    f"grid data is {shape} of {dtype}, the spec says {spec.shape} of int8", p
                )
            data = z.load("data")
            layers = {}
            for k, name in enumerate(list(meta["layers"])):
                key = f"layer_{k}"
                if key not in files:
                    raise CorruptFileError(f"layer {short_repr(name)} ({key}) is missing", p)
                layers[str(name)] = np.asarray(z.load(key), dtype=np.float32)
            labels = np.asarray(z.load("point_labels"), dtype=np.uint8) if "point_labels" in files else None
            point_fields = {}
            for k, name in enumerate(list(meta.get("point_fields", []))):
                key = f"point_field_{k}"
                if key not in files:
                    raise CorruptFileError(f"point field {short_repr(name)} ({key}) is missing", p)
                point_fields[str(name)] = z.load(key)
            return OccupancyGrid(
                spec, data, layers, labels, str(meta.get("method", "")), dict(meta.get("stats", {})),
                point_fields, dict(meta.get("extras", {})),
            )  # fmt: skip
    except (CorruptFileError, InputNotFoundError) as exc:
        if exc.path is None:
            raise type(exc)(exc.problem, p) from None
        raise
    except UnsupportedDtypeError as exc:
        raise CorruptFileError(f"not a cloud2grid grid archive: {exc.problem}", p) from None
    except OSError as exc:
        raise InputNotFoundError(f"cannot read grid file: {exc.strerror or exc}", p) from exc
    except (ValueError, KeyError, TypeError, OverflowError, RecursionError, ConfigError) as exc:
        # json / int() / float() / GridSpec / OccupancyGrid on damaged metadata
        raise CorruptFileError(
            f"inconsistent grid archive: {type(exc).__name__}: {short_repr(str(exc))}", p
        ) from exc
