"""Terrain: a per-cell ground elevation model estimated from the cloud itself (numpy + kernels).

Every method can measure heights against it instead of one flat plane: on hills,
embankments, ramps and rough ground the ground is where the cloud says it is.

How (``cloud2grid.kernels.terrain`` has one kernel per step):

* **Cell statistics.** The points are binned on a square lattice of ``cell_size``
  (counting sort; on a lattice of few cells for its points — a depth frame — two streaming
  passes over them instead, with identical results). Per cell: the *robust low* — the lowest height with at least
  ``min_consistent - 1`` other points within ``gap`` above it (an isolated return below
  the rest does not count) — the points in the ground ``band`` above it and their plane
  moments, and the points standing on it (between the band and ``clearance``).
* **Bare-ground patches.** A plane is fitted to the band points of each cell's 3 × 3
  patch (the cell alone when it holds ``own_count`` band points); the cell is a ground
  candidate when the plane's rms residual is at most ``max_rms``, its slope at most
  ``max_slope`` and at most ``max_impurity`` points per band point stand above the band
  (variance and purity: GroundGrid's ground test). A patch that fails is refitted without
  the neighbours far off its plane (a rock or a wall foot beside bare ground); points far
  below a candidate's plane mark a face (the cell is no candidate).
* **Pooled step test** (``range_noise`` > 0: depth cameras). Far from a depth camera a cell holds
  a couple of points and the depth noise (``range_noise`` × range², along the ray) is larger than
  a curb: no per-cell test tells bare ground from a step. Pooled over a cell's window of
  (2 ``pool_radius`` + 1)² cells (some 50 points) it can: a plane fitted to the points' depth
  along the ray (the noise's direction) leaves an rms residual of the noise on a slope or a ramp,
  and more on a step, a rock or a box (tested where the noise exceeds ``max_rms``: nearer, the
  cell's own tests see through it). Where it leaves at most ``pool_ratio`` × the noise, the
  window's plane is the cell's candidate, and its height at the cell centre (its *level*) stands
  for the cell's noisy robust low in the slope envelope. A cell whose window is not one surface (a
  rock beside it) takes the best window centred up to ``pool_shift`` cells away that is (within
  ``pool_shift_ratio`` × the noise), when its own points lie on that plane within
  ``pool_own_sigmas`` × their height noise (the range noise projected on the plane's normal). The
  pooled planes continue one another cell by cell up a ramp beside its side face
  (``continue_planes``, repeated).
* **Slope-limited envelope.** The highest surface below every robust low that rises no
  faster than ``max_slope`` (two raster passes; isolated dips removed first — a low more than
  ``outlier_depth`` below all its neighbours, or more than ``clearance`` below three quarters of
  the ground candidates around it, 5 × 5 cells: stray returns side by side under bare ground):
  candidates more than ``tolerance`` above it stand on something (box lids, desks, car roofs)
  and are dropped, while ramps and hills up to ``max_slope`` pass. A candidate it drops only
  because of lower ground *beyond* it seen from the sensor — lows more than ``outlier_depth``
  below it, none on the sensor's side, where scan lines lie closer than a cell
  (``scan_resolution``) — is a pit's *rim*, not a lid: the growth takes it back when it
  continues the ground grown up to it.
* **Lowest surface** (``object_window`` > 0; the airborne preset). The lows are opened with
  square windows growing to ``object_window`` (a progressive morphological filter, as the
  airborne ground filters do: Zhang et al. 2003, SMRF): opening keeps a hillside of any slope but
  cuts whatever stands above its surroundings and is narrower than the window, so a cell that one
  window step lowers by more than ``object_slope`` × the radius is no candidate — roofs and
  canopies too wide for the envelope — and no cell without ground evidence gets a ground below
  the opened surface.
* **Growth from the sensor.** With a sensor position, cells are visited in square rings
  outward from it. Each predicts its ground from the confidence-weighted mean of the cells
  grown around it (or the last grown cell on the line back to the sensor, within
  ``bridge``); its candidate is accepted when it rises at most one cell's slope above the
  prediction (``gap_slope`` across stretches without evidence), and at most ``max_step``
  across cells holding an obstacle unless the candidate's own grade explains the rise (a
  ramp behind a rough cell): the terrain does not climb onto a box or a building; a rim
  candidate (above) is accepted when its grown neighbour is ground evidence, nothing stands in
  between and it lies from ``tolerance`` + one cell's slope below to ``tolerance`` above the
  prediction. Lower
  candidates are accepted (the ground may drop) unless their line of sight passes below
  confidently observed ground: then the returns more than ``outlier_depth`` below it are
  *impossible returns* (reflections, multipath), flagged and ignored. A sloped candidate the
  envelope dropped comes back when its plane and a grown evidence neighbour's each pass within
  ``tolerance`` of the other's centre and it stands no higher above the evidence beside it than
  the slope allows (``continue_planes``: a ramp's cells beside its side face, which the envelope
  of the ground beside them caps; level lids and shelves stay dropped).
* **Confidence and interpolation.** Evidence cells get ``min(1, n / full_count)`` from the
  points in their band; every other cell within ``reach`` cells of a point takes its
  neighbours' weighted mean, confidence decaying by ``fill_decay`` per cell (outward from
  the sensor, else breadth-first from the evidence). A cell holding points never gets a
  ground above the lowest of them (``tolerance`` allowed for noise).
* **Observed ground** (``support``, what ``require_ground_evidence`` asks for): the evidence cells,
  and a sparse cell (under ``own_count`` band points) without a candidate of its own between
  ``support_neighbours`` confident evidence cells
  whose planes agree on its height (sparse ground amid well-seen ground — not a curb face, where
  the two levels' planes disagree).

Three stages (so that a stream can run the model on clouds bigger than memory, exactly):

* **LOCAL** (``terrain_cells``): everything that reads points — binning, robust low, band
  moments, patch planes, the own-point check — into per-cell statistics (``TerrainCells``:
  count, low, top, nband, candidate, gx, gy). A cell needs its own points and the statistics
  of its 8 neighbours: halo ``terrain_halo(params)`` = 1 lattice cell. Tiles run on their
  points plus the halo ring and ``paste`` their interior cells into the whole lattice.
* **GLOBAL** (``terrain_from_cells``): the lattice only — dips, slope envelope, lowest
  surface, growth from the sensor (line-of-sight test: flags *cells*), plane continuation, fill. Bounded by the lattice.
* **CLASSIFY** (``Terrain.outliers_of``): per point, given the terrain — the impossible
  returns of the flagged cells.

``estimate_terrain`` = LOCAL on the whole lattice → GLOBAL → CLASSIFY on the same points.

Inspired by GroundGrid (Steinke et al., RA-L 2023: elevation grid, variance-based
ground cells, confidence-weighted updates, spiral interpolation from the vehicle,
occlusion test for outliers) and Patchwork++ (Lee et al., RA-L 2022: plane fits per patch
with flatness and elevation tests); the slope-limited envelope and the step limit on growth
replace GroundGrid's multi-frame update, so that one frame is enough.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any, ClassVar

import numpy as np
import numpy.typing as npt
from pydantic import BaseModel, ConfigDict, Field

from cloud2grid.kernels.points import finite_bounds
from cloud2grid.kernels.terrain import (
    bilinear,
    bin_points,
    bin_runs,
    binned_outliers,
    cell_statistics,
    continue_planes,
    envelope_reject,
    evidence_gradient,
    fill_outward,
    grow_from_sensor,
    lowest_surface,
    near_cells,
    off_plane_cells,
    patch_planes,
    pit_rims,
    plane_outliers,
    point_outliers,
    pooled_ground,
    remove_dips,
    run_outliers,
    stream_statistics,
    supported_cells,
)

__all__ = [
    "TERRAIN_HALO",
    "Terrain",
    "TerrainCells",
    "TerrainParams",
    "estimate_terrain",
    "terrain_cells",
    "terrain_from_cells",
    "terrain_halo",
    "terrain_lattice",
]

F32 = npt.NDArray[np.float32]
I32 = npt.NDArray[np.int32]
Lattice = tuple[float, float, float]

#: lattice cells around a window whose points the LOCAL stage needs (``terrain_halo``)
TERRAIN_HALO = 1
#: the pooled step test judges a window on at least this many points
POOL_MIN_POINTS = 12.0

#: the LOCAL stage streams over the points (``kernels.terrain.stream_statistics``: per-cell
#: accumulators, no sorted copy of the points) when they are at least this many per lattice cell
#: (a VGA depth frame on 0.1 m cells: ~70; a LiDAR scan on 0.4 m cells: 1-7, sorted: measured faster)
STREAM_POINTS_PER_CELL = 16


class TerrainParams(BaseModel):
    """Parameters of the terrain model (metres and degrees). Defaults suit spinning LiDARs on
    ground vehicles; presets set their own for RGB-D cameras and airborne scans."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    cell_size: float = Field(0.4, gt=0, description="terrain lattice step, m")
    max_slope: float = Field(
        35.0, gt=0, lt=90, description="steepest ground the terrain follows, DEGREES from level"
    )
    gap_slope: float = Field(
        20.0,
        gt=0,
        lt=90,
        description="slope the ground may rise at across stretches without ground evidence (shadows, "
        "obstacles), DEGREES",
    )
    max_step: float = Field(
        0.15,
        ge=0,
        description="the terrain climbs at most this across cells holding something that stands on the "
        "ground (curb faces, box sides, hedges), m",
    )
    tolerance: float = Field(
        0.08,
        gt=0,
        description="height noise allowed when a cell's ground candidate is checked against its "
        "neighbours and the slope envelope, m",
    )
    gap: float = Field(
        0.1, gt=0, description="a cell's low needs min_consistent - 1 other points within this above it, m"
    )
    min_consistent: int = Field(2, ge=1, description="points that make a cell's robust low")
    band: float | None = Field(
        None,
        gt=0,
        description="ground band: the points up to this above a cell's robust low, m; unset = tolerance "
        "+ the rise of max_slope over one cell",
    )
    clearance: float = Field(
        1.5,
        gt=0,
        description="points between the ground band and this above a cell's low stand on it (bushes, "
        "walls, boxes); higher ones (canopies, ceilings) do not count; a low this far below most of the "
        "ground candidates around it is a stray return the slope envelope ignores, m",
    )
    max_impurity: float = Field(
        0.2,
        ge=0,
        description="a patch is bare ground only if at most this many points per ground-band point "
        "stand on it",
    )
    max_rms: float = Field(
        0.04,
        gt=0,
        description="a patch is bare ground only if a plane through its ground-band points leaves at "
        "most this rms residual, m",
    )
    ridge: float = Field(
        0.01,
        ge=0,
        description="regularization of the patch planes' gradient, m² per point (points on one scan "
        "ring still give a level height)",
    )
    own_count: int = Field(
        5, ge=1, description="a cell with this many ground-band points is judged on its own points"
    )
    full_count: float = Field(4.0, gt=0, description="ground-band points that give a cell full confidence")
    fill_decay: float = Field(
        0.85, gt=0, le=1, description="confidence factor per cell step away from ground evidence"
    )
    reach: int = Field(
        2, ge=1, description="cells farther than this from any point are not grown (they stay unknown), cells"
    )
    bridge: float = Field(
        15.0,
        ge=0,
        description="the ground prediction crosses empty stretches up to this long on the way out from "
        "the sensor, m",
    )
    scan_resolution: float = Field(
        0.0,
        ge=0,
        description="angle between neighbouring scan lines (LiDAR beams, camera pixel rows) seen from "
        "the sensor, DEGREES; where they lie closer than a hole is long, missing ground is evidence of "
        "a drop; 0 = unknown (no missing-ground test)",
    )
    hole_needs_floor: bool = Field(
        False,
        description="missing ground is evidence of a drop only where the stretch ends at returns more than "
        "max_drop below its edge (the hole's far wall or floor, which the rays over the edge must hit) — "
        "for depth cameras, which return nothing from far floor at grazing angles, dark or shiny patches "
        "and the image border; false: a stretch that ends at ground again or at nothing also counts (a "
        "LiDAR's beams over a trench, a cliff or a loading dock)",
    )
    max_hole: float = Field(
        3.0,
        gt=0,
        description="negative obstacles spread over observed ground below a drop edge up to this far, m",
    )
    range_noise: float = Field(
        0.0,
        ge=0,
        description="noise that grows with the square of the range (depth cameras), m per m² of range: "
        "added to max_rms, and 3 x it is the least obstacle height at that range; 0 = none",
    )
    pool_radius: int = Field(
        2,
        ge=1,
        description="with range_noise: a cell's ground candidate is the plane of its window of "
        "(2 pool_radius + 1)² cells when their points lie on it within the depth noise (the pooled step "
        "test), cells",
    )
    pool_ratio: float = Field(
        1.0,
        gt=0,
        description="the pooled step test's window is one surface when its rms residual along the rays is at "
        "most this × range_noise × range²",
    )
    pool_shift: int = Field(
        1,
        ge=0,
        description="with range_noise: a cell whose window is not one surface (a rock or a box in it) takes "
        "the plane of a window centred up to this many cells away that is (it still holds the cell), when the "
        "cell's own points lie on it; 0 = its own window only, cells",
    )
    pool_shift_ratio: float = Field(
        0.9,
        gt=0,
        description="a shifted window is one surface when its rms residual along the rays is at most this × "
        "range_noise × range² (stricter than pool_ratio: the best of (2 pool_shift + 1)² windows is taken)",
    )
    pool_own_sigmas: float = Field(
        2.0,
        gt=0,
        description="a cell takes a shifted window's plane when its own points' rms offset from it is at most "
        "this × their height noise off the plane (range_noise × range² along the ray, projected on the plane's "
        "normal)",
    )
    outlier_depth: float = Field(
        0.3,
        gt=0,
        description="a cell whose low lies this far below the ground grown so far gets the line-of-sight "
        "test (sensor known), m",
    )
    object_window: float = Field(
        0.0,
        ge=0,
        description="lowest-surface filter: the largest window radius, m — cells standing on something "
        "narrower than twice this (roofs, canopies, hedges) are no ground candidates, and no cell's ground "
        "lies below the surface that window leaves; 0 = off (airborne scans: more than half the widest "
        "building)",
    )
    object_slope: float = Field(
        0.15,
        gt=0,
        description="lowest-surface filter: a cell is an object when growing the window by one cell "
        "lowers it by more than this × the window radius (m per m)",
    )

    support_confidence: float = Field(
        0.5,
        ge=0,
        le=1,
        description="a sparse cell (fewer than own_count ground-band points) without ground evidence of its "
        "own counts as observed ground when support_neighbours of its 8 neighbours hold evidence at least this confident whose planes agree "
        "on its height (within tolerance)",
    )
    support_neighbours: int = Field(
        2,
        ge=0,
        le=8,
        description="neighbours that must agree for support_confidence; 0 = only a cell's own evidence "
        "counts as observed ground",
    )

    def band_height(self) -> float:
        """The ground band above a cell's robust low, m."""
        if self.band is not None:
            return self.band
        return self.tolerance + math.tan(math.radians(self.max_slope)) * self.cell_size


