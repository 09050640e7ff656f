"""Voxel-grid downsampling with PCL ``VoxelGrid`` semantics, as compiled hash passes.

Voxels are aligned to multiples of the leaf size from the lattice origin
(PCL: ``floor(p / leaf)`` in the cloud frame); each voxel holding at least
``min_points`` points yields the centroid of its points. No np.unique, no
sorting.

Two phases: a streaming pass computes each selected point's packed voxel
key, then the keys go through an open-addressing table (key and voxel id side
by side, one cache line per probe) sized from an estimate and rehashed into a
table twice as large whenever it is half full (no second pass over the points).

``classify_voxelize`` fuses the FOGG input stage into the first phase: range
filter, ground cut and clearance band label every point, and only obstacle
points reach the hash.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba as nb
import numpy as np
import numpy.typing as npt

from cloud2grid.kernels import KernelLimitError
from cloud2grid.kernels.spatial_hash import _OFFSET, _slot_hash, pack_key

__all__ = [
    "CLOUD_FRAME",
    "BandFilter",
    "BandVoxels",
    "VoxelFrame",
    "Voxels",
    "classify_voxelize",
    "voxelize",
]

# PointLabel values as plain ints for the compiled loops
_INVALID, _GROUND, _OBSTACLE, _IGNORED = 0, 1, 2, 3
_GROUND_KEY = np.int64(-2)  # key of a ground point: not hashed, but counted in the bounds
_BIG = 1.0e9  # clamp before float → int conversion (NaN / huge values are masked out anyway)


class Voxels(NamedTuple):
    """Result of ``voxelize``.

    Attributes:
        centroids: (M, 3) float32 centroid of each kept voxel, m.
        counts: (M,) int32 points per kept voxel.
        point_voxel: (N,) int32 index into ``centroids`` for every input point,
            −1 for non-finite / masked points and points of dropped voxels.

    Memory: besides the per-point keys and ``point_voxel`` (12 bytes a point), everything is
    proportional to the number of voxels (the accumulators grow with the hash table).
    """

    centroids: npt.NDArray[np.float32]
    counts: npt.NDArray[np.int32]
    point_voxel: npt.NDArray[np.int32]


class VoxelFrame(NamedTuple):
    """The lattice the voxels are aligned to: keys are ``floor(axes @ (p − origin) / leaf)``.

    Attributes:
        origin: (3,) lattice origin in the cloud frame, m.
        axes: (3, 3) rows = the lattice's x, y, z unit axes in cloud coordinates (orthonormal).
    """

    origin: tuple[float, float, float]
    axes: tuple[tuple[float, float, float], tuple[float, float, float], tuple[float, float, float]]


#: The cloud's own axes and origin: PCL VoxelGrid run on the cloud as given.
CLOUD_FRAME = VoxelFrame((0.0, 0.0, 0.0), ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)))


# ---------------------------------------------------------------- keys and the hash accumulator


@nb.njit(cache=True, inline="always")
def _voxel_key(x: float, y: float, z: float, ix: float, iy: float, iz: float) -> int:
    """Packed voxel key of a point (lattice coordinates), −1 when an index falls outside ±2^20."""
    i = math.floor(x * ix)
    j = math.floor(y * iy)
    k = math.floor(z * iz)
    if i < -_OFFSET or i >= _OFFSET or j < -_OFFSET or j >= _OFFSET or k < -_OFFSET or k >= _OFFSET:
        return -1
    return pack_key(i, j, k)


@nb.njit(cache=True, inline="always")
def _voxel_slot(
    table: npt.NDArray[np.int64], tmask: int, key: int, n_vox: int, sums: npt.NDArray[np.float64]
) -> tuple[int, int]:
    """(voxel index of ``key``, voxel count): found by linear probing in the open-addressing
    ``table`` (rows ``key, voxel``; −1 = empty), or inserted as voxel ``n_vox`` with zeroed sums."""
    s = _slot_hash(key, tmask)
    while True:
        kk = table[s, 0]
        if kk == key:
            return table[s, 1], n_vox
        if kk == -1:
            table[s, 0] = key
            table[s, 1] = n_vox
            sums[n_vox, 0] = 0.0
            sums[n_vox, 1] = 0.0
            sums[n_vox, 2] = 0.0
            sums[n_vox, 3] = 0.0
            return n_vox, n_vox + 1
        s = (s + 1) & tmask


@nb.njit(cache=True, nogil=True)
def _grow(table: npt.NDArray[np.int64]) -> npt.NDArray[np.int64]:
    """The [key, voxel] table rehashed into one twice as large."""
    size = 2 * table.shape[0]
    tmask = size - 1
    out = np.full((size, 2), -1, dtype=np.int64)
    for t in range(table.shape[0]):
        key = table[t, 0]
        if key == -1:
            continue
        s = _slot_hash(key, tmask)
        while out[s, 0] != -1:
            s = (s + 1) & tmask
        out[s, 0] = key
        out[s, 1] = table[t, 1]
    return out


@nb.njit(cache=True, nogil=True)
def _grow_sums(sums: npt.NDArray[np.float64], rows: int, used: int) -> npt.NDArray[np.float64]:
    """The per-voxel accumulators with room for ``rows`` voxels (the first ``used`` kept)."""
    out = np.empty((rows, 4), dtype=np.float64)
    out[:used] = sums[:used]
    return out


@nb.njit(cache=True, nogil=True)
def _fill(
    table: npt.NDArray[np.int64],
    keys: npt.NDArray[np.int64],
    flat: npt.NDArray[np.float32],
    start: int,
    n_vox: int,
    sums: npt.NDArray[np.float64],
    point_voxel: npt.NDArray[np.int32],
    bounds: npt.NDArray[np.float64],
    band: npt.NDArray[np.int32],
    n_band: int,
    list_band: bool | np.bool_,
) -> tuple[int, int, int]:
    """Hash the points from ``start`` on into ``table`` until it is half full; returns the next
    point, the number of voxels and of band (ground and obstacle) points listed in ``band``
    (only with ``list_band``). ``sums`` has room for half the table plus two voxels.
    (A separate function: a table replaced inside the loop would cost the loop its registers.)"""
    n = keys.shape[0]
    size = table.shape[0]
    tmask = size - 1
    for p in range(start, n):
        key = keys[p]
        if key < 0:
            point_voxel[p] = -1
            if key == _GROUND_KEY:
                if list_band:
                    band[n_band] = p
                n_band += 1
                x = flat[3 * p]
                y = flat[3 * p + 1]
                bounds[0] = min(bounds[0], x)
                bounds[1] = min(bounds[1], y)
                bounds[2] = max(bounds[2], x)
                bounds[3] = max(bounds[3], y)
            continue
        v, n_vox = _voxel_slot(table, tmask, key, n_vox, sums)
        point_voxel[p] = v
        if list_band:
            band[n_band] = p
        n_band += 1
        x = flat[3 * p]
        y = flat[3 * p + 1]
        sums[v, 0] += x
        sums[v, 1] += y
        sums[v, 2] += flat[3 * p + 2]
        sums[v, 3] += 1.0
        bounds[0] = min(bounds[0], x)
        bounds[1] = min(bounds[1], y)
        bounds[2] = max(bounds[2], x)
        bounds[3] = max(bounds[3], y)
        if 2 * n_vox > size:
            return p + 1, n_vox, n_band
    return n, n_vox, n_band


@nb.njit(cache=True, nogil=True)
def _centroids(
    sums: npt.NDArray[np.float64], n_vox: int, min_points: int
) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.float32], npt.NDArray[np.int32]]:
    """Raw voxel → kept row (−1 for voxels under ``min_points``), the kept centroids and counts."""
    keep = np.empty(n_vox, dtype=np.int64)
    kept = 0
    for v in range(n_vox):
        if sums[v, 3] >= min_points:
            keep[v] = kept
            kept += 1
        else:
            keep[v] = -1
    centroids = np.empty((kept, 3), dtype=np.float32)
    counts = np.empty(kept, dtype=np.int32)
    for v in range(n_vox):
        r = keep[v]
        if r >= 0:
            c = sums[v, 3]
            centroids[r, 0] = sums[v, 0] / c
            centroids[r, 1] = sums[v, 1] / c
            centroids[r, 2] = sums[v, 2] / c
            counts[r] = np.int32(c)
    return keep, centroids, counts


@nb.njit(cache=True, nogil=True)
def _accumulate(
    keys: npt.NDArray[np.int64],
    flat: npt.NDArray[np.float32],
    guess: int,
    n_keyed: int,
    min_points: int,
    list_band: bool = True,
) -> tuple[
    npt.NDArray[np.int32],
    npt.NDArray[np.float32],
    npt.NDArray[np.int32],
    npt.NDArray[np.int64],
    npt.NDArray[np.float64],
    npt.NDArray[np.int32],
]:
    """Voxel id per point (raw, −1 for unselected), kept centroids and counts, raw → kept map,
    the x, y bounds [xmin, ymin, xmax, ymax] of the selected (key ≥ 0) and ground (key −2)
    points, and the indices of those points in order, in one pass over the points (``flat``: the (N, 3) points raveled).

    The [key, voxel] table (one cache line per probe) starts at 2 × ``guess`` slots and is
    rehashed into one twice as large whenever it is half full; the per-voxel sums grow with it
    (memory follows the voxels, not the points). ``n_keyed`` (the number of keys ≥ 0) bounds
    the number of voxels. Without ``list_band`` the point list is not kept (empty)."""
    n = keys.shape[0]
    size = 64
    while size < 2 * guess:
        size *= 2
    table = np.full((size, 2), -1, dtype=np.int64)
    # x, y, z sums and count per voxel, rows set when used; _fill returns once 2 n_vox > size
    sums = np.empty((min(size // 2 + 2, max(n_keyed, 1)), 4), dtype=np.float64)
    point_voxel = np.empty(n, dtype=np.int32)
    bounds = np.array([np.inf, np.inf, -np.inf, -np.inf])
    band = np.empty(n if list_band else 0, dtype=np.int32)
    p = np.int64(0)  # typed, not literals: a literal argument compiles a kernel twice
    n_vox = np.int64(0)
    n_band = np.int64(0)
    while p < n:
        p, n_vox, n_band = _fill(
            table, keys, flat, p, n_vox, sums, point_voxel, bounds, band, n_band, np.bool_(list_band)
        )
        if p < n:
            table = _grow(table)
            sums = _grow_sums(sums, min(table.shape[0] // 2 + 2, max(n_keyed, 1)), n_vox)
    keep, centroids, counts = _centroids(sums, n_vox, min_points)
    return point_voxel, centroids, counts, keep, bounds, band[: n_band if list_band else 0]


# ---------------------------------------------------------------- plain voxel grid


@nb.njit(cache=True, nogil=True)
def _fill_xyz(
    table: npt.NDArray[np.int64],
    flat: npt.NDArray[np.float32],
    mask: npt.NDArray[np.bool_],
    use_mask: bool,
    ix: float,
    iy: float,
    iz: float,
    start: int,
    n_vox: int,
    sums: npt.NDArray[np.float64],
    point_voxel: npt.NDArray[np.int32],
) -> tuple[int, int]:
    """``_fill`` for the plain voxel grid with each point's key computed on the way (no per-point
    key array); returns the next point and the number of voxels."""
    n = point_voxel.shape[0]
    size = table.shape[0]
    tmask = size - 1
    for p in range(start, n):
        point_voxel[p] = -1
        if use_mask and not mask[p]:
            continue
        x = flat[3 * p]
        y = flat[3 * p + 1]
        z = flat[3 * p + 2]
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
            continue
        key = _voxel_key(x, y, z, ix, iy, iz)
        if key < 0:
            continue
        v, n_vox = _voxel_slot(table, tmask, key, n_vox, sums)
        point_voxel[p] = v
        sums[v, 0] += x
        sums[v, 1] += y
        sums[v, 2] += z
        sums[v, 3] += 1.0
        if 2 * n_vox > size:
            return p + 1, n_vox
    return n, n_vox


@nb.njit(cache=True, nogil=True)
def _accumulate_xyz(
    flat: npt.NDArray[np.float32],
    mask: npt.NDArray[np.bool_],
    use_mask: bool,
    ix: float,
    iy: float,
    iz: float,
    guess: int,
    n_keyed: int,
    min_points: int,
) -> tuple[npt.NDArray[np.int32], npt.NDArray[np.float32], npt.NDArray[np.int32], npt.NDArray[np.int64]]:
    """``_accumulate`` without the per-point keys: voxel per point, kept centroids and counts,
    raw → kept map. Memory beyond ``point_voxel`` follows the number of voxels."""
    n = flat.shape[0] // 3
    size = 64
    while size < 2 * guess:
        size *= 2
    table = np.full((size, 2), -1, dtype=np.int64)
    sums = np.empty((min(size // 2 + 2, max(n_keyed, 1)), 4), dtype=np.float64)
    point_voxel = np.empty(n, dtype=np.int32)
    p = np.int64(0)  # typed, not literals: a literal argument compiles a kernel twice
    n_vox = np.int64(0)
    while p < n:
        p, n_vox = _fill_xyz(table, flat, mask, use_mask, ix, iy, iz, p, n_vox, sums, point_voxel)
        if p < n:
            table = _grow(table)
            sums = _grow_sums(sums, min(table.shape[0] // 2 + 2, max(n_keyed, 1)), n_vox)
    keep, centroids, counts = _centroids(sums, n_vox, min_points)
    return point_voxel, centroids, counts, keep


@nb.njit(cache=True, nogil=True)
def _count_keyed(
    xyz: npt.NDArray[np.float32], mask: npt.NDArray[np.bool_], use_mask: bool, ix: float, iy: float, iz: float
) -> tuple[int, bool]:
    """How many selected finite points get a voxel key, and whether any index overflows."""
    m = 0
    overflow = False
    for p in range(xyz.shape[0]):
        if use_mask and not mask[p]:
            continue
        x = xyz[p, 0]
        y = xyz[p, 1]
        z = xyz[p, 2]
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
            continue
        if _voxel_key(x, y, z, ix, iy, iz) < 0:
            overflow = True
            continue
        m += 1
    return m, overflow


def _check_leaf(leaf: float | tuple[float, float, float], min_points: int) -> tuple[float, float, float]:
    lx, ly, lz = (leaf, leaf, leaf) if isinstance(leaf, (int, float)) else leaf
    if not all(math.isfinite(v) and v > 0 for v in (lx, ly, lz)):
        raise KernelLimitError(f"voxel leaf sizes must be positive metres, got {(lx, ly, lz)}")
    if min_points < 1:
        raise KernelLimitError(f"min_points per voxel must be >= 1, got {min_points}")
    return float(lx), float(ly), float(lz)


def _overflow_error(leaf: tuple[float, float, float]) -> KernelLimitError:
    return KernelLimitError(
        f"leaf size {leaf} m is too small for the cloud's extent (integer voxel indices "
        "would overflow); crop the cloud or use larger leaves"
    )


#: voxels the plain voxel grid's hash table is sized for at first (it doubles when half full)
_TABLE_START = 1 << 16


def voxelize(
    xyz: npt.NDArray[np.float32],
    leaf: float | tuple[float, float, float],
    *,
    min_points: int = 1,
    mask: npt.NDArray[np.bool_] | None = None,
) -> Voxels:
    """Downsample to voxel centroids (voxels aligned to the cloud frame's origin and axes).

    Args:
        xyz: (N, 3) points, m; non-finite rows are skipped.
        leaf: voxel edge, m, one value or (x, y, z).
        min_points: voxels with fewer points are dropped (PCL's minimum points per voxel).
        mask: optional (N,) selection of the points to use.

    Voxels are numbered in the order their first point appears.
    """
    lx, ly, lz = _check_leaf(leaf, min_points)
    m = np.ascontiguousarray(mask, dtype=np.bool_) if mask is not None else np.empty(0, np.bool_)
    pts = np.ascontiguousarray(xyz, dtype=np.float32)
    ix, iy, iz = 1.0 / lx, 1.0 / ly, 1.0 / lz
    n_sel, overflow = _count_keyed(pts, m, mask is not None, ix, iy, iz)
    if overflow:
        raise _overflow_error((lx, ly, lz))
    # keys computed on the way and a hash table that starts small and doubles as voxels appear:
    # beyond point_voxel (4 bytes a point), memory follows the voxels
    guess = min(n_sel // 2, _TABLE_START)
    pv, cent, counts, keep = _accumulate_xyz(
        pts.reshape(-1), m, mask is not None, ix, iy, iz, guess, n_sel, min_points
    )
    if min_points > 1:
        sel = pv >= 0
        pv[sel] = keep[pv[sel]]
    return Voxels(cent, counts, pv)


# ---------------------------------------------------------------- fused filter + ground cut + voxel grid


class BandFilter(NamedTuple):
    """Which points ``classify_voxelize`` keeps and how it labels them (metres, z-up frame).

    Attributes:
        origin: (3,) sensor position the ranges are measured from.
        axis: (3,) unit viewing axis for forward depth, or all zeros for Euclidean range.
        depth_min, depth_max: kept interval of forward depth (or of Euclidean range).
        range_min, range_max: kept interval of Euclidean range (the shared min/max_range).
        ground_z: height of the ground plane.
        ground_tolerance: points with |z − ground_z| ≤ this are ground.
        max_height: points higher than this above ground are ignored (clearance band).
        ground_max_height: with per-point ``traversable`` flags, a traversable point up to
            this high above ground is ground (see ``classify_voxelize``).
    """

    origin: tuple[float, float, float]
    axis: tuple[float, float, float]
    depth_min: float
    depth_max: float
    range_min: float
    range_max: float
    ground_z: float
    ground_tolerance: float
    max_height: float
    ground_max_height: float = math.inf


class BandVoxels(NamedTuple):
    """Result of ``classify_voxelize``.

    Attributes:
        labels: (N,) uint8 ``PointLabel``: INVALID, GROUND, OBSTACLE (voxelized) or
            IGNORED (out of range, below the ground band or above the clearance band).
        point_voxel: (N,) int32 raw voxel id of each obstacle point, −1 for the others.
        voxel_kept: (V,) int64 raw voxel id → row of ``centroids``, −1 for voxels with
            fewer than ``min_points`` points.
        centroids: (M, 3) float32 centroids of the kept voxels (cloud frame), m.
        counts: (M,) int32 points per kept voxel.
        lo, hi: (2,) float64 x, y bounds of the ground and obstacle points, m (inf / −inf if none).
        n_finite, n_ground, n_obstacle: numbers of finite, ground and obstacle points.
        band: (n_ground + n_obstacle,) int32 indices of the ground and obstacle points, ascending
            (None: not listed).
    """

    labels: npt.NDArray[np.uint8]
    point_voxel: npt.NDArray[np.int32]
    voxel_kept: npt.NDArray[np.int64]
    centroids: npt.NDArray[np.float32]
    counts: npt.NDArray[np.int32]
    lo: npt.NDArray[np.float64]
    hi: npt.NDArray[np.float64]
    n_finite: int
    n_ground: int
    n_obstacle: int
    band: npt.NDArray[np.int32] | None = None


@nb.njit(cache=True, nogil=True, error_model="numpy")
def _band_labels(
    flat: npt.NDArray[np.float32], f: npt.NDArray[np.float64], trav: npt.NDArray[np.uint8], use_trav: bool
) -> npt.NDArray[np.uint8]:
    """PointLabel of every point by the range filter, ground cut and clearance band, branch-free
    so that the loop vectorizes (``flat``: the (N, 3) points raveled; ``f``: the filter numbers
    of ``classify_voxelize``). With ``use_trav``, ground is decided per point by ``trav``:
    1 = traversable (ground up to f[25] above ground_z), 0 = steep (never ground), 2 = unknown
    (the plane test)."""
    ox, oy, oz = f[0], f[1], f[2]
    ax, ay, az = f[3], f[4], f[5]
    euclid = ax == 0.0 and ay == 0.0 and az == 0.0
    dmin, dmax = f[6], f[7]
    if euclid:
        dmin = dmin * dmin if dmin > 0 else -1.0
        dmax = dmax * dmax
    rmin2 = f[8] * f[8] if f[8] > 0 else -1.0
    rmax2 = f[9] * f[9]
    g_lo = f[10] - f[11]
    g_hi = f[10] + f[11]
    top = f[10] + f[12]
    g_flat = f[10] + f[25]
    fe = 0.0 if euclid else 1.0
    n = flat.shape[0] // 3
    labels = np.empty(n, dtype=np.uint8)
    for p in range(n):
        x = np.float64(flat[3 * p])
        y = np.float64(flat[3 * p + 1])
        z = np.float64(flat[3 * p + 2])
        finite = (abs(x) < np.inf) & (abs(y) < np.inf) & (abs(z) < np.inf)
        dx = x - ox
        dy = y - oy
        dz = z - oz
        r2 = dx * dx + dy * dy + dz * dz
        d = fe * (dx * ax + dy * ay + dz * az) + (1.0 - fe) * r2
        keep = (d >= dmin) & (d <= dmax) & (r2 >= rmin2) & (r2 <= rmax2) & (z <= top) & (z >= g_lo)
        if use_trav:
            t = trav[p]
            ground = keep & (((t == 1) & (z <= g_flat)) | ((t == 2) & (z <= g_hi)))
        else:
            ground = keep & (z <= g_hi)
        obstacle = keep & ~ground
        # INVALID 0, GROUND 1, OBSTACLE 2, IGNORED 3
        labels[p] = np.uint8(finite) * (np.uint8(3) - np.uint8(2) * np.uint8(ground) - np.uint8(obstacle))
    return labels


@nb.njit(cache=True, nogil=True, error_model="numpy")
def _band_keys(
    labels: npt.NDArray[np.uint8],
    flat: npt.NDArray[np.float32],
    f: npt.NDArray[np.float64],
    inv: npt.NDArray[np.float64],
) -> npt.NDArray[np.int64]:
    """Voxel key of every obstacle point on the lattice (f[13:25]; ``inv`` = 1 / leaf), −2 for
    ground points, −1 for the others, branch-free (it vectorizes: for clouds that are mostly
    obstacle). An obstacle point whose voxel index would overflow is relabelled IGNORED."""
    vo0, vo1, vo2 = f[13], f[14], f[15]
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = (
        f[16],
        f[17],
        f[18],
        f[19],
        f[20],
        f[21],
        f[22],
        f[23],
        f[24],
    )
    ix, iy, iz = inv[0], inv[1], inv[2]
    lim = float(_OFFSET)
    n = labels.shape[0]
    keys = np.empty(n, dtype=np.int64)
    for p in range(n):
        qx = np.float64(flat[3 * p]) - vo0
        qy = np.float64(flat[3 * p + 1]) - vo1
        qz = np.float64(flat[3 * p + 2]) - vo2
        u = math.floor(min(max((r00 * qx + r01 * qy + r02 * qz) * ix, -_BIG), _BIG))
        v = math.floor(min(max((r10 * qx + r11 * qy + r12 * qz) * iy, -_BIG), _BIG))
        w = math.floor(min(max((r20 * qx + r21 * qy + r22 * qz) * iz, -_BIG), _BIG))
        inside = (u >= -lim) & (u < lim) & (v >= -lim) & (v < lim) & (w >= -lim) & (w < lim)
        lab = labels[p]
        obstacle = lab == _OBSTACLE
        key = ((np.int64(u) + _OFFSET) << 42) | ((np.int64(v) + _OFFSET) << 21) | (np.int64(w) + _OFFSET)
        keys[p] = key if obstacle & inside else (_GROUND_KEY if lab == _GROUND else np.int64(-1))
        labels[p] = np.uint8(_IGNORED) if obstacle & ~inside else lab
    return keys


@nb.njit(cache=True, nogil=True)
def _unlabelled(word: np.uint64) -> bool:
    """True when none of the eight uint8 labels packed in ``word`` is GROUND (1) or OBSTACLE (2):
    every byte is INVALID (0) or IGNORED (3), i.e. its two low bits are equal."""
    return bool((word ^ (word >> np.uint64(1))) & np.uint64(0x0101010101010101) == 0)


@nb.njit(cache=True, nogil=True, error_model="numpy")
def _fill_labelled(
    table: npt.NDArray[np.int64],
    labels: npt.NDArray[np.uint8],
    words: npt.NDArray[np.uint64],
    flat: npt.NDArray[np.float32],
    f: npt.NDArray[np.float64],
    inv: npt.NDArray[np.float64],
    start: int,
    n_vox: int,
    sums: npt.NDArray[np.float64],
    point_voxel: npt.NDArray[np.int32],
    bounds: npt.NDArray[np.float64],
    band: npt.NDArray[np.int32],
    n_band: int,
) -> tuple[int, int, int]:
    """``_fill`` from the labels: the voxel key is computed for the obstacle points only (for
    clouds that are mostly not obstacle); overflowing obstacle points are relabelled IGNORED."""
    vo0, vo1, vo2 = f[13], f[14], f[15]
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = (
        f[16],
        f[17],
        f[18],
        f[19],
        f[20],
        f[21],
        f[22],
        f[23],
        f[24],
    )
    ix, iy, iz = inv[0], inv[1], inv[2]
    n = labels.shape[0]
    size = table.shape[0]
    tmask = size - 1
    p = start
    while p < n:
        if p % 8 == 0 and p + 8 <= n and _unlabelled(words[p // 8]):
            p += 8  # eight points neither ground nor obstacle: skipped in one test
            continue
        q = p
        lab = labels[q]
        p += 1
        if lab != _OBSTACLE:
            if lab == _GROUND:
                band[n_band] = q
                n_band += 1
                x = flat[3 * q]
                y = flat[3 * q + 1]
                bounds[0] = min(bounds[0], x)
                bounds[1] = min(bounds[1], y)
                bounds[2] = max(bounds[2], x)
                bounds[3] = max(bounds[3], y)
            continue
        x = flat[3 * q]
        y = flat[3 * q + 1]
        z = flat[3 * q + 2]
        qx = np.float64(x) - vo0
        qy = np.float64(y) - vo1
        qz = np.float64(z) - vo2
        u = math.floor(min(max((r00 * qx + r01 * qy + r02 * qz) * ix, -_BIG), _BIG))
        v = math.floor(min(max((r10 * qx + r11 * qy + r12 * qz) * iy, -_BIG), _BIG))
        w = math.floor(min(max((r20 * qx + r21 * qy + r22 * qz) * iz, -_BIG), _BIG))
        if not (-_OFFSET <= u < _OFFSET and -_OFFSET <= v < _OFFSET and -_OFFSET <= w < _OFFSET):
            labels[q] = _IGNORED
            continue
        key = ((np.int64(u) + _OFFSET) << 42) | ((np.int64(v) + _OFFSET) << 21) | (np.int64(w) + _OFFSET)
        vv, n_vox = _voxel_slot(table, tmask, key, n_vox, sums)
        point_voxel[q] = vv
        band[n_band] = q
        n_band += 1
        sums[vv, 0] += x
        sums[vv, 1] += y
        sums[vv, 2] += z
        sums[vv, 3] += 1.0
        bounds[0] = min(bounds[0], x)
        bounds[1] = min(bounds[1], y)
        bounds[2] = max(bounds[2], x)
        bounds[3] = max(bounds[3], y)
        if 2 * n_vox > size:
            return p, n_vox, n_band
    return n, n_vox, n_band


@nb.njit(cache=True, nogil=True)
def _accumulate_labelled(
    labels: npt.NDArray[np.uint8],
    words: npt.NDArray[np.uint64],
    flat: npt.NDArray[np.float32],
    f: npt.NDArray[np.float64],
    inv: npt.NDArray[np.float64],
    guess: int,
    n_keyed: int,
    min_points: int,
) -> tuple[
    npt.NDArray[np.int32],
    npt.NDArray[np.float32],
    npt.NDArray[np.int32],
    npt.NDArray[np.int64],
    npt.NDArray[np.float64],
    npt.NDArray[np.int32],
]:
    """``_accumulate`` with the voxel keys computed on the way (``_fill_labelled``)."""
    n = labels.shape[0]
    size = 64
    while size < 2 * guess:
        size *= 2
    table = np.full((size, 2), -1, dtype=np.int64)
    sums = np.empty((min(size // 2 + 2, max(n_keyed, 1)), 4), dtype=np.float64)  # grows with the table
    point_voxel = np.full(n, -1, dtype=np.int32)
    bounds = np.array([np.inf, np.inf, -np.inf, -np.inf])
    band = np.empty(n, dtype=np.int32)
    p = np.int64(0)  # typed, not literals: a literal argument compiles a kernel twice
    n_vox = np.int64(0)
    n_band = np.int64(0)
    while p < n:
        p, n_vox, n_band = _fill_labelled(
            table, labels, words, flat, f, inv, p, n_vox, sums, point_voxel, bounds, band, n_band
        )
        if p < n:
            table = _grow(table)
            sums = _grow_sums(sums, min(table.shape[0] // 2 + 2, max(n_keyed, 1)), n_vox)
    keep, centroids, counts = _centroids(sums, n_vox, min_points)
    return point_voxel, centroids, counts, keep, bounds, band[:n_band]


def classify_voxelize(
    xyz: npt.NDArray[np.float32],
    leaf: float | tuple[float, float, float],
    band: BandFilter,
    *,
    frame: VoxelFrame = CLOUD_FRAME,
    min_points: int = 1,
    traversable: npt.NDArray[np.uint8] | None = None,
) -> BandVoxels:
    """Range filter, ground cut, clearance band and voxel grid over the points.

    A finite point is kept when its forward depth ``(p − origin) · axis`` (or its
    Euclidean range, when ``axis`` is zero) lies in [depth_min, depth_max], its
    Euclidean range in [range_min, range_max], and its height above ground
    ``h = z − ground_z`` in [−ground_tolerance, max_height]; kept points with
    ``h ≤ ground_tolerance`` are ground, the others obstacle points, which are
    voxelized as ``voxelize`` does (PCL VoxelGrid semantics) on the lattice
    ``frame`` (default: the cloud frame); centroids are in the cloud frame.

    ``traversable`` (N,) replaces the ground test: 1 = a traversable surface (e.g. by its
    normal), ground when ``h ≤ ground_max_height``; 0 = steep, an obstacle point; 2 = not
    known, the plane test above. The range and band limits apply as before.
    """
    lx, ly, lz = _check_leaf(leaf, min_points)
    f = np.array(
        [
            *band.origin,
            *band.axis,
            band.depth_min,
            band.depth_max,
            band.range_min,
            band.range_max,
            band.ground_z,
            band.ground_tolerance,
            band.max_height,
            *frame.origin,
            *(v for row in frame.axes for v in row),
            band.ground_max_height,
        ],
        dtype=np.float64,
    )
    pts = np.ascontiguousarray(xyz, dtype=np.float32).reshape(-1, 3)
    if traversable is not None and np.shape(traversable) != (len(pts),):
        raise ValueError(f"traversable has shape {np.shape(traversable)}, the cloud has {len(pts)} points")
    trav = np.empty(0, np.uint8) if traversable is None else np.ascontiguousarray(traversable, dtype=np.uint8)
    flat = pts.reshape(-1)
    labels = _band_labels(flat, f, trav, traversable is not None)
    n_obstacle = int(np.count_nonzero(labels == _OBSTACLE))
    inv = np.array([1.0 / lx, 1.0 / ly, 1.0 / lz])
    if 8 * n_obstacle < len(labels):  # few obstacle points: keys only for them, on the way
        words = labels[: len(labels) - len(labels) % 8].view(np.uint64)  # eight labels per test
        pv, cent, counts, keep, bounds, listed = _accumulate_labelled(
            labels, words, flat, f, inv, n_obstacle // 4, n_obstacle, min_points
        )
    else:  # mostly obstacle: all keys in one vectorized pass first
        keys = _band_keys(labels, flat, f, inv)
        # a camera frame's obstacle points fill about one voxel in 2.5: no table growth on the way
        pv, cent, counts, keep, bounds, listed = _accumulate(
            keys, flat, n_obstacle // 2, n_obstacle, min_points
        )
    n_finite = len(labels) - int(np.count_nonzero(labels == _INVALID))
    n_obstacle = int(counts.sum()) if min_points == 1 else int(np.count_nonzero(labels == _OBSTACLE))
    n_ground = len(listed) - n_obstacle  # ground and obstacle points are listed (overflows are not)
    return BandVoxels(
        labels,
        pv,
        keep,
        cent,
        counts,
        bounds[:2].copy(),
        bounds[2:].copy(),
        n_finite,
        n_ground,
        n_obstacle,
        listed,
    )
