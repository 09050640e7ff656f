"""The one interface every grid-making method implements.

A method is a pydantic parameter model (``extra="forbid"``, units in the
field descriptions) plus a pure function ``run(cloud, params, spec)`` that
returns an ``OccupancyGrid`` with its evidence layers and per-point labels.
``spec=None`` fits the grid to the cloud using the grid fields every
parameter model inherits from ``MethodParams``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from contextvars import ContextVar
from dataclasses import dataclass
from typing import Any, ClassVar, Generic, TypeVar

import numpy as np
import numpy.typing as npt
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from cloud2grid.core.cloud import PointCloud
from cloud2grid.core.errors import ConfigError, EmptyCloudError
from cloud2grid.core.grid import DEFAULT_MAX_CELLS, GridSpec, OccupancyGrid
from cloud2grid.kernels import KernelLimitError

__all__ = [
    "CellReduction",
    "Extent",
    "Method",
    "MethodParams",
    "TerrainReduction",
    "Tiling",
    "check_far_outliers",
    "fit_grid",
    "grid_from_extent",
    "is_ranged",
    "kernel_limits",
    "merge_extents",
    "range_extent",
    "range_mask",
    "validate_params",
]


class MethodParams(BaseModel):
    """Grid parameters shared by every method."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)  # NaN/inf: refused

    #: name of a method-specific field that may stand in for ``resolution`` (the reference
    #: node's own name, e.g. ``cell_resolution``); it replaces ``resolution`` on validation.
    resolution_alias: ClassVar[str | None] = None

    resolution: float = Field(0.05, gt=0, description="cell edge length, m/cell")
    margin: float = Field(
        0.0, ge=0, description="border added around the cloud's extent when the grid is fitted, m"
    )
    extent: tuple[float, float, float, float] | None = Field(
        None,
        description="fixed grid extent [xmin, ymin, xmax, ymax], m; points outside are ignored (default: fit the cloud)",
    )
    max_cells: int = Field(DEFAULT_MAX_CELLS, gt=0, description="refuse grids with more cells than this")
    min_range: float = Field(
        0.0, ge=0, description="ignore points closer than this to the sensor (self/mount returns), m"
    )
    max_range: float | None = Field(
        None, gt=0, description="ignore points farther than this from the sensor, m; unset = no limit"
    )

    @model_validator(mode="before")
    @classmethod
    def _apply_resolution_alias(cls, data: Any) -> Any:
        alias = cls.resolution_alias
        if alias is None or not isinstance(data, dict) or data.get(alias) is None:
            return data
        data = dict(data)
        value = data.pop(alias)
        given = data.get("resolution")
        default = MethodParams.model_fields["resolution"].default
        if given is not None and given != default and given != value:
            raise ValueError(f"resolution {given} and {alias} {value} disagree: set one of them")
        data["resolution"] = value
        return data

    @model_validator(mode="after")
    def _check_extent(self) -> MethodParams:
        if self.extent is not None:
            xmin, ymin, xmax, ymax = self.extent
            if not (xmax > xmin and ymax > ymin):
                raise ValueError("extent must be [xmin, ymin, xmax, ymax] with xmax > xmin and ymax > ymin")
        if self.max_range is not None and self.max_range <= self.min_range:
            raise ValueError("max_range must be greater than min_range")
        return self


P = TypeVar("P", bound=MethodParams)