@dataclass(frozen=True)
class Terrain:
    """A terrain estimate on an axis-aligned lattice (cell (i, j) = ``height[j, i]``).

    Attributes:
        lattice: (ox, oy, cell_size) — the lattice corner and step, m.
        height: (rows, cols) ground elevation, m; NaN where nothing is known.
        confidence: (rows, cols) in [0, 1]: 1 = well observed ground, decaying with distance
            from evidence; 0 where unknown.
        evidence: (rows, cols) True where the cell's own points were accepted as ground.
        points: (rows, cols) points binned per cell (outliers included).
        low: (rows, cols) robust lowest point height per cell, NaN where no point.
        top: (rows, cols) highest point per cell, NaN where no point.
        gradient: (2, rows, cols) ∂z/∂x and ∂z/∂y of the plane of each ground-evidence cell, NaN
            elsewhere: heights inside such a cell follow its own plane (a curb between two cells
            stays a step), elsewhere they are bilinear between cell centres.
        outliers: (N,) True for the points the terrain was estimated from (``estimate_terrain``)
            that are impossible below-ground returns; empty for a terrain made from merged cell
            statistics (``terrain_from_cells``): ``outliers_of`` classifies any points.
        outlier_cells: (rows, cols) True for the cells the line-of-sight test flagged.
        outlier_depth: a point of a flagged cell this far below its height is an outlier, m.
        support: (rows, cols) True where the ground counts as observed (``require_ground_evidence``):
            the evidence cells and the cells between agreeing confident evidence cells
            (``kernels.terrain.supported_cells``).
    """

    lattice: tuple[float, float, float]
    height: F32
    confidence: F32
    evidence: npt.NDArray[np.bool_]
    points: npt.NDArray[np.int32]
    low: F32
    top: F32
    gradient: F32
    outliers: npt.NDArray[np.bool_]
    outlier_cells: npt.NDArray[np.bool_]
    outlier_depth: float
    support: npt.NDArray[np.bool_]

    @property
    def shape(self) -> tuple[int, int]:
        """(rows, cols) of the lattice."""
        return (int(self.height.shape[0]), int(self.height.shape[1]))

    @property
    def cell_size(self) -> float:
        return self.lattice[2]

    def outliers_of(
        self, xyz: npt.ArrayLike, keep: npt.NDArray[np.bool_] | None = None
    ) -> npt.NDArray[np.bool_]:
        """(N,) CLASSIFY stage: the points (of ``keep``: default all) that are impossible returns —
        in a cell the line-of-sight test flagged and more than ``outlier_depth`` below its height.
        Pointwise: a stream classifies chunk by chunk and gets the one-pass flags."""
        p = np.ascontiguousarray(np.asarray(xyz, dtype=np.float32))
        use = np.ones(len(p), dtype=np.bool_) if keep is None else keep
        if not self.outlier_cells.any():
            return np.zeros(len(p), dtype=np.bool_)
        return point_outliers(
            p, use, self.height, self.outlier_cells, self.lattice, self.shape, self.outlier_depth
        )

    def at(self, xy: npt.ArrayLike) -> F32:
        """(N,) terrain height at world (x, y) (the first two columns), bilinear between cell
        centres; NaN off the lattice or where unknown."""
        a = np.asarray(xy, dtype=np.float32)
        a = a.reshape(-1, a.shape[-1])[:, :2]
        return bilinear(self.height, self.lattice, self.shape, a, self.gradient)

    def height_above(self, xyz: npt.ArrayLike) -> F32:
        """(N,) z minus the terrain height under each point, m (NaN where the terrain is unknown)."""
        p = np.asarray(xyz, dtype=np.float32)
        out: F32 = (p[:, 2] - self.at(p)).astype(np.float32)
        return out

    def slope_at(self, xy: npt.ArrayLike) -> F32:
        """(N,) terrain slope under each (x, y), DEGREES (central differences of the cell heights,
        one-sided at unknown neighbours); NaN off the lattice or where unknown."""
        t = self.height.astype(np.float64)
        s = self.cell_size

        def diff(axis: int) -> npt.NDArray[np.float64]:
            fwd = (np.roll(t, -1, axis) - t) / s
            bwd = (t - np.roll(t, 1, axis)) / s
            if axis == 0:
                fwd[-1, :] = np.nan
                bwd[0, :] = np.nan
            else:
                fwd[:, -1] = np.nan
                bwd[:, 0] = np.nan
            out = np.where(np.isnan(fwd), bwd, np.where(np.isnan(bwd), fwd, 0.5 * (fwd + bwd)))
            return out

        with np.errstate(invalid="ignore"):
            g = np.degrees(np.arctan(np.hypot(diff(1), diff(0)))).astype(np.float32)
        flat, ok = self.cells_of(xy)
        out = np.full(len(flat), np.nan, dtype=np.float32)
        out[ok] = g.ravel()[flat[ok]]
        return out

    def cells_of(self, xy: npt.ArrayLike) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.bool_]]:
        """(flat lattice cell, inside) of each (x, y)."""
        a = np.asarray(xy, dtype=np.float64)
        a = a.reshape(-1, a.shape[-1])
        ox, oy, s = self.lattice
        with np.errstate(invalid="ignore"):
            i = np.floor((a[:, 0] - ox) / s)
            j = np.floor((a[:, 1] - oy) / s)
        rows, cols = self.shape
        ok = (i >= 0) & (j >= 0) & (i < cols) & (j < rows)
        flat = np.where(ok, j * cols + i, -1).astype(np.int64)
        return flat, ok


