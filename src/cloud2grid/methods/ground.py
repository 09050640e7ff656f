"""The ground every method measures heights from: one plane, or the terrain model.

``ground_model: plane`` (the default) is the flat ground at ``ground_z`` of a z-up cloud — what a
floor alignment produces. ``ground_model: terrain`` estimates a per-cell ground elevation from the
cloud itself (``cloud2grid.frames.terrain``) and every height becomes a height above the
local ground; the rules that follow from it are shared by the methods:

* **height above terrain** — a point is ground within ``min_obstacle_height`` (height, fogg)
  of the terrain, an obstacle above, an *overhang* above the clearance band
  (``max_obstacle_height``), *negative* more than ``max_drop`` below it.
* **ground must be seen** (``require_ground_evidence``) — a point over a terrain cell whose
  own points were not accepted as bare ground (a curb face, a bush, the edge of a box) is an
  obstacle: a cell is free only where the ground itself was observed.
* **step test** (``max_step``) — a point standing at least ``max_step`` above the terrain is
  an obstacle whatever its surface slope: box lids, desks, roofs, curbs (the slope method's
  votes see only slopes).
* **faces** — a spinning LiDAR's curb faces from its beams (``scan_faces``) and a depth camera's
  from its image columns (``image_faces``: two drivable surfaces whose heights, which grazing
  rays measure well, stand a step apart) are step cells too.
* **negative obstacles** (``negative_obstacles``) — a cell whose terrain lies more than
  ``max_drop`` below a neighbour's (beyond what the slope limit allows) is a drop, and so is
  a *missing-ground* cell: no return although the line of sight to the ground continued from
  the sensor's side was clear (over the edge and everything between it and the sensor), scan
  lines lie closer than the hole is long and the hidden ground lies within ``max_range`` and
  the scan's field of view (``frames.view``) — craters, stairs down, loading docks, the far
  side of a cliff; not the ground beyond the range kept, outside a camera's frustum or in the
  shadow of a seat. Depth cameras (``terrain.hole_needs_floor``) need returns from the hole's
  far wall or floor: a dark or grazing floor patch returns nothing without being a hole.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
import numpy.typing as npt
from pydantic import Field

from cloud2grid.core.cloud import PointCloud
from cloud2grid.core.grid import GridSpec
from cloud2grid.core.labels import PointLabel
from cloud2grid.frames.prepare import GROUND_FRAME
from cloud2grid.frames.terrain import Terrain, TerrainParams, estimate_terrain
from cloud2grid.frames.view import FieldOfView
from cloud2grid.kernels.binning import cell_indices, scatter_max
from cloud2grid.kernels.faces import scan_faces
from cloud2grid.kernels.image_faces import image_faces
from cloud2grid.kernels.terrain import (
    accumulate_ground_cells,
    classify_points,
    lattice_to_grid,
    reduce_on_terrain,
    step_cells,
    terrain_drops,
)
from cloud2grid.methods.base import MethodParams

__all__ = [
    "GroundCells",
    "GroundModel",
    "GroundedParams",
    "TerrainSettings",
    "face_cells",
    "fit_ground",
    "ground_layers",
    "ground_layers_from",
    "ground_model_of",
    "image_face_cells",
    "negative_cells",
    "plane_fits",
    "reduce_labelled",
    "steps_from_cells",
    "steps_on_grid",
    "terrain_labels",
    "terrain_settings",
    "wants_view",
]

F32 = npt.NDArray[np.float32]


class GroundedParams(MethodParams):
    """The ground model shared by every method (see the module docstring)."""

    ground_model: Literal["plane", "terrain", "auto"] = Field(
        "plane",
        description="ground model: plane = the flat ground at ground_z; terrain = a per-cell ground "
        "elevation estimated from the cloud (hills, ramps, embankments, craters); auto = the plane when "
        "the cloud is floor-aligned and the terrain found lies on it, else the terrain",
    )
    terrain: TerrainParams = Field(
        default_factory=TerrainParams,
        description="terrain model parameters (ground_model: terrain): cell_size m, max_slope deg, ... "
        "(see cloud2grid.frames.terrain.TerrainParams)",
    )
    max_step: float = Field(
        0.15,
        gt=0,
        description="points at least this high above the terrain are obstacles whatever their slope "
        "(steps, curbs, box lids, desks); the terrain climbs at most this across obstacles, m",
    )
    max_drop: float = Field(
        0.3,
        gt=0,
        description="terrain dropping more than this between neighbouring cells (beyond the slope "
        "limit), and points this far below the terrain, are negative obstacles, m",
    )
    negative_obstacles: bool = Field(
        True,
        description="mark drops, holes and missing ground behind drop edges occupied (ground_model: terrain)",
    )
    require_ground_evidence: bool = Field(
        True,
        description="ground_model: terrain — points over cells where no bare ground was seen are obstacles "
        "(a cell is free only where the ground itself was observed)",
    )
    scan_faces: bool = Field(
        False,
        description="ground_model: terrain, spinning LiDAR scans with a sensor position — the scan-line face "
        "test: returns on a steep face at least 0.8 x max_step tall under a level top seen at its edge (curbs, "
        "steps), found from the beams' structure among the returns within 3 x max_step of the terrain (two "
        "beams at the same horizontal range, and a beam grazing the face along it; kernels.faces), make their "
        "cells step cells; a height stream collects those returns for it (up to 8 M, else goes without)",
    )
    image_faces: bool = Field(
        False,
        description="ground_model: terrain, organized depth frames (H x W) with terrain.range_noise and a sensor "
        "position — the image-column face test: along strips of image columns, two drivable runs of rows "
        "(grade at most the terrain's max_slope) whose lines stand at least 0.8 x max_step and "
        "image_face_sigmas standard deviations of their depth noise apart at both ends of the face (and one "
        "row farther out), the farther higher, with the rays between them steeper than the terrain may "
        "climb, make the face's top edge a step cell (kernels.image_faces): a grazing ray measures a "
        "surface's height well and its position badly, so far from the camera a curb is told by the heights "
        "of the ground either side of it, which a window's plane fit smooths into a ramp; one pass only",
    )
    image_face_sigmas: float = Field(
        4.0,
        gt=0,
        description="image_faces: the two lines must stand this many standard deviations of their depth noise "
        "apart (at the face)",
    )


@dataclass(frozen=True)
class GroundModel:
    """The ground a method works against.

    Attributes:
        kind: ``plane`` or ``terrain``.
        ground_z: the plane's height (``plane``), m.
        terrain: the terrain estimate (``terrain``).
        sensor: sensor position when known, m.
        view: the directions the sensor looked in (``frames.view``), when the missing-ground test
            needs them (``wants_view``).
    """

    kind: str
    ground_z: float
    terrain: Terrain | None
    sensor: npt.NDArray[np.float64] | None
    range_noise: float = 0.0
    view: FieldOfView | None = None
    #: the scan-line face test is on (``GroundedParams.scan_faces``, ``face_cells``)
    scan_faces: bool = False
    #: the image-column face test is on (``GroundedParams.image_faces``, ``image_face_cells``)
    image_faces: bool = False

    def height_above(self, xyz: F32) -> F32:
        """(N,) height of each point above the ground, m (NaN where the terrain is unknown)."""
        if self.terrain is None:
            out: F32 = (xyz[:, 2] - np.float32(self.ground_z)).astype(np.float32)
            return out
        return self.terrain.height_above(xyz)

    def ground_at(self, spec: GridSpec) -> F32:
        """(height, width) ground height at the map's cell centres, m (NaN where unknown)."""
        if self.terrain is None:
            return np.full(spec.shape, self.ground_z, dtype=np.float32)
        return _on_grid(self.terrain, self.terrain.height, spec, mode=1)


