"""Neighbourhood methods on a stream: partition on disk, then tile by tile with an overlap.

A first pass finds the grid (the method's own fit, from the merged extents of the points it
uses); a second writes those points — prepared, with their position in the input (``seq``) —
into a ``PointStore`` bucketed by square blocks of the grid. Each tile is then one or more
blocks: its points plus every point within the method's margin (``Tiling.margin``) are read
back, put in input order, and the method runs on them with the tile as a ``GridSpec.window``
of the whole grid, so each cell sees exactly the neighbourhoods and the binning arithmetic of
a one-pass run. A tile whose points would not fit the memory budget is split into smaller
blocks (down to one block).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from cloud2grid.core.errors import ConfigError
from cloud2grid.core.grid import GridSpec, OccupancyGrid
from cloud2grid.core.labels import PointLabel
from cloud2grid.methods.base import Extent, merge_extents
from cloud2grid.pipelines.stream import (
    _CHUNK_BYTES_PER_POINT,
    StreamResult,
    _cloud_of,
    _Emitter,
    _fit_params,
    _Input,
    _records,
    _tiles,
)

__all__ = ["TILE_BYTES_PER_POINT", "tiled"]

#: working memory per point of a tile run (normals, voxels, neighbour grid, labels, copies)
TILE_BYTES_PER_POINT = 400


def _blocks_per_tile(tile_cells: int, margin_cells: int) -> int:
    """Blocks per tile edge: blocks at least as wide as the margin, about 8 per tile."""
    k = 8
    while k > 1 and tile_cells // k < max(margin_cells, 1):
        k //= 2
    return k


def tiled(inp: _Input, yaml_path: Any, group: Any, png: bool, npz: bool) -> StreamResult:
    """Run ``inp``'s neighbourhood method tile by tile and write its map (see the module doc)."""
    from cloud2grid.io.pointstore import PointStore

    conv = inp.converter
    method = conv.method
    tl = method.tiling
    assert tl is not None and inp.prep is not None
    params = conv.params
    opts = inp.options
    fields = tl.fields(params)

    ext: Extent | None = None
    if params.extent is None:
        for _seq, chunk in inp.prepared((), "extent"):
            _use, _uv, e = tl.select(chunk, params)
            ext = merge_extents(ext, e)
    fit = _fit_params(params, opts)
    if params.extent is not None:
        from cloud2grid.methods.base import grid_from_extent

        spec = grid_from_extent(None, fit, None, inp.frame_id)
    else:
        spec = tl.fit(ext, fit, inp.frame_id)
    res = spec.resolution
    margin = tl.margin(params)
    m_cells = math.ceil(margin / res) + 1
    tc = opts.tile_cells
    budget = opts.budget() - opts.chunk_points * _CHUNK_BYTES_PER_POINT * 3
    k = _blocks_per_tile(tc, m_cells)
    bc = math.ceil(tc / k)  # block edge, cells
    if ext is not None and ext[2] > 0:
        # blocks small enough that one block and its ring of neighbours hold, at 8 x the mean
        # density, a quarter of what the budget allows
        per_cell = ext[2] / spec.n_cells
        side = math.sqrt(budget / (4 * 8 * 9 * TILE_BYTES_PER_POINT * per_cell))
        bc = max(min(bc, math.floor(side)), m_cells, 8)
    ring = math.ceil(m_cells / bc)  # blocks of margin around a tile
    nbx, nby = math.ceil(spec.width / bc), math.ceil(spec.height / bc)
    lo_u, lo_v = -m_cells, -m_cells
    hi_u, hi_v = spec.width + m_cells, spec.height + m_cells

    keep_layers = spec.n_cells * 48 <= budget
    emit = _Emitter(spec, method.name, opts, yaml_path, group, keep_layers)
    like = None
    dtype = None
    store: PointStore | None = None
    try:
        for seq, chunk in inp.prepared(fields, "partition"):
            use, uv, _e = tl.select(chunk, params)
            g = spec.world_to_grid(uv)
            with np.errstate(invalid="ignore"):
                near = use & (g[:, 0] >= lo_u) & (g[:, 0] < hi_u) & (g[:, 1] >= lo_v) & (g[:, 1] < hi_v)
            bi = np.clip(np.floor(g[:, 0] / bc), 0, nbx - 1)
            bj = np.clip(np.floor(g[:, 1] / bc), 0, nby - 1)
            buckets = np.where(near, bj * nbx + bi, -1).astype(np.int64)
            rec = _records(chunk, fields, seq)
            if store is None:
                dtype = rec.dtype
                store = PointStore(dtype, nbx, nby, opts.scratch)
            like = chunk
            store.add(rec, buckets)
        assert store is not None
        store.finish()
        counts = store.counts
        labels = np.zeros(len(PointLabel), dtype=np.int64)
        cols = math.ceil(spec.width / tc)
        rows = math.ceil(spec.height / tc)
        for row, col, window in _tiles(spec, tc, top_first=True):
            out = OccupancyGrid.unknown(window, method=method.name)
            # the tile's blocks, split while a part's points (with its margin) exceed the budget
            i0, j0 = window.offset
            todo = [
                (
                    i0 // bc,
                    j0 // bc,
                    math.ceil((i0 + window.width) / bc),
                    math.ceil((j0 + window.height) / bc),
                )
            ]
            while todo:
                b0, c0, b1, c1 = todo.pop()
                n = int(counts[max(c0 - ring, 0) : c1 + ring, max(b0 - ring, 0) : b1 + ring].sum())
                if n * TILE_BYTES_PER_POINT > budget and (b1 - b0 > 1 or c1 - c0 > 1):
                    bm, cm = (b0 + b1 + 1) // 2, (c0 + c1 + 1) // 2
                    todo += [
                        r
                        for r in ((b0, c0, bm, cm), (bm, c0, b1, cm), (b0, cm, bm, c1), (bm, cm, b1, c1))
                        if r[0] < r[2] and r[1] < r[3]
                    ]
                    continue
                if n * TILE_BYTES_PER_POINT > budget:
                    raise ConfigError(
                        f"{n:,} points fall in one {bc} x {bc}-cell block and its margin, more than the memory "
                        f"budget holds ({budget / 2**30:.1f} GiB); raise --memory or use a finer --tile-cells"
                    )
                part = _run_part(
                    store, spec, window, (b0, c0, b1, c1), bc, ring, m_cells, fields, like, inp, tl, params
                )
                if part is None:
                    continue
                grid, counted = part
                labels += counted
                pi, pj = grid.spec.offset
                h, w = grid.spec.shape
                oi, oj = pi - i0, pj - j0
                out.data[oj : oj + h, oi : oi + w] = grid.data
                for name, layer in grid.layers.items():
                    if name not in out.layers:
                        out.layers[name] = np.full(window.shape, np.nan, dtype=np.float32)
                    out.layers[name][oj : oj + h, oi : oi + w] = layer
                for key, v in grid.extras.items():
                    out.extras.setdefault(key, v)
            emit.add(out, row, col)
            if inp.progress is not None:
                inp.progress("tiles", emit.count, rows * cols)
    finally:
        if store is not None:
            store.close()
    emit.stats = tl.stats(labels, inp.points)
    files, grid_out, notes = emit.finish(inp.prep, png, npz, yaml_path)
    return StreamResult(
        spec, grid_out, files, inp.prep, emit.stats, passes=inp.passes, tiles=emit.count, mode="tiles",
        points=inp.points, notes=notes,
    )  # fmt: skip