def terrain_lattice(
    bounds: tuple[float, float, float, float] | None, cell_size: float
) -> tuple[Lattice, tuple[int, int]]:
    """((ox, oy, cell_size), (rows, cols)) of the lattice covering ``bounds`` (xmin, ymin, xmax,
    ymax, m: the kept points' — ``kernels.points.finite_bounds``, which merge by min / max over
    chunks — or a fixed extent); one cell at the origin when None (no points)."""
    if bounds is None:
        return (0.0, 0.0, cell_size), (1, 1)
    xmin, ymin, xmax, ymax = bounds
    ox = math.floor(xmin / cell_size) * cell_size
    oy = math.floor(ymin / cell_size) * cell_size
    cols = max(1, math.floor((xmax - ox) / cell_size) + 1)
    rows = max(1, math.floor((ymax - oy) / cell_size) + 1)
    return (ox, oy, cell_size), (rows, cols)


def _lattice(
    xyz: F32, keep: npt.NDArray[np.bool_], cell_size: float, extent: tuple[float, float, float, float] | None
) -> tuple[Lattice, tuple[int, int]]:
    if extent is not None:
        return terrain_lattice(extent, cell_size)
    lo, hi, count = finite_bounds(xyz, keep)
    if count == 0:
        return terrain_lattice(None, cell_size)
    return terrain_lattice((float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])), cell_size)


