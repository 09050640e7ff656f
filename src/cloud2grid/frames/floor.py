"""Floor estimation and alignment: find the floor plane, make it z = 0 with +z up (numpy only).

The floor is found by RANSAC over a strided sample of the cloud (≈ 20k points),
constrained by an explicit *up prior* (from the frame convention: −y for camera
optical frames, +z for body frames):

* candidate planes have their normal within ``max_tilt`` of up and lie between
  ``min_sensor_height`` and ``max_sensor_height`` below the sensor origin;
* a candidate is the floor only if at most ``max_below_fraction`` of the sampled
  points lie more than ``below_margin`` below it. Among those, the one holding the
  most points within ``distance`` wins: the *lowest large* plane, not the largest
  (a desk top has the floor and the desk's legs below it);
* a candidate must be one surface: the least-squares plane of its inliers and, in
  organized clouds, the mean of their local normals must agree with it (a plane
  cutting obliquely through a tabletop collects a band of it, whose own normals
  point elsewhere);
* the winner is refined by least-squares fits to subsets of its inliers, kept
  when they hold more points (LO-RANSAC), then polished by a few Tukey-weighted
  least-squares fits (cut-off ``distance``), kept when the result still qualifies;
* planes down to ``2 · distance`` closer to the sensor than ``min_sensor_height``
  are searched too, so that a cloud already in a ground frame (floor at the
  origin) is reported as such instead of yielding a plane pressed against the bound.

When nothing qualifies (a tabletop scene, a wall close up) the result says why and
``align_ground`` leaves the cloud in its given frame rather than inventing a floor.
Everything is deterministic for a given ``seed``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt
from pydantic import BaseModel, ConfigDict, Field, model_validator

from cloud2grid.core.cloud import PointCloud
from cloud2grid.frames.transforms import (
    FrameConvention,
    get_frame,
    matrix_to_rpy,
    rotation_between,
    to_body,
    transform_cloud,
)
from cloud2grid.kernels.floor import grid_normals, plane_counts, polish_plane, ransac_floor, sample_points

__all__ = [
    "CAMERA_GROUND",
    "LIDAR_GROUND",
    "GroundEstimate",
    "GroundParams",
    "align_ground",
    "estimate_ground",
]

F64 = npt.NDArray[np.float64]

# search internals (not user parameters): hypothesis tries per scored hypothesis, local
# sampling window (sample-grid cells), hypotheses scored on every EVAL_STRIDE-th point,
# LO refinement rounds, surface-coherence bounds, depth-edge limit for sample normals
_TRIES_PER_HYPOTHESIS = 30
_WINDOW = 3
_EVAL_STRIDE = 4
_REFINE_ITERS = 30
_COHERENCE_DEG = 5.0
_NORMAL_AGREEMENT_DEG = 6.0
_MAX_CHECKS = 32
_POLISH_ITERS = 8
_MAX_EDGE = 0.2
_MIN_SAMPLES = 50


class GroundParams(BaseModel):
    """Floor-search parameters (m and degrees). Defaults suit RGB-D cameras; ``LIDAR_GROUND``
    suits spinning LiDARs (wider band, level mounting, local search radius)."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)  # NaN/inf: refused

    max_tilt: float = Field(
        35.0, gt=0, le=89, description="largest angle between floor normal and up prior, deg"
    )
    distance: float = Field(0.02, gt=0, description="half-width of a plane's inlier band, m")
    below_margin: float = Field(
        0.05, gt=0, description="a point this far below a plane counts as below it, m"
    )
    max_below_fraction: float = Field(
        0.01, ge=0, le=1, description="a floor has at most this fraction of the sampled points below it"
    )
    min_support: float = Field(
        0.02, gt=0, le=1, description="a floor holds at least this fraction of the sampled points"
    )
    min_sensor_height: float = Field(0.1, description="lowest sensor height above the floor accepted, m")
    max_sensor_height: float = Field(
        5.0, gt=0, description="highest sensor height above the floor accepted, m"
    )
    min_range: float = Field(0.0, ge=0, description="ignore points nearer than this to the sensor, m")
    max_range: float | None = Field(
        None, gt=0, description="search only points within this range, m; unset = all"
    )
    samples: int = Field(20000, ge=500, description="points sampled (strided) for the search")
    hypotheses: int = Field(500, ge=10, description="RANSAC hypotheses scored")
    seed: int = Field(0, ge=0, description="random seed (the search is deterministic for a seed)")

    @model_validator(mode="after")
    def _check(self) -> GroundParams:
        if self.max_sensor_height <= self.min_sensor_height:
            raise ValueError("max_sensor_height must be greater than min_sensor_height")
        if self.max_range is not None and self.max_range <= self.min_range:
            raise ValueError("max_range must be greater than min_range")
        return self