def _run_part(
    store: Any,
    spec: GridSpec,
    window: GridSpec,
    blocks: tuple[int, int, int, int],
    bc: int,
    ring: int,
    m_cells: int,
    fields: tuple[str, ...],
    like: Any,
    inp: _Input,
    tl: Any,
    params: Any,
) -> tuple[OccupancyGrid, np.ndarray] | None:
    """The method on one part of a tile (blocks b0..b1 × c0..c1 clipped to the tile)."""
    b0, c0, b1, c1 = blocks
    i0, j0 = window.offset
    pi0, pj0 = max(b0 * bc, i0), max(c0 * bc, j0)
    pi1 = min(b1 * bc, i0 + window.width, spec.width)
    pj1 = min(c1 * bc, j0 + window.height, spec.height)
    if pi1 <= pi0 or pj1 <= pj0:
        return None
    rec = store.read(b0 - ring, c0 - ring, b1 + ring, c1 + ring)
    cloud = _cloud_of(rec, fields, like, inp.frame_id)
    if len(rec):
        _use, uv, _e = tl.select(cloud, params)
        g = spec.world_to_grid(uv)
        near = (
            (g[:, 0] >= pi0 - m_cells)
            & (g[:, 0] < pi1 + m_cells)
            & (g[:, 1] >= pj0 - m_cells)
            & (g[:, 1] < pj1 + m_cells)
        )
        order = np.argsort(rec["seq"][near], kind="stable")
        cloud = cloud.select(np.flatnonzero(near)[order])
    # an empty part still runs: its cells get what the method gives a cell without points
    part = spec.window(pi0, pj0, pi1 - pi0, pj1 - pj0)
    grid = tl.run(cloud, params, part)
    lab = grid.point_labels
    counted = np.zeros(len(PointLabel), dtype=np.int64)
    if lab is not None:
        mine = lab != PointLabel.IGNORED
        counted += np.bincount(lab[mine], minlength=len(PointLabel))[: len(PointLabel)]
    return grid, counted