@dataclass(frozen=True)
class Method(Generic[P]):
    """A method: its name, parameter model and pure function ``function(cloud, params, spec)``."""

    name: str
    params: type[P]
    function: Callable[[PointCloud, P, GridSpec | None], OccupancyGrid]
    summary: str
    #: how a stream reduces the method chunk by chunk (pointwise methods), if it can
    reduction: CellReduction[P, Any] | None = None
    #: how a stream runs the method tile by tile with an overlap (neighbourhood methods), if it can
    tiling: Tiling[P] | None = None
    #: how a stream reduces the method on the terrain (``ground_model`` terrain / auto), if it can
    terrain: TerrainReduction[P, Any] | None = None

    def make_params(self, values: Mapping[str, Any] | None = None) -> P:
        """Validate ``values`` into this method's parameter model (ConfigError on failure)."""
        return validate_params(self.params, dict(values or {}), self.name)

    def run(self, cloud: PointCloud, params: P | None = None, spec: GridSpec | None = None) -> OccupancyGrid:
        """The grid of ``cloud``; a kernel's limit (e.g. a leaf too small for the extent) is a ConfigError.

        When the grid is to be fitted to the cloud, a cloud whose extent a handful of far points
        would set is refused first (``check_far_outliers``), whatever the method.
        """
        p = params if params is not None else self.params()
        extent: Extent | None = None
        if spec is None and p.extent is None:
            extent = range_extent(cloud, p)  # one pass, no mask; a method fitting to it reuses it
            lo, hi, count = extent
            if count and _grid_cells(lo, hi, p.resolution) > OUTLIER_CHECK_CELLS:
                keep = range_mask(cloud, p) if is_ranged(p) else None
                check_far_outliers(cloud, keep, lo, hi, p, count)
        token = _known_extent.set((cloud.xyz, p, extent))
        try:
            with kernel_limits(f"method {self.name!r}"):
                return self.function(cloud, p, spec)
        finally:
            _known_extent.reset(token)

    __call__ = run


S = TypeVar("S")


@dataclass(frozen=True)
class CellReduction(Generic[P, S]):
    """A pointwise method as per-cell statistics that merge associatively: reducing a cloud in
    any number of chunks (in any order) and merging gives the grid of the whole cloud.

    Every callable is pure but ``add``, which updates its statistics in place. The chunks are
    parts of the same input, already prepared (frames, floor) the same way.

    Attributes:
        extent: ``extent(chunk, params)`` → (min (3,), max (3,), count) of the chunk's points the
            fitted grid must hold (``merge_extents``, then ``grid_from_extent``).
        start: ``start(spec, params)`` → empty statistics for the grid (or a window of it).
        add: ``add(stats, chunk, params, spec)``: accumulate a chunk.
        merge: ``merge(a, b)`` → the statistics of both (``a`` may be reused).
        finish: ``finish(stats, params, spec)`` → the grid (no per-point labels).
        bytes_per_cell: memory the statistics take per grid cell.
        ranged: ``ranged(params)`` → True when range limits select the points (for the message
            of an empty grid).
    """

    extent: Callable[[PointCloud, P], Extent]
    start: Callable[[GridSpec, P], S]
    add: Callable[[S, PointCloud, P, GridSpec], None]
    merge: Callable[[S, S], S]
    finish: Callable[[S, P, GridSpec], OccupancyGrid]
    bytes_per_cell: int
    ranged: Callable[[P], bool] = lambda p: p.min_range > 0 or p.max_range is not None


@dataclass(frozen=True)
class TerrainReduction(Generic[P, S]):
    """A pointwise method on the terrain (``ground_model`` terrain or auto) as per-cell statistics
    given the ground model: once a stream has estimated the terrain (``pipelines.terrain``),
    the chunks, accumulated in input order, give the grid of the whole cloud.

    Attributes:
        keep: ``keep(chunk, params)`` → (N,) the points the terrain is estimated from (what the
            one-pass method hands ``fit_ground``).
        extent: ``extent(chunk, params)`` → the chunk's (min, max, count) the fitted grid holds.
        start: ``start(spec, params, model)`` → empty statistics (``model``: the
            ``methods.ground.GroundModel``, a terrain).
        add: ``add(stats, chunk, params, spec, model)``: accumulate a chunk.
        finish: ``finish(stats, params, spec, model)`` → the grid.
        bytes_per_cell: memory the statistics take per grid cell.
        ranged: as ``CellReduction.ranged``.
    """

    keep: Callable[[PointCloud, P], npt.NDArray[np.bool_]]
    extent: Callable[[PointCloud, P], Extent]
    start: Callable[[GridSpec, P, Any], S]
    add: Callable[[S, PointCloud, P, GridSpec, Any], None]
    finish: Callable[[S, P, GridSpec, Any], OccupancyGrid]
    bytes_per_cell: int
    ranged: Callable[[P], bool] = lambda p: p.min_range > 0 or p.max_range is not None


