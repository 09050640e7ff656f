"""Terrain kernels, GLOBAL stage: the growth outward from the sensor (with its line-of-sight
test), the breadth-first fill, and the step edges and step cells on the finished terrain."""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from cloud2grid.kernels._arrays import F32, I32, U8, B, _u

__all__ = ["fill_outward", "grow_from_sensor", "plane_grade", "step_cells", "step_edges"]


@nb.njit(cache=True, inline="always")
def _ray_blocked(
    t: F32, flag: U8, width: int, height: int, ox: float, oy: float, s: float,
    sx: float, sy: float, sz: float, px: float, py: float, pz: float, ground: float,
    tolerance: float, skip: float,
) -> bool:  # fmt: skip
    """The line of sight sensor → point passes more than ``tolerance`` below observed ground
    (an evidence cell) before reaching the point. Walked back from the point, one cell at a
    time, only as far as the ray can lie below ``ground`` (the height expected there)."""
    dx = px - sx
    dy = py - sy
    dist = math.sqrt(dx * dx + dy * dy)
    if dist <= skip + s or pz >= sz:
        return False
    ux = dx / dist
    uy = dy / dist
    rise = (sz - pz) / dist  # ray height gained per metre back towards the sensor
    back = min((ground - pz) / rise + s, dist - skip)
    d = s
    while d < back:
        fi = math.floor((px - ux * d - ox) / s)
        fj = math.floor((py - uy * d - oy) / s)
        if 0 <= fi < width and 0 <= fj < height:
            q = _u(int(fj) * width + int(fi))
            if (flag[q] & _EVIDENCE) and t[q] > pz + rise * d + tolerance:
                return True
        d += s
    return False


#: ``_grow_from_sensor``'s per-cell flag bits
_NEAR = 1
_DONE = 2
_CROSSED = 4
_EVIDENCE = 8
_OUTLIER = 16