def _on_grid(terrain: Terrain, values: npt.NDArray[np.generic], spec: GridSpec, mode: int) -> F32:
    """A terrain lattice layer at the map's cell centres, (height, width) float32 (mode: see
    ``kernels.terrain.lattice_to_grid``)."""
    v = np.ascontiguousarray(values, dtype=np.float32)
    return lattice_to_grid(v, terrain.lattice, terrain.shape, *spec.raster(), mode).reshape(spec.shape)


@dataclass(frozen=True)
class TerrainSettings:
    """How a method's parameters and a cloud's frame set up the terrain estimate (one pass and
    stream alike): the terrain parameters, the sensor position, the ground under the sensor
    (0 in a floor-aligned frame), the ego radius and whether the frame is floor-aligned."""

    params: TerrainParams
    sensor: npt.NDArray[np.float64] | None
    sensor_ground: float | None
    ego_radius: float
    aligned: bool


def terrain_settings(
    params: GroundedParams, frame_id: str, sensor: npt.NDArray[np.float64] | None
) -> TerrainSettings:
    """The terrain estimate's settings for a cloud in ``frame_id`` seen from ``sensor``."""
    tp = params.terrain
    if tp.max_step != params.max_step:
        tp = tp.model_copy(update={"max_step": params.max_step})
    aligned = frame_id == GROUND_FRAME  # REP-105: z = 0 on the ground under the robot
    return TerrainSettings(tp, sensor, 0.0 if aligned else None, params.min_range, aligned)


