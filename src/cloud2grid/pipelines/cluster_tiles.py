"""fogg on a stream: clusters of any size, tile by tile, with windows grown until complete.

A cluster (a chain of voxel centroids at most ``cluster_tolerance`` apart) has no size limit,
so no fixed overlap margin makes a tile exact. Each tile's window therefore grows: the method's
clustering steps (``methods.fogg.fogg_clusters``) run on the tile plus a margin, and every
component with a centroid on the tile is checked against the window's border — a component
with a centroid within reach of a border (tolerance + two voxel diagonals) that is not the data's
own edge may continue outside, and the margin doubles until none does. Then every component
that decides a cell of the tile is the whole-cloud component, point for point (the window's
points are put in input order, so voxel centroids and cluster footprints are bit-identical).

Phase 1 runs over a lattice fitted to all points and collects each cluster once (in the tile
holding its lowest centroid, by x then y): footprint polygons, records, and the band points'
bounds — what fogg fits its grid to. Phase 2 runs over the tiles of that grid and bins every
tile's points (ground, clustered obstacle, noise counts per cell, with the whole grid's
arithmetic). The footprints, the rays from the sensor and the three states are then computed
once on the whole grid (``methods.fogg.fogg_cells``), exactly as a one-pass run does; memory is
bounded by the grid plus one window.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import numpy.typing as npt

from cloud2grid.core.cloud import PointCloud
from cloud2grid.core.errors import ConfigError
from cloud2grid.core.grid import GridSpec, OccupancyGrid
from cloud2grid.core.labels import PointLabel
from cloud2grid.kernels.points import finite_bounds
from cloud2grid.methods.base import merge_extents
from cloud2grid.pipelines.stream import (
    _CHUNK_BYTES_PER_POINT,
    StreamResult,
    _cloud_of,
    _Emitter,
    _Input,
    _records,
    _tiles,
)

__all__ = ["tiled_clusters"]

#: working memory per point of a window run (voxels, labels, clusters, copies)
WINDOW_BYTES_PER_POINT = 300


class _Windows:
    """The on-disk partition and windows of it in world x, y (axis-aligned blocks)."""

    def __init__(
        self,
        store: Any,
        x0: float,
        y0: float,
        block: float,
        nbx: int,
        nby: int,
        data: tuple[float, float, float, float],
    ) -> None:
        self.store, self.x0, self.y0, self.block, self.nbx, self.nby = store, x0, y0, block, nbx, nby
        self.data = data  # xmin, ymin, xmax, ymax of all points

    def count(self, rect: tuple[float, float, float, float]) -> int:
        i0, j0, i1, j1 = self._blocks(rect)
        return int(self.store.counts[j0:j1, i0:i1].sum())

    def _blocks(self, rect: tuple[float, float, float, float]) -> tuple[int, int, int, int]:
        big = 1e18  # an open side (a last tile) reaches every block
        x0, y0, x1, y1 = (min(max(v, -big), big) for v in rect)
        b = self.block
        return (
            max(0, math.floor((x0 - self.x0) / b) - 1),
            max(0, math.floor((y0 - self.y0) / b) - 1),
            min(self.nbx, math.floor((x1 - self.x0) / b) + 2),
            min(self.nby, math.floor((y1 - self.y0) / b) + 2),
        )

    def read(
        self, rect: tuple[float, float, float, float], like: PointCloud | None, frame_id: str
    ) -> PointCloud:
        i0, j0, i1, j1 = self._blocks(rect)
        rec = self.store.read(i0, j0, i1, j1)
        xy = rec["xyz"][:, :2].astype(np.float64)
        inside = (xy[:, 0] >= rect[0]) & (xy[:, 0] < rect[2]) & (xy[:, 1] >= rect[1]) & (xy[:, 1] < rect[3])
        sel = np.flatnonzero(inside)
        sel = sel[np.argsort(rec["seq"][sel], kind="stable")]
        return _cloud_of(rec[sel], (), like, frame_id)


def _complete(
    win: _Windows,
    core: tuple[float, float, float, float],
    margin: float,
    reach: float,
    params: Any,
    inp: _Input,
    like: PointCloud | None,
    budget: int,
) -> tuple[Any, PointCloud, float] | None:
    """fogg's clusters on ``core`` plus a margin grown until every component touching the core
    is whole; (clusters, window cloud, margin), None when the window holds no point."""
    from cloud2grid.methods.fogg import fogg_clusters

    dx0, dy0, dx1, dy1 = win.data
    while True:
        rect = (core[0] - margin, core[1] - margin, core[2] + margin, core[3] + margin)
        n = win.count(rect)
        if n * WINDOW_BYTES_PER_POINT > budget:
            raise ConfigError(
                f"a fogg cluster reaches beyond {margin:.1f} m around a tile, and the window's {n:,} points do not "
                f"fit the memory budget ({budget / 2**30:.1f} GiB); raise --memory, or convert in one pass"
            )
        cloud = win.read(rect, like, inp.frame_id)
        if len(cloud) == 0:
            return None
        fc = fogg_clusters(cloud, params)
        cent = fc.bv.centroids.astype(np.float64)
        labels = fc.comps.labels
        if len(cent) == 0:
            return fc, cloud, margin
        # components that decide a cell of the core: a centroid on (or just beside) it
        pad = reach
        on_core = (cent[:, 0] >= core[0] - pad) & (cent[:, 0] < core[2] + pad)
        on_core &= (cent[:, 1] >= core[1] - pad) & (cent[:, 1] < core[3] + pad)
        # centroids within reach of a window border that is not the data's own edge
        cut = np.zeros(len(cent), dtype=np.bool_)
        if rect[0] > dx0:
            cut |= cent[:, 0] < rect[0] + reach
        if rect[1] > dy0:
            cut |= cent[:, 1] < rect[1] + reach
        if rect[2] <= dx1:
            cut |= cent[:, 0] >= rect[2] - reach
        if rect[3] <= dy1:
            cut |= cent[:, 1] >= rect[3] - reach
        relevant = np.zeros(len(fc.comps.sizes), dtype=np.bool_)
        relevant[labels[on_core]] = True
        if not relevant[labels[cut]].any():
            return fc, cloud, margin
        whole = rect[0] <= dx0 and rect[1] <= dy0 and rect[2] > dx1 and rect[3] > dy1
        if whole:  # pragma: no cover - a window holding everything has no cut border
            return fc, cloud, margin
        margin *= 2.0


def tiled_clusters(inp: _Input, yaml_path: Any, group: Any, png: bool, npz: bool) -> StreamResult:
    """fogg on ``inp`` tile by tile (see the module docstring) and its map written."""
    if getattr(inp.converter.params, "ground_model", "plane") != "plane":
        raise ConfigError(
            "ground_model terrain needs the whole cloud at once (drops and steps look across tiles): "
            "convert in one pass (--no-stream), or use ground_model plane to stream"
        )
    from cloud2grid.io.pointstore import PointStore
    from cloud2grid.kernels.raster import bin_labelled_points
    from cloud2grid.kernels.voxel import BandVoxels
    from cloud2grid.methods.fogg import _grid, _heading, _sensor, fogg_cells

    conv = inp.converter
    params: Any = conv.params
    opts = inp.options
    budget = opts.budget() - opts.chunk_points * _CHUNK_BYTES_PER_POINT * 3

    # pass 1: the points' bounds; pass 2: the partition, blocks of ~ a tenth of a tile
    ext = None
    for _seq, chunk in inp.prepared((), "extent"):
        ext = merge_extents(ext, finite_bounds(chunk.xyz))
    assert ext is not None
    lo, hi, _n = ext
    res = params.resolution
    tile_m = opts.tile_cells * res
    block = tile_m / 8
    nbx = max(1, math.ceil((hi[0] - lo[0]) / block) + 1)
    nby = max(1, math.ceil((hi[1] - lo[1]) / block) + 1)
    store: PointStore | None = None
    like: PointCloud | None = None
    try:
        for seq, chunk in inp.prepared((), "partition"):
            xy = chunk.xyz[:, :2].astype(np.float64)
            bi = np.clip(np.floor((xy[:, 0] - lo[0]) / block), 0, nbx - 1)
            bj = np.clip(np.floor((xy[:, 1] - lo[1]) / block), 0, nby - 1)
            rec = _records(chunk, (), seq)
            if store is None:
                store = PointStore(rec.dtype, nbx, nby, opts.scratch)
            like = chunk
            store.add(rec, (bj * nbx + bi).astype(np.int64))
        assert store is not None
        store.finish()
        data_box = (float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1]))
        win = _Windows(store, float(lo[0]), float(lo[1]), block, nbx, nby, data_box)
        diag = math.sqrt(params.leaf_x**2 + params.leaf_y**2 + params.leaf_z**2)
        reach = params.cluster_tolerance + 2 * diag
        margin0 = reach + (3 * params.normal_radius + 2 * diag if params.ground_test == "normals" else 0.0)

        # phase 1: clusters (each once), band bounds
        polygons: list[npt.NDArray[np.float64]] = []
        records: list[dict[str, Any]] = []
        blo = np.full(2, np.inf)
        bhi = np.full(2, -np.inf)
        n_ground = n_obstacle = 0
        nx = max(1, math.ceil((hi[0] - lo[0]) / tile_m + 1e-9))
        ny = max(1, math.ceil((hi[1] - lo[1]) / tile_m + 1e-9))
        margins: dict[tuple[int, int], float] = {}
        for tj in range(ny):
            for ti in range(nx):
                x0, y0 = float(lo[0]) + ti * tile_m, float(lo[1]) + tj * tile_m
                core = (
                    x0,
                    y0,
                    x0 + tile_m if ti < nx - 1 else math.inf,
                    y0 + tile_m if tj < ny - 1 else math.inf,
                )
                got = _complete(win, core, margin0, reach, params, inp, like, budget)
                if got is None:
                    continue
                fc, cloud, m = got
                margins[(ti, tj)] = m
                xy = cloud.xyz[:, :2].astype(np.float64)
                mine = (
                    (xy[:, 0] >= core[0])
                    & (xy[:, 0] < core[2])
                    & (xy[:, 1] >= core[1])
                    & (xy[:, 1] < core[3])
                )
                band = mine & ((fc.bv.labels == PointLabel.GROUND) | (fc.bv.labels == PointLabel.OBSTACLE))
                if band.any():
                    blo = np.minimum(blo, xy[band].min(axis=0))
                    bhi = np.maximum(bhi, xy[band].max(axis=0))
                n_ground += int(np.count_nonzero(mine & (fc.bv.labels == PointLabel.GROUND)))
                n_obstacle += int(np.count_nonzero(mine & (fc.bv.labels == PointLabel.OBSTACLE)))
                cent = fc.bv.centroids.astype(np.float64)
                k = 0
                for c, rec in enumerate(fc.records):
                    members = np.flatnonzero(fc.kept_cluster == c)
                    first = members[np.lexsort((cent[members, 1], cent[members, 0]))[0]]
                    owned = core[0] <= cent[first, 0] < core[2] and core[1] <= cent[first, 1] < core[3]
                    poly = None
                    if rec["polygon"] is not None:
                        poly = fc.polygons[k]
                        k += 1
                    if owned:
                        records.append(rec)
                        if poly is not None:
                            polygons.append(poly)

        origin, _rot, known = _sensor(
            like if like is not None else PointCloud(np.empty((0, 3), np.float32)), params
        )
        forward = _rot[:, 0] if params.depth_axis == "x" else _rot[:, 2]
        e = np.empty(0)
        bv = BandVoxels(
            e.astype(np.uint8),
            e.astype(np.int32),
            e.astype(np.int64),
            np.empty((0, 3), np.float32),
            e.astype(np.int32),
            blo,
            bhi,
            0,
            n_ground,
            n_obstacle,
        )
        fit = params if opts.layout == "single" else params.model_copy(update={"max_cells": 1 << 62})
        spec: GridSpec = _grid(
            PointCloud(np.empty((0, 3), np.float32), frame_id=inp.frame_id),
            fit,
            None,
            bv,
            polygons,
            origin,
            known,
            _heading(forward),
        )
        if spec.n_cells * 64 > budget:
            raise ConfigError(
                f"fogg's grid of {spec.n_cells:,} cells does not fit the memory budget ({budget / 2**30:.1f} GiB) "
                "for its rays and footprints; raise --memory or use a coarser --resolution"
            )

        # phase 2: per-cell counts tile by tile on the grid
        ground = np.zeros(spec.n_cells, np.int32)
        obstacle = np.zeros(spec.n_cells, np.int32)
        noise = np.zeros(spec.n_cells, np.int32)
        start = max(margins.values(), default=margin0)
        for _row, _col, window in _tiles(spec, opts.tile_cells, top_first=False):
            corner = window.cell_to_world([[0, 0], [window.width - 1, window.height - 1]])
            half = res / 2
            core = (corner[0, 0] - half, corner[0, 1] - half, corner[1, 0] + half, corner[1, 1] + half)
            got = _complete(win, core, start, reach, params, inp, like, budget)
            if got is None:
                continue
            fc, cloud, _m = got
            labels = fc.bv.labels.copy()
            counts = bin_labelled_points(
                cloud.xyz, labels, fc.bv.point_voxel, fc.voxel_cluster, *window.raster()
            )
            i0, j0 = window.offset
            h, w = window.shape
            for dst, src in ((ground, counts.ground), (obstacle, counts.obstacle), (noise, counts.noise)):
                dst.reshape(spec.shape)[j0 : j0 + h, i0 : i0 + w] = src.reshape(h, w)
    finally:
        if store is not None:
            store.close()

    data, layers, steps, _t = fogg_cells(spec, params, ground, obstacle, noise, polygons, origin, known)
    records.sort(key=lambda r: (-r["points"], r["centre"][0], r["centre"][1]))
    for i, r in enumerate(records):
        r["id"] = i
    stats = {
        "points": float(inp.points),
        "ground_points": float(n_ground),
        "obstacle_points": float(n_obstacle),
        "clusters": float(len(records)),
        "oversize_clusters": float(sum(1 for r in records if r["oversize"])),
        "noise_points": float(noise.sum()),
        "ray_cells": float(steps),
    }
    grid = OccupancyGrid(
        spec,
        data,
        layers,
        None,
        "fogg",
        stats,
        extras={"clusters": records, "sensor_origin": [float(v) for v in origin] if known else None},
    )
    emit = _Emitter(spec, "fogg", opts, yaml_path, group, keep_layers=True)
    if emit.grid is not None:
        emit.grid = grid
        emit.add_stats(stats)
        emit.extras.update(grid.extras)
        emit.count = 1
    else:
        for row, col, window in _tiles(spec, opts.tile_cells, top_first=True):
            i0, j0 = window.offset
            h, w = window.shape
            emit.add(OccupancyGrid(window, data[j0 : j0 + h, i0 : i0 + w], method="fogg"), row, col)
        emit.stats = stats
    assert inp.prep is not None
    files, grid_out, notes = emit.finish(inp.prep, png, npz, yaml_path)
    return StreamResult(
        spec, grid_out, files, inp.prep, stats, passes=inp.passes, tiles=emit.count, mode="tiles",
        points=inp.points, notes=notes,
    )  # fmt: skip