@nb.njit(cache=True, nogil=True, error_model="numpy")  # (no zero test per division: none is by 0)
def _grow_from_sensor(
    zc: F32, gx: F32, gy: F32, zlow: F32, nband_cell: I32, near: B, width: int, height: int, ox: float, oy: float,
    s: float, sx: float, sy: float, sz: float, seed: float, seed_radius: int, rise: float,
    gap_rise: float, step: float, tolerance: float, full_count: float, decay: float,
    outlier_depth: float, skip: float, bridge: int, rim: F32,
) -> tuple[F32, F32, B, B]:  # fmt: skip
    nc = width * height
    t = np.full(nc, np.nan, dtype=np.float32)
    conf = np.zeros(nc, dtype=np.float32)
    gap = np.empty(nc, dtype=np.float32)  # metres since the last ground evidence (read once done)
    # a cell's flags in one byte (a ring walks the lattice's columns: one array to look at, not
    # one per flag): near, done, crossed (the stretch since the last evidence holds points of
    # something standing there), evidence, outlier
    flag = np.empty(nc, dtype=np.uint8)
    for k in range(nc):
        flag[k] = _NEAR if near[k] else 0
    si = math.floor((sx - ox) / s)
    sj = math.floor((sy - oy) / s)
    if math.isfinite(seed):  # the ground under the sensor, where the vehicle hides it
        for jj in range(max(0, sj - seed_radius), min(height, sj + seed_radius + 1)):
            for ii in range(max(0, si - seed_radius), min(width, si + seed_radius + 1)):
                c = _u(jj * width + ii)
                t[c] = seed
                conf[c] = 0.5
                gap[c] = 0.0
                flag[c] |= _DONE
    diag = s * 1.4142135
    rmax = max(si, width - 1 - si, sj, height - 1 - sj)
    for r in range(0, rmax + 1):
        j0 = sj - r
        j1 = sj + r
        for j in range(max(j0, 0), min(j1, height - 1) + 1):
            full_row = (j == j0) | (j == j1)
            i = max(si - r, 0) if full_row else si - r
            ib = min(si + r, width - 1) if full_row else si + r
            inc = 1 if full_row else max(2 * r, 1)
            while i <= ib:
                if i < 0 or i >= width:
                    i += inc
                    continue
                c = _u(j * width + i)  # (unsigned: no wraparound test per index)
                if flag[c] & (_DONE | _NEAR) != _NEAR:
                    i += inc
                    continue
                wsum = 0.0
                zsum = 0.0
                csum = 0.0
                g = np.inf
                x = False
                for dj in range(-1, 2):
                    jj = j + dj
                    if jj < 0 or jj >= height:
                        continue
                    row = jj * width
                    for di in range(-1, 2):
                        ii = i + di
                        if ii < 0 or ii >= width:
                            continue
                        q = _u(row + ii)
                        fq = flag[q]
                        if not fq & _DONE:
                            continue
                        cq = conf[q]
                        if di != 0 and dj != 0:
                            d = diag
                            w = 0.7071 * (cq + 1e-3)
                        else:
                            d = s
                            w = cq + 1e-3
                        wsum += w
                        zsum += w * t[q]
                        csum += w * cq
                        if gap[q] + d < g:
                            g = gap[q] + d
                            x = (fq & _CROSSED) != 0
                if wsum <= 0.0 and bridge > 0:  # across the empty stretch back towards the sensor
                    cx = ox + (i + 0.5) * s
                    cy = oy + (j + 0.5) * s
                    dx = sx - cx
                    dy = sy - cy
                    dist = math.sqrt(dx * dx + dy * dy)
                    if dist > 0.0:
                        ux = dx / dist * s
                        uy = dy / dist * s
                        for k in range(2, bridge + 1):
                            fi = math.floor((cx + ux * k - ox) / s)
                            fj = math.floor((cy + uy * k - oy) / s)
                            if fi < 0 or fj < 0 or fi >= width or fj >= height:
                                break
                            q = _u(int(fj) * width + int(fi))
                            if flag[q] & _DONE:
                                wsum = conf[q] + 1e-3
                                zsum = wsum * t[q]
                                csum = wsum * conf[q]
                                g = gap[q] + k * s
                                x = (flag[q] & _CROSSED) != 0
                                break
                z = zc[c]
                if wsum <= 0.0:  # nothing known before this cell: its evidence starts a front
                    if math.isfinite(z):
                        t[c] = z
                        conf[c] = min(1.0, nband_cell[c] / full_count)
                        gap[c] = 0.0
                        flag[c] |= _EVIDENCE | _DONE
                    i += inc
                    continue
                pred = zsum / wsum
                # the ground may rise by the slope over one cell and at gap_rise over unseen
                # stretches — across something standing on it by no more than a step, unless the
                # candidate's own slope carries it up there (a ramp past a rough cell; a box lid
                # or a hedge top is level)
                far = gap_rise * max(g - s, 0.0)
                if x:
                    a = gx[c]
                    b = gy[c]
                    # the candidate plane's grade: float32 hypot, as np.hypot (0 where no plane)
                    gr = np.float32(math.hypot(a, b)) if (math.isfinite(a) and math.isfinite(b)) else 0.0
                    gr = gr if math.isfinite(gr) else 0.0
                    up = tolerance + step + max(far, gr * g)
                else:
                    up = tolerance + rise + far
                ok = math.isfinite(z) and z <= pred + up
                if not ok and rim.shape[0] > 0 and not x and g <= diag + 1e-6 and not math.isfinite(z):
                    # a candidate the slope envelope dropped (lower ground within the slope's reach:
                    # a pit's floor) that continues the ground grown up to it is the pit's rim
                    zr = rim[c]
                    if math.isfinite(zr) and pred - tolerance - rise <= zr <= pred + tolerance:
                        z = zr
                        ok = True
                zl = zlow[c]
                out = False
                if zl < pred - outlier_depth:
                    # far below the ground grown so far: possible only if the line of sight allows
                    cx = ox + (i + 0.5) * s
                    cy = oy + (j + 0.5) * s
                    if _ray_blocked(
                        t, flag, width, height, ox, oy, s, sx, sy, sz, cx, cy, zl, pred,
                        tolerance, skip,
                    ):  # fmt: skip
                        out = True
                        ok = False
                if ok:
                    t[c] = z
                    conf[c] = min(1.0, nband_cell[c] / full_count)
                    gap[c] = 0.0
                    flag[c] = (flag[c] & ~_CROSSED) | _EVIDENCE | _DONE
                else:
                    t[c] = pred
                    conf[c] = decay * csum / wsum
                    gap[c] = g
                    f = flag[c] | _DONE | (_OUTLIER if out else 0)
                    if x or (math.isfinite(zl) and not out):
                        f |= _CROSSED
                    else:
                        f &= ~_CROSSED
                    flag[c] = f
                i += inc
    evidence = np.empty(nc, dtype=np.bool_)
    outlier = np.empty(nc, dtype=np.bool_)
    for k in range(nc):
        evidence[k] = (flag[k] & _EVIDENCE) != 0
        outlier[k] = (flag[k] & _OUTLIER) != 0
    return t, conf, evidence, outlier