def ground_model_of(
    terrain: Terrain, params: GroundedParams, settings: TerrainSettings, view: FieldOfView | None = None
) -> GroundModel:
    """The ground model once the terrain is estimated: ``auto`` takes the floor plane when the frame
    is floor-aligned and the plane fits the terrain. ``view``: the scan's field of view, for the
    missing-ground test."""
    sensor = settings.sensor
    if params.ground_model == "auto" and settings.aligned and plane_fits(terrain, 0.0, params):
        return GroundModel("plane", 0.0, None, sensor)
    ground_z = float(getattr(params, "ground_z", 0.0))
    faces = params.scan_faces and sensor is not None
    image = params.image_faces and sensor is not None and settings.params.range_noise > 0
    return GroundModel("terrain", ground_z, terrain, sensor, settings.params.range_noise, view, faces, image)


def wants_view(params: GroundedParams, pose: npt.NDArray[np.float64] | None) -> bool:
    """True when the missing-ground test runs (terrain, negative obstacles on, scan lines known, a
    sensor pose) and so needs the scan's field of view."""
    return (
        pose is not None
        and params.ground_model != "plane"
        and params.negative_obstacles
        and params.terrain.scan_resolution > 0
    )


def fit_ground(cloud: PointCloud, params: GroundedParams, keep: npt.NDArray[np.bool_]) -> GroundModel:
    """The ground model of ``params`` for ``cloud``; ``keep`` selects the points it may use (the
    field of view is taken from every finite point: out-of-range returns show rays too)."""
    sensor = cloud.sensor_origin
    if params.ground_model == "plane":
        return GroundModel("plane", float(getattr(params, "ground_z", 0.0)), None, sensor)
    st = terrain_settings(params, cloud.frame_id, sensor)
    terrain = estimate_terrain(
        cloud.xyz, st.params, keep=keep, sensor=sensor, sensor_ground=st.sensor_ground,
        ego_radius=st.ego_radius,
    )  # fmt: skip
    pose = cloud.sensor_pose
    view = (
        FieldOfView.of(cloud.xyz, pose, lazy=True) if pose is not None and wants_view(params, pose) else None
    )
    return ground_model_of(terrain, params, st, view)


def plane_fits(terrain: Terrain, z: float, params: GroundedParams) -> bool:
    """A single plane fits: 95 % of the ground evidence lies within max(2 × tolerance, max_step / 2)
    of the plane at height ``z`` (and there is evidence at all)."""
    ev = terrain.evidence & np.isfinite(terrain.height)
    if not ev.any():
        return True
    dev = np.abs(terrain.height[ev] - np.float32(z))
    limit = max(2.0 * params.terrain.tolerance, params.max_step / 2.0)
    # np.percentile(dev, 95) (linear between the order statistics around 0.95 (n - 1)) <= limit,
    # decided by counting (np.percentile's own sort costs ~0.1 ms a frame) unless the limit lies
    # between those order statistics; counted against the limit in float64 and float32 alike
    idx = 0.95 * (len(dev) - 1)
    lo, hi = math.floor(idx - 1e-6), min(math.ceil(idx + 1e-6), len(dev) - 1)
    d64 = dev.astype(np.float64)
    lims = (limit, float(np.float32(limit)))
    if np.count_nonzero(d64 <= min(lims)) >= hi + 1:
        return True
    if np.count_nonzero(d64 <= max(lims)) <= lo:
        return False
    return bool(np.percentile(dev, 95) <= limit)