#: RGB-D cameras (Kinect-class noise, floors 0.3–3 m below, tilts up to ~35°)
CAMERA_GROUND = GroundParams()
#: spinning LiDARs mounted about level: 15 cm band (terrain is rarely flat over 40 m),
#: lenient "below" test (ditches and embankments beside roads), search within 40 m; mounts
#: from 0.1 m up (small indoor robots carry their LiDAR 0.15 m above the floor)
LIDAR_GROUND = GroundParams(
    max_tilt=10.0,
    distance=0.15,
    below_margin=0.5,
    max_below_fraction=0.1,
    min_sensor_height=0.1,
    min_range=0.5,
    max_range=40.0,
)


@dataclass(frozen=True)
class GroundEstimate:
    """The floor found in a cloud (or the best rejected candidate, when ``found`` is False).

    Attributes:
        found: a plausible floor was found.
        normal: (3,) unit floor normal pointing up, in the cloud's frame (NaN when no
            candidate plane existed at all).
        offset: the plane is ``normal · p + offset = 0`` in the cloud's frame, m.
        sensor_height: the sensor origin's height above the plane, m.
        tilt_deg: angle between ``normal`` and the up prior, deg.
        inlier_fraction: share of the sampled points within ``distance`` of the plane.
        below_fraction: share of the sampled points more than ``below_margin`` below it.
        sampled: number of points the search used.
        up: (3,) up prior in the cloud's frame (from the frame convention).
        frame: name of the frame convention the cloud was in.
        reason: why no floor was accepted ("" when found).
        transform: (4, 4) cloud frame → aligned frame (floor z = 0, +z up, x forward
            levelled, sensor above the origin), None unless found.
    """

    found: bool
    normal: F64
    offset: float
    sensor_height: float
    tilt_deg: float
    inlier_fraction: float
    below_fraction: float
    sampled: int
    up: F64
    frame: str
    reason: str = ""
    transform: F64 | None = field(default=None, repr=False)

    @property
    def sensor_rpy_deg(self) -> tuple[float, float, float] | None:
        """(roll, pitch, yaw) of the sensor's body frame in the aligned frame, deg (pitch > 0 =
        nose down, REP-103); None unless found."""
        if self.transform is None:
            return None
        conv = get_frame(self.frame)
        return matrix_to_rpy(self.transform[:3, :3] @ conv.to_body.T, degrees=True)

    def describe(self) -> str:
        """One line: the floor found, or why there is none."""
        if self.found:
            return (
                f"floor found: sensor {self.sensor_height:.3f} m above it, tilt {self.tilt_deg:.1f}° "
                f"({100 * self.inlier_fraction:.0f}% of sampled points on it)"
            )
        return f"no plausible floor: {self.reason}"