def grow_from_sensor(
    zc: F32, gx: F32, gy: F32, zlow: F32, nband_cell: I32, near: B, lattice: tuple[float, float, float],
    shape: tuple[int, int], sensor: tuple[float, float, float], seed: float, seed_radius: int,
    rise: float, gap_rise: float, step: float, tolerance: float, full_count: float, decay: float,
    outlier_depth: float, skip: float, bridge: int, rim: F32 | None = None,
) -> tuple[F32, F32, B, B]:  # fmt: skip
    """Grow the terrain in square rings outward from the sensor's cell (it may lie off the lattice).

    Only cells flagged ``near`` are visited. Each predicts its height from the confidence-weighted
    mean of the grown cells around it — or, with none, from the first grown cell on the line back
    to the sensor within ``bridge`` cells. Its candidate ``zc`` (NaN = none) is ground evidence
    when it lies at most ``tolerance`` + ``rise`` (m, the slope over one cell) + ``gap_rise``
    (m/m) × the length of the stretch without evidence before it above the prediction — with
    ``step`` (m) instead of ``rise`` when that stretch held points of something standing on the
    ground (a box side, a curb face, a hedge): the terrain climbs no higher than a step across an
    obstacle unless the candidate's own ``grade`` (tan of its plane's slope) times the stretch
    explains the rise (a ramp past a rough cell; ``grade`` = hypot of the cell's plane gradient ``gx``,
    ``gy``, m/m, 0 where it has none). Lower candidates are accepted (the ground may drop) unless the robust low lies more
    than ``outlier_depth`` below the prediction on a line of sight that passes below observed
    ground (from ``skip`` m out): then the cell is an *outlier* cell (reflections, multipath) and
    keeps the prediction. ``rim`` (``pit_rims``; NaN / None = none): the candidates the slope
    envelope dropped at a pit's rim — ground evidence when ``zc`` has none, the cell's grown
    neighbour is evidence, nothing stood between and the rim lies from ``tolerance`` + ``rise``
    below to ``tolerance`` above the prediction (the level ground continues to the edge).
    Evidence confidence is ``min(1, nband_cell / full_count)``; a
    predicted cell gets ``decay`` × its neighbours'. A finite ``seed`` starts the cells within
    ``seed_radius`` of the sensor at that height.

    Returns per cell: height (NaN where not reached), confidence, evidence, outlier flags.
    """
    ox, oy, s = lattice
    h, w = shape
    return _grow_from_sensor(
        zc, gx, gy, zlow, nband_cell, near, int(w), int(h), float(ox), float(oy), float(s),
        float(sensor[0]), float(sensor[1]), float(sensor[2]), float(seed), int(seed_radius),
        float(rise), float(gap_rise), float(step), float(tolerance), float(full_count), float(decay),
        float(outlier_depth), float(skip), int(bridge),
        np.empty(0, dtype=np.float32) if rim is None else rim,
    )  # fmt: skip