def terrain_labels(
    cloud: PointCloud,
    model: GroundModel,
    keep: npt.NDArray[np.bool_],
    obstacle: float,
    top: float,
    params: GroundedParams,
    outliers: npt.NDArray[np.bool_] | None = None,
) -> tuple[npt.NDArray[np.uint8], F32]:
    """Per-point labels and heights above the terrain (``ground_model: terrain``): ground, obstacle
    (above ``obstacle`` m, or over unseen ground), overhang (above ``top`` m), negative (more
    than ``max_drop`` below; ignored when negative obstacles are off), ignored (outliers,
    out of range, over unknown terrain). ``outliers``: the cloud's impossible returns (default
    the terrain's own, for the cloud it was estimated from)."""
    ter = model.terrain
    assert ter is not None
    drop = params.max_drop
    out = ter.outliers if outliers is None else outliers
    labels, h = classify_points(
        cloud.xyz, keep & ~out, ter.height, ter.support, ter.lattice, ter.shape,
        obstacle, drop, top, params.require_ground_evidence, ter.gradient,
        None if model.sensor is None else (float(model.sensor[0]), float(model.sensor[1]), float(model.sensor[2])),
        params.terrain.range_noise,
    )  # fmt: skip
    if not params.negative_obstacles:
        labels[labels == 6] = 3  # PointLabel.NEGATIVE → IGNORED
    return labels, h


def negative_cells(
    model: GroundModel,
    spec: GridSpec,
    params: GroundedParams,
    with_points: npt.NDArray[np.bool_] | None = None,
) -> F32:
    """(height, width) depth of the terrain drop into each map cell, m (0 where none): drops
    between neighbouring terrain cells and missing ground behind drop edges (see the module
    docstring); a map cell holding no point (``with_points``: (cells,) bool) next to a drop is part
    of it. Zeros for the plane model or with negative obstacles off."""
    ter = model.terrain
    if ter is None or not params.negative_obstacles:
        return np.zeros(spec.shape, dtype=np.float32)
    tp = params.terrain
    sensor = model.sensor
    rise = math.tan(math.radians(tp.max_slope)) * ter.cell_size
    depth = terrain_drops(
        ter.height, ter.evidence, ter.points, ter.top, ter.low, ter.lattice, ter.shape,
        None if sensor is None else (float(sensor[0]), float(sensor[1]), float(sensor[2])),
        params.max_drop, rise + tp.tolerance, math.radians(tp.scan_resolution), params.min_range,
        tp.max_hole, math.inf if params.max_range is None else params.max_range,
        None if model.view is None else (model.view.rotation, *model.view.spans(), model.view.margin),
        tp.hole_needs_floor,
    )  # fmt: skip
    own = np.nan_to_num(_on_grid(ter, depth.reshape(ter.shape), spec, mode=0), nan=0.0)
    if with_points is None:
        return own
    near = np.nan_to_num(_on_grid(ter, depth.reshape(ter.shape), spec, mode=2), nan=0.0)
    empty = ~np.asarray(with_points, dtype=np.bool_).reshape(spec.shape)
    out: F32 = np.where(own > 0, own, np.where(empty, near, 0.0)).astype(np.float32)
    return out


_NO_LABELS = np.zeros(8, dtype=np.bool_)


