"""``Fuser``: many posed frames in, one probabilistic occupancy grid out (numpy in/out, no I/O).

Per frame (``insert(cloud, pose)``):

1. The cloud (in the sensor frame) is moved into the map frame with ``pose`` (the sensor's
   4 × 4 pose in the map); the sensor origin is ``pose``'s translation. Returns closer than
   ``min_range`` are dropped; returns beyond ``max_range`` become clearing rays truncated
   at ``max_range`` (no hit).
2. The frame's **method** (height, slope, fogg, … any registered one) runs on the in-range
   returns on a window of the map's own lattice, so its cells line up with the map's:
   its occupied cells are this frame's hits, its free cells are misses.
3. **Every** return — also the ground, overhangs and ceilings the method discards — casts a
   ray from the sensor that clears the cells before its endpoint cell (the endpoint cell
   takes the method's verdict). Beams that returned nothing (``no_return``, e.g. a
   LaserScan's ``inf`` / ``range_max``) clear all the way to their end.
4. Log-odds update, each cell at most once per frame, hits vetoing the same frame's
   misses, clamped (OctoMap / RTAB-Map defaults: hit 0.7, miss 0.4, clamp 0.12 – 0.97).

``grid()`` thresholds the log-odds as Nav2's map_io does (occupied p ≥ 0.65, free
p ≤ 0.196, unknown in between or never observed) or, ``mode="scale"``, writes
``round(100 p)``. Moving objects: a cell hit while something passed and later seen
through by enough frames falls below the occupied threshold and ends free; with
``dynamic="strict"`` (the DUFOMap idea) a cell seen confidently empty in at least
``strict_min_frames`` frames, and in at least ``strict_ratio`` times as many frames as hit
it, is free whatever its log-odds.

A rolling map (``window``) keeps a fixed square around the latest sensor position, for
live nodes; otherwise the map grows as the robot moves.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import numpy.typing as npt
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from cloud2grid.core.cloud import PointCloud
from cloud2grid.core.errors import ConfigError, InputError
from cloud2grid.core.grid import GridSpec, OccupancyGrid
from cloud2grid.core.labels import PointLabel
from cloud2grid.fusion.logodds import LogOddsMap
from cloud2grid.kernels.fusion import classify, height_band_labels, observed_bounds
from cloud2grid.kernels.points import finite_rows
from cloud2grid.kernels.rigid import transform_points
from cloud2grid.methods import Method, MethodParams, get_method

__all__ = ["FrameStats", "Fuser", "FusionParams", "fusion_params", "logit"]


def fusion_params(values: Mapping[str, Any]) -> FusionParams:
    """Validate a mapping into ``FusionParams`` (one readable ConfigError on failure)."""
    try:
        return FusionParams.model_validate(dict(values))
    except ValidationError as exc:
        problems = "; ".join(
            f"{'.'.join(str(p) for p in err['loc']) or 'params'}: {err['msg']}" for err in exc.errors()
        )
        raise ConfigError(f"invalid fusion parameters: {problems}") from None


def logit(p: float) -> float:
    """log(p / (1 − p))."""
    return math.log(p / (1.0 - p))


class FusionParams(BaseModel):
    """Parameters of the log-odds fusion (probabilities in (0, 1), lengths in metres)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    resolution: float = Field(0.05, gt=0, description="cell edge length of the fused map, m/cell")
    p_hit: float = Field(0.7, gt=0.5, lt=1, description="occupancy probability of a hit (OctoMap 0.7)")
    p_miss: float = Field(0.4, gt=0, lt=0.5, description="occupancy probability of a miss (OctoMap 0.4)")
    clamp_min: float = Field(0.12, gt=0, lt=0.5, description="lower probability clamp (OctoMap 0.12)")
    clamp_max: float = Field(0.97, gt=0.5, lt=1, description="upper probability clamp (OctoMap 0.97)")
    occupied_thresh: float = Field(
        0.65, gt=0.5, lt=1, description="p at or above this is occupied (Nav2 map_io 0.65)"
    )
    free_thresh: float = Field(0.196, gt=0, lt=0.5, description="p at or below this is free (Nav2 0.196)")
    min_range: float = Field(0.0, ge=0, description="drop returns closer than this to the sensor, m")
    max_range: float | None = Field(
        None,
        gt=0,
        description="returns farther than this clear up to it and mark nothing, m; unset = no limit",
    )
    no_return_range: float | None = Field(
        None,
        gt=0,
        description="beams that returned nothing clear up to this, m (default: the sensor's range_max, "
        "capped by max_range)",
    )
    clear_discarded: bool = Field(
        True,
        description="rays to returns the method discards (ignored: ceilings, overhangs) clear too; false = "
        "the Nav2 obstacle layer / octomap_server behaviour",
    )
    protect_radius: float = Field(
        0.1,
        ge=0,
        description="a frame does not clear occupied cells within this distance of its own hits, m (thin "
        "walls then survive grazing rays and pose jitter); 0 = plain OctoMap updates",
    )
    angle_sigma: float = Field(
        0.6,
        ge=0,
        description="angular uncertainty of a ray (sensor + pose), deg: a miss d m from the sensor counts "
        "min(1, resolution / (d sigma sqrt(2 pi))) of a full miss (0 = full misses at any range)",
    )
    clear_range: float | None = Field(
        None,
        gt=0,
        description="rays clear only this far from the sensor, m (Nav2's raytrace_max_range); returns "
        "beyond still mark hits; unset = the whole ray",
    )
    clear_band: tuple[float, float] | None = Field(
        None,
        description="3D sensors: rays clear only where they pass between these heights (map z, m; e.g. "
        "the method's obstacle band [ground + 0.1, ground + 2.0]), and never a cell they pass above the "
        "highest return hit there (a parked car under a ray to a facade); unset = 2D: the whole ray",
    )
    ray_stop: int | None = Field(
        None,
        ge=0,
        description="rays are walked back from their endpoints and stop after this many cells in a row that "
        "earlier rays of the frame cleared (0 = every ray in full; unset = by ray density: 2 from 50k rays "
        "a frame, 4 from 5k, else 8 — measured to keep >= 97 % of the cells full rays clear)",
    )
    method_free: bool = Field(True, description="cells the frame's method calls free count as misses")
    dynamic: Literal["logodds", "strict"] = Field(
        "logodds",
        description="moving objects: logodds (seen-through cells decay to free) | strict (DUFOMap: a cell "
        "seen empty in enough other frames is never occupied)",
    )
    strict_margin: float = Field(
        0.3,
        ge=0,
        description="strict: a crossed cell counts as seen empty only this far before the return, m",
    )
    strict_dilation: int = Field(
        1, ge=0, description="strict: cells within this many cells of a frame's hit never count as seen empty"
    )
    strict_min_frames: int = Field(
        2, ge=1, description="strict: frames that must see a cell empty to veto it"
    )
    strict_ratio: float = Field(
        1.0,
        ge=0,
        description="strict: and at least this many times as many frames as hit it (a wall face sharing a "
        "cell with the free space before it is hit more often than seen through)",
    )
    window: float | None = Field(
        None,
        gt=0,
        description="rolling map: side of the square window kept around the sensor, m; unset = grow",
    )
    max_cells: int = Field(100_000_000, gt=0, description="refuse to grow the map beyond this many cells")

    @model_validator(mode="after")
    def _check(self) -> FusionParams:
        if not self.clamp_min < self.free_thresh:
            raise ValueError("free_thresh must be above clamp_min, or no cell could ever be free")
        if not self.occupied_thresh <= self.clamp_max:
            raise ValueError("occupied_thresh must not exceed clamp_max, or no cell could ever be occupied")
        if self.max_range is not None and self.max_range <= self.min_range:
            raise ValueError("max_range must be greater than min_range")
        if self.clear_band is not None and not self.clear_band[0] < self.clear_band[1]:
            raise ValueError("clear_band must be [zmin, zmax] with zmin < zmax")
        return self

    @property
    def log_odds(self) -> tuple[float, float, float, float]:
        """(l_hit, l_miss, l_min, l_max)."""
        return logit(self.p_hit), logit(self.p_miss), logit(self.clamp_min), logit(self.clamp_max)