@nb.njit(cache=True, nogil=True)
def _plane_grade(gx: F32, gy: F32) -> F32:
    out = np.empty(gx.shape[0], dtype=np.float32)
    for c in range(gx.shape[0]):
        a = gx[c]
        b = gy[c]
        if a != a or b != b:  # hypot of a NaN, without the call (slow): inf if the other is infinite
            out[c] = np.float32(np.inf) if (math.isinf(a) or math.isinf(b)) else np.float32(np.nan)
        else:
            out[c] = math.hypot(a, b)  # float32: libm's hypotf, as np.hypot
    return out


def plane_grade(gx: F32, gy: F32) -> F32:
    """(cells,) float32 ``np.hypot(gx, gy)``: the tangent of each candidate plane's slope (NaN where none)."""
    return _plane_grade(
        np.ascontiguousarray(gx, np.float32).ravel(), np.ascontiguousarray(gy, np.float32).ravel()
    )


@nb.njit(cache=True, nogil=True)
def _fill_outward(
    t: F32, conf: F32, zlow: F32, allowed: B, width: int, height: int, decay: float, clamp: float,
    max_steps: int,
) -> int:  # fmt: skip
    nc = width * height
    done = np.zeros(nc, dtype=np.bool_)
    queued = ~allowed
    frontier = np.empty(nc, dtype=np.int32)
    nxt = np.empty(nc, dtype=np.int32)
    for c in range(nc):
        if math.isfinite(t[_u(c)]):
            done[_u(c)] = True
    nf = 0
    for c in range(nc):
        if done[_u(c)] or queued[_u(c)]:
            continue
        i = c % width
        j = c // width
        hit = False
        for jj in range(max(0, j - 1), min(height, j + 2)):
            for ii in range(max(0, i - 1), min(width, i + 2)):
                if done[_u(jj * width + ii)]:
                    hit = True
        if hit:
            frontier[nf] = c
            queued[_u(c)] = True
            nf += 1
    filled = 0
    steps = 0
    while nf > 0 and steps < max_steps:
        steps += 1
        for q in range(nf):  # a layer sees only the layers before it
            c = frontier[q]
            i = c % width
            j = c // width
            wsum = 0.0
            zsum = 0.0
            csum = 0.0
            for jj in range(max(0, j - 1), min(height, j + 2)):
                for ii in range(max(0, i - 1), min(width, i + 2)):
                    p = jj * width + ii
                    if done[_u(p)] and math.isfinite(t[_u(p)]):
                        w = conf[_u(p)] + 1e-3
                        if ii != i and jj != j:
                            w *= 0.7071
                        wsum += w
                        zsum += w * t[_u(p)]
                        csum += w * conf[_u(p)]
            if wsum > 0.0:
                v = zsum / wsum
                z0 = zlow[_u(c)]
                if math.isfinite(z0) and v > z0 + clamp:  # never above the points seen in the cell
                    v = z0 + clamp
                t[_u(c)] = v
                conf[_u(c)] = decay * csum / wsum
        for q in range(nf):
            done[frontier[q]] = True
        filled += nf
        nn = 0
        for q in range(nf):
            c = frontier[q]
            i = c % width
            j = c // width
            for jj in range(max(0, j - 1), min(height, j + 2)):
                for ii in range(max(0, i - 1), min(width, i + 2)):
                    p = jj * width + ii
                    if not done[_u(p)] and not queued[_u(p)]:
                        queued[_u(p)] = True
                        nxt[nn] = p
                        nn += 1
        frontier, nxt = nxt, frontier
        nf = nn
    return filled


def fill_outward(
    t: F32, conf: F32, zlow: F32, allowed: B, shape: tuple[int, int], decay: float, clamp: float,
    max_steps: int,
) -> int:  # fmt: skip
    """In place: give every unknown (NaN) ``allowed`` cell of ``t`` a height, breadth-first outward
    from the known cells (at most ``max_steps`` layers), each the confidence-weighted mean of its
    known neighbours, never more than ``clamp`` m above the cell's robust low; confidence ×
    ``decay`` per layer. Returns the number of cells filled."""
    h, w = shape
    return int(
        _fill_outward(t, conf, zlow, allowed, int(w), int(h), float(decay), float(clamp), int(max_steps))
    )