@dataclass
class GroundCells:
    """Per map cell statistics of points labelled on the terrain, flat (``spec.n_cells``): what
    the terrain rules need from the points once each point has its label (see
    ``kernels.terrain.accumulate_ground_cells``). ``add`` accumulates a cloud or a chunk; chunks
    in input order give the whole cloud's statistics exactly.

    ``r2max`` is empty unless range noise needs it; ``n_obstacle`` / ``n_ground`` are empty
    unless the method counts with them (``counts``).
    """

    with_points: npt.NDArray[np.bool_]
    zmin: F32
    zmax: F32
    gmin: F32
    hmax: F32
    r2max: F32
    n_obstacle: npt.NDArray[np.int32]
    n_ground: npt.NDArray[np.int32]
    hmax_labels: npt.NDArray[np.bool_]
    obstacle_labels: npt.NDArray[np.bool_]

    #: bytes per map cell with counts and ranges
    BYTES_PER_CELL = 29

    @classmethod
    def start(
        cls,
        n_cells: int,
        model: GroundModel,
        hmax_labels: tuple[int, ...] = (),
        obstacle_labels: tuple[int, ...] | None = None,
    ) -> GroundCells:
        """Empty statistics; ``hmax`` over the points labelled ``hmax_labels``, counts of points
        labelled ``obstacle_labels`` (and ground points) when given."""

        def nan() -> F32:
            return np.full(n_cells, np.nan, dtype=np.float32)

        def flags(labels: tuple[int, ...]) -> npt.NDArray[np.bool_]:
            out = np.zeros(len(_NO_LABELS), dtype=np.bool_)
            out[list(labels)] = True
            return out

        ranges = model.range_noise > 0 and model.sensor is not None
        counts = obstacle_labels is not None
        zeros = np.zeros(n_cells if counts else 0, dtype=np.int32)
        return cls(
            np.zeros(n_cells, dtype=np.bool_), nan(), nan(), nan(), nan(),
            nan() if ranges else np.empty(0, np.float32), zeros, zeros.copy(), flags(hmax_labels),
            flags(obstacle_labels or ()),
        )  # fmt: skip

    def add(
        self,
        model: GroundModel,
        xyz: F32,
        idx: npt.NDArray[np.int64],
        labels: npt.NDArray[np.uint8],
        h: F32 | None = None,
    ) -> None:
        """Accumulate points: their map cells ``idx`` (−1 = none), labels and heights above the
        terrain ``h`` (needed when ``hmax`` is wanted)."""
        s = model.sensor
        accumulate_ground_cells(
            np.ascontiguousarray(idx, dtype=np.int64), xyz, labels,
            np.empty(len(idx), np.float32) if h is None else h,
            None if s is None else (float(s[0]), float(s[1]), float(s[2])),
            self.hmax_labels if h is not None else _NO_LABELS, self.obstacle_labels, self.with_points,
            self.zmin, self.zmax, self.gmin, self.hmax, self.r2max, self.n_obstacle, self.n_ground,
        )  # fmt: skip


def reduce_labelled(
    cells: GroundCells,
    model: GroundModel,
    xyz: F32,
    keep: npt.NDArray[np.bool_] | None,
    spec: GridSpec,
    obstacle: float,
    top: float,
    params: GroundedParams,
    per_label: npt.NDArray[np.int64],
    labels: npt.NDArray[np.uint8] | None = None,
    heights: F32 | None = None,
) -> tuple[int, int]:
    """``terrain_labels`` (with the terrain's impossible returns among ``keep`` dropped first, and
    IGNORED outside ``spec``) and ``GroundCells.add`` in one compiled pass over the points
    (``kernels.terrain.reduce_on_terrain``); adds the label counts to ``per_label`` and fills
    ``labels`` / ``heights`` when given; ``keep`` None keeps every point. Returns the number of
    impossible returns and of finite points not kept."""
    ter = model.terrain
    assert ter is not None
    s = model.sensor
    return reduce_on_terrain(
        xyz, keep, ter.height, ter.gradient, ter.support, ter.outlier_cells, ter.outlier_depth, ter.lattice,
        ter.shape, obstacle, params.max_drop, top, params.require_ground_evidence,
        None if s is None else (float(s[0]), float(s[1]), float(s[2])), params.terrain.range_noise,
        params.negative_obstacles, *spec.raster(), cells.hmax_labels, cells.obstacle_labels, cells.with_points,
        cells.zmin, cells.zmax, cells.gmin, cells.hmax, cells.r2max, cells.n_obstacle, cells.n_ground,
        per_label, labels, heights,
    )  # fmt: skip