@dataclass(frozen=True)
class FrameStats:
    """What one ``insert`` did."""

    points: int  #: returns in the frame
    rays: int  #: rays cast (returns in range + truncated + no-return beams)
    hit_cells: int  #: cells the method called occupied
    steps: int  #: cells traversed by the rays
    hit_updates: int  #: cells whose log-odds went up
    miss_updates: int  #: cells whose log-odds went down
    method_ms: float  #: time in the per-frame method
    total_ms: float  #: time of the whole insert


class Fuser:
    """Fuse posed frames into one log-odds grid; see the module docstring.

    >>> from cloud2grid import PointCloud
    >>> fuser = Fuser({"resolution": 0.1})            # height method, OctoMap defaults
    >>> wall = PointCloud.from_arrays([[2.05, y / 10 + 0.05, 0.3] for y in range(-5, 5)])
    >>> for _ in range(4):                              # four scans from the map origin
    ...     _ = fuser.insert(wall, np.eye(4))
    >>> grid = fuser.grid()
    >>> (i, j), (i_free, j_free) = grid.spec.world_to_cell([[2.05, 0.05], [1.05, 0.05]])
    >>> int(grid.data[j, i]), int(grid.data[j_free, i_free])   # the wall, and free space before it
    (100, 0)

    Args:
        params: fusion parameters (FusionParams or a mapping of them).
        method: the per-frame method (a registered name or a ``Method``).
        method_params: its parameters (model or mapping); ``resolution`` is always the map's.
        frame_id: name of the map frame the poses are in.
    """

    def __init__(
        self,
        params: FusionParams | Mapping[str, Any] | None = None,
        method: str | Method[Any] = "height",
        method_params: MethodParams | Mapping[str, Any] | None = None,
        *,
        frame_id: str = "map",
    ) -> None:
        if params is None:
            params = FusionParams()
        elif not isinstance(params, FusionParams):
            params = fusion_params(params)
        self.params: FusionParams = params
        self.method: Method[Any] = get_method(method) if isinstance(method, str) else method
        values = (
            method_params.model_dump()
            if isinstance(method_params, MethodParams)
            else dict(method_params or {})
        )
        values["resolution"] = params.resolution
        self.method_params: MethodParams = self.method.make_params(values)
        self.frame_id = frame_id
        #: use a method's per-point evidence when it has one (same verdicts, no per-frame grid)
        self.point_evidence = True
        window = None
        if params.window is not None:
            side = max(1, round(params.window / params.resolution))
            window = (side, side)
        self.map = LogOddsMap(
            params.resolution, strict=params.dynamic == "strict", three_d=params.clear_band is not None,
            window=window, max_cells=params.max_cells,
        )  # fmt: skip
        self.trajectory: list[tuple[float, float]] = []
        self._l = params.log_odds
        sigma = math.radians(params.angle_sigma)
        #: cells around a frame's hits whose occupied state that frame cannot clear
        self.protect = round(params.protect_radius / params.resolution)
        #: distance from the sensor (m) beyond which misses weaken as 1 / d
        self.miss_reach = params.resolution / (sigma * math.sqrt(2 * math.pi)) if sigma > 0 else math.inf

    @property
    def frames(self) -> int:
        """Frames fused so far."""
        return self.map.frames

    def reserve(self, xmin: float, ymin: float, xmax: float, ymax: float) -> None:
        """Allocate the map for this extent (m) up front when it is known (e.g. the trajectory's
        bounds plus the sensor range), so that it need not grow frame by frame. Untouched cells
        cost no physical memory (the arrays are allocated zeroed, lazily by the OS)."""
        m = self.map
        lo = m.lattice(np.array([xmin, ymin]))
        hi = m.lattice(np.array([xmax, ymax]))
        m.ensure(int(lo[0]), int(lo[1]), int(hi[0]), int(hi[1]), slack=False)

    def insert(
        self,
        cloud: PointCloud,
        pose: npt.ArrayLike | None = None,
        *,
        no_return: npt.ArrayLike | None = None,
        range_max: float | None = None,
    ) -> FrameStats:
        """Fuse one frame.

        Args:
            cloud: the returns, in the sensor frame (or, with ``pose=None``, already in the map
                frame with ``cloud.sensor_pose`` set).
            pose: 4 × 4 pose of the sensor in the map frame (maps sensor points into the map).
            no_return: (M, 3) points in the sensor frame along beams that returned nothing, at
                the distance the beam is known free to (e.g. a LaserScan's range_max).
            range_max: the sensor's range limit, m (caps ``no_return`` clearing with the
                ``no_return_range`` / ``max_range`` parameters).

        Raises:
            ConfigError: no pose given and the cloud has no sensor pose.
            InputError: a pose that is not a finite 4 × 4 matrix.
        """
        t0 = time.perf_counter()
        p = self.params
        if pose is None:
            if cloud.sensor_pose is None:
                raise ConfigError(
                    "Fuser.insert needs the sensor pose: pass pose=, or a cloud with sensor_pose"
                )
            sensor = cloud.sensor_pose
            pts = cloud.xyz
        else:
            sensor = np.asarray(pose, dtype=np.float64)
            if sensor.shape == (3, 4):
                sensor = np.vstack([sensor, [0.0, 0.0, 0.0, 1.0]])
            if sensor.shape != (4, 4) or not np.isfinite(sensor).all():
                raise InputError(f"sensor pose must be a finite 4 x 4 matrix, got shape {sensor.shape}")
            pts = transform_points(cloud.xyz, sensor)
        origin = sensor[:3, 3]
        m = self.map
        if m.rolling:
            m.recenter(float(origin[0]), float(origin[1]))
        self.trajectory.append((float(origin[0]), float(origin[1])))

        finite = finite_rows(pts)
        d = pts - origin.astype(np.float32)
        r2 = np.einsum("ij,ij->i", d, d)
        keep = finite
        if p.min_range > 0:
            keep = keep & (r2 >= np.float32(p.min_range) ** 2)
        if p.max_range is not None:
            far = keep & (r2 > np.float32(p.max_range) ** 2)
            near = keep & ~far
        else:
            far = None
            near = keep

        # --- the frame's method, on the map's lattice
        t_m = time.perf_counter()
        hit_cells = free_cells = np.empty((0, 2), dtype=np.int64)
        ray_mask = near
        n_near = int(np.count_nonzero(near))
        fast = _POINT_EVIDENCE.get(self.method.name) if self.point_evidence else None
        labels_near = None if fast is None or not n_near else fast(pts, near, origin, self.method_params)
        top_mask = near
        if labels_near is not None:
            # per-point evidence, no per-frame grid: obstacle points' cells are hits, ground points' misses
            top_mask = labels_near == PointLabel.OBSTACLE
            hit_cells = m.lattice(pts[top_mask, :2])
            if p.method_free:
                free_cells = m.lattice(pts[labels_near == PointLabel.GROUND, :2])
            if not p.clear_discarded:
                ray_mask = near & (labels_near != PointLabel.IGNORED)
        elif n_near:
            lat = m.lattice(pts[near, :2])
            o_lat = m.lattice(origin[:2])
            lo = np.minimum(lat.min(axis=0), o_lat)
            hi = np.maximum(lat.max(axis=0), o_lat)
            spec = GridSpec(
                p.resolution, int(hi[0] - lo[0] + 1), int(hi[1] - lo[1] + 1),
                round(float(lo[0]) * p.resolution, 9), round(float(lo[1]) * p.resolution, 9), 0.0, self.frame_id,
            )  # fmt: skip
            mcloud = self._method_cloud(cloud, pts, near, sensor)
            g = self.method.run(mcloud, self.method_params, spec)
            flat = g.data.reshape(-1)
            hit_cells = _lattice_cells(np.flatnonzero(flat == 100), spec.width, lo)
            if p.method_free:
                free_cells = _lattice_cells(np.flatnonzero(flat == 0), spec.width, lo)
            if not p.clear_discarded and g.point_labels is not None:
                labels = g.point_labels if len(g.point_labels) == len(pts) else None
                if labels is None:  # the method cloud held the near points only
                    labels = np.full(len(pts), PointLabel.IGNORED, dtype=np.uint8)
                    labels[near] = g.point_labels
                ray_mask = near & (labels != PointLabel.IGNORED)
        method_ms = (time.perf_counter() - t_m) * 1e3

        # --- rays: returns in range (endpoint cell excluded), truncated returns and no-return beams
        ends = [pts if ray_mask.all() else pts[ray_mask]]
        through = [np.zeros(len(ends[0]), dtype=np.bool_)]
        if far is not None and far.any():
            scale = np.float32(p.max_range) / np.sqrt(r2[far])
            ends.append((origin + d[far] * scale[:, None]).astype(np.float64))
            through.append(np.ones(len(ends[-1]), dtype=np.bool_))
        if no_return is not None:
            nr = np.asarray(no_return, dtype=np.float64).reshape(-1, 3)
            if len(nr):
                w = (
                    transform_points(nr.astype(np.float32), sensor).astype(np.float64)
                    if pose is not None
                    else nr
                )
                dn = w - origin
                rn = np.sqrt(np.einsum("ij,ij->i", dn, dn))
                limit = min(v for v in (p.no_return_range, p.max_range, range_max, math.inf) if v is not None)
                with np.errstate(invalid="ignore", divide="ignore"):
                    s = np.where(rn > limit, limit / rn, 1.0)
                ends.append(origin + dn * s[:, None])
                through.append(np.ones(len(nr), dtype=np.bool_))
        e3 = np.concatenate(ends) if len(ends) > 1 else ends[0]
        th = np.concatenate(through) if len(through) > 1 else through[0]
        if p.clear_range is not None and len(e3):
            de = e3 - origin
            rr = np.sqrt(np.einsum("ij,ij->i", de, de))
            long = rr > p.clear_range
            if long.any():
                e3 = e3.copy()
                th = th.copy()
                e3[long] = origin + de[long] * (p.clear_range / rr[long])[:, None]
                th[long] = True
        e = e3
        if not m.rolling:
            lat_e = m.lattice(e[:, :2]) if len(e) else np.empty((0, 2), np.int64)
            o_lat = m.lattice(origin[:2])
            parts = [o_lat[None, :], lat_e]
            if len(hit_cells):
                parts.append(hit_cells)
            if len(free_cells):
                parts.append(free_cells)
            allc = np.concatenate(parts)
            lo2, hi2 = allc.min(axis=0), allc.max(axis=0)
            m.ensure(int(lo2[0]), int(lo2[1]), int(hi2[0]), int(hi2[1]))
        steps, n_hit, n_miss = m.integrate(
            (float(origin[0]), float(origin[1]), float(origin[2])), e, th, hit_cells, free_cells, self._l,
            l_occ=logit(p.occupied_thresh), margin=p.strict_margin, dilation=p.strict_dilation,
            protect=self.protect, miss_reach=self.miss_reach,
            points=None if not (m.three_d and len(hit_cells)) else pts[top_mask],
            band=p.clear_band if p.clear_band is not None else (-math.inf, math.inf),
            early_stop=p.ray_stop if p.ray_stop is not None else (2 if len(e) >= 50_000 else 4 if len(e) >= 5_000 else 8),
        )  # fmt: skip
        return FrameStats(
            len(cloud), len(e), len(hit_cells), steps, n_hit, n_miss, method_ms,
            (time.perf_counter() - t0) * 1e3,
        )  # fmt: skip

    def _method_cloud(
        self,
        cloud: PointCloud,
        pts: npt.NDArray[np.float32],
        near: npt.NDArray[np.bool_],
        pose: npt.NDArray[np.float64],
    ) -> PointCloud:
        """The in-range returns in the map frame for the method (organized clouds stay organized)."""
        if cloud.is_organized:
            xyz = pts.copy()
            xyz[~near] = np.nan
            return PointCloud(xyz, cloud.fields, cloud.shape, self.frame_id, cloud.stamp_ns, pose)
        if near.all():
            return PointCloud(pts, cloud.fields, None, self.frame_id, cloud.stamp_ns, pose)
        fields = {k: v[near] for k, v in cloud.fields.items()}
        return PointCloud(pts[near], fields, None, self.frame_id, cloud.stamp_ns, pose)

    def grid(self, *, mode: Literal["trinary", "scale"] = "trinary", layers: bool = True) -> OccupancyGrid:
        """The fused map as an ``OccupancyGrid`` in the map frame.

        ``mode="trinary"``: 100 where p ≥ occupied_thresh, 0 where p ≤ free_thresh, −1 elsewhere
        and where never observed (Nav2 map_io semantics). ``mode="scale"``: ``round(100 p)``,
        −1 where never observed. A growing map is cropped to the observed cells; a rolling map
        returns its whole window. ``layers`` adds ``probability`` (NaN where never observed),
        ``log_odds``, ``hits``, ``misses`` (and ``void`` in strict mode).
        """
        if mode not in ("trinary", "scale"):
            raise ConfigError(f"fused grid mode must be trinary or scale, got {mode!r}")
        p = self.params
        m = self.map
        if m.empty:
            raise InputError("nothing fused yet: insert at least one frame with returns or no-return beams")
        data, vetoed = classify(
            m.logodds, m.hits, m.misses, m.void, logit(p.occupied_thresh), logit(p.free_thresh),
            p.strict_min_frames, p.strict_ratio, scale=mode == "scale",
        )  # fmt: skip
        h, w = m.height, m.width
        box = (0, 0, w - 1, h - 1)
        if not m.rolling:
            b = observed_bounds(m.hits, m.misses, w)
            if b is None:
                raise InputError("nothing observed yet: every frame so far was empty")
            box = b
        i0, j0, i1, j1 = box
        full = m.spec(self.frame_id)
        spec = GridSpec(
            p.resolution, i1 - i0 + 1, j1 - j0 + 1, round(full.origin_x + i0 * p.resolution, 9),
            round(full.origin_y + j0 * p.resolution, 9), 0.0, self.frame_id,
        )  # fmt: skip

        def crop(a: npt.NDArray[Any]) -> npt.NDArray[Any]:
            return a.reshape(h, w)[j0 : j1 + 1, i0 : i1 + 1]

        out_layers: dict[str, npt.NDArray[np.float32]] = {}
        if layers:
            lo = crop(m.logodds).astype(np.float32)
            seen = (crop(m.hits) > 0) | (crop(m.misses) > 0)
            prob = np.where(seen, 1.0 / (1.0 + np.exp(-lo)), np.nan).astype(np.float32)
            out_layers = {
                "probability": prob,
                "log_odds": lo,
                "hits": crop(m.hits).astype(np.float32),
                "misses": crop(m.misses).astype(np.float32),
            }
            if m.strict:
                out_layers["void"] = crop(m.void).astype(np.float32)
        stats = {
            "frames": float(m.frames),
            "observed_cells": float(np.count_nonzero((crop(m.hits) > 0) | (crop(m.misses) > 0))),
            "vetoed_cells": float(vetoed),
            "state_bytes": float(m.nbytes),
        }
        return OccupancyGrid(
            spec,
            np.ascontiguousarray(crop(data)),
            out_layers,
            method=f"fusion+{self.method.name}",
            stats=stats,
            extras={"trajectory": [[round(x, 4), round(y, 4)] for x, y in self.trajectory]},
        )