@nb.njit(cache=True, nogil=True)
def _step_edges(t: F32, evidence: B, gx: F32, gy: F32, width: int, height: int, s: float, step: float) -> B:
    out = np.zeros(width * height, dtype=np.bool_)
    h = 0.5 * s
    for c in range(width * height):
        if not evidence[c]:
            continue
        i = c % width
        j = c // width
        for k in range(2):  # the right and the upper neighbour: every pair once
            ii = i + 1 - k
            jj = j + k
            if ii >= width or jj >= height:
                continue
            q = jj * width + ii
            if not evidence[q]:
                continue
            if not (
                math.isfinite(gx[c])
                and math.isfinite(gy[c])
                and math.isfinite(gx[q])
                and math.isfinite(gy[q])
            ):
                continue
            # both planes at the midpoint of the shared edge: a kink meets there, a step does not
            if k == 0:
                a = t[c] + gx[c] * h
                b = t[q] - gx[q] * h
            else:
                a = t[c] + gy[c] * h
                b = t[q] - gy[q] * h
            if b - a >= step:
                out[q] = True  # the upper side of the step
            elif a - b >= step:
                out[c] = True
    return out


def step_edges(
    t: F32, evidence: B, gx: F32, gy: F32, shape: tuple[int, int], cell_size: float, step: float
) -> B:
    """(cells,) evidence cells on the upper side of a step: of two neighbouring ground cells whose
    planes (height ``t`` at the centre, gradient ``gx``, ``gy``: m/m) lie ``step`` m or more apart
    where they meet — a curb, a ledge; a ramp's or a hill's planes meet at their shared edge."""
    h, w = shape
    return _step_edges(t, evidence, gx, gy, int(w), int(h), float(cell_size), float(step))


@nb.njit(cache=True, nogil=True)
def _step_cells(
    zmin: F32, zmax: F32, base: B, grade: F32, width: int, height: int, res: float, step: float
) -> B:  # fmt: skip
    out = np.zeros(width * height, dtype=np.bool_)
    diag = res * 1.4142135
    for c in range(width * height):
        z = zmin[c]
        if not math.isfinite(z):
            continue
        i = c % width
        j = c // width
        g = grade[c] if math.isfinite(grade[c]) else 0.0
        if zmax[c] - z - g * diag >= step:  # a step inside the cell (a curb's face with its top)
            out[c] = True
            continue
        for jj in range(max(0, j - 2), min(height, j + 3)):
            for ii in range(max(0, i - 2), min(width, i + 3)):
                q = jj * width + ii
                if q == c or not base[q]:
                    continue
                d = res * math.sqrt((ii - i) ** 2 + (jj - j) ** 2)
                gq = grade[q] if math.isfinite(grade[q]) else 0.0
                if z - zmin[q] - max(g, gq) * d >= step:
                    out[c] = True
                    break
    return out


def step_cells(
    zmin: F32, zmax: F32, base: B, grade: F32, width: int, height: int, resolution: float, step: float
) -> B:  # fmt: skip
    """(cells,) map cells holding a step: their points span ``step`` m or more (``zmin`` to ``zmax``)
    beyond what the terrain's grade (``grade``: tan of the slope, per cell) explains across the
    cell, or their lowest point stands ``step`` m above the lowest point of a cell up to two cells
    away whose lowest point is ground (``base``), beyond the grade over the distance (a scan may
    leave the cell between empty) —
    a curb, a box lid, a desk edge; not a ramp."""
    return _step_cells(
        np.ascontiguousarray(zmin, dtype=np.float32), np.ascontiguousarray(zmax, dtype=np.float32),
        np.ascontiguousarray(base, dtype=np.bool_),
        np.ascontiguousarray(grade, dtype=np.float32), int(width), int(height), float(resolution),
        float(step),
    )  # fmt: skip
