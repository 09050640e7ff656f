"""Streaming conversion: clouds bigger than memory, grids bigger than one image.

The input is read in chunks (the reader's chunked capability, ``io.readers.open_chunks``),
each chunk prepared exactly as the one-pass cloud would be (``frames.prepare.apply_preparation``:
the same frame steps and floor alignment, the floor found on the very points the one-pass
floor search samples), then:

* **pointwise methods** (``Method.reduction``: height) reduce every chunk into per-cell
  statistics that merge associatively. A first pass finds the grid's extent, a second
  accumulates. When the statistics fit the memory budget they live for the whole grid;
  otherwise the points are partitioned on disk by map tile (``io.pointstore``) and each tile
  is reduced on its own. Memory is bounded by the grid (or one tile), not the point count.
* **neighbourhood methods** (``Method.tiling``: slope) are partitioned by tile on disk and
  run tile by tile on the tile's points plus every point within the method's overlap margin,
  in the input's order: the same cells as a one-pass run.

The map is written as one map (``layout="single"``, the usual cap on cells applies), as
tiles (``"tiles"``: a map_server map per tile plus an index) or as one PGM written band by
band (``"strips"``); see ``io.bigmap``. Everything is written atomically as one group.
"""

from __future__ import annotations

import importlib
import math
import os
import queue
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

from cloud2grid.core.cloud import PointCloud
from cloud2grid.core.errors import Cloud2GridError, ConfigError, InputError
from cloud2grid.core.grid import UNKNOWN, GridSpec, OccupancyGrid
from cloud2grid.frames.prepare import Preparation, apply_preparation
from cloud2grid.methods.base import Extent, MethodParams, grid_from_extent, merge_extents
from cloud2grid.pipelines.convert import Converter

__all__ = [
    "ONE_PASS_BYTES_PER_POINT",
    "MapLayout",
    "StreamOptions",
    "StreamResult",
    "available_memory",
    "parse_size",
    "should_stream",
    "stream_convert",
]

MapLayout = Literal["single", "tiles", "strips"]

#: methods that stream their own way (neither a per-cell reduction nor a fixed tile margin):
#: method name → ``module:function(inp, yaml_path, group, png, npz) -> StreamResult``
STREAMERS: dict[str, str] = {"fogg": "cloud2grid.pipelines.cluster_tiles:tiled_clusters"}
LAYOUTS: tuple[str, ...] = ("single", "tiles", "strips")

#: one-pass peak memory per input point (measured: a 10 M-point PCD peaks at 0.9-1.0 GB)
ONE_PASS_BYTES_PER_POINT = 110
#: cells per tile edge of tiled maps and of the on-disk partition, unless asked otherwise
DEFAULT_TILE_CELLS = 4096
#: working memory per grid cell on top of a reduction's statistics (the int8 map, the layers
#: the finished grid carries and the temporaries of finishing)
_FINISH_BYTES_PER_CELL = 48
#: working memory per point in a chunk (raw block, coordinates, prepared copy, masks, fields)
_CHUNK_BYTES_PER_POINT = 80
#: a grid this big is never accumulated in memory whatever the budget
_HUGE = 1 << 62

Progress = Callable[[str, int, int | None], None]