@dataclass(frozen=True)
class Tiling(Generic[P]):
    """A method whose points need their neighbours (normals, clusters) run tile by tile: each
    tile of the grid with every point within ``margin`` of it gives exactly the cells of the
    whole-cloud run, because every neighbourhood that decides a cell of the tile lies inside.

    Attributes:
        margin: ``margin(params)`` → the overlap, m, around a tile in the grid plane.
        select: ``select(chunk, params)`` → ((N,) points the method uses, (N, 2) float64 their
            position in the grid plane, (min, max, count) of the points the fitted grid holds).
        fit: ``fit(extent, params, frame_id)`` → the grid fitted to the merged extents (what
            the method fits to a whole cloud, errors included).
        fields: ``fields(params)`` → the per-point fields the method reads.
        run: ``run(cloud, params, window)`` → the grid of one tile (a ``GridSpec.window``), the
            cloud holding the tile's used points and its margin's; points outside the window
            are labelled IGNORED.
        stats: ``stats(label_counts, points)`` → the grid's stats from the labels of the tiles'
            own points summed over all tiles and the number of points read.
    """

    margin: Callable[[P], float]
    select: Callable[[PointCloud, P], tuple[npt.NDArray[np.bool_], npt.NDArray[np.float64], Extent]]
    fit: Callable[[Extent | None, P, str], GridSpec]
    fields: Callable[[P], tuple[str, ...]]
    run: Callable[[PointCloud, P, GridSpec], OccupancyGrid]
    stats: Callable[[npt.NDArray[np.int64], int], dict[str, float]]


@contextmanager
def kernel_limits(context: str) -> Iterator[None]:
    """Report a kernel's ``KernelLimitError`` as a ConfigError prefixed with ``context``."""
    try:
        yield
    except KernelLimitError as exc:
        raise ConfigError(f"{context}: {exc}") from None


def validate_params(model: type[P], values: dict[str, Any], method: str) -> P:
    """``model(**values)`` with pydantic's errors turned into one readable ConfigError."""
    try:
        return model.model_validate(values)
    except ValidationError as exc:
        problems = "; ".join(
            f"{'.'.join(str(p) for p in err['loc']) or 'params'}: {err['msg']}" for err in exc.errors()
        )
        raise ConfigError(f"invalid parameters for method {method!r}: {problems}") from None


def range_mask(cloud: PointCloud, params: MethodParams) -> npt.NDArray[np.bool_]:
    """(N,) True for finite points within [min_range, max_range] of the sensor origin (m).

    The sensor origin is ``cloud.sensor_origin``, or the frame origin when unknown.
    """
    from cloud2grid.kernels.points import range_rows

    hi = math.inf if params.max_range is None else params.max_range
    return range_rows(cloud.xyz, cloud.sensor_origin, params.min_range, hi)


def fit_grid(
    cloud: PointCloud,
    params: MethodParams,
    spec: GridSpec | None,
    keep: npt.NDArray[np.bool_] | None = None,
    *,
    in_range: bool = False,
) -> GridSpec:
    """The grid a method works on: ``spec`` if given, else ``params.extent``, else fitted to the
    cloud's points selected by ``keep`` (all points when None) — or, with ``in_range``, to the
    points within ``params``' range limits of the sensor (``range_mask`` without the mask)."""
    ranged = keep is not None or (in_range and is_ranged(params))
    if spec is not None or params.extent is not None:
        return grid_from_extent(None, params, spec, cloud.frame_id, ranged)
    if in_range:
        return grid_from_extent(range_extent(cloud, params), params, None, cloud.frame_id, ranged)
    from cloud2grid.kernels.points import finite_bounds

    return grid_from_extent(finite_bounds(cloud.xyz, keep), params, None, cloud.frame_id, ranged)