def _height_evidence(
    pts: npt.NDArray[np.float32], near: npt.NDArray[np.bool_], origin: npt.NDArray[np.float64], params: Any
) -> npt.NDArray[np.uint8] | None:
    """Per-point labels of the height method (None when its cell verdict is not per point:
    ``min_obstacle_points`` > 1 or a fixed ``extent``). Same rule and range limits as ``run_height``."""
    if params.min_obstacle_points != 1 or params.extent is not None:
        return None
    keep = near
    if params.min_range > 0 or params.max_range is not None:
        d = pts - origin.astype(np.float32)
        r2 = np.einsum("ij,ij->i", d, d)
        keep = keep & (r2 >= np.float32(params.min_range) ** 2)
        if params.max_range is not None:
            keep = keep & (r2 <= np.float32(params.max_range) ** 2)
    hole = params.negative_obstacle_depth if params.negative_obstacle_depth is not None else math.inf
    return height_band_labels(
        pts, keep, params.ground_z, params.min_obstacle_height, params.max_obstacle_height, hole
    )


#: methods whose per-frame verdict follows from per-point labels ("a cell holding an obstacle
#: point is occupied, one holding only ground points free"): the fusion then needs no per-frame
#: grid. Each returns None when the parameters make the verdict depend on cell counts.
_POINT_EVIDENCE: dict[
    str,
    Any,
] = {"height": _height_evidence}


def _lattice_cells(
    flat: npt.NDArray[np.intp], width: int, lo: npt.NDArray[np.int64]
) -> npt.NDArray[np.int64]:
    """(K, 2) lattice cells of flat indices into a window whose cell (0, 0) is lattice ``lo``."""
    out = np.empty((len(flat), 2), dtype=np.int64)
    out[:, 0] = flat % width + lo[0]
    out[:, 1] = flat // width + lo[1]
    return out