def available_memory() -> int:
    """Bytes of memory available now (``MemAvailable`` of /proc/meminfo; 4 GiB if unknown)."""
    try:
        with open("/proc/meminfo", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return 4 << 30


def parse_size(text: str) -> int:
    """``"2G"``, ``"512M"``, ``"1.5GiB"``, ``"100000000"`` → bytes (ConfigError otherwise)."""
    t = text.strip().upper().removesuffix("B").removesuffix("I")
    scale = 1
    for suffix, mult in (("K", 1 << 10), ("M", 1 << 20), ("G", 1 << 30), ("T", 1 << 40)):
        if t.endswith(suffix):
            t, scale = t[:-1], mult
            break
    try:
        value = float(t)
    except ValueError:
        raise ConfigError(
            f"memory size must be a number of bytes with an optional K/M/G/T suffix, got {text!r}"
        ) from None
    if not (math.isfinite(value) and value > 0):
        raise ConfigError(f"memory size must be positive, got {text!r}")
    return int(value * scale)


@dataclass(frozen=True)
class StreamOptions:
    """How a stream runs.

    Attributes:
        chunk_points: points per chunk read.
        memory: memory budget, bytes (None = half the memory available now).
        layout: ``single`` map, ``tiles`` (a map per tile + index) or ``strips`` (one PGM
            written band by band); see ``io.bigmap``.
        tile_cells: tile edge, cells (tiled maps, the on-disk partition, neighbourhood tiles).
        scratch: directory for scratch files (None = ``$CLOUD2GRID_TMPDIR`` or the system's).
        prefetch: read and prepare the next chunk in a second thread while one is reduced.
        partition: True = always partition the points by tile on disk and reduce tile by tile,
            False = never (the statistics must fit), None = when they do not fit the budget.
    """

    chunk_points: int = 1 << 20
    memory: int | None = None
    layout: MapLayout = "single"
    tile_cells: int = DEFAULT_TILE_CELLS
    scratch: Path | None = None
    prefetch: bool = True
    partition: bool | None = None

    def __post_init__(self) -> None:
        if self.chunk_points < 1:
            raise ConfigError(f"chunk size must be at least 1 point, got {self.chunk_points}")
        if self.layout not in LAYOUTS:
            raise ConfigError(f"map layout must be one of {', '.join(LAYOUTS)}, got {self.layout!r}")
        if self.tile_cells < 16:
            raise ConfigError(f"tiles must be at least 16 cells across, got {self.tile_cells}")
        if self.memory is not None and self.memory < (64 << 20):
            raise ConfigError(f"memory budget must be at least 64 MB, got {self.memory} bytes")

    def budget(self) -> int:
        return self.memory if self.memory is not None else max(256 << 20, available_memory() // 2)


@dataclass
class StreamResult:
    """What ``stream_convert`` did.

    ``grid`` is the whole grid when it was assembled in memory (layout ``single``, or a grid
    that fit), else None (the map was written tile by tile); ``spec`` is its geometry either way.
    """

    spec: GridSpec
    grid: OccupancyGrid | None
    written: list[Path]
    preparation: Preparation
    stats: dict[str, float]
    timings_ms: dict[str, float] = field(default_factory=dict)
    passes: int = 0
    tiles: int = 0
    mode: str = "memory"
    points: int = 0
    notes: list[str] = field(default_factory=list)
    #: what the stream did, for the user (not a warning)
    info: list[str] = field(default_factory=list)


# --------------------------------------------------------------------------- the decision


def should_stream(
    input_path: str | Path,
    converter: Converter,
    format: str | None = None,
    options: StreamOptions | None = None,
) -> tuple[bool, str]:
    """Whether ``convert`` should stream ``input_path``, and why: the one-pass conversion's
    estimated peak (``ONE_PASS_BYTES_PER_POINT`` per point from the header's count, or the
    file size for formats without one) against the memory budget."""
    from cloud2grid.io.readers import can_chunk, format_for, open_chunks

    opts = options or StreamOptions()
    path = Path(input_path)
    spec = format_for(path, format)
    if not can_chunk(path, format):
        return False, f"the {spec.name} reader reads in one pass only"
    method = converter.method
    if not _streams(method):
        return False, f"method {method.name!r} converts in one pass only"
    if _terrain_refusal(converter) is not None:
        return False, f"method {method.name!r} converts on the terrain in one pass only"
    with open_chunks(path, format, **_reader_options(path, format, converter)) as reader:
        info = reader.info
    if info.organized is not None:
        return False, "organized (image-like) clouds are converted in one pass"
    size = path.stat().st_size
    points = info.points if info.points is not None else size // 30
    need = points * ONE_PASS_BYTES_PER_POINT
    budget = opts.budget()
    verdict = need > budget
    return verdict, (
        f"{points:,} points: one pass would need about {need / 2**30:.1f} GiB, the budget is {budget / 2**30:.1f} GiB"
    )


def _streams(method: Any) -> bool:
    return method.reduction is not None or method.tiling is not None or method.name in STREAMERS


def _terrain_refusal(converter: Converter) -> str | None:
    """Why ``converter`` cannot stream on its ground model (None: it can). A method streams on
    the terrain (``ground_model`` terrain / auto) only with a ``TerrainReduction``: the
    neighbourhood methods' tiles would each see a piece of the terrain (drops, steps and the
    growth from the sensor look across tiles), a silently different map."""
    method = converter.method
    model = getattr(converter.params, "ground_model", "plane")
    if model == "plane" or method.terrain is not None:
        return None
    return (
        f"method {method.name!r} with ground_model {model} cannot stream (its tiles would each see a piece "
        "of the terrain: drops, steps and the growth from the sensor look across tiles); convert in one pass "
        "(--no-stream), or stream with ground_model plane or method height"
    )


def _reader_options(path: Path, format: str | None, converter: Converter) -> dict[str, Any]:
    from cloud2grid.io.readers import reader_options

    return converter.source.reader_options(reader_options(path, format))


# --------------------------------------------------------------------------- the input


def _ahead(it: Iterator[Any], depth: int = 2) -> Iterator[Any]:
    """``it`` produced in a second thread, at most ``depth`` items ahead (errors re-raised here)."""
    q: queue.Queue[tuple[str, Any]] = queue.Queue(maxsize=depth)
    stop = threading.Event()

    def run() -> None:
        try:
            for item in it:
                while not stop.is_set():
                    try:
                        q.put(("item", item), timeout=0.1)
                        break
                    except queue.Full:
                        continue
                if stop.is_set():
                    return
            q.put(("end", None))
        except BaseException as exc:  # handed to the consumer
            q.put(("error", exc))

    t = threading.Thread(target=run, name="cloud2grid-read-ahead", daemon=True)
    t.start()
    try:
        while True:
            kind, item = q.get()
            if kind == "end":
                return
            if kind == "error":
                raise item
            yield item
    finally:
        stop.set()
        while t.is_alive():
            try:
                q.get_nowait()
            except queue.Empty:
                t.join(0.05)


@dataclass
class _Input:
    """An opened chunked input and how its chunks are prepared."""

    path: Path
    reader: Any  # io.readers.chunked.ChunkedReader
    converter: Converter
    options: StreamOptions
    progress: Progress | None
    prep: Preparation | None = None
    frame_id: str = ""
    points: int = 0
    passes: int = 0

    def raw(self, fields: tuple[str, ...] | None = (), label: str = "read") -> Iterator[PointCloud]:
        from cloud2grid.io.readers import read_chunks

        self.passes += 1
        done = 0
        total = self.reader.info.points
        it: Iterator[PointCloud] = read_chunks(self.reader, self.options.chunk_points, fields)
        for chunk in it:
            done += len(chunk) + chunk.dropped_nonfinite
            if self.progress is not None:
                self.progress(label, done, total)
            yield chunk

    def prepared(
        self, fields: tuple[str, ...] | None = (), label: str = "read"
    ) -> Iterator[tuple[int, PointCloud]]:
        """(sequence number of the chunk's first point among the finite points, prepared chunk)."""
        prep = self.prep
        assert prep is not None

        def gen() -> Iterator[tuple[int, PointCloud]]:
            seq = 0
            for chunk in self.raw(fields, label):
                yield seq, apply_preparation(chunk, prep)
                seq += len(chunk)
            self.points = seq

        return _ahead(gen()) if self.options.prefetch else gen()


def _prepare(inp: _Input) -> None:
    """The one-pass preparation, found on the stream: the floor search runs on exactly the points
    the one-pass search samples (every ``step``-th finite point), so it finds the same floor."""
    conv = inp.converter
    src = conv.source
    peek = inp.raw(None, "header")
    first = next(peek, None)
    peek.close()  # type: ignore[attr-defined]
    assert first is not None  # read_chunks raises EmptyCloudError otherwise
    inp.passes -= 1  # a peek, not a pass
    if not src.align_ground:
        _prepared, inp.prep = conv.prepare(first)
        inp.frame_id = _prepared.frame_id
        return
    from cloud2grid.frames.prepare import frame_convention

    conv_name, _ = frame_convention(first, src.frame, src.preset)
    target = src.ground_params(conv_name).samples
    n = _count_finite(inp) if inp.reader.info.points is None else inp.reader.info.points
    for _attempt in range(2):
        step = max(1, -(-n // target))
        xyz: list[npt.NDArray[np.float32]] = []
        seen = 0
        for chunk in inp.raw((), "floor sample"):
            k0 = (-seen) % step
            xyz.append(chunk.xyz[k0::step])
            seen += len(chunk)
        if seen == n:
            break
        n = seen  # non-finite points were dropped: sample again with the right step
    sample = PointCloud(
        np.concatenate(xyz) if xyz else np.empty((0, 3), np.float32),
        frame_id=first.frame_id, sensor_pose=first.sensor_pose, file_to_cloud=first.file_to_cloud,
    )  # fmt: skip
    prepared, inp.prep = conv.prepare(sample)
    inp.frame_id = prepared.frame_id


def _count_finite(inp: _Input) -> int:
    return sum(len(c) for c in inp.raw((), "count"))


# --------------------------------------------------------------------------- outputs


class _Emitter:
    """Collects finished tiles into the chosen layout (the whole grid, map tiles, strips)."""

    def __init__(
        self,
        spec: GridSpec,
        method: str,
        options: StreamOptions,
        yaml_path: Path,
        group: Any,
        keep_layers: bool,
    ) -> None:
        from cloud2grid.io.bigmap import StripMapWriter, TiledMapWriter

        self.spec = spec
        self.method = method
        self.layout = options.layout
        self.tile_cells = options.tile_cells
        self.group = group
        self.keep_layers = keep_layers
        self.grid: OccupancyGrid | None = None
        self.tiled: TiledMapWriter | None = None
        self.strips: StripMapWriter | None = None
        self.row_buffer: dict[int, OccupancyGrid] = {}
        self.stats: dict[str, float] = {}
        self.extras: dict[str, Any] = {}
        self.count = 0
        if self.layout == "single":
            self.grid = OccupancyGrid.unknown(spec, method=method)
        elif self.layout == "tiles":
            self.tiled = TiledMapWriter(yaml_path, spec, options.tile_cells, group, method)
        else:
            self.strips = StripMapWriter(yaml_path, spec, group)

    def add_stats(self, stats: dict[str, float]) -> None:
        for k, v in stats.items():
            self.stats[k] = self.stats.get(k, 0.0) + float(v)

    def add(self, tile: OccupancyGrid, row: int, col: int) -> None:
        self.count += 1
        self.add_stats(tile.stats)
        for k, v in tile.extras.items():
            self.extras.setdefault(k, v)
        i0, j0 = tile.spec.offset
        h, w = tile.spec.shape
        if self.grid is not None:
            self.grid.data[j0 : j0 + h, i0 : i0 + w] = tile.data
            if self.keep_layers:
                for name, layer in tile.layers.items():
                    if name not in self.grid.layers:
                        self.grid.layers[name] = np.full(self.spec.shape, np.nan, dtype=np.float32)
                    self.grid.layers[name][j0 : j0 + h, i0 : i0 + w] = layer
        elif self.tiled is not None:
            self.tiled.add(tile, row, col)
        else:
            self._band(tile, row, col)

    def _band(self, tile: OccupancyGrid, row: int, col: int) -> None:
        """Strips: tiles come a row at a time from the top; a complete row is one band."""
        assert self.strips is not None
        cols = math.ceil(self.spec.width / self.tile_cells)
        self.row_buffer[col] = tile
        if len(self.row_buffer) < cols:
            return
        first = self.row_buffer[0]
        data = np.concatenate([self.row_buffer[c].data for c in range(cols)], axis=1)
        j0, h = first.spec.offset[1], first.spec.height
        self.strips.add(OccupancyGrid(self.spec.window(0, j0, self.spec.width, h), data))
        self.row_buffer.clear()

    def finish(
        self, prep: Preparation, png: bool, npz: bool, yaml_path: Path
    ) -> tuple[list[Path], OccupancyGrid | None, list[str]]:
        notes: list[str] = []
        frame = prep.metadata()
        if self.grid is not None:
            from cloud2grid.io.outputs import WRITERS
            from cloud2grid.pipelines.convert import output_paths

            grid = self.grid
            grid.stats = dict(self.stats)
            grid.extras.update(self.extras)
            grid.extras["frame"] = frame
            files: list[Path] = []
            for name, path in output_paths(yaml_path, png=png, npz=npz).items():
                spec = WRITERS[name]
                spec.write(grid, None, path, self.group)
                files += spec.files(path)
            return files, grid, notes
        if png or npz:
            notes.append(
                f"no {'PNG preview' if png else ''}{' or ' if png and npz else ''}{'npz' if npz else ''} for a map written as {self.layout}"
            )
        if self.tiled is not None:
            return self.tiled.finish(frame), None, notes
        assert self.strips is not None
        self.strips.meta = OccupancyGrid.unknown(
            GridSpec(self.spec.resolution, 1, 1), method=self.method, extras={"frame": frame}
        )
        return self.strips.finish(), None, notes


# --------------------------------------------------------------------------- the conversion


def _fit_params(params: MethodParams, options: StreamOptions) -> MethodParams:
    """The parameters the grid is fitted with: for tiled layouts the cell cap holds per tile."""
    if options.layout == "single":
        return params
    if options.tile_cells * options.tile_cells > params.max_cells:
        raise ConfigError(
            f"map tiles of {options.tile_cells} x {options.tile_cells} cells exceed the cap of "
            f"{params.max_cells:,} cells per image; use a smaller --tile-cells or raise --max-cells"
        )
    return params.model_copy(update={"max_cells": _HUGE})


def stream_convert(
    input_path: str | Path,
    output_yaml: str | Path,
    converter: Converter,
    *,
    format: str | None = None,
    options: StreamOptions | None = None,
    png: bool = True,
    npz: bool = False,
    progress: Progress | None = None,
) -> StreamResult:
    """Convert a file chunk by chunk (see the module docstring) and write its map."""
    from cloud2grid.io.atomic import atomic_group
    from cloud2grid.io.readers import open_chunks

    opts = options or StreamOptions()
    path = Path(input_path)
    yaml_path = Path(output_yaml)
    method = converter.method
    if not _streams(method):
        raise ConfigError(f"method {method.name!r} cannot stream; convert in one pass (--no-stream)")
    refusal = _terrain_refusal(converter)
    if refusal is not None:
        raise ConfigError(refusal)
    t0 = time.perf_counter()
    reader = open_chunks(path, format, **_reader_options(path, format, converter))
    try:
        if reader.info.organized is not None and (method.reduction is None or converter.source.align_ground):
            raise ConfigError(
                f"{path}: an organized (image-like) cloud is converted in one pass (--no-stream): "
                "its normals and floor search use the image structure"
            )
        inp = _Input(path, reader, converter, opts, progress)
        _prepare(inp)
        assert inp.prep is not None
        t1 = time.perf_counter()
        with atomic_group() as group:
            if method.terrain is not None and getattr(converter.params, "ground_model", "plane") != "plane":
                from cloud2grid.pipelines.terrain import terrain_streamed

                res = terrain_streamed(inp, yaml_path, group, png, npz)
            elif method.reduction is not None:
                res = _reduce(inp, yaml_path, group, png, npz)
            elif method.tiling is not None:
                from cloud2grid.pipelines.tiles import tiled

                res = tiled(inp, yaml_path, group, png, npz)
            else:
                module, _, attr = STREAMERS[method.name].partition(":")
                res = getattr(importlib.import_module(module), attr)(inp, yaml_path, group, png, npz)
        t2 = time.perf_counter()
    except Cloud2GridError as exc:
        if exc.path is None and isinstance(exc, InputError):
            raise type(exc)(exc.problem, path) from exc
        raise
    finally:
        reader.close()
    res.timings_ms = {"prepare": (t1 - t0) * 1e3, "convert": (t2 - t1) * 1e3}
    return res


def _reduce(inp: _Input, yaml_path: Path, group: Any, png: bool, npz: bool) -> StreamResult:
    conv = inp.converter
    method = conv.method
    red = method.reduction
    assert red is not None and inp.prep is not None
    params = conv.params
    opts = inp.options
    ext: Extent | None = None
    if params.extent is None:
        for _seq, chunk in inp.prepared((), "extent"):
            ext = merge_extents(ext, red.extent(chunk, params))
    spec = grid_from_extent(ext, _fit_params(params, opts), None, inp.frame_id, red.ranged(params))
    budget = opts.budget() - opts.chunk_points * _CHUNK_BYTES_PER_POINT * 3
    need = spec.n_cells * (red.bytes_per_cell + _FINISH_BYTES_PER_CELL)
    in_memory = need <= budget if opts.partition is None else not opts.partition
    if in_memory and need > budget:
        raise ConfigError(
            f"the grid's statistics need about {need / 2**30:.1f} GiB, more than the memory budget "
            f"{budget / 2**30:.1f} GiB; let the stream partition the points by tile"
        )
    keep_layers = spec.n_cells * _FINISH_BYTES_PER_CELL <= budget
    emit = _Emitter(spec, method.name, opts, yaml_path, group, keep_layers=keep_layers)
    mode = "memory"
    if in_memory:
        stats = red.start(spec, params)
        for _seq, chunk in inp.prepared((), "reduce"):
            red.add(stats, chunk, params, spec)
        grid = red.finish(stats, params, spec)
        del stats
        emit_whole(emit, grid, opts.tile_cells)
    else:
        mode = "tiles"
        _reduce_tiles(inp, spec, emit)
    files, grid_out, notes = emit.finish(inp.prep, png, npz, yaml_path)
    return StreamResult(
        spec,
        grid_out,
        files,
        inp.prep,
        emit.stats,
        passes=inp.passes,
        tiles=emit.count,
        mode=mode,
        points=inp.points,
        notes=notes,
    )


def emit_whole(emit: _Emitter, grid: OccupancyGrid, tile_cells: int) -> None:
    """Hand a grid made whole in memory to the emitter (as it is, or cut into its map tiles)."""
    if emit.grid is not None:
        emit.grid = grid
        emit.add_stats(grid.stats)
        emit.count = 1
        return
    for row, col, window in _tiles(grid.spec, tile_cells, top_first=True):
        i0, j0 = window.offset
        h, w = window.shape
        emit.add(
            OccupancyGrid(window, grid.data[j0 : j0 + h, i0 : i0 + w], method=grid.method, stats={}),
            row,
            col,
        )
    emit.stats = dict(grid.stats)


def _tiles(spec: GridSpec, tc: int, *, top_first: bool) -> Iterator[tuple[int, int, GridSpec]]:
    """(row, col, window) of the tiles of ``spec``, rows from the top (highest y) when asked."""
    cols, rows = math.ceil(spec.width / tc), math.ceil(spec.height / tc)
    for r in reversed(range(rows)) if top_first else range(rows):
        for c in range(cols):
            i0, j0 = c * tc, r * tc
            yield r, c, spec.window(i0, j0, min(tc, spec.width - i0), min(tc, spec.height - j0))


def _records(chunk: PointCloud, fields: tuple[str, ...], seq0: int | None) -> np.ndarray:
    """A chunk as store records: x, y, z (float32), the fields asked for, and ``seq``."""
    dt: list[Any] = [("xyz", np.float32, (3,))]
    for name in fields:
        v = chunk.fields[name]
        dt.append((name, v.dtype, v.shape[1:]) if v.ndim > 1 else (name, v.dtype))
    if seq0 is not None:
        dt.append(("seq", np.int64))
    rec = np.empty(len(chunk), dtype=dt)
    rec["xyz"] = chunk.xyz
    for name in fields:
        rec[name] = chunk.fields[name]
    if seq0 is not None:
        rec["seq"] = np.arange(seq0, seq0 + len(chunk), dtype=np.int64)
    return rec


def _cloud_of(rec: np.ndarray, fields: tuple[str, ...], like: PointCloud | None, frame_id: str) -> PointCloud:
    return PointCloud(
        np.ascontiguousarray(rec["xyz"]),
        {name: np.ascontiguousarray(rec[name]) for name in fields},
        frame_id=frame_id,
        sensor_pose=None if like is None else like.sensor_pose,
    )


def _reduce_tiles(inp: _Input, spec: GridSpec, emit: _Emitter) -> None:
    """Statistics too big for memory: partition the points by map tile on disk, reduce each tile."""
    from cloud2grid.io.pointstore import PointStore
    from cloud2grid.kernels.binning import cell_indices

    conv = inp.converter
    red = conv.method.reduction
    assert red is not None
    params = conv.params
    tc = inp.options.tile_cells
    cols, rows = math.ceil(spec.width / tc), math.ceil(spec.height / tc)
    one = GridSpec(spec.resolution, 1, 1, frame_id=spec.frame_id)
    outside = red.start(one, params)
    like: PointCloud | None = None
    store = PointStore(
        _records(PointCloud(np.empty((0, 3), np.float32)), (), None).dtype, cols, rows, inp.options.scratch
    )
    try:
        for _seq, chunk in inp.prepared((), "partition"):
            like = chunk
            idx = cell_indices(chunk.xyz, *spec.raster())
            inside = idx >= 0
            i = idx % spec.width
            j = idx // spec.width
            buckets = np.where(inside, (j // tc) * cols + i // tc, -1)
            store.add(_records(chunk, (), None), buckets)
            if not inside.all():
                # points that fall in no cell still count in the statistics (ignored, out of range)
                red.add(outside, chunk.select(~inside), params, spec)
        store.finish()
        emit.add_stats(red.finish(outside, params, one).stats)
        n = inp.options.chunk_points
        for row, col, window in _tiles(spec, tc, top_first=True):
            stats = red.start(window, params)
            rec = store.read(col, row, col + 1, row + 1)
            for a in range(0, len(rec), n):
                red.add(stats, _cloud_of(rec[a : a + n], (), like, inp.frame_id), params, window)
            del rec
            tile = red.finish(stats, params, window)
            emit.add(tile, row, col)
            if inp.progress is not None:
                inp.progress("tiles", emit.count, rows * cols)
    finally:
        store.close()


def grid_is_empty(grid: OccupancyGrid) -> bool:
    """True when no cell of ``grid`` was observed."""
    return not bool((grid.data != UNKNOWN).any())


def workers_default() -> int:
    """Threads a stream may use (the CPUs this process may run on)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return os.cpu_count() or 1