def is_ranged(params: MethodParams) -> bool:
    """True when ``params`` limit the range (min_range > 0 or a max_range)."""
    return params.min_range > 0 or params.max_range is not None


#: the extent ``Method.run`` computed for the cloud it is running on (xyz, params, extent), so that
#: a method fitting its grid to the same points (``fit_grid(..., in_range=True)``) does not scan again
_known_extent: ContextVar[tuple[Any, Any, Extent | None] | None] = ContextVar("_known_extent", default=None)


def range_extent(cloud: PointCloud, params: MethodParams) -> Extent:
    """(min, max, count) of the finite points within ``params``' range limits of the sensor origin
    — the bounds of ``range_mask``'s points in one pass, without the mask."""
    known = _known_extent.get()
    if known is not None and known[0] is cloud.xyz and known[1] is params and known[2] is not None:
        return known[2]
    from cloud2grid.kernels.points import range_bounds

    rmax = math.inf if params.max_range is None else params.max_range
    return range_bounds(cloud.xyz, cloud.sensor_origin, params.min_range, rmax)


def _grid_cells(lo: npt.ArrayLike, hi: npt.ArrayLike, resolution: float) -> float:
    """Cells of a grid fitted over the x, y box [lo, hi]."""
    lo2 = np.asarray(lo, dtype=np.float64)[:2]
    hi2 = np.asarray(hi, dtype=np.float64)[:2]
    return float(np.prod(np.floor((hi2 - lo2) / resolution) + 1))


Extent = tuple[npt.NDArray[np.float64], npt.NDArray[np.float64], int]


def merge_extents(a: Extent | None, b: Extent) -> Extent:
    """The extent (min, max, count) of two sets of points: associative, any order."""
    if a is None:
        return (np.array(b[0], dtype=np.float64), np.array(b[1], dtype=np.float64), int(b[2]))
    return (np.fmin(a[0], b[0]), np.fmax(a[1], b[1]), a[2] + int(b[2]))


def grid_from_extent(
    extent: Extent | None,
    params: MethodParams,
    spec: GridSpec | None,
    frame_id: str,
    ranged: bool = False,
) -> GridSpec:
    """``fit_grid`` from the bounds (min, max, count) of the points the grid must hold, however
    they were gathered (one cloud, or chunk after chunk of a stream: ``merge_extents``)."""
    if spec is not None:
        spec.check_cells(params.max_cells)
        return spec
    if params.extent is not None:
        xmin, ymin, xmax, ymax = params.extent
        return GridSpec.from_extent(
            xmin, ymin, xmax, ymax, params.resolution, frame_id=frame_id, max_cells=params.max_cells
        )
    if extent is None or extent[2] == 0:
        if ranged:
            raise EmptyCloudError(
                f"no points left within the range limits (min_range {params.min_range} m, max_range {params.max_range} m)"
            )
        raise EmptyCloudError("cannot fit a grid: the cloud has no finite points")
    lo, hi, _count = extent
    return GridSpec.from_bounds(
        lo, hi, params.resolution, margin=params.margin, frame_id=frame_id, max_cells=params.max_cells
    )


#: fitted grids with more cells than this are checked for far outliers first
OUTLIER_CHECK_CELLS = 1_000_000
#: points fewer than this fraction of the cloud (and at most ``_MAX_OUTLIERS``) count as a handful
_OUTLIER_FRACTION = 0.001
_MAX_OUTLIERS = 10


def count_points(cloud: PointCloud, keep: npt.NDArray[np.bool_] | None) -> int:
    """Finite points (selected by ``keep``)."""
    return int(np.count_nonzero(cloud.finite_mask() if keep is None else keep))


