"""The terrain ground model on a stream: clouds bigger than memory, the one-pass grid.

``frames.terrain`` splits the model into a LOCAL stage (every step that reads points, per
lattice cell, needing the points of a ``terrain_halo`` ring of cells around), a GLOBAL stage
(lattice only) and a CLASSIFY stage (per point). The stream runs them out of core:

1. **extent** — one pass: the bounds of the points the terrain is estimated from (the
   lattice) and of the points the grid holds (the map);
2. **partition** — one pass: each such point goes to an on-disk bucket of ``BAND_ROWS``
   lattice rows (``io.pointstore``), in input order;
3. **local** — strip by strip of whole lattice rows: the strip's buckets plus the halo's are
   read back and ``terrain_cells`` runs on the strip grown by the halo; the strip's own
   cells are pasted into the lattice's statistics. Each cell sees exactly its own and its
   neighbours' points, in input order, so its statistics are the one-pass ones bit for bit;
4. **global** — ``terrain_from_cells`` once on the whole lattice (growth from the sensor, the
   line-of-sight test, fill: what the one-pass model does with the same sensor — an
   accumulated map's sensor is its file's viewpoint, as in one pass);
5. **classify** — one more pass over the input: each chunk's points are labelled on the
   terrain (impossible returns, heights above it) and reduced per map cell by the method's
   ``TerrainReduction`` (counts and extremes accumulated in input order: exact).

Memory: the lattice's statistics and the terrain (about 100 bytes per lattice cell), the
method's per-cell statistics (``bytes_per_cell`` per map cell), one strip's points
(``LOCAL_BYTES_PER_POINT`` each, strips sized to the budget) and the chunks in flight — bounded
by the grid, not the point count. ``ground_model: auto`` takes the floor plane when the
terrain found lies on it (as in one pass) and then reduces the plane method instead.
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from cloud2grid.core.errors import ConfigError
from cloud2grid.frames.terrain import (
    TerrainCells,
    terrain_cells,
    terrain_from_cells,
    terrain_halo,
    terrain_lattice,
)
from cloud2grid.frames.view import FieldOfView
from cloud2grid.kernels.points import finite_bounds
from cloud2grid.kernels.terrain import lattice_bands
from cloud2grid.methods.base import Extent, grid_from_extent, merge_extents
from cloud2grid.methods.ground import (
    GroundedParams,
    GroundModel,
    ground_model_of,
    terrain_settings,
    wants_view,
)
from cloud2grid.pipelines.stream import (
    _CHUNK_BYTES_PER_POINT,
    _FINISH_BYTES_PER_CELL,
    StreamResult,
    _Emitter,
    _fit_params,
    _Input,
    _records,
    emit_whole,
)

__all__ = ["BAND_ROWS", "LOCAL_BYTES_PER_POINT", "terrain_streamed"]

#: lattice rows per on-disk bucket of the partition
BAND_ROWS = 8
#: working memory per point of a strip in the local stage (the record read, its coordinates,
#: the cell-sorted copy, cell and order indices)
LOCAL_BYTES_PER_POINT = 64
#: memory per lattice cell: the merged statistics, the global stage's arrays, the terrain
_LATTICE_BYTES_PER_CELL = 110
#: the least memory the local stage is left for its strips
_LEAST_STRIP_BYTES = 64 << 20


def terrain_streamed(inp: _Input, yaml_path: Path, group: Any, png: bool, npz: bool) -> StreamResult:
    """Run ``inp``'s method on the terrain out of core and write its map (see the module doc)."""
    conv = inp.converter
    method = conv.method
    tr = method.terrain
    assert tr is not None and inp.prep is not None
    params = conv.params
    if not isinstance(params, GroundedParams):
        raise ConfigError(f"method {method.name!r} has no ground model to stream on")
    opts = inp.options
    t0 = time.perf_counter()

    # 1. extent: the lattice's (points the terrain uses) and the map's (points the grid holds)
    bounds: Extent | None = None
    ext: Extent | None = None
    sensor = None
    view: FieldOfView | None = None
    for seq, chunk in inp.prepared((), "extent"):
        if seq == 0:
            sensor = chunk.sensor_origin
            if chunk.sensor_pose is not None and wants_view(params, chunk.sensor_pose):
                view = FieldOfView.start(chunk.sensor_pose)
        if view is not None and chunk.sensor_pose is not None:
            view.add(chunk.xyz, chunk.sensor_pose)  # every finite point, as the one-pass model
        bounds = merge_extents(bounds, finite_bounds(chunk.xyz, tr.keep(chunk, params)))
        if params.extent is None:
            ext = merge_extents(ext, tr.extent(chunk, params))
    spec = grid_from_extent(ext, _fit_params(params, opts), None, inp.frame_id, tr.ranged(params))
    settings = terrain_settings(params, inp.frame_id, sensor)
    tp = settings.params
    box = None
    if bounds is not None and bounds[2] > 0:
        lo, hi = bounds[0], bounds[1]
        box = (float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1]))
    lattice, lshape = terrain_lattice(box, tp.cell_size)
    rows, cols = lshape
    budget = opts.budget() - opts.chunk_points * _CHUNK_BYTES_PER_POINT * 3
    # the lattice lives through every stage; the grid's statistics and the finished map only
    # from the classify pass on, after the local stage's strips are gone
    lattice_bytes = rows * cols * _LATTICE_BYTES_PER_CELL
    fixed = lattice_bytes + spec.n_cells * (tr.bytes_per_cell + _FINISH_BYTES_PER_CELL)
    if fixed > budget or lattice_bytes + _LEAST_STRIP_BYTES > budget:
        raise ConfigError(
            f"the terrain lattice ({cols} x {rows} cells of {tp.cell_size:g} m) and the grid's statistics "
            f"({spec.width} x {spec.height} cells) need about {fixed / 2**30:.1f} GiB, more than the memory "
            f"budget {budget / 2**30:.1f} GiB; raise --memory, or coarsen --resolution / terrain.cell_size"
        )
    t1 = time.perf_counter()

    # 2. partition the terrain's points by bands of lattice rows, in input order
    # strips of whole lattice rows, at most a map tile high (and as the budget allows)
    most = max(1, math.floor(opts.tile_cells * spec.resolution / tp.cell_size) // BAND_ROWS)
    cells, strips, t_part = _local_stage(
        inp, params, tr.keep, lattice, lshape, tp, sensor, budget - lattice_bytes, most
    )
    t2 = time.perf_counter()

    # 4. global stage on the whole lattice
    terrain = terrain_from_cells(
        cells,
        tp,
        lattice,
        sensor=sensor,
        sensor_ground=settings.sensor_ground,
        ego_radius=settings.ego_radius,
    )
    del cells
    model = ground_model_of(terrain, params, settings, view)
    t3 = time.perf_counter()

    # 5. classify every point on the terrain, reduce per map cell
    keep_layers = spec.n_cells * _FINISH_BYTES_PER_CELL <= budget
    emit = _Emitter(spec, method.name, opts, yaml_path, group, keep_layers=keep_layers)
    grid = _classify(inp, params, spec, model)
    t4 = time.perf_counter()
    if model.kind == "terrain":
        grid.stats["time_terrain_ms"] = (t3 - t0) * 1e3
        grid.stats["time_labels_ms"] = (t4 - t3) * 1e3
    emit_whole(emit, grid, opts.tile_cells)
    del grid
    files, grid_out, notes = emit.finish(inp.prep, png, npz, yaml_path)
    info = [
        f"terrain: {cols} x {rows} lattice cells of {tp.cell_size:g} m from {strips} strip(s) "
        f"(s: extent {t1 - t0:.1f}, partition {t_part:.1f}, local {t2 - t1 - t_part:.1f}, global {t3 - t2:.1f}, "
        f"classify {t4 - t3:.1f})"
    ]
    if model.kind != "terrain":
        info.append("ground_model auto: the floor plane fits the terrain found; reduced on the plane")
    return StreamResult(
        spec, grid_out, files, inp.prep, emit.stats, passes=inp.passes, tiles=emit.count, mode="terrain",
        points=inp.points, notes=notes, info=info,
    )  # fmt: skip


def _local_stage(
    inp: _Input,
    params: Any,
    keep: Any,
    lattice: tuple[float, float, float],
    lshape: tuple[int, int],
    tp: Any,
    sensor: Any,
    budget: int,
    most: int,
) -> tuple[TerrainCells, int, float]:
    """Steps 2 and 3: partition the points the terrain uses into bands of lattice rows on disk,
    then ``terrain_cells`` strip by strip (a strip and its halo; at most ``most`` bands, as many
    as the budget holds), merged into the whole lattice."""
    from cloud2grid.io.pointstore import PointStore

    rows, cols = lshape
    nb = math.ceil(rows / BAND_ROWS)
    dtype = _records_dtype()
    assert dtype.itemsize == 12  # x y z float32: a chunk's coordinates are its records
    t0 = time.perf_counter()
    store = PointStore(dtype, 1, nb, inp.options.scratch)
    try:
        for _seq, chunk in inp.prepared((), "partition"):
            bucket = lattice_bands(chunk.xyz, keep(chunk, params), lattice, lshape, BAND_ROWS)
            store.add(chunk.xyz.view(dtype).reshape(-1), bucket)  # the records are the coordinates
        store.finish()
        t_part = time.perf_counter() - t0
        counts = store.counts.ravel()
        halo = terrain_halo(tp)
        hb = math.ceil(halo / BAND_ROWS)  # bands of halo on each side of a strip
        limit = max(budget // 2, 1)
        cells = TerrainCells.empty(lshape)
        strips = 0
        k = 0
        while k < nb:
            k1 = k + 1  # the strip: bands [k, k1), grown while it fits
            while (
                k1 < nb
                and k1 - k < most
                and int(counts[max(k - hb, 0) : k1 + 1 + hb].sum()) * LOCAL_BYTES_PER_POINT <= limit
            ):
                k1 += 1
            n = int(counts[max(k - hb, 0) : k1 + hb].sum())
            if n * LOCAL_BYTES_PER_POINT > 2 * limit:
                raise ConfigError(
                    f"{n:,} points fall in {BAND_ROWS} rows of the terrain lattice and its halo, more than the "
                    f"{budget / 2**20:.0f} MiB the memory budget leaves for them beside the lattice; raise --memory"
                )
            r0, r1 = k * BAND_ROWS, min(k1 * BAND_ROWS, rows)
            a0, a1 = max(r0 - halo, 0), min(r1 + halo, rows)
            rec = store.read(0, k - hb, 1, k1 + hb)
            part = terrain_cells(
                rec["xyz"], tp, lattice, lshape, sensor=sensor, window=(0, a0, cols, a1 - a0)
            )
            del rec
            cells.paste(part.crop(0, r0, cols, r1 - r0))
            del part
            strips += 1
            if inp.progress is not None:
                inp.progress("terrain", k1, nb)
            k = k1
    finally:
        store.close()
    return cells, strips, t_part


def _records_dtype() -> np.dtype:
    from cloud2grid.core.cloud import PointCloud

    return _records(PointCloud(np.empty((0, 3), np.float32)), (), None).dtype


def _classify(inp: _Input, params: Any, spec: Any, model: GroundModel) -> Any:
    """Step 5: every chunk labelled on the model and reduced per map cell (the plane method's
    reduction when ``ground_model: auto`` chose the floor plane)."""
    method = inp.converter.method
    if model.kind == "terrain":
        tr = method.terrain
        assert tr is not None
        stats = tr.start(spec, params, model)
        for _seq, chunk in inp.prepared((), "classify"):
            tr.add(stats, chunk, params, spec, model)
        return tr.finish(stats, params, spec, model)
    red = method.reduction
    if red is None:
        raise ConfigError(f"method {method.name!r} cannot stream on the floor plane")
    plane = params.model_copy(update={"ground_model": "plane", "ground_z": model.ground_z})
    pstats = red.start(spec, plane)
    for _seq, chunk in inp.prepared((), "classify"):
        red.add(pstats, chunk, plane, spec)
    return red.finish(pstats, plane, spec)