def terrain_halo(params: TerrainParams) -> int:
    """Lattice cells of halo the LOCAL stage needs around a window: a cell's statistics need only
    its own points, its candidate (patch plane + own-point check) the statistics of its 8
    neighbours. The stage run on a window's points plus this ring gives the window's interior
    cells exactly as on the whole cloud."""
    if params.range_noise > 0:  # the pooled step test's windows, shifted up to pool_shift
        return max(TERRAIN_HALO, params.pool_radius + params.pool_shift)
    return TERRAIN_HALO  # the patch is 3 x 3 whatever the parameters


@dataclass
class TerrainCells:
    """LOCAL stage output: per-cell statistics of a window of the lattice, flat row-major
    (``shape`` = (rows, cols) of the window, at ``offset`` = (i0, j0) of the lattice).

    Attributes:
        count: points binned per cell (outliers included).
        low: robust low per cell, m (NaN where no point).
        top: highest point per cell, m (NaN where no point).
        nband: points in the ground band above the low.
        candidate: the cell's bare-ground candidate height at its centre, m (patch plane,
            checked against the cell's own points); NaN where the cell is no candidate.
        gx, gy: the candidate plane's gradient, m/m (NaN likewise).
        level: the cell's ground level where the pooled step test (``range_noise`` > 0) found its window
            one surface, m (NaN elsewhere): the slope envelope takes it for the cell's noisy robust low.
    """

    offset: tuple[int, int]
    shape: tuple[int, int]
    count: I32
    low: F32
    top: F32
    nband: I32
    candidate: F32
    gx: F32
    gy: F32
    level: F32

    #: how the LOCAL stage binned the points it read, for the CLASSIFY stage on the same points
    #: (``estimate_terrain``); not a statistic (crop / paste drop it): ``bin_points``' (start,
    #: order) when it sorted them, else ``stream_statistics``' runs (run, run_cell) in ``runs``
    binning: tuple[I32, I32] | None = field(default=None, repr=False)
    runs: tuple[I32, I32] | None = field(default=None, repr=False)
    #: the occupied cells (``count > 0``, ascending) as the LOCAL stage found them, for the GLOBAL stage;
    #: not a statistic either (crop drops it, paste clears it)
    occupied: I32 | None = field(default=None, repr=False)

    FIELDS: ClassVar[tuple[str, ...]] = ("count", "low", "top", "nband", "candidate", "gx", "gy", "level")

    @classmethod
    def empty(cls, shape: tuple[int, int], offset: tuple[int, int] = (0, 0)) -> TerrainCells:
        """A window without points (what ``terrain_cells`` gives it)."""
        n = shape[0] * shape[1]
        nan = np.full(n, np.nan, dtype=np.float32)
        zero = np.zeros(n, dtype=np.int32)
        return cls(
            offset, shape, zero, nan, nan.copy(), zero.copy(), nan.copy(), nan.copy(), nan.copy(), nan.copy()
        )

    def crop(self, i0: int, j0: int, cols: int, rows: int) -> TerrainCells:
        """The cells of the sub-window at lattice (i0, j0) of ``cols`` x ``rows`` cells (inside this one)."""
        a, b = i0 - self.offset[0], j0 - self.offset[1]
        h, w = self.shape
        if a < 0 or b < 0 or a + cols > w or b + rows > h:
            raise ValueError(f"window {(i0, j0, cols, rows)} is not inside {(*self.offset, w, h)}")
        sub: dict[str, Any] = {
            f: np.ascontiguousarray(getattr(self, f).reshape(h, w)[b : b + rows, a : a + cols]).ravel()
            for f in self.FIELDS
        }
        return TerrainCells((i0, j0), (rows, cols), **sub)

    def paste(self, part: TerrainCells) -> None:
        """In place: ``part``'s cells replace this window's at their lattice position (merge of
        tiles: every cell comes from the one tile whose interior holds it)."""
        a, b = part.offset[0] - self.offset[0], part.offset[1] - self.offset[1]
        rows, cols = part.shape
        h, w = self.shape
        if a < 0 or b < 0 or a + cols > w or b + rows > h:
            raise ValueError(f"window {(*part.offset, cols, rows)} is not inside {(*self.offset, w, h)}")
        for f in self.FIELDS:
            getattr(self, f).reshape(h, w)[b : b + rows, a : a + cols] = getattr(part, f).reshape(rows, cols)
        self.occupied = None


