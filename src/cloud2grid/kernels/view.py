"""Field-of-view kernels: which directions a scan had rays in (arrays in, arrays out).

The sensor's directions are binned by azimuth in its body axes (x forward, y left, z up) with a
pseudo-angle in [0, 4) — the "diamond angle" dy / (|dx| + |dy|) per quadrant, increasing with
atan2(dy, dx), no trigonometry per point — and each bin keeps the lowest and highest elevation of
the returns in it, as dz / (|dx| + |dy|) (increasing with the elevation at a given azimuth; the
same measure is used for the query, so no square root either). ``view_span`` accumulates a cloud or
a chunk (min / max: chunks merge exactly); ``in_view`` tells whether a world direction lies inside
the span — the sensor looked there, whether or not a return came back (ground outside a camera's
frustum was never looked at).
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np
import numpy.typing as npt

__all__ = ["in_view", "view_span"]

F32 = npt.NDArray[np.float32]
F64 = npt.NDArray[np.float64]


@nb.njit(cache=True, inline="always")
def _bin_of(dx: float, dy: float, inv: float, nbins: int) -> int:
    """Azimuth bin of (dx, dy), ``inv`` = 1 / (|dx| + |dy|): the diamond angle in [0, 4) scaled."""
    if dy >= 0.0:
        p = dy * inv if dx >= 0.0 else 1.0 - dx * inv
    else:
        p = 2.0 - dy * inv if dx < 0.0 else 3.0 + dx * inv
    b = int(p * (nbins / 4.0))
    return min(max(b, 0), nbins - 1)


@nb.njit(cache=True, nogil=True)
def _view_span(xyz: F32, rot: F64, ox: float, oy: float, oz: float, lo: F64, hi: F64) -> None:
    nbins = lo.shape[0]
    r00, r01, r02 = rot[0, 0], rot[0, 1], rot[0, 2]  # in registers (the stores below may alias rot)
    r10, r11, r12 = rot[1, 0], rot[1, 1], rot[1, 2]
    r20, r21, r22 = rot[2, 0], rot[2, 1], rot[2, 2]
    for n in range(xyz.shape[0]):
        px = xyz[n, 0] - ox
        py = xyz[n, 1] - oy
        pz = xyz[n, 2] - oz
        dx = r00 * px + r10 * py + r20 * pz  # Rᵀ (p − o): body axes
        dy = r01 * px + r11 * py + r21 * pz
        dz = r02 * px + r12 * py + r22 * pz
        l1 = abs(dx) + abs(dy)
        if not (l1 > 1e-9 and math.isfinite(l1) and math.isfinite(dz)):  # NaN fails the first test
            continue
        inv = 1.0 / l1
        b = _bin_of(dx, dy, inv, nbins)
        e = dz * inv
        a = lo[b]  # select, not branch: the same values (e < lo, e > hi), no mispredictions
        lo[b] = e if e < a else a
        c = hi[b]
        hi[b] = e if e > c else c


def view_span(xyz: F32, pose: F64, lo: F64, hi: F64) -> None:
    """In place: widen the per-bin elevation spans ``lo`` / ``hi`` ((bins,) tan of the elevation;
    start at +inf / -inf) by the finite points of ``xyz`` ((N, 3), m) seen from the sensor at
    ``pose`` ((4, 4): the sensor's body axes in the cloud's frame)."""
    p = np.asarray(pose, dtype=np.float64)
    _view_span(
        np.ascontiguousarray(xyz, dtype=np.float32), np.ascontiguousarray(p[:3, :3]),
        float(p[0, 3]), float(p[1, 3]), float(p[2, 3]), lo, hi,
    )  # fmt: skip


@nb.njit(cache=True, inline="always")
def in_view(dx: float, dy: float, dz: float, rot: F64, lo: F64, hi: F64, margin: float) -> bool:
    """True when the world direction (dx, dy, dz) from the sensor (body axes ``rot``: (3, 3)) lies
    inside the scan's span: its azimuth bin and both neighbours hold returns and its elevation lies
    ``margin`` (rad) inside the bin's. Always True for an empty table (no field of view known)."""
    nbins = lo.shape[0]
    if nbins == 0:
        return True
    bx = rot[0, 0] * dx + rot[1, 0] * dy + rot[2, 0] * dz
    by = rot[0, 1] * dx + rot[1, 1] * dy + rot[2, 1] * dz
    bz = rot[0, 2] * dx + rot[1, 2] * dy + rot[2, 2] * dz
    l1 = abs(bx) + abs(by)
    if l1 < 1e-9:
        return False
    b = _bin_of(bx, by, 1.0 / l1, nbins)
    left = (b + nbins - 1) % nbins
    right = (b + 1) % nbins
    if not (lo[b] <= hi[b] and lo[left] <= hi[left] and lo[right] <= hi[right]):
        return False
    # elevations as angles over the L1 "radius" (a monotonic stand-in within a bin)
    el = math.atan(bz / l1)
    return math.atan(lo[b]) + margin <= el <= math.atan(hi[b]) - margin