def _sample_step(cloud: PointCloud, target: int) -> tuple[int, int, int]:
    """(rows, cols, step) of the strided sample for ``sample_points``."""
    if cloud.shape is not None and cloud.shape[0] > 1:
        rows, cols = cloud.shape
        return rows, cols, max(1, round(math.sqrt(rows * cols / target)))
    n = len(cloud)
    return 1, n, max(1, -(-n // target))


#: m: a horizontal surface at the origin's height seen farther out than this is the ground of a
#: cloud already in a ground frame, not a desk or roof the sensor stands on (those end within a
#: few metres; a sensor at the origin meets a surface at its own height only at grazing incidence)
_GROUND_FRAME_REACH = 8.0
_REACH_NORMAL_COS = math.cos(math.radians(20.0))


def _surface_reach(pts: F64, normals: F64, normal: F64, d_rel: float, distance: float) -> float:
    """Horizontal distance from the origin (m) within which 90 % of the plane's inliers lie
    (``pts`` relative to the sensor origin; inliers whose own normal is the plane's, so a wall
    crossing the plane's height is not part of it)."""
    with np.errstate(invalid="ignore"):
        on = (np.abs(pts @ normal + d_rel) <= distance) & (np.abs(normals @ normal) >= _REACH_NORMAL_COS)
    inliers = pts[on]
    if len(inliers) == 0:
        return 0.0
    return float(np.percentile(np.hypot(inliers[:, 0], inliers[:, 1]), 90))


def _alignment(normal: F64, offset: float, origin: F64, conv: FrameConvention) -> F64:
    """Cloud frame → aligned frame: body axes, floor normal onto +z by the smallest rotation
    (so the heading is kept), floor at z = 0, sensor origin at x = y = 0."""
    rb = conv.to_body
    r = rotation_between(rb @ normal, [0.0, 0.0, 1.0]) @ rb
    height = float(normal @ origin + offset)
    t = np.eye(4)
    t[:3, :3] = r
    t[:3, 3] = -r @ origin + np.array([0.0, 0.0, height])
    return t


def estimate_ground(
    cloud: PointCloud, params: GroundParams | None = None, frame: str | FrameConvention = "body"
) -> GroundEstimate:
    """Find the floor of ``cloud``, whose axes follow the ``frame`` convention (which gives the
    up prior). The sensor origin is ``cloud.sensor_origin`` (the frame origin when unknown)."""
    p = params if params is not None else CAMERA_GROUND
    conv = frame if isinstance(frame, FrameConvention) else get_frame(frame)
    up = np.asarray(conv.up, dtype=np.float64)
    origin = cloud.sensor_origin
    origin = np.zeros(3) if origin is None else origin
    rows, cols, step = _sample_step(cloud, p.samples)
    max_r = math.inf if p.max_range is None else p.max_range
    pts, lut = sample_points(cloud.xyz, rows, cols, step, origin, p.min_range, max_r)
    nan3 = np.full(3, np.nan)
    if len(pts) < _MIN_SAMPLES:
        return GroundEstimate(
            False, nan3, math.nan, math.nan, math.nan, 0.0, 0.0, len(pts), up, conv.name,
            f"only {len(pts)} valid points within the search range (need {_MIN_SAMPLES})",
        )  # fmt: skip
    normals = grid_normals(pts, lut, up, _MAX_EDGE)
    cos_tilt = math.cos(math.radians(p.max_tilt))
    min_h = p.min_sensor_height - 2 * p.distance
    planes, counts = ransac_floor(
        pts, normals, lut, up, cos_tilt, min_h, p.max_sensor_height,
        p.distance, p.below_margin, p.max_below_fraction,
        p.hypotheses, p.hypotheses * _TRIES_PER_HYPOTHESIS, _WINDOW, _EVAL_STRIDE, _REFINE_ITERS,
        math.cos(math.radians(_COHERENCE_DEG)), math.cos(math.radians(_NORMAL_AGREEMENT_DEG)), _MAX_CHECKS,
        np.random.default_rng(p.seed),
    )  # fmt: skip
    m = len(pts)
    bounds = (
        f"within {p.max_tilt:g}° of up and {p.min_sensor_height:g}–{p.max_sensor_height:g} m below the sensor"
    )
    row = 0 if counts[0, 0] >= 0 else 1
    if counts[row, 0] < 0:
        reason = f"no plane {bounds}"
        if counts[2, 0] > 0:
            reason = (
                f"no single surface {bounds}: the {counts[2, 0]} candidate planes cut through surfaces "
                "tilted further from up (a steeply viewed tabletop or a wall)"
            )
        return GroundEstimate(False, nan3, math.nan, math.nan, math.nan, 0.0, 0.0, m, up, conv.name, reason)
    n = planes[row, :3].copy()
    d_rel = float(planes[row, 3])  # plane offset with points relative to the sensor origin: the height
    inl_n, below_n = int(counts[row, 0]), int(counts[row, 1])
    if row == 0:
        n2, d2 = polish_plane(pts, n, d_rel, p.distance, _POLISH_ITERS)
        inl2, below2 = plane_counts(pts, n2, d2, p.distance, p.below_margin)
        if (
            float(n2 @ up) >= cos_tilt
            and min_h <= d2 <= p.max_sensor_height
            and below2 <= p.max_below_fraction * m
        ):
            n, d_rel, inl_n, below_n = n2, float(d2), int(inl2), int(below2)
    offset = d_rel - float(n @ origin)
    tilt = math.degrees(math.acos(max(-1.0, min(1.0, float(n @ up)))))
    inl = inl_n / m
    below = below_n / m

    def result(reason: str = "", transform: F64 | None = None) -> GroundEstimate:
        return GroundEstimate(
            transform is not None, n, offset, d_rel, tilt, inl, below, m, up, conv.name, reason, transform
        )

    where = f"{d_rel:.2f} m below the sensor, tilt {tilt:.1f}°"
    if row == 1:
        reason = (
            f"the largest plane within {p.max_tilt:g}° of up ({where}) has {100 * below:.0f}% of the points "
            f"more than {p.below_margin:g} m below it (allowed {100 * p.max_below_fraction:g}%): "
            "a table, desk or step, not a floor"
        )
        return result(reason)
    if d_rel < p.min_sensor_height:
        where_plane = f"{d_rel:.2f} m below" if d_rel >= 0 else f"{-d_rel:.2f} m above"
        reason = (
            f"the largest horizontal surface lies {where_plane} the sensor origin (min_sensor_height "
            f"{p.min_sensor_height:g} m) and no lower floor is visible: "
        )
        reach = _surface_reach(pts, normals, n, d_rel, p.distance)
        if reach > _GROUND_FRAME_REACH:
            reason += (
                f"that surface reaches {reach:.0f} m from the origin, and a sensor cannot see a surface "
                "at its own height that far: the cloud is most likely already in a ground frame "
                "(its origin on the ground, not at the sensor)"
            )
        else:
            reason += (
                "the sensor stands on that surface (a desk, a vehicle roof), the floor is hidden below it, "
                "or the cloud is already in a ground frame"
            )
        return result(reason)
    if inl < p.min_support:
        reason = (
            f"the best floor candidate ({where}) holds only {100 * inl:.1f}% of the sampled points "
            f"(need {100 * p.min_support:g}%)"
        )
        return result(reason)
    return result(transform=_alignment(n, offset, origin, conv))


def align_ground(
    cloud: PointCloud,
    params: GroundParams | None = None,
    frame: str | FrameConvention = "body",
    frame_id: str | None = None,
) -> tuple[PointCloud, GroundEstimate]:
    """``cloud`` moved into a gravity-aligned frame (floor z = 0, +z up, body axes) and the
    estimate. Without a plausible floor the cloud is only converted to body axes (its given
    frame otherwise) and ``estimate.found`` is False with the reason."""
    est = estimate_ground(cloud, params, frame)
    if est.transform is None:
        return to_body(cloud, frame), est
    return transform_cloud(cloud, est.transform, frame_id), est
