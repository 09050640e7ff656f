"""Grid geometry (``GridSpec``) and the occupancy grid itself (numpy only, no I/O).

Conventions follow ``nav_msgs/OccupancyGrid``: cell (0, 0) is the one whose
outer corner sits at ``origin``; column ``i`` runs along the grid's x axis,
row ``j`` along its y axis; ``data`` is row-major from cell (0, 0), so
``data[j, i]`` here is element ``j * width + i`` of the message.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from cloud2grid.core.errors import ConfigError, GridTooLargeError, InputError

__all__ = [
    "DEFAULT_MAX_CELLS",
    "FREE",
    "OCCUPIED",
    "UNKNOWN",
    "GridSpec",
    "OccupancyGrid",
    "merge_grids",
]

FREE = 0
OCCUPIED = 100
UNKNOWN = -1
DEFAULT_MAX_CELLS = 25_000_000

# Tolerance (in cells) when snapping extents to the resolution, so that an
# extent that is an exact multiple of the resolution does not gain a cell
# from floating-point noise.
_SNAP = 1e-6


@dataclass(frozen=True)
class GridSpec:
    """Geometry of a 2D grid, exactly as ``nav_msgs/MapMetaData``.

    Attributes:
        resolution: cell edge length in metres.
        width: number of cells along the grid's x axis (columns).
        height: number of cells along the grid's y axis (rows).
        origin_x: x of cell (0, 0)'s outer corner, metres, in ``frame_id``.
        origin_y: y of that corner, metres.
        origin_yaw: rotation of the grid about z, radians.
        frame_id: frame the origin is expressed in.
        anchor: for a window cut from a larger grid (``window``): that grid's origin (x, y) and
            the window's first cell (i0, j0) in it. Kernels then bin with the larger grid's
            arithmetic minus the offset, so a point lands in exactly the same cell whether the
            whole grid or a tile of it is computed. None for an ordinary grid.
    """

    resolution: float
    width: int
    height: int
    origin_x: float = 0.0
    origin_y: float = 0.0
    origin_yaw: float = 0.0
    frame_id: str = ""
    anchor: tuple[float, float, int, int] | None = None

    def __post_init__(self) -> None:
        if not (math.isfinite(self.resolution) and self.resolution > 0):
            raise ConfigError(f"grid resolution must be a positive number of metres, got {self.resolution}")
        if self.width < 1 or self.height < 1:
            raise ConfigError(f"grid must have at least one cell, got {self.width}x{self.height}")
        for name in ("origin_x", "origin_y", "origin_yaw"):
            if not math.isfinite(getattr(self, name)):
                raise ConfigError(f"grid {name} must be finite")

    @property
    def n_cells(self) -> int:
        """width × height."""
        return self.width * self.height

    @property
    def shape(self) -> tuple[int, int]:
        """(height, width): the shape of ``OccupancyGrid.data``."""
        return (self.height, self.width)

    @property
    def size_m(self) -> tuple[float, float]:
        """Extent (x, y) in metres along the grid's own axes."""
        return (self.width * self.resolution, self.height * self.resolution)

    def check_cells(self, max_cells: int = DEFAULT_MAX_CELLS) -> None:
        """Raise ``GridTooLargeError`` when the grid exceeds ``max_cells``."""
        _check_cap(self.width, self.height, self.resolution, max_cells)

    def raster(self) -> tuple[npt.NDArray[np.float64], int, int]:
        """The grid as the kernels take it: ``geom`` (7,) = [origin_x, origin_y, cos yaw, sin yaw,
        1 / resolution, i0, j0], width, height (see ``cloud2grid.kernels.binning``); i0, j0 are 0
        except for a ``window``, whose origin is then its parent's."""
        ox, oy, i0, j0 = (self.origin_x, self.origin_y, 0, 0) if self.anchor is None else self.anchor
        geom = np.array(
            [
                ox,
                oy,
                math.cos(self.origin_yaw),
                math.sin(self.origin_yaw),
                1.0 / self.resolution,
                float(i0),
                float(j0),
            ]
        )
        return geom, self.width, self.height

    def window(self, i0: int, j0: int, width: int, height: int) -> GridSpec:
        """The ``width`` × ``height`` cells of this grid from cell (i0, j0): a tile whose cell
        (i, j) is this grid's (i0 + i, j0 + j), binned with this grid's arithmetic (``anchor``)."""
        if min(i0, j0) < 0 or min(width, height) < 1:
            raise ConfigError(f"bad grid window at ({i0}, {j0}) of {width} x {height} cells")
        if i0 + width > self.width or j0 + height > self.height:
            raise ConfigError(
                f"grid window ({i0}, {j0}) + {width} x {height} exceeds the grid's {self.width} x {self.height} cells"
            )
        ax, ay, pi, pj = (self.origin_x, self.origin_y, 0, 0) if self.anchor is None else self.anchor
        c, s = math.cos(self.origin_yaw), math.sin(self.origin_yaw)
        di, dj = (pi + i0) * self.resolution, (pj + j0) * self.resolution
        return GridSpec(
            self.resolution, width, height, _tidy(ax + c * di - s * dj), _tidy(ay + s * di + c * dj),
            self.origin_yaw, self.frame_id, (ax, ay, pi + i0, pj + j0),
        )  # fmt: skip

    @property
    def offset(self) -> tuple[int, int]:
        """(i0, j0) of this window in the grid it was cut from; (0, 0) for an ordinary grid."""
        return (0, 0) if self.anchor is None else (self.anchor[2], self.anchor[3])

    def world_to_grid(self, xy: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """(N, 2) world x, y (m) → continuous grid coordinates in cells (float)."""
        p = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        c, s = math.cos(self.origin_yaw), math.sin(self.origin_yaw)
        dx = p[:, 0] - self.origin_x
        dy = p[:, 1] - self.origin_y
        gx = (c * dx + s * dy) / self.resolution
        gy = (-s * dx + c * dy) / self.resolution
        return np.stack([gx, gy], axis=1)

    def world_to_cell(self, xy: npt.ArrayLike) -> npt.NDArray[np.int64]:
        """(N, 2) world x, y (m) → integer cell (i, j); may lie outside the grid."""
        g = self.world_to_grid(xy)
        with np.errstate(invalid="ignore"):
            return np.floor(g).astype(np.int64)

    def cell_to_world(self, ij: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """(N, 2) cell (i, j), integer or fractional → world x, y (m) of the cell centre."""
        g = (np.asarray(ij, dtype=np.float64).reshape(-1, 2) + 0.5) * self.resolution
        c, s = math.cos(self.origin_yaw), math.sin(self.origin_yaw)
        x = self.origin_x + c * g[:, 0] - s * g[:, 1]
        y = self.origin_y + s * g[:, 0] + c * g[:, 1]
        return np.stack([x, y], axis=1)

    def contains(self, ij: npt.ArrayLike) -> npt.NDArray[np.bool_]:
        """(N,) True where cell (i, j) lies inside the grid."""
        a = np.asarray(ij).reshape(-1, 2)
        return (a[:, 0] >= 0) & (a[:, 0] < self.width) & (a[:, 1] >= 0) & (a[:, 1] < self.height)

    @classmethod
    def from_extent(
        cls,
        xmin: float,
        ymin: float,
        xmax: float,
        ymax: float,
        resolution: float,
        *,
        frame_id: str = "",
        max_cells: int = DEFAULT_MAX_CELLS,
    ) -> GridSpec:
        """An axis-aligned grid covering [xmin, xmax] × [ymin, ymax] (m).

        The origin is snapped down to a multiple of ``resolution`` so that
        grids of the same resolution share cell boundaries.
        """
        if not (math.isfinite(resolution) and resolution > 0):
            raise ConfigError(f"grid resolution must be a positive number of metres, got {resolution}")
        if not all(math.isfinite(v) for v in (xmin, ymin, xmax, ymax)):
            raise ConfigError("grid extent must be finite")
        if xmax < xmin or ymax < ymin:
            raise ConfigError(f"empty grid extent x [{xmin}, {xmax}], y [{ymin}, {ymax}]")
        ox = _tidy(math.floor(xmin / resolution + _SNAP) * resolution)
        oy = _tidy(math.floor(ymin / resolution + _SNAP) * resolution)
        width = max(1, math.floor((xmax - ox) / resolution - _SNAP) + 1)
        height = max(1, math.floor((ymax - oy) / resolution - _SNAP) + 1)
        _check_cap(width, height, resolution, max_cells, (xmin, ymin, xmax, ymax))
        return cls(resolution, width, height, ox, oy, 0.0, frame_id)

    @classmethod
    def fit(
        cls,
        xyz: npt.ArrayLike,
        resolution: float,
        *,
        margin: float = 0.0,
        frame_id: str = "",
        max_cells: int = DEFAULT_MAX_CELLS,
        mask: npt.NDArray[np.bool_] | None = None,
    ) -> GridSpec:
        """The smallest axis-aligned grid holding every finite point's x, y plus ``margin`` (m)
        (only the points whose ``mask`` entry is True, when given).

        The origin is snapped down to a multiple of ``resolution`` (grids of one
        resolution share cell borders); a point on the upper border gets its own cell.
        """
        pts = np.asarray(xyz, dtype=np.float32).reshape(-1, 3)
        ok = np.isfinite(pts).all(axis=1)
        if mask is not None:
            ok &= mask
        if not ok.any():
            raise InputError("cannot fit a grid: the cloud has no finite points")
        sel = pts[ok]
        return cls.from_bounds(
            sel.min(axis=0),
            sel.max(axis=0),
            resolution,
            margin=margin,
            frame_id=frame_id,
            max_cells=max_cells,
        )

    @classmethod
    def from_bounds(
        cls,
        lo: npt.ArrayLike,
        hi: npt.ArrayLike,
        resolution: float,
        *,
        margin: float = 0.0,
        frame_id: str = "",
        max_cells: int = DEFAULT_MAX_CELLS,
    ) -> GridSpec:
        """The smallest axis-aligned grid holding the box [lo, hi] (x, y of (2,) or (3,), m) plus
        ``margin``; the snapping rules of ``fit``."""
        lo = np.asarray(lo, dtype=np.float64)[:2]
        hi = np.asarray(hi, dtype=np.float64)[:2]
        if not (np.isfinite(lo).all() and np.isfinite(hi).all()):
            raise InputError(f"cannot fit a grid to non-finite bounds {lo.tolist()}, {hi.tolist()}")
        if not (math.isfinite(margin) and margin >= 0):
            raise ConfigError(f"grid margin must be >= 0 m, got {margin}")
        lo = lo - margin
        hi = hi + margin
        if not (math.isfinite(resolution) and resolution > 0):
            raise ConfigError(f"grid resolution must be a positive number of metres, got {resolution}")
        inv = 1.0 / resolution
        # Same arithmetic as the binning kernel (floor((x - origin) * (1 / res))), so that
        # every point, the extreme ones included, lands inside the fitted grid.
        origin = [_tidy(math.floor(float(v) * inv) * resolution) for v in lo[:2]]
        cells = []
        for a in range(2):
            if math.floor((float(lo[a]) - origin[a]) * inv) < 0:
                origin[a] = _tidy(origin[a] - resolution)
            cells.append(math.floor((float(hi[a]) - origin[a]) * inv) + 1)
        extent = (float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1]))
        _check_cap(cells[0], cells[1], resolution, max_cells, extent)
        return cls(resolution, cells[0], cells[1], origin[0], origin[1], 0.0, frame_id)