def _sensor(sensor: npt.ArrayLike | None) -> tuple[float, float, float] | None:
    if sensor is None:
        return None
    sx, sy, sz = (float(v) for v in np.asarray(sensor, dtype=np.float64)[:3])
    return (sx, sy, sz)


def terrain_cells(
    xyz: npt.ArrayLike,
    params: TerrainParams,
    lattice: Lattice,
    shape: tuple[int, int],
    *,
    keep: npt.NDArray[np.bool_] | None = None,
    sensor: npt.ArrayLike | None = None,
    window: tuple[int, int, int, int] | None = None,
) -> TerrainCells:
    """LOCAL stage: the per-cell statistics of the lattice cells of ``window`` (i0, j0, cols,
    rows; default the whole lattice ``shape``) from the points that fall in it.

    Everything that reads points happens here: binning, the robust low, the band moments, the
    patch planes and the check of each candidate against its own points. A cell needs only the
    points of its own cell for its statistics and those of its 8 neighbours for its candidate
    (``terrain_halo``): run on a window grown by the halo, the window's interior cells are
    exactly the whole cloud's (``crop`` them). The points of a cell must come in the same order
    as in the whole cloud (the band moments are float64 sums in input order).
    """
    p = params
    pts = np.ascontiguousarray(np.asarray(xyz, dtype=np.float32))
    use = np.ones(len(pts), dtype=np.bool_) if keep is None else np.ascontiguousarray(keep, dtype=np.bool_)
    if window is None:
        window = (0, 0, shape[1], shape[0])
    i0, j0, cols, rows = window
    if i0 < 0 or j0 < 0 or i0 + cols > shape[1] or j0 + rows > shape[0] or cols < 1 or rows < 1:
        raise ValueError(f"window {window} is not inside the lattice of {shape[1]} x {shape[0]} cells")
    off = (i0, j0)
    wshape = (rows, cols)
    s = p.cell_size
    stats = (p.gap, p.band_height(), p.min_consistent, p.clearance)
    sorted_xyz: F32 | None = None
    binning: tuple[I32, I32] | None = None
    runs: tuple[I32, I32] | None = None
    if rows * cols * STREAM_POINTS_PER_CELL <= len(pts):  # accumulators in cache: no sorted copy
        run, run_cell, count, zlow, zmax, occ, slot, nband, nabove, mom = stream_statistics(
            pts, use, lattice, wshape, *stats, off
        )
        runs = (run, run_cell)
    else:
        start, order, sorted_xyz = bin_points(pts, use, lattice, wshape, off)[1:]  # not the points' cells
        zlow, zmax, occ, slot, nband, nabove, mom = cell_statistics(
            sorted_xyz, start, lattice, wshape, *stats, off
        )
        count = np.diff(start).astype(np.int32, copy=False)
        binning = (start, order)
    sens = _sensor(sensor)
    zc, gx, gy = patch_planes(
        zlow, occ, slot, nband, nabove, mom, wshape, s, p.ridge, p.max_rms,
        math.tan(math.radians(p.max_slope)), p.max_impurity, p.own_count,
        max(p.max_step / 2, 2 * p.max_rms), lattice[:2], sens, p.range_noise, off,
    )  # fmt: skip
    del slot, nabove, mom  # the peak of fresh memory stays low (a page fault per fresh 4 kB page)
    face = max(p.max_step / 2, 1.5 * p.max_rms)  # off-plane distance that makes a face, m
    if p.max_step > 0:
        if runs is not None:  # plane_outliers reads only the points of the candidates it changes
            off_plane = off_plane_cells(
                pts, *runs, zc, gx, gy, zlow, zmax, lattice, wshape, p.band_height(), face, sens,
                p.range_noise, off,
            )  # fmt: skip
            start, sorted_xyz = bin_runs(pts, *runs, count, off_plane)
            del off_plane
        assert sorted_xyz is not None
        plane_outliers(
            sorted_xyz, start, zc, gx, gy, zlow, lattice, wshape, p.band_height(), face, p.ridge,
            p.max_rms, sens, p.range_noise, off, occ, zmax,
        )  # fmt: skip
    if p.range_noise > 0 and sens is not None:  # depth noise: the pooled step test's planes where it passes
        level = pooled_ground(
            zlow, zc, gx, gy, lattice, wshape, p.clearance, p.pool_radius, p.pool_ratio, POOL_MIN_POINTS,
            (2 * p.pool_radius + 1) ** 2 // 3 + 1, math.tan(math.radians(p.max_slope)), sens, p.range_noise,
            p.max_rms, off, p.pool_shift, p.pool_shift_ratio, p.pool_own_sigmas, sorted_xyz=sorted_xyz,
            start=start, xyz=pts, runs=runs, count=count,
        )  # fmt: skip
    else:
        level = np.full(rows * cols, np.nan, dtype=np.float32)
    del sorted_xyz
    n_cells = rows * cols
    nband_cell = np.zeros(n_cells, dtype=np.int32)
    nband_cell[occ] = nband
    return TerrainCells(
        off,
        wshape,
        count,
        zlow,
        zmax,
        nband_cell,
        zc,
        gx,
        gy,
        level,
        binning=binning,
        runs=runs,
        occupied=occ,
    )