def steps_on_grid(
    model: GroundModel, spec: GridSpec, xyz: F32, idx: npt.NDArray[np.int64], labels: npt.NDArray[np.uint8],
    max_step: float, heights: F32 | None = None,
) -> npt.NDArray[np.bool_]:  # fmt: skip
    """(height, width) map cells standing at least ``max_step`` above the ground-labelled cells
    beside them, beyond the terrain's slope (``kernels.terrain.step_cells``), and the scan-line
    faces (``face_cells``; ``heights``: the points' heights above the terrain, m, taken when not
    given); all False for the plane model."""
    if model.terrain is None:
        return np.zeros(spec.shape, dtype=np.bool_)
    cells = GroundCells.start(spec.n_cells, model)
    cells.add(model, xyz, idx, labels)
    steps = steps_from_cells(model, spec, cells, max_step)
    if model.scan_faces:
        counted = (labels == PointLabel.GROUND) | (labels == PointLabel.OBSTACLE)
        h = model.height_above(xyz) if heights is None else heights
        steps |= face_cells(model, spec, xyz, idx, counted, h, max_step)
    return steps


#: the scan-line face test looks at the returns within this many ``max_step`` of the terrain: the
#: ground's own steps (a taller face stands above ``min_obstacle_height`` anyway)
FACE_BAND = 3.0


def face_cells(
    model: GroundModel, spec: GridSpec, xyz: F32, idx: npt.NDArray[np.int64], use: npt.NDArray[np.bool_],
    heights: F32, max_step: float,
) -> npt.NDArray[np.bool_]:  # fmt: skip
    """(height, width) map cells holding a return on a steep face at least 0.8 × ``max_step`` m
    tall under a level top, found from the scan's beams (``kernels.faces.scan_faces``) among the
    points ``use`` (the ground and obstacle returns) within FACE_BAND × ``max_step`` of the terrain
    (``heights``, m) — a curb grazed by one beam, whose points alone look like a gentle rise. All
    False unless ``model.scan_faces`` (a terrain and a sensor)."""
    out = np.zeros(spec.n_cells, dtype=np.bool_)
    if not model.scan_faces or model.terrain is None or model.sensor is None:
        return out.reshape(spec.shape)
    band = np.float32(FACE_BAND * max_step)
    with np.errstate(invalid="ignore"):
        near = use & (np.abs(heights) <= band)
    s = model.sensor
    face = scan_faces(xyz, near, (float(s[0]), float(s[1]), float(s[2])), 0.8 * max_step)
    sel = face & (idx >= 0)
    out[idx[sel]] = True
    return out.reshape(spec.shape)


def image_face_cells(
    model: GroundModel, spec: GridSpec, cloud: PointCloud, keep: npt.NDArray[np.bool_], params: GroundedParams
) -> npt.NDArray[np.bool_]:
    """(height, width) map cells holding the top edge of a step face found along the image columns of an
    organized depth frame (``kernels.image_faces``) among the pixels ``keep`` (in range, no impossible
    returns): at least 0.8 × ``max_step`` and ``image_face_sigmas`` noise deviations tall. All False
    unless ``model.image_faces`` (a terrain, a sensor, range noise) and the cloud is H × W."""
    out = np.zeros(spec.n_cells, dtype=np.bool_)
    shape = cloud.shape
    if not model.image_faces or model.terrain is None or model.sensor is None or shape is None:
        return out.reshape(spec.shape)
    if min(shape) < 2 or shape[0] * shape[1] != len(cloud):
        return out.reshape(spec.shape)
    s = model.sensor
    use = keep & ~model.terrain.outliers if len(model.terrain.outliers) == len(cloud) else keep
    edges = image_faces(
        cloud.xyz, use, (int(shape[0]), int(shape[1])), (float(s[0]), float(s[1]), float(s[2])),
        model.range_noise, 0.8 * params.max_step, params.terrain.max_slope, params.image_face_sigmas,
        params.terrain.max_rms,
    )  # fmt: skip
    pts = np.zeros((len(edges), 3), dtype=np.float32)
    pts[:, :2] = edges
    idx = cell_indices(pts, *spec.raster())
    out[idx[idx >= 0]] = True
    return out.reshape(spec.shape)