def _tidy(v: float) -> float:
    """``v`` rounded to 1e-9 m: drops float noise such as -202.20000000000002 from snapped origins."""
    return round(v, 9) + 0.0


def _check_cap(
    width: int,
    height: int,
    resolution: float,
    max_cells: int,
    extent: tuple[float, float, float, float] | None = None,
) -> None:
    n = width * height
    if n <= max_cells:
        return
    where = (
        f"x [{extent[0]:.2f}, {extent[2]:.2f}] m, y [{extent[1]:.2f}, {extent[3]:.2f}] m"
        if extent is not None
        else f"{width * resolution:.2f} x {height * resolution:.2f} m"
    )
    coarser = resolution
    while math.ceil(width * resolution / coarser) * math.ceil(height * resolution / coarser) > max_cells:
        coarser *= 2
    raise GridTooLargeError(
        f"grid of {width} x {height} = {n:,} cells exceeds the cap of {max_cells:,} "
        f"(extent {where} at {resolution:g} m/cell); crop the cloud (--extent / --max-range), "
        f"use a coarser --resolution (e.g. {coarser:g}), raise --max-cells, or write the map as "
        f"tiles of at most --max-cells each (convert --stream --map-layout tiles, or --map-layout strips "
        f"for one PGM written row by row)"
    )