def check_far_outliers(
    cloud: PointCloud,
    keep: npt.NDArray[np.bool_] | None,
    lo: npt.ArrayLike,
    hi: npt.ArrayLike,
    params: MethodParams,
    count: int | None = None,
) -> None:
    """Refuse a fitted grid whose extent a handful of far points set (``FarOutliersError``).

    ``count``: the number of finite selected points, when the caller has it. Memory: a sample
    of at most a million points and one pass over the cloud (``kernels.points.outside_box``).

    Checked only when the grid over all points would have more than ``OUTLIER_CHECK_CELLS``
    cells. The bulk is the box of x and y without the max(11, 0.1 % + 1) lowest and highest
    values per axis, grown by half its size (at least 1 m); when at most max(10, 0.1 % of the
    points) lie outside it and
    the grid over all points would cover more than 4 times the grown box's area, those points
    set the extent: the error gives their count, how far they are, and the ``max_range`` /
    ``extent`` values that crop them.
    """
    lo2 = np.asarray(lo, dtype=np.float64)[:2]
    hi2 = np.asarray(hi, dtype=np.float64)[:2]
    res = params.resolution
    cells = float(np.prod(np.floor((hi2 - lo2) / res) + 1))
    if cells <= OUTLIER_CHECK_CELLS:
        return
    from cloud2grid.kernels.points import outside_box

    n = count if count is not None else count_points(cloud, keep)
    if n < 100:
        return
    step = max(1, len(cloud) // 1_000_000)
    strided = cloud.xyz[::step, :2]  # a view; then at most a million rows are copied
    ok = np.isfinite(strided).all(axis=1) & np.isfinite(cloud.xyz[::step, 2])
    if keep is not None:
        ok &= keep[::step]
    sample = strided[ok].astype(np.float64)
    del strided, ok
    # the bulk: without the t lowest and t highest values per axis (t covers a handful of outliers)
    t = max(_MAX_OUTLIERS, math.ceil(_OUTLIER_FRACTION * len(sample))) + 1
    if len(sample) < 4 * t:
        return
    part = np.partition(sample, (t, len(sample) - 1 - t), axis=0)
    qlo, qhi = part[t], part[len(sample) - 1 - t]
    del sample, part
    pad = np.maximum(0.5 * (qhi - qlo), max(1.0, 10 * res))
    blo, bhi = qlo - pad, qhi + pad
    origin = cloud.sensor_origin
    o = (0.0, 0.0) if origin is None else (float(origin[0]), float(origin[1]))
    k, far_d, far, bulk_r = outside_box(cloud.xyz, keep, (blo[0], blo[1], bhi[0], bhi[1]), o)
    if k == 0 or k > max(_MAX_OUTLIERS, int(_OUTLIER_FRACTION * n)):
        return
    if float(np.prod(hi2 - lo2)) < 4.0 * float(np.prod(bhi - blo)):
        return
    suggest_r = math.ceil(bulk_r * 1.05)
    x0, y0 = (math.floor(v) for v in blo)
    x1, y1 = (math.ceil(v) for v in bhi)
    fx, fy = (float(v) for v in cloud.xyz[far, :2])
    from cloud2grid.core.errors import FarOutliersError

    raise FarOutliersError(
        f"{k} of {n} points lie far from the rest and would set the grid's extent: the other points span "
        f"x [{qlo[0]:.1f}, {qhi[0]:.1f}], y [{qlo[1]:.1f}, {qhi[1]:.1f}] m, these lie up to {far_d:.0f} m "
        f"beyond (farthest at {fx:.1f}, {fy:.1f}); a grid over all of them would have "
        f"{cells:,.0f} cells at {res:g} m. Crop them with --max-range {suggest_r} (m from the sensor) or "
        f"--extent {x0},{y0},{x1},{y1}"
    )
