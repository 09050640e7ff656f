"""Surface normals of a point cloud: one API, two estimators.

* **radius** (any cloud) — PCL ``NormalEstimation`` semantics: the normal is the
  eigenvector of the smallest eigenvalue of the covariance of the neighbours
  within ``search_radius`` (optionally only the ``max_nn`` nearest). By default
  it runs on the cloud voxel-downsampled with leaf ``voxel_fraction ·
  search_radius`` (PCL ``VoxelGrid`` centroids) and every point takes its
  voxel's normal; ``voxel_fraction=0`` uses every point.
* **organized** (H × W frames) — image-space windows from summed-area tables,
  O(N), excluding neighbours across depth discontinuities; see
  ``normals_organized``.

Normals have an arbitrary sign unless a ``viewpoint`` is given (then they face
it, as PCL flips them). Points with fewer than 3 neighbours, a degenerate
(coincident or collinear) neighbourhood, or excluded by ``mask`` get NaN.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

from cloud2grid.core.cloud import PointCloud
from cloud2grid.core.errors import ConfigError
from cloud2grid.kernels.normals_organized import estimate_pitch, organized_normals_spread, pixel_blocks
from cloud2grid.kernels.normals_radius import radius_normals
from cloud2grid.kernels.voxel import voxelize
from cloud2grid.methods.base import kernel_limits

__all__ = [
    "DEFAULT_IMAGE_BLOCK",
    "DEFAULT_IMAGE_STRIDE",
    "DEFAULT_MAX_DEPTH_JUMP",
    "DEFAULT_VOXEL_FRACTION",
    "NormalField",
    "NormalOptions",
    "estimate_normals",
    "normal_field",
    "normal_field_of",
]

#: radius path: voxel leaf = 0.6 × search_radius (π / 0.6² ≈ 9 centroids per planar neighbourhood)
DEFAULT_VOXEL_FRACTION = 0.6
#: organized path: one normal per 6 × 6 pixel block, moments from every 2nd pixel of every 2nd row
DEFAULT_IMAGE_BLOCK = 6
DEFAULT_IMAGE_STRIDE = 2
#: organized path: a range step above 5 cm per metre of range per pixel is a discontinuity
DEFAULT_MAX_DEPTH_JUMP = 0.05


@dataclass(frozen=True)
class NormalField:
    """Normals shared by groups of points (voxels or pixel blocks), without expanding them.

    Attributes:
        normals: (M, 3) float32 unit normal per representative (voxel centroid, pixel block
            or point), NaN where undefined.
        index: (N,) int32 or int64 representative of every input point, −1 for points without
            one (non-finite, masked); None for organized clouds, whose index follows ``layout``.
        layout: (height, width, block) of an organized cloud: pixel (v, u) belongs to block
            ``(v // block) · ⌈width / block⌉ + u // block``; None otherwise.
        valid: (N,) True for the points that have a representative.
        method: ``"radius"`` or ``"organized"``.
        spread: (M,) float32 standard deviation of each normal's tilt from the depth noise, rad
            (organized path with ``NormalOptions.range_noise``); None otherwise.
    """

    normals: npt.NDArray[np.float32]
    index: npt.NDArray[np.int32] | npt.NDArray[np.int64] | None
    layout: tuple[int, int, int] | None
    valid: npt.NDArray[np.bool_]
    method: str
    spread: npt.NDArray[np.float32] | None = None

    def point_index(self) -> npt.NDArray[np.int32] | npt.NDArray[np.int64]:
        """(N,) representative of every point, −1 where none."""
        if self.index is not None:
            return self.index
        assert self.layout is not None
        h, w, block = self.layout
        return pixel_blocks(self.valid, h, w, block)

    def per_point(self) -> npt.NDArray[np.float32]:
        """(N, 3) float32 normal of every point, NaN where undefined."""
        idx = self.point_index()
        out = np.full((len(idx), 3), np.nan, dtype=np.float32)
        has = idx >= 0
        out[has] = self.normals[idx[has]]
        return out


@dataclass(frozen=True)
class NormalOptions:
    """How normals are estimated (validated on construction; ConfigError on a bad value).

    Attributes:
        search_radius: neighbourhood radius, m (PCL ``setRadiusSearch``).
        max_nn: radius path: use at most this many nearest neighbours within the radius.
        voxel_fraction: radius path: voxel leaf as a fraction of ``search_radius``
            (0.6 → 3.6 cm for 6 cm: ~9 centroids in a planar neighbourhood); 0 = no
            downsampling, every point searched (exactly PCL's NormalEstimation on the raw cloud).
        organized: True for the image-space path (needs ``cloud.shape``), False for the
            radius path, "auto" = organized when the cloud is H × W with H, W > 1.
        image_block: organized path: pixels per block edge; each block gets one normal.
        image_stride: organized path: use every n-th pixel of every n-th row (1 = all).
        image_window: organized path: fixed window half-size, px (None = from the radius
            at each block's range).
        max_depth_jump: organized path: neighbouring pixels whose ranges differ by more
            than this × range × pixels apart lie across a discontinuity (m per m per px).
        pixel_pitch: organized path: angle between neighbouring pixels' rays (along a row,
            along a column), rad; None = measured from the cloud and its sensor origin.
        range_noise: organized path: depth noise along the rays, m per m² of range; > 0 also gives
            each normal's tilt noise (``NormalField.spread``).
    """

    search_radius: float = 0.06
    max_nn: int | None = None
    voxel_fraction: float = DEFAULT_VOXEL_FRACTION
    organized: bool | Literal["auto"] = "auto"
    image_block: int = DEFAULT_IMAGE_BLOCK
    image_stride: int = DEFAULT_IMAGE_STRIDE
    image_window: int | None = None
    max_depth_jump: float = DEFAULT_MAX_DEPTH_JUMP
    pixel_pitch: tuple[float, float] | None = None
    range_noise: float = 0.0

    def __post_init__(self) -> None:
        r, jump, frac = self.search_radius, self.max_depth_jump, self.voxel_fraction
        if not (math.isfinite(r) and r > 0):
            raise ConfigError(f"search radius must be a positive number of metres, got {r}")
        if self.max_nn is not None and self.max_nn < 3:
            raise ConfigError(f"max_nn must be at least 3 (a plane needs 3 points), got {self.max_nn}")
        if not (math.isfinite(frac) and frac >= 0):
            raise ConfigError(f"voxel_fraction must be >= 0 (0 = no downsampling), got {frac}")
        block, stride = self.image_block, self.image_stride
        if block < 1 or stride < 1 or stride > block:
            raise ConfigError(f"need 1 <= image_stride <= image_block, got stride {stride}, block {block}")
        if self.image_window is not None and self.image_window < 0:
            raise ConfigError(f"image_window must be >= 0 px, got {self.image_window}")
        if not (math.isfinite(jump) and jump > 0):
            raise ConfigError(f"max_depth_jump must be a positive number, got {jump}")


def normal_field(
    cloud: PointCloud | npt.ArrayLike,
    options: NormalOptions | None = None,
    mask: npt.NDArray[np.bool_] | None = None,
) -> NormalField:
    """Normals of ``cloud`` per voxel / pixel block (``mask`` (N,) False: leave a point out)."""
    pc = cloud if isinstance(cloud, PointCloud) else PointCloud(np.asarray(cloud, dtype=np.float32))
    use = pc.finite_mask()
    if mask is not None:
        m = np.asarray(mask, dtype=np.bool_)
        if m.shape != (len(pc),):
            raise ConfigError(f"normal mask has shape {m.shape}, the cloud has {len(pc)} points")
        use &= m
    return normal_field_of(pc, use, options or NormalOptions())


def normal_field_of(pc: PointCloud, use: npt.NDArray[np.bool_], options: NormalOptions) -> NormalField:
    """``normal_field`` for callers that already hold the selection: ``use`` (N,) must be True
    only for finite points (not checked again)."""
    with kernel_limits("normals"):
        return _normal_field(pc, use, options)


def _normal_field(pc: PointCloud, use: npt.NDArray[np.bool_], options: NormalOptions) -> NormalField:
    o = options
    organized = o.organized
    if organized == "auto":
        organized = pc.shape is not None and min(pc.shape) > 1
    if organized:
        if pc.shape is None:
            raise ConfigError(
                "organized normals need an organized (H x W) cloud; this one has no image shape"
            )
        origin = pc.sensor_origin if pc.sensor_origin is not None else np.zeros(3)
        pitch = o.pixel_pitch if o.pixel_pitch is not None else estimate_pitch(pc.xyz, use, pc.shape, origin)
        normals, spread = organized_normals_spread(
            pc.xyz, use, pc.shape, origin, block=o.image_block, stride=o.image_stride,
            radius=o.search_radius, pitch=pitch, window=o.image_window, max_depth_jump=o.max_depth_jump,
            range_noise=o.range_noise,
        )  # fmt: skip
        layout = (pc.shape[0], pc.shape[1], o.image_block)
        return NormalField(normals, None, layout, use, "organized", spread if o.range_noise > 0 else None)
    if o.voxel_fraction > 0:
        vox = voxelize(pc.xyz, o.voxel_fraction * o.search_radius, mask=use)
        normals, _ = radius_normals(vox.centroids, o.search_radius, o.max_nn)
        return NormalField(normals, vox.point_voxel, None, use, "radius")
    index = np.where(use, np.cumsum(use) - 1, -1).astype(np.int32)
    normals, _ = radius_normals(pc.xyz[use], o.search_radius, o.max_nn)
    return NormalField(normals, index, None, use, "radius")


def estimate_normals(
    cloud: PointCloud | npt.ArrayLike,
    search_radius: float = 0.06,
    *,
    mask: npt.NDArray[np.bool_] | None = None,
    viewpoint: npt.ArrayLike | None = None,
    **options: Any,
) -> npt.NDArray[np.float32]:
    """(N, 3) float32 unit normals of ``cloud``, NaN where undefined.

    Args:
        cloud: a PointCloud, or (N, 3) points in metres (unorganized).
        search_radius: neighbourhood radius, m.
        mask: (N,) False for points to leave out (no normal, not a neighbour).
        viewpoint: (3,) point the normals should face (PCL's viewpoint flip), m; None =
            arbitrary sign.
        options: the other ``NormalOptions`` fields (``voxel_fraction``, ``organized``,
            ``image_block`` …).
    """
    field = normal_field(cloud, NormalOptions(search_radius, **options), mask)
    out = field.per_point()
    if viewpoint is not None:
        xyz = cloud.xyz if isinstance(cloud, PointCloud) else np.asarray(cloud, dtype=np.float32)
        vp = np.asarray(viewpoint, dtype=np.float32).reshape(3)
        with np.errstate(invalid="ignore"):
            away = np.einsum("ij,ij->i", out, vp - xyz) < 0
        out[away] *= -1
    return out