@dataclass(eq=False)
class OccupancyGrid:
    """An occupancy grid with ``nav_msgs`` semantics plus the evidence behind it.

    Attributes:
        spec: the grid geometry.
        data: (height, width) int8; −1 unknown, 0 free, 100 occupied, 1..99 probabilities.
        layers: named (height, width) float32 evidence layers (``points``,
            ``obstacle_points``, ``max_height`` …); NaN where undefined.
        point_labels: (N,) uint8 ``PointLabel`` per input point, or None.
        method: name of the method that made the grid.
        stats: small scalar summary (point counts, timings in ms …).
        point_fields: further per-point outputs of the method, N rows each
            (e.g. ``cluster``: cluster id, −1 for ground/noise).
        extras: JSON-serializable structured results (e.g. ``clusters``: one
            footprint record per cluster).
    """

    spec: GridSpec
    data: npt.NDArray[np.int8]
    layers: dict[str, npt.NDArray[np.float32]] = field(default_factory=dict)
    point_labels: npt.NDArray[np.uint8] | None = None
    method: str = ""
    stats: dict[str, float] = field(default_factory=dict)
    point_fields: dict[str, np.ndarray] = field(default_factory=dict)
    extras: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        data = np.asarray(self.data)
        if data.shape != self.spec.shape:
            raise ValueError(f"grid data shape {data.shape} does not match spec {self.spec.shape}")
        self.data = np.ascontiguousarray(data, dtype=np.int8)
        bad = (self.data < UNKNOWN) | (self.data > OCCUPIED)
        if bad.any():
            raise ValueError("grid values must be -1 (unknown) or 0..100")
        for name, layer in self.layers.items():
            if np.shape(layer) != self.spec.shape:
                raise ValueError(f"layer {name!r} shape {np.shape(layer)} does not match {self.spec.shape}")
        n = None if self.point_labels is None else len(self.point_labels)
        for name, values in self.point_fields.items():
            if n is not None and len(values) != n:
                raise ValueError(f"point field {name!r} has {len(values)} rows, labels have {n}")

    @classmethod
    def unknown(cls, spec: GridSpec, **kwargs: object) -> OccupancyGrid:
        """A grid of ``spec`` with every cell unknown."""
        return cls(spec, np.full(spec.shape, UNKNOWN, dtype=np.int8), **kwargs)  # type: ignore[arg-type]

    def counts(self) -> dict[str, int]:
        """Number of free (0), occupied (100), unknown (−1) and intermediate (1..99) cells."""
        d = self.data
        free = int(np.count_nonzero(d == FREE))
        occ = int(np.count_nonzero(d == OCCUPIED))
        unk = int(np.count_nonzero(d == UNKNOWN))
        return {"free": free, "occupied": occ, "unknown": unk, "other": d.size - free - occ - unk}

    def flat_data(self) -> npt.NDArray[np.int8]:
        """Row-major int8 data from cell (0, 0): ``nav_msgs/OccupancyGrid.data``."""
        return self.data.reshape(-1)