def terrain_from_cells(
    cells: TerrainCells,
    params: TerrainParams,
    lattice: Lattice,
    *,
    sensor: npt.ArrayLike | None = None,
    sensor_ground: float | None = None,
    ego_radius: float = 0.0,
) -> Terrain:
    """GLOBAL stage: the terrain from the statistics of every lattice cell (``cells`` covers the
    whole lattice: ``terrain_cells`` on all points, or tiles merged with ``paste``). Lattice
    only, no point: slope envelope, lowest surface, growth from the sensor (with the line-of-sight
    test, which flags cells), fill. The result's ``outliers`` is empty: ``Terrain.outliers_of`` (CLASSIFY)
    flags the points."""
    p = params
    if cells.offset != (0, 0):
        raise ValueError("the global stage needs the statistics of the whole lattice")
    shape = cells.shape
    s = p.cell_size
    zlow = cells.low
    zc = cells.candidate.copy()
    gx, gy = cells.gx, cells.gy
    occ = cells.occupied if cells.occupied is not None else np.flatnonzero(cells.count > 0).astype(np.int32)
    grad = math.tan(math.radians(p.max_slope))
    sens = _sensor(sensor)
    # other cells' lows say it stands on something: zc[~(zlow - env <= tolerance)] = NaN with env the
    # slope envelope of the lows without their dips (one kernel)
    # the pooled step test's ground level stands for a noisy robust low (depth cameras)
    env_low = zlow if p.range_noise <= 0 else np.where(np.isfinite(cells.level), cells.level, zlow)
    envelope_reject(zc, env_low, occ, shape, p.outlier_depth, grad * s, p.tolerance, p.clearance)
    del env_low
    rim: F32 | None = None
    if sens is not None and p.scan_resolution > 0:  # the envelope's drops that are a pit's rim, not a lid
        rim = pit_rims(
            cells.candidate, zc, zlow, lattice, shape, sens, p.scan_resolution, grad * s, p.tolerance,
            p.outlier_depth, math.ceil(p.max_hole / s), occ,
        )  # fmt: skip
    opened: F32 | None = None
    if p.object_window > 0:  # roofs and canopies wider than the envelope's slope lets it see
        lows = remove_dips(zlow, occ, shape, p.outlier_depth)
        with np.errstate(invalid="ignore"):
            grade1 = (np.abs(gx) + np.abs(gy)).astype(np.float32)
        objects, opened = lowest_surface(
            lows, shape, p.object_slope * s, math.ceil(p.object_window / s), grade1, s
        )
        zc[objects] = np.nan
        if rim is not None:
            rim[objects] = np.nan
        del objects, grade1, lows
    n_cells = shape[0] * shape[1]
    near = near_cells(occ, shape, p.reach)
    if sens is not None:
        seed = math.nan if sensor_ground is None else float(sensor_ground)
        t, conf, evidence, outlier_cell = grow_from_sensor(
            zc, gx, gy, zlow, cells.nband, near, lattice, shape,
            sens, seed, max(0, math.ceil(ego_radius / s)), grad * s,
            math.tan(math.radians(p.gap_slope)), p.max_step, p.tolerance, p.full_count, p.fill_decay,
            p.outlier_depth, ego_radius, math.ceil(p.bridge / s), rim,
        )  # fmt: skip
        continue_planes(
            t, conf, evidence, outlier_cell, cells.candidate, gx, gy, cells.nband, shape, s, p.tolerance,
            grad * s, p.full_count, p.own_count, occ,
        )  # fmt: skip
        if p.range_noise > 0 and np.isfinite(cells.level).any():
            # the pooled planes (some 50 points each: their gradients hold) continue from cell to cell
            # up a ramp beside its side face, however sparse each cell
            pooled = np.where(np.isfinite(cells.level), cells.candidate, np.nan).astype(np.float32)
            for _ in range(max(shape)):
                if not continue_planes(
                    t, conf, evidence, outlier_cell, pooled, gx, gy, cells.nband, shape, s, p.tolerance,
                    grad * s, p.full_count, 0,
                ):  # fmt: skip
                    break
    else:
        t = zc.copy()
        evidence = np.isfinite(t)
        nband_cell = cells.nband.astype(np.float32)
        conf = np.where(evidence, np.minimum(1.0, nband_cell / p.full_count), 0.0).astype(np.float32)
        outlier_cell = np.zeros(n_cells, dtype=np.bool_)
    del zc, rim  # fewer live lattices at the peak (the result's own): fewer fresh pages
    fill_outward(t, conf, zlow, near, shape, p.fill_decay, p.tolerance, n_cells)
    del near
    if opened is not None:  # no ground without evidence below the lowest surface
        with np.errstate(invalid="ignore"):
            below = ~evidence & (t < opened)
        t[below] = opened[below]
    support = supported_cells(
        t, evidence, conf, gx, gy, cells.nband, shape, s, p.support_confidence, p.tolerance,
        p.support_neighbours, p.own_count, occ,
    )  # fmt: skip
    rows, cols = shape
    return Terrain(
        lattice,
        t.reshape(rows, cols),
        conf.reshape(rows, cols),
        evidence.reshape(rows, cols),
        cells.count.reshape(rows, cols),
        zlow.reshape(rows, cols),
        cells.top.reshape(rows, cols),
        evidence_gradient(gx, gy, evidence).reshape(2, rows, cols),
        np.zeros(0, dtype=np.bool_),
        outlier_cell.reshape(rows, cols),
        float(p.outlier_depth),
        support.reshape(rows, cols),
    )