def steps_from_cells(
    model: GroundModel, spec: GridSpec, cells: GroundCells, max_step: float
) -> npt.NDArray[np.bool_]:
    """``steps_on_grid`` from the accumulated per-cell statistics (a whole cloud's or a stream's)."""
    ter = model.terrain
    if ter is None:
        return np.zeros(spec.shape, dtype=np.bool_)
    zmin, zmax, gmin = cells.zmin, cells.zmax, cells.gmin
    with np.errstate(invalid="ignore"):
        lowest_is_ground = np.isfinite(gmin) & (gmin <= zmin + np.float32(1e-6))
    # the grade of observed ground is its own plane's (a step inside the lattice cell does not
    # steepen it); elsewhere the slope between cell heights
    plane = np.hypot(ter.gradient[0], ter.gradient[1])
    grade_cells = np.where(np.isfinite(plane), plane, np.tan(np.radians(_slope_deg(ter))))
    grade = np.nan_to_num(_on_grid(ter, grade_cells, spec, mode=0).ravel(), nan=0.0).astype(np.float32)
    out = step_cells(zmin, zmax, lowest_is_ground, grade, spec.width, spec.height, spec.resolution, max_step)
    noise = model.range_noise
    if noise > 0 and model.sensor is not None:  # where 3 sigma of range noise reach a step, none can be told
        out &= ~(3.0 * noise * np.nan_to_num(cells.r2max, nan=0.0) >= max_step)
    return out.reshape(spec.shape)


def _slope_deg(ter: Terrain) -> F32:
    """(rows, cols) terrain slope per lattice cell, degrees (central differences of the heights)."""
    rows, cols = ter.shape
    ox, oy, s = ter.lattice
    j, i = np.mgrid[0:rows, 0:cols]
    centres = np.stack([ox + (i.ravel() + 0.5) * s, oy + (j.ravel() + 0.5) * s], axis=1)
    return ter.slope_at(centres).reshape(rows, cols)


def ground_layers(
    model: GroundModel,
    spec: GridSpec,
    idx: npt.NDArray[np.int64],
    h: F32,
    counted: npt.NDArray[np.bool_],
    max_step: float,
    drop: F32 | None = None,
) -> dict[str, F32]:
    """Map layers of the ground model: ``terrain_height`` (m), ``terrain_confidence`` (0..1),
    ``height_above_terrain`` (highest counted point per cell above the ground, m),
    ``step`` (1 where a counted point stands at least ``max_step`` above the ground) and
    ``drop`` (depth of a terrain drop into the cell, m)."""
    sel = counted & (idx >= 0) & np.isfinite(h)
    hmax = scatter_max(np.where(sel, idx, -1), h, spec.n_cells)
    return ground_layers_from(model, spec, hmax, max_step, drop)


def ground_layers_from(
    model: GroundModel, spec: GridSpec, hmax: F32, max_step: float, drop: F32 | None = None
) -> dict[str, F32]:
    """``ground_layers`` from ``hmax`` (the highest counted point per cell above the ground, m:
    ``GroundCells.hmax`` of a whole cloud or a stream)."""
    shape = spec.shape
    n = spec.n_cells
    step = np.zeros(n, dtype=np.float32)
    with np.errstate(invalid="ignore"):
        step[hmax >= max_step] = 1.0
    layers = {
        "terrain_height": model.ground_at(spec),
        "height_above_terrain": hmax.reshape(shape),
        "step": step.reshape(shape),
    }
    if model.terrain is not None:
        conf = _on_grid(model.terrain, model.terrain.confidence, spec, mode=0)
        layers["terrain_confidence"] = np.nan_to_num(conf, nan=0.0)
    else:
        layers["terrain_confidence"] = np.ones(shape, dtype=np.float32)
    layers["drop"] = drop if drop is not None else np.zeros(shape, dtype=np.float32)
    return layers