def merge_grids(acc: OccupancyGrid | None, grid: OccupancyGrid) -> OccupancyGrid:
    """Accumulate ``grid`` into ``acc``: occupied wins over free, unknown only where never observed.

    Both grids must share resolution and yaw (fitted grids snap their origins to
    multiples of the resolution, so their cells line up); the result covers both.
    """
    if acc is None:
        return OccupancyGrid(grid.spec, grid.data.copy(), method=grid.method)
    a, b = acc.spec, grid.spec
    if not np.isclose(a.resolution, b.resolution) or not np.isclose(a.origin_yaw, b.origin_yaw):
        raise InputError("cannot merge grids of different resolution or yaw")
    res = a.resolution
    ox, oy = min(a.origin_x, b.origin_x), min(a.origin_y, b.origin_y)
    ex = max(a.origin_x + a.width * res, b.origin_x + b.width * res)
    ey = max(a.origin_y + a.height * res, b.origin_y + b.height * res)
    spec = GridSpec(res, round((ex - ox) / res), round((ey - oy) / res), ox, oy, a.origin_yaw, a.frame_id)
    data = np.full(spec.shape, -1, dtype=np.int8)
    for g in (acc, grid):
        i0 = round((g.spec.origin_x - ox) / res)
        j0 = round((g.spec.origin_y - oy) / res)
        view = data[j0 : j0 + g.spec.height, i0 : i0 + g.spec.width]
        np.maximum(view, g.data, out=view)  # −1 < 0 (free) < 1..99 < 100 (occupied)
    return OccupancyGrid(spec, data, method=grid.method)