def estimate_terrain(
    xyz: npt.ArrayLike,
    params: TerrainParams | None = None,
    *,
    keep: npt.NDArray[np.bool_] | None = None,
    sensor: npt.ArrayLike | None = None,
    sensor_ground: float | None = None,
    ego_radius: float = 0.0,
    extent: tuple[float, float, float, float] | None = None,
) -> Terrain:
    """Estimate the terrain under a z-up cloud; see the module docstring.

    The three stages in one pass: ``terrain_cells`` (LOCAL, every point-reading step) on the
    whole lattice → ``terrain_from_cells`` (GLOBAL, lattice only) → ``Terrain.outliers_of``
    (CLASSIFY, per point). A stream runs the same stages tile by tile (``pipelines.terrain``).

    Args:
        xyz: (N, 3) points in a gravity-aligned frame (z up), m.
        params: the model's parameters (defaults: ``TerrainParams()``).
        keep: (N,) points to use (e.g. the range limits); default all finite points.
        sensor: (3,) sensor position, m, when known: ring-ordered growth from it and the
            line-of-sight test for impossible returns.
        sensor_ground: ground height under the sensor, m, when known (a floor-aligned
            frame: 0): seeds the cells within ``ego_radius`` of it, where the vehicle's own
            body hides the ground.
        ego_radius: radius around the sensor without usable returns, m.
        extent: (xmin, ymin, xmax, ymax) the lattice must cover, m; default the kept points'.
    """
    p = params if params is not None else TerrainParams()
    pts = np.ascontiguousarray(np.asarray(xyz, dtype=np.float32))
    use = np.ones(len(pts), dtype=np.bool_) if keep is None else np.ascontiguousarray(keep, dtype=np.bool_)
    lattice, shape = _lattice(pts, use, p.cell_size, extent)
    cells = terrain_cells(pts, p, lattice, shape, keep=use, sensor=sensor)
    ter = terrain_from_cells(
        cells, p, lattice, sensor=sensor, sensor_ground=sensor_ground, ego_radius=ego_radius
    )
    # CLASSIFY (``Terrain.outliers_of``) from the LOCAL stage's binning: only the flagged cells' points
    t, flagged, depth = ter.height, ter.outlier_cells, ter.outlier_depth
    if cells.runs is not None:
        return replace(ter, outliers=run_outliers(pts, *cells.runs, t, flagged, depth))
    assert cells.binning is not None
    return replace(ter, outliers=binned_outliers(pts, *cells.binning, t, flagged, depth))
