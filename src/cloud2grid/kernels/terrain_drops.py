"""Terrain kernels: negative obstacles — drops, and missing ground the sensor should have seen."""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from cloud2grid.kernels._arrays import F32, F64, I32, B
from cloud2grid.kernels.view import in_view

__all__ = ["terrain_drops"]


@nb.njit(cache=True, nogil=True)
def _terrain_drops(
    t: F32, evidence: B, count: I32, top: F32, low: F32, width: int, height: int, ox: float, oy: float,
    s: float, has_sensor: bool, sx: float, sy: float, sz: float, max_drop: float, slope_step: float,
    scan_res: float, skip: float, max_hole: float, max_range: float, view_rot: F64, view_lo: F64,
    view_hi: F64, view_margin: float, needs_floor: bool,
) -> F32:  # fmt: skip
    nc = width * height
    depth = np.zeros(nc, dtype=np.float32)
    ref = np.full(nc, np.nan, dtype=np.float32)  # height of the edge a negative cell drops from
    # (a) observed ground more than max_drop (and more than the slope allows) below an observed
    # neighbour — seen from the higher side when the sensor is known
    for c in range(nc):
        if not evidence[c]:
            continue
        i = c % width
        j = c // width
        dc = (ox + (i + 0.5) * s - sx) ** 2 + (oy + (j + 0.5) * s - sy) ** 2
        for jj in range(max(0, j - 2), min(height, j + 3)):
            for ii in range(max(0, i - 2), min(width, i + 3)):
                q = jj * width + ii
                if q == c or not evidence[q]:
                    continue
                d = t[q] - t[c]
                allow = slope_step * math.sqrt((ii - i) ** 2 + (jj - j) ** 2)
                if d <= max_drop or d <= allow:
                    continue
                if has_sensor:
                    dq = (ox + (ii + 0.5) * s - sx) ** 2 + (oy + (jj + 0.5) * s - sy) ** 2
                    if dq > dc:
                        continue  # a step up seen from below: the step test's business
                if d > depth[c]:
                    depth[c] = d
                    ref[c] = t[q]
    # (b) missing ground behind a drop edge: from each observed ground cell, outward along the
    # line of sight over cells without points; the ground hidden there must lie below the ray
    # grazing the edge's highest point — a drop deeper than max_drop once that stretch is long
    # enough, provided scan lines lie closer together there than the stretch is long
    if has_sensor and scan_res > 0.0:
        diagonal = s * math.sqrt(2.0)
        for e in range(nc):
            # the edge: ground evidence, or the last few returns at ground level before the edge
            # (a rim cell the pit's border cuts holds too few to be evidence of its own)
            if not (evidence[e] or (count[e] > 0 and abs(low[e] - t[e]) <= slope_step)):
                continue
            i = e % width
            j = e // width
            cx = ox + (i + 0.5) * s
            cy = oy + (j + 0.5) * s
            dx = cx - sx
            dy = cy - sy
            de = math.sqrt(dx * dx + dy * dy)
            above = sz - top[e]
            if de <= skip or above <= 0.0:
                continue
            graze = above / de  # the grazing ray's descent per metre beyond the edge
            # stretch after which the ray, and so the hidden ground, lies max_drop below the edge's
            # ground — from its highest point: behind something standing on the edge cell (a wall,
            # a partition) the ray starts that much higher and the shadow is no evidence of a drop
            need = (max(top[e] - t[e], 0.0) + max_drop) / graze
            # the next scan line's ground point beyond the edge (exact: the first-order
            # de² · scan_res / height falls short by a sixth at 1.33° and 12 m, so the gap between
            # two rings read as a hole)
            lift = max(sz - t[e], 1e-3)
            beyond = math.atan2(lift, de) - scan_res
            spacing = lift / math.tan(beyond) - de if beyond > 0.0 else math.inf
            if spacing >= need or need > max_hole:
                continue
            ux = dx / de
            uy = dy / de
            # only an edge followed by a cell without points starts a stretch
            k0 = 1
            fi0 = math.floor((cx + ux * 0.5 * s - ox) / s)
            fj0 = math.floor((cy + uy * 0.5 * s - oy) / s)
            while k0 < 4 and fj0 * width + fi0 == e:
                k0 += 1
                fi0 = math.floor((cx + ux * k0 * 0.5 * s - ox) / s)
                fj0 = math.floor((cy + uy * k0 * 0.5 * s - oy) / s)
            if fi0 < 0 or fj0 < 0 or fi0 >= width or fj0 >= height or count[fj0 * width + fi0] > 0:
                continue
            # anything standing between the sensor and the edge casts its own shadow beyond it: the
            # ray over its top (at the far side of its cell) must also lie max_drop below the edge's
            # ground at the stretch's end
            drop_z = sz - t[e] + max_drop
            reach = de + need
            m = 1
            while m * 0.5 * s < de - 0.5 * s:
                d = m * 0.5 * s
                fi = math.floor((sx + ux * d - ox) / s)
                fj = math.floor((sy + uy * d - oy) / s)
                m += 1
                if fi < 0 or fj < 0 or fi >= width or fj >= height:
                    continue
                q = int(fj) * width + int(fi)
                if q == e or count[q] == 0:
                    continue
                if top[q] >= sz:
                    reach = math.inf
                    break
                reach = max(reach, (d + 0.71 * s) * drop_z / (sz - top[q]))
            need = reach - de
            if need > max_hole:
                continue
            # the walk measures the stretch between cell centres, the edge's and the next line's
            # returns lie anywhere in theirs: within a cell's diagonal of the line spacing only
            # points deep down at the stretch's end tell a hole from the gap between two lines
            floor_only = needs_floor or spacing + diagonal >= need
            # the next cells outward hold no point — for a stretch long enough that the ground
            # hidden there lies max_drop down, or up to points that lie that deep (a pit's floor
            # or far wall), within max_hole
            steps = math.ceil(need / (0.5 * s))
            longest = math.ceil(max_hole / (0.5 * s))
            # returns beyond max_range are not kept: the walk ends there (ground the sensor
            # cannot report is no evidence of a drop)
            seen = longest
            if max_range < math.inf:
                dz = sz - t[e] + max_drop
                if max_range * max_range <= dz * dz:
                    continue
                seen = min(longest, int((math.sqrt(max_range * max_range - dz * dz) - de) / (0.5 * s)))
                if seen < steps:
                    continue
            ok = False
            first = True
            last = 0
            floor = -1  # the cell where the stretch meets points deep down
            for k in range(1, longest + 1):
                fi = math.floor((cx + ux * k * 0.5 * s - ox) / s)
                fj = math.floor((cy + uy * k * 0.5 * s - oy) / s)
                hx = cx + ux * k * 0.5 * s
                hy = cy + uy * k * 0.5 * s
                if (
                    fi < 0 or fj < 0 or fi >= width or fj >= height or k > seen
                    or not in_view(hx - sx, hy - sy, t[e] - sz, view_rot, view_lo, view_hi, view_margin)
                ):  # fmt: skip
                    ok = k > steps and not floor_only  # beyond: nothing the sensor looked at
                    break
                q = int(fj) * width + int(fi)
                if q == e:
                    continue
                if count[q] > 0:
                    if not first and low[q] < t[e] - max_drop:
                        ok = True
                        floor = q
                    else:
                        ok = k > steps + 1 and not floor_only
                    break
                first = False
                last = k
                if k > steps + 1 and floor < 0 and k == longest and not floor_only:
                    ok = True  # nothing seen up to max_hole
            if not ok or first:
                continue
            last = min(last, steps + 1) if floor < 0 else last
            if floor >= 0 and t[e] - low[floor] > depth[floor]:
                depth[floor] = t[e] - low[floor]
                ref[floor] = t[e]
            for k in range(1, last + 1):
                fi = math.floor((cx + ux * k * 0.5 * s - ox) / s)
                fj = math.floor((cy + uy * k * 0.5 * s - oy) / s)
                q = int(fj) * width + int(fi)
                if q == e:
                    continue
                if depth[q] < max_drop:
                    depth[q] = max_drop
                    ref[q] = t[e]
    # (c) observed ground next to a negative cell and more than max_drop below its edge is part of
    # the same hole (the visible floor of a crater), up to max_hole from where it started
    # — not into ground within max_drop of the ground the sensor stands on (that of the evidence
    # cell nearest to it): the plain below a ramp's or a platform's side face is no hole for a
    # sensor standing on that plain
    level = np.inf
    if has_sensor:
        best = np.inf
        for c in range(nc):
            if evidence[c]:
                d2 = (ox + (c % width + 0.5) * s - sx) ** 2 + (oy + (c // width + 0.5) * s - sy) ** 2
                if d2 < best:
                    best = d2
                    level = t[c] - max_drop
    frontier = np.empty(nc, dtype=np.int32)
    dist = np.full(nc, np.inf, dtype=np.float32)
    nf = 0
    for c in range(nc):
        if depth[c] > 0.0:
            frontier[nf] = c
            dist[c] = 0.0
            nf += 1
    head = 0
    while head < nf:
        c = frontier[head]
        head += 1
        i = c % width
        j = c // width
        for jj in range(max(0, j - 1), min(height, j + 2)):
            for ii in range(max(0, i - 1), min(width, i + 2)):
                q = jj * width + ii
                if q == c or not evidence[q] or depth[q] > 0.0:
                    continue
                nd = dist[c] + s
                if nd > max_hole:
                    continue
                d = ref[c] - t[q]
                if d > max_drop and t[q] < level:
                    depth[q] = d
                    ref[q] = ref[c]
                    dist[q] = nd
                    frontier[nf] = q
                    nf += 1
    return depth


def terrain_drops(
    t: F32, evidence: B, count: I32, top: F32, low: F32, lattice: tuple[float, float, float],
    shape: tuple[int, int], sensor: tuple[float, float, float] | None, max_drop: float,
    slope_step: float, scan_res: float, skip: float, max_hole: float = 3.0, max_range: float = math.inf,
    view: tuple[F64, F64, F64, float] | None = None, needs_floor: bool = False,
) -> F32:  # fmt: skip
    """(cells,) depth of the drop into each lattice cell, m (0 where none): observed ground more
    than ``max_drop`` and ``slope_step`` (m per cell) below observed ground up to two cells away
    (a pit's wall may lie between; seen from the
    higher side when the sensor is known); cells without points behind an observed edge whose
    hidden ground must lie more than ``max_drop`` below the ray grazing the edge — or that end at
    points lying that far below it (``low``: lowest point per cell) — where scan lines
    (``scan_res`` rad apart, seen from the sensor) lie closer than that stretch is long; and the
    observed ground joined to those, more than ``max_drop`` below their edge, within
    ``max_hole`` m. ``skip``: radius around the sensor to leave out, m; ``max_range``: the
    farthest return kept, m (no missing-ground evidence beyond it); ``view``: (rotation, lo, hi,
    margin) of ``frames.view.FieldOfView`` — no missing-ground evidence outside the directions the
    sensor looked in (default: everywhere); ``needs_floor``: a stretch counts only when it ends at
    points more than ``max_drop`` below the edge (depth cameras: no return is no evidence)."""
    ox, oy, s = lattice
    h, w = shape
    has = sensor is not None
    sx, sy, sz = sensor if sensor is not None else (0.0, 0.0, 0.0)
    if view is None:
        view = (np.eye(3), np.zeros(0), np.zeros(0), 0.0)
    rot, lo, hi, margin = view
    return _terrain_drops(
        np.ascontiguousarray(t, dtype=np.float32).ravel(),
        np.ascontiguousarray(evidence, dtype=np.bool_).ravel(),
        np.ascontiguousarray(count, dtype=np.int32).ravel(),
        np.ascontiguousarray(top, dtype=np.float32).ravel(),
        np.ascontiguousarray(low, dtype=np.float32).ravel(), int(w), int(h), float(ox), float(oy),
        float(s), has, float(sx), float(sy), float(sz), float(max_drop), float(slope_step),
        float(scan_res), float(skip), float(max_hole), float(max_range),
        np.ascontiguousarray(rot, dtype=np.float64), np.ascontiguousarray(lo, dtype=np.float64),
        np.ascontiguousarray(hi, dtype=np.float64), float(margin), bool(needs_floor),
    )  # fmt: skip
