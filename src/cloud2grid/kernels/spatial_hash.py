"""A hashed uniform grid over 3D points for fixed-radius neighbour search.

``build(xyz, cell)`` buckets points into cubic cells of edge ``cell`` (m) and
returns a ``CellHash``: an open-addressing table from packed cell keys to
buckets, and the point indices sorted by bucket. Kernels find the points of
a cell with ``bucket_of`` + ``starts``; scanning the 27 cells around a point
covers every neighbour within ``cell`` metres. Build is O(N), no sorting.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba as nb
import numpy as np
import numpy.typing as npt

from cloud2grid.kernels import KernelLimitError

__all__ = ["CellHash", "bucket_of", "build", "pack_key"]

_BITS = 21
_OFFSET = 1 << (_BITS - 1)  # cell coordinates must lie in [-2^20, 2^20)
_MASK = (1 << _BITS) - 1
_EMPTY = np.int64(-1)


class CellHash(NamedTuple):
    """Arrays of a built hash (all numpy, usable inside numba kernels).

    Attributes:
        table_keys: (T,) packed cell key per table slot, −1 where empty (T a power of two).
        table_bucket: (T,) bucket index per table slot.
        starts: (B + 1,) bucket b holds ``order[starts[b]:starts[b + 1]]``.
        order: (M,) indices of the hashed points, grouped by bucket.
        cell_ijk: (N, 3) integer cell of every input point (undefined where not hashed).
        point_bucket: (N,) bucket of every input point, −1 for non-finite / masked points.
        inv_cell: 1 / cell edge, 1/m.
    """

    table_keys: npt.NDArray[np.int64]
    table_bucket: npt.NDArray[np.int64]
    starts: npt.NDArray[np.int64]
    order: npt.NDArray[np.int64]
    cell_ijk: npt.NDArray[np.int64]
    point_bucket: npt.NDArray[np.int64]
    inv_cell: float


@nb.njit(cache=True, inline="always")
def pack_key(i: int, j: int, k: int) -> int:
    """One int64 from three cell coordinates (each within ±2^20)."""
    return ((i + _OFFSET) << (2 * _BITS)) | ((j + _OFFSET) << _BITS) | (k + _OFFSET)


_M1 = np.uint64(0xFF51AFD7ED558CCD)
_M2 = np.uint64(0xC4CEB9FE1A85EC53)
_S33 = np.uint64(33)


@nb.njit(cache=True, inline="always")
def _slot_hash(key: int, mask: int) -> int:
    """Table slot of a key: the murmur3 64-bit finalizer, in unsigned arithmetic."""
    h = np.uint64(key)
    h ^= h >> _S33
    h *= _M1
    h ^= h >> _S33
    h *= _M2
    h ^= h >> _S33
    return np.int64(h & np.uint64(mask))  # type: ignore[no-any-return]


@nb.njit(cache=True)
def bucket_of(table_keys: npt.NDArray[np.int64], table_bucket: npt.NDArray[np.int64], key: int) -> int:
    """The bucket of a packed cell key, −1 when the cell holds no point."""
    mask = table_keys.shape[0] - 1
    s = _slot_hash(key, mask)
    while True:
        k = table_keys[s]
        if k == key:
            return table_bucket[s]  # type: ignore[no-any-return]
        if k == -1:
            return -1
        s = (s + 1) & mask


@nb.njit(cache=True, nogil=True)
def _build(
    xyz: npt.NDArray[np.float32], mask: npt.NDArray[np.bool_], use_mask: bool, inv: float
) -> tuple[
    npt.NDArray[np.int64],
    npt.NDArray[np.int64],
    npt.NDArray[np.int64],
    npt.NDArray[np.int64],
    npt.NDArray[np.int64],
    npt.NDArray[np.int64],
    bool,
]:
    n = xyz.shape[0]
    size = 1
    while size < 2 * n + 2:
        size *= 2
    tmask = size - 1
    table_keys = np.full(size, -1, dtype=np.int64)
    table_bucket = np.empty(size, dtype=np.int64)
    ijk = np.zeros((n, 3), dtype=np.int64)
    point_bucket = np.full(n, -1, dtype=np.int64)
    counts = np.zeros(n + 1, dtype=np.int64)
    n_buckets = 0
    overflow = False
    for p in range(n):
        if use_mask and not mask[p]:
            continue
        x, y, z = xyz[p, 0], xyz[p, 1], xyz[p, 2]
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
            continue
        i = math.floor(x * inv)
        j = math.floor(y * inv)
        k = math.floor(z * inv)
        if not (-_OFFSET <= i < _OFFSET and -_OFFSET <= j < _OFFSET and -_OFFSET <= k < _OFFSET):
            overflow = True
            continue
        ijk[p, 0], ijk[p, 1], ijk[p, 2] = i, j, k
        key = pack_key(i, j, k)
        s = _slot_hash(key, tmask)
        while True:
            kk = table_keys[s]
            if kk == key:
                b = table_bucket[s]
                break
            if kk == -1:
                table_keys[s] = key
                table_bucket[s] = n_buckets
                b = n_buckets
                n_buckets += 1
                break
            s = (s + 1) & tmask
        point_bucket[p] = b
        counts[b + 1] += 1
    starts = np.empty(n_buckets + 1, dtype=np.int64)
    starts[0] = 0
    for b in range(n_buckets):
        starts[b + 1] = starts[b] + counts[b + 1]
    fill = starts[:-1].copy()
    order = np.empty(starts[n_buckets], dtype=np.int64)
    for p in range(n):
        b = point_bucket[p]
        if b >= 0:
            order[fill[b]] = p
            fill[b] += 1
    return table_keys, table_bucket, starts, order, ijk, point_bucket, overflow


def build(xyz: npt.NDArray[np.float32], cell: float, mask: npt.NDArray[np.bool_] | None = None) -> CellHash:
    """Hash the finite points (those with ``mask`` True, if given) into cubic cells of edge ``cell`` m."""
    if not (math.isfinite(cell) and cell > 0):
        raise KernelLimitError(f"neighbour-search cell size must be a positive number of metres, got {cell}")
    inv = 1.0 / cell
    m = np.ascontiguousarray(mask, dtype=np.bool_) if mask is not None else np.empty(0, np.bool_)
    keys, bucket, starts, order, ijk, pb, overflow = _build(
        np.ascontiguousarray(xyz, dtype=np.float32), m, mask is not None, inv
    )
    if overflow:
        raise KernelLimitError(
            f"cell size {cell} m is too small for the cloud's extent (more than 2^20 cells from the origin); "
            "crop the cloud or use a larger radius"
        )
    return CellHash(keys, bucket, starts, order, ijk, pb, inv)
