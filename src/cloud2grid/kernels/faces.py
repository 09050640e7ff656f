"""Scan-line faces: returns on a steep face near the ground, from the structure of a spinning LiDAR's
scan (arrays in, arrays out; no ring field and no organized cloud needed).

The beams are recovered from the elevation angle about the sensor, the columns from the azimuth:
the points are sorted into azimuth bins of ``_BIN`` degrees and by elevation inside each bin. A
point's *upper neighbour* is the return of the next beam up in the same column (the lowest
elevation at least ``_DEL_MIN`` above it, up to ``_DEL_MAX``, in its bin or the two beside it; of
that beam the nearest azimuth). Then (the classic inter-beam angle of Himmelsbach et al. 2010 and
Bogoslavskyi & Stachniss 2016, made into a step test):

* **Seed** — a point and its upper neighbour landing at nearly the same horizontal range
  (``atan(dz / |d range|)`` ≥ ``_THETA``, dz ≥ ``_DZ_MIN``, the upper one at most ``_BACK`` m
  nearer): two beams on one face. Up the column while the pairs stay steep, the last return must
  be the face's *level top seen at its edge*: the beam above it lands as high (``_LEVEL2`` plus
  ``_GRADE`` per metre between them: a sidewalk's cross-fall, a frame tilted a little) and its own
  beam stays within ``_LEVEL`` of its height for at least three returns on one side (``_SPAN`` m)
  — a curb's sidewalk, a step's tread; a top seen only further on may as well be a short steep bit
  and a gentle rise (a verge, an embankment) and is no face. The face, from the chain of steep
  pairs below up to the top, is at least ``hmin`` tall (a low road edge is no face).
* **Along the beam** — a beam that grazes a long face (a curb seen obliquely) crosses it with ONE
  return per column for a long stretch, sliding down the face from the top to the foot; only near
  the foot does the beam above land right past the edge (the seed). From every seed both ways
  along its beam, the returns are face points while the beam above them still lands on the top
  (within ``_TOP_TOL`` of the previous return's: a street's grade is followed), at least
  ``_BELOW`` and at most the seed's face height (+ ``_DZ_MIN``) under it, on the straight line of
  the face (``_LINE`` m, once ``_BASELINE`` m long) and without a jump (``_JUMP`` m between
  returns); gaps of up to ``_GAP`` degrees of azimuth are crossed.

Returned: the face points (the seeds' chains, their tops' edge returns and the points grown along
the beams). Cost: about 4 ms for the 68k low returns of a KITTI HDL-64 scan (one thread).
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np
import numpy.typing as npt

__all__ = ["scan_faces"]

F32 = npt.NDArray[np.float32]
B = npt.NDArray[np.bool_]

_BIN = 0.2  # azimuth bin, degrees
_DEL_MIN = 0.15  # the next beam up lies at least this higher, degrees
_DEL_MAX = 2.0  # ... and at most this
_SAME_BEAM = 0.1  # elevations this close are one beam (choosing among a bin's candidates), degrees
_EL_TOL = 0.12  # a beam's returns along azimuth keep their elevation within this, degrees
_THETA = 45.0  # a seed's two beams: steeper than this, degrees
_DZ_MIN = 0.03  # ... and this far apart in height, m
_FACE = 70.0  # two returns on the face itself: steeper than this (a curb, not a sloped verge), degrees
_LEVEL = 0.015  # a level top: its beam's returns within this of its height, m
_SPAN = 0.3  # ... over this far on one side, m
_LEVEL2 = 0.01  # the beam above the top lands this close to its height, m
_GRADE = 0.0175  # ... plus this much per metre between them (a 1° grade: a frame tilted a little)
_TOP_TOL = 0.02  # along the beam: the beam above stays on the seed's top within this, m
_BELOW = 0.015  # ... and the point at least this under the top, m
_LINE = 0.02  # off the face's line, m
_BASELINE = 0.2  # the line is checked once this long, m
_JUMP = 0.3  # between consecutive returns of a beam on the face, m
_GAP = 1.0  # azimuth gaps crossed along a beam, degrees
_MIN_RANGE = 0.5  # closer returns are left out, m
_BACK = 0.03  # the beam above lands at most this nearer than the one below on a face, m


@nb.njit(cache=True, inline="always")
def _atan2_deg(y: float, x: float) -> float:
    """atan2 in degrees to about 1e-5 rad (a minimax polynomial; libm's atan2 costs more than the
    whole rest of a point's work here, and only differences between nearby angles matter)."""
    ax = abs(x)
    ay = abs(y)
    mx = max(ax, ay)
    a = min(ax, ay) / mx if mx > 0.0 else 0.0
    q = a * a
    r = a * (0.9998660 + q * (-0.3302995 + q * (0.1801410 + q * (-0.0851330 + q * 0.0208351))))
    r = 1.5707963267948966 - r if ay > ax else r  # selects, no branches: the caller's loop vectorizes
    r = 3.141592653589793 - r if x < 0.0 else r
    r = -r if y < 0.0 else r
    return r * 57.29577951308232


@nb.njit(cache=True, inline="always")
def _lower_bound(el: F32, lo: int, hi: int, v: float) -> int:
    """First position in el[lo:hi] (ascending) with el >= v."""
    while lo < hi:
        mid = (lo + hi) >> 1
        if el[mid] < v:
            lo = mid + 1
        else:
            hi = mid
    return lo


@nb.njit(cache=True, inline="always")
def _nearest_el(el: F32, lo: int, hi: int, v: float) -> int:
    """Position in el[lo:hi] (ascending) of the value nearest v; -1 when empty."""
    if hi <= lo:
        return -1
    k = _lower_bound(el, lo, hi, v)
    if k >= hi:
        return hi - 1
    if k > lo and v - el[k - 1] < el[k] - v:
        return k - 1
    return k


@nb.njit(cache=True, inline="always")
def _steep(z: F32, rho: F32, a: int, b: int, tan_t: float) -> bool:
    """b (the beam above a) stands at least _DZ_MIN higher at nearly the same horizontal range, and
    not nearer than _BACK (a beam above landing in front of the one below hit something standing
    before the face: grass, clutter)."""
    dz = float(z[b] - z[a])
    dr = float(rho[b] - rho[a])
    return dz >= _DZ_MIN and dr >= -_BACK and dz >= tan_t * abs(dr)


@nb.njit(cache=True, inline="always")
def _next_on_beam(
    se: F32, start: npt.NDArray[np.int64], nbins: int, home: int, bb: int, step: int, el: float
) -> tuple[int, int]:
    """(bin, position in ``se``) of the next return on the beam at elevation ``el`` from azimuth bin
    ``bb`` in direction ``step`` (±1): the nearest elevation in the next bin that holds one within
    _EL_TOL; position -1 once the bins without one span more than _GAP or the walk is back at
    ``home`` (the bin it started from)."""
    miss = 0
    while True:
        bb = (bb + step) % nbins
        if bb == home:
            return bb, -1
        k = _nearest_el(se, start[bb], start[bb + 1], el)
        if k < 0 or abs(se[k] - el) > _EL_TOL:
            miss += 1
            if miss * _BIN > _GAP:
                return bb, -1
            continue
        return bb, k


@nb.njit(cache=True)
def _is_top(
    x: int, xyz: F32, up: npt.NDArray[np.int64], azb: npt.NDArray[np.int32], el: F32, se: F32,
    start: npt.NDArray[np.int64], order: npt.NDArray[np.int64], nbins: int,
) -> bool:  # fmt: skip
    """x lies on a level top: the beam above lands as high (_LEVEL2 + _GRADE per metre), and x's own
    beam stays within _LEVEL of its height for at least three returns over _SPAN m on one side."""
    z = xyz[:, 2]
    x2 = up[x]
    if x2 < 0:
        return False
    run = math.hypot(xyz[x2, 0] - xyz[x, 0], xyz[x2, 1] - xyz[x, 1])
    if abs(z[x2] - z[x]) > _LEVEL2 + _GRADE * run:
        return False
    for step in (-1, 1):
        bb = azb[x]
        prev = x
        good = 0
        while True:
            bb, k = _next_on_beam(se, start, nbins, azb[x], bb, step, el[prev])
            if k < 0:
                break
            c = order[k]
            if math.hypot(xyz[c, 0] - xyz[x, 0], xyz[c, 1] - xyz[x, 1]) > _SPAN:
                break
            if abs(z[c] - z[x]) > _LEVEL:
                good = -1
                break
            good += 1
            prev = c
        if good >= 3:
            return True
    return False


@nb.njit(cache=True)
def _scan_faces(xyz_all: F32, use: B, sx: float, sy: float, sz: float, hmin: float) -> B:
    out = np.zeros(xyz_all.shape[0], dtype=np.bool_)
    n = 0
    for i in range(xyz_all.shape[0]):
        n += 1 if use[i] else 0
    pick = np.empty(n, dtype=np.int64)  # the points used, compacted
    xyz = np.empty((n, 3), dtype=np.float32)
    k = 0
    for i in range(xyz_all.shape[0]):
        if use[i]:
            pick[k] = i
            xyz[k, 0] = xyz_all[i, 0]
            xyz[k, 1] = xyz_all[i, 1]
            xyz[k, 2] = xyz_all[i, 2]
            k += 1
    face = _faces(xyz, sx, sy, sz, hmin)
    for k in range(n):
        out[pick[k]] = face[k]
    return out


@nb.njit(cache=True)
def _faces(xyz: F32, sx: float, sy: float, sz: float, hmin: float) -> B:
    n = xyz.shape[0]
    nbins = int(360.0 / _BIN + 0.5)
    face = np.zeros(n, dtype=np.bool_)
    azb = np.full(n, -1, dtype=np.int32)
    el = np.empty(n, dtype=np.float32)
    az = np.empty(n, dtype=np.float32)
    rho = np.empty(n, dtype=np.float32)
    for i in range(n):  # branch-free: vectorizes
        dx = xyz[i, 0] - sx
        dy = xyz[i, 1] - sy
        r = math.sqrt(dx * dx + dy * dy)
        el[i] = _atan2_deg(xyz[i, 2] - sz, r)
        a = _atan2_deg(dy, dx)
        az[i] = a + 360.0 if a < 0.0 else a
        rho[i] = r
    elo = np.inf
    ehi = -np.inf
    for i in range(n):
        if rho[i] >= _MIN_RANGE and math.isfinite(el[i]):
            azb[i] = min(int(az[i] / _BIN), nbins - 1)
            elo = min(elo, el[i])
            ehi = max(ehi, el[i])
    if not (ehi >= elo):
        return face
    # two stable counting sorts: by elevation (0.01 degree buckets), then by azimuth bin
    q = 0.01
    ne = int((ehi - elo) / q) + 1
    cnt = np.zeros(ne + 1, dtype=np.int64)
    m = 0
    for i in range(n):
        if azb[i] >= 0:
            cnt[int((el[i] - elo) / q) + 1] += 1
            m += 1
    for k in range(ne):
        cnt[k + 1] += cnt[k]
    by_el = np.empty(m, dtype=np.int64)
    for i in range(n):
        if azb[i] >= 0:
            k = int((el[i] - elo) / q)
            by_el[cnt[k]] = i
            cnt[k] += 1
    start = np.zeros(nbins + 1, dtype=np.int64)
    for t in range(m):
        start[azb[by_el[t]] + 1] += 1
    for k in range(nbins):
        start[k + 1] += start[k]
    fill = start[:-1].copy()
    order = np.empty(m, dtype=np.int64)
    for t in range(m):
        i = by_el[t]
        b = azb[i]
        order[fill[b]] = i
        fill[b] += 1
    se = np.empty(m, dtype=np.float32)  # elevations and azimuths in sorted order (elevations
    sa = np.empty(m, dtype=np.float32)  # ascending inside each bin, to 0.01 degree)
    for t in range(m):
        se[t] = el[order[t]]
        sa[t] = az[order[t]]
    # the upper neighbour of every point: per bin, a sweep up its elevations with one pointer into
    # each of the three bins (the first return at least _DEL_MIN higher only moves up); of the
    # lowest beam found (within _SAME_BEAM) the return nearest in azimuth
    up = np.full(n, -1, dtype=np.int64)
    for b in range(nbins):
        lo0 = start[(b + nbins - 1) % nbins]
        hi0 = start[(b + nbins - 1) % nbins + 1]
        lo1 = start[b]
        hi1 = start[b + 1]
        lo2 = start[(b + 1) % nbins]
        hi2 = start[(b + 1) % nbins + 1]
        p0 = lo0
        p1 = lo1
        p2 = lo2
        for t in range(lo1, hi1):
            et = se[t]
            lim = et + _DEL_MIN
            while p0 < hi0 and se[p0] < lim:
                p0 += 1
            while p1 < hi1 and se[p1] < lim:
                p1 += 1
            while p2 < hi2 and se[p2] < lim:
                p2 += 1
            emin = np.inf
            if p0 < hi0:
                emin = se[p0]
            if p1 < hi1:
                emin = min(emin, se[p1])
            if p2 < hi2:
                emin = min(emin, se[p2])
            if emin - et > _DEL_MAX:
                continue
            cap = emin + _SAME_BEAM
            at = sa[t]
            best = -1
            best_a = np.inf
            for p, hi in ((p0, hi0), (p1, hi1), (p2, hi2)):
                for k in range(p, min(p + 2, hi)):
                    if se[k] > cap:
                        break
                    da = abs(sa[k] - at)
                    da = min(da, 360.0 - da)
                    if da < best_a:
                        best = k
                        best_a = da
            if best >= 0:
                up[order[t]] = order[best]
    down = np.full(n, -1, dtype=np.int64)
    for i in range(n):
        if up[i] >= 0:
            down[up[i]] = i
    tan_t = math.tan(math.radians(_THETA))
    tan_f = math.tan(math.radians(_FACE))
    z = xyz[:, 2]
    for t in range(m):
        s = order[t]
        u = up[s]
        if u < 0 or not _steep(z, rho, s, u, tan_t):
            continue
        # up the column while the beams stay on the face: (f, c) the last steep pair
        f = s
        c = u
        for _ in range(64):
            c2 = up[c]
            if c2 < 0 or not _steep(z, rho, c, c2, tan_t):
                break
            f = c
            c = c2
        # the face ends in a level top seen at its edge: c itself, on which the beam above lands as
        # high (a top only seen further on, past the edge, may as well be a short steep bit and a
        # gentle rise: a verge, an embankment)
        if not _is_top(c, xyz, up, azb, el, se, start, order, nbins):
            continue
        top_pt = c
        # tall enough: from the chain of steep pairs below f up to the top's level
        top = z[top_pt]
        bottom = z[f]
        c = f
        for _ in range(64):
            d = down[c]
            if d < 0 or not _steep(z, rho, d, c, tan_f):
                break
            bottom = z[d]
            c = d
        if top - bottom < hmin:
            continue
        face[top_pt] = True
        face[f] = True
        c = f
        for _ in range(64):
            d = down[c]
            if d < 0 or not _steep(z, rho, d, c, tan_f):
                break
            face[d] = True
            c = d
        # along f's beam, both ways, while the beam above it stays on the same top (followed from
        # return to return: a street's grade, a frame tilted a little) and the return lies under it
        # by at least _BELOW and at most the seed's face height (+ _DZ_MIN)
        deepest = z[top_pt] - z[f] + _DZ_MIN
        for step in (-1, 1):
            bb = azb[f]
            prev = f
            ztop = z[top_pt]
            while True:
                bb, k = _next_on_beam(se, start, nbins, azb[f], bb, step, el[prev])
                if k < 0:
                    break
                c = order[k]
                uc = up[c]
                if uc < 0 or abs(z[uc] - ztop) > _TOP_TOL:
                    break
                if not (_BELOW <= z[uc] - z[c] <= deepest):
                    break
                if math.hypot(xyz[c, 0] - xyz[prev, 0], xyz[c, 1] - xyz[prev, 1]) > _JUMP:
                    break
                lx = xyz[prev, 0] - xyz[f, 0]
                ly = xyz[prev, 1] - xyz[f, 1]
                ln = math.hypot(lx, ly)
                if ln >= _BASELINE:
                    off = abs(lx * (xyz[c, 1] - xyz[f, 1]) - ly * (xyz[c, 0] - xyz[f, 0])) / ln
                    if off > _LINE:
                        break
                face[c] = True
                prev = c
                ztop = z[uc]
    return face


def scan_faces(
    xyz: npt.ArrayLike, use: npt.NDArray[np.bool_], sensor: tuple[float, float, float], hmin: float
) -> B:
    """(N,) the returns of ``xyz`` (a z-up scan, m) among ``use`` that lie on a steep face at least
    ``hmin`` m tall under a level top, seen from ``sensor`` (x, y, z, m) — see the module docstring."""
    p = np.ascontiguousarray(np.asarray(xyz, dtype=np.float32))
    u = np.ascontiguousarray(use, dtype=np.bool_)
    return _scan_faces(p, u, float(sensor[0]), float(sensor[1]), float(sensor[2]), float(hmin))
