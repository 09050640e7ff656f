"""Step faces of an organized depth frame from its image columns: two drivable surfaces whose lines
along a column stand a step apart (see ``image_faces``)."""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from cloud2grid.kernels._arrays import F32, F64, B

__all__ = ["FACE_GAP", "FACE_GRAZING", "FACE_ROWS", "FACE_RUN", "FACE_STRIP", "image_faces"]

#: pixels per run: each side of a face is a line fitted to this many consecutive valid pixels
FACE_RUN = 5
#: a face may hold at most this many pixels of the column between the two runs
FACE_GAP = 12
#: neighbouring valid pixels of a column lie on one surface when at most this many rows apart (one
#: dropped pixel) and it is seen at more than FACE_GRAZING incidence between their rays
FACE_ROWS = 2
#: (the range difference at most range × the angle between the rays / tan of this), DEGREES
FACE_GRAZING = 3.0
#: image columns taken together as one strip: a strip's row is the mean of its pixels (all valid, their
#: ranges within 4 sigma of one another), its noise the depth noise over √FACE_STRIP
FACE_STRIP = 3

# per run: ok, mean τ (tan of the elevation), centred sum of τ², mean range, d range / d τ, grade, and the line's
# (horizontal range, height above the sensor) at its first and its last pixel
_OK, _MP, _SPP, _A, _B, _G, _X0, _Z0, _X1, _Z1 = range(10)


@nb.njit(cache=True, inline="always")
def _run_fit(pre: F64, s: int, m: int, grade: float, fit: F64) -> None:
    """The run [s, s + m) of a column as a surface, into ``fit[s]`` (the _OK ... _G fields), from the
    column's prefix sums ``pre`` (τ, range, τ², τ × range, cos, sin of the elevation, breaks): the range
    r = A + B (τ − mean τ) fitted over τ = tan of the rays' elevation angles, which the depth noise does
    not move (it lies along the rays: no error in the regressor, no regression dilution);
    ok when its pixels lie on one surface and it is no steeper than ``grade`` (drivable)."""
    fit[s, _OK] = 0.0
    e = s + m
    if pre[e - 1, 6] - pre[s, 6] > 0.0:  # a break between two of its pixels
        return
    mp = (pre[e, 0] - pre[s, 0]) / m
    a = (pre[e, 1] - pre[s, 1]) / m
    spp = pre[e, 2] - pre[s, 2] - m * mp * mp
    spr = pre[e, 3] - pre[s, 3] - m * mp * a
    if spp <= 1e-12:
        return
    b = spr / spp
    c = pre[e, 4] - pre[s, 4]  # the mean ray's direction in the column
    sn = pre[e, 5] - pre[s, 5]
    norm = math.sqrt(c * c + sn * sn)
    c /= norm
    sn /= norm
    c2 = c * c  # d phi / d tan(phi)
    drho = b * c - a * sn * c2  # the surface's tangent along the column
    dz = b * sn + a * c * c2
    if not abs(dz) <= grade * abs(drho):
        return
    fit[s, _OK] = 1.0
    fit[s, _MP] = mp
    fit[s, _SPP] = spp
    fit[s, _A] = a
    fit[s, _B] = b
    fit[s, _G] = dz / drho


@nb.njit(cache=True, inline="always")
def _on_line(phi: F64, rr: F64, s: int, m: int, noise: float, fit: F64) -> bool:
    """Every pixel of run ``s`` within 3 sigma of the depth noise of its fitted range (one surface)."""
    mp = fit[s, _MP]
    a = fit[s, _A]
    b = fit[s, _B]
    lim = 3.0 * noise * a * a
    worst = 0.0
    for k in range(s, s + m):
        worst = max(worst, abs(rr[k] - a - b * (phi[k] - mp)))
    return bool(worst <= lim)


@nb.njit(cache=True, inline="always")
def _ends(phi: F64, cph: F64, sph: F64, s: int, m: int, fit: F64) -> None:
    """The line of run ``s`` at its first and last pixel: (horizontal range, height above the sensor)."""
    mp = fit[s, _MP]
    a = fit[s, _A]
    b = fit[s, _B]
    q = s
    r = a + b * (phi[q] - mp)
    fit[s, _X0] = r * cph[q]
    fit[s, _Z0] = r * sph[q]
    q = s + m - 1
    r = a + b * (phi[q] - mp)
    fit[s, _X1] = r * cph[q]
    fit[s, _Z1] = r * sph[q]


@nb.njit(cache=True, inline="always")
def _stands(
    phi: F64, fit: F64, sa: int, a: int, b: int, m: int, noise: float, min_step: float, sigmas: float
) -> tuple[float, int, int, float]:  # fmt: skip
    """(offset, nearer run, farther run, the farther line's inner end) of the runs ending at ``a``
    (starting at ``sa``) and starting at ``b``: the least height of the farther line above the nearer
    at the two ends of the face between them (the runs' inner pixels), m; −inf when it is below
    ``min_step`` or ``sigmas`` standard deviations of the two lines' heights there at either end (two
    lines that meet at a bend do not stand apart at both). A step up seen from the sensor has the
    farther surface higher (a step down hides its face)."""
    if fit[b, _X0] >= fit[sa, _X1]:
        near, far = sa, b
        xn, zn, xf, zf, tn, tf = fit[sa, _X1], fit[sa, _Z1], fit[b, _X0], fit[b, _Z0], phi[a], phi[b]
    else:
        near, far = b, sa
        xn, zn, xf, zf, tn, tf = fit[b, _X0], fit[b, _Z0], fit[sa, _X1], fit[sa, _Z1], phi[b], phi[a]
    off = math.inf
    for x, t in ((xn, tn), (xf, tf)):
        d = zf + fit[far, _G] * (x - xf) - zn - fit[near, _G] * (x - xn)
        if d < min_step:  # before the variance: the same answer, without its square roots
            return -math.inf, near, far, xf
        cm = 1.0 / math.sqrt(1.0 + t * t)  # cos and sin of the elevation there
        sm = t * cm
        var = 0.0
        for q in (near, far):  # a line's height at x: its range's error at t, along the ray
            sr = noise * fit[q, _A] * fit[q, _A]
            e = t - fit[q, _MP]
            h = sm - fit[q, _G] * cm
            var += sr * sr * h * h * (1.0 / m + e * e / fit[q, _SPP])
        if d < min_step or d * d < sigmas * sigmas * var:
            return -math.inf, near, far, xf
        off = min(off, d)
    return off, near, far, xf


@nb.njit(cache=True, inline="always")
def _last_far(xyz: F32, use: B, rows: int, cols: int, u: int, strip: int, sensor: F64, min_r2: float) -> int:
    """The last row (from the bottom up, −1 if none) of the strip at column ``u`` with a pixel whose
    squared range (m²) may reach ``min_r2``: a bound on its row's mean ray range (at most its pixels'
    largest; 1e-6 for rounding) without a square root."""
    for v in range(rows - 1, -1, -1):
        for w in range(u, u + strip):
            p = v * cols + w
            if use[p]:
                ex = xyz[p, 0] - sensor[0]
                ey = xyz[p, 1] - sensor[1]
                ez = xyz[p, 2] - sensor[2]
                if (ex * ex + ey * ey + ez * ez) * (1.0 + 1e-6) >= min_r2:
                    return v
    return -1


@nb.njit(cache=True, nogil=True)
def _image_faces(
    xyz: F32, use: B, rows: int, cols: int, sensor: F64, noise: float, min_step: float, grade: float,
    sigmas: float, min_noise: float, m: int, max_gap: int, grazing: float, max_rows: int, strip: int,
) -> F64:  # fmt: skip
    out = np.empty((rows * cols, 2), dtype=np.float64)
    n = 0
    idx = np.empty(rows, dtype=np.int64)
    row = np.empty(rows, dtype=np.int64)
    phi = np.empty(rows, dtype=np.float64)
    cph = np.empty(rows, dtype=np.float64)
    sph = np.empty(rows, dtype=np.float64)
    rr = np.empty(rows, dtype=np.float64)
    ux = np.empty(rows, dtype=np.float64)
    uy = np.empty(rows, dtype=np.float64)
    uz = np.empty(rows, dtype=np.float64)
    cont = np.zeros(rows, dtype=np.bool_)  # pixels k and k + 1 of the column lie on one surface
    fit = np.zeros((rows, 10), dtype=np.float64)
    pre = np.zeros((rows + 1, 7), dtype=np.float64)
    need = np.zeros(rows + 1, dtype=np.int64)  # runs to fit: +1 / -1 where a far pixel's window opens / ends
    inv = 1.0 / math.tan(math.radians(grazing))
    noise_px = noise
    noise = noise / math.sqrt(strip)  # a strip's row: the mean of strip pixels' ranges
    tail = m + max_gap + 3  # rows read past the last far enough one: its face's farthest run and one more
    min_r2 = min_noise / noise_px if noise_px > 0.0 else -math.inf  # a far enough row's squared range, m²
    for u in range(0, cols - strip + 1, strip):
        last = _last_far(xyz, use, rows, cols, u, strip, sensor, min_r2)
        if last < 0:
            continue  # no row of the strip can be far enough
        k = 0
        kfar = -1  # the last far enough row read
        for v in range(rows):  # the strip's rows whose pixels are all valid, on one surface, in order
            if v > last and k >= kfar + tail:
                break  # no face test reads a row from here on (nor do its runs' prefix sums)
            good = True
            sx = 0.0
            sy = 0.0
            sz = 0.0
            rlo = math.inf
            rhi = 0.0
            for w in range(u, u + strip):
                p = v * cols + w
                if not use[p]:
                    good = False
                    break
                ex = xyz[p, 0] - sensor[0]
                ey = xyz[p, 1] - sensor[1]
                ez = xyz[p, 2] - sensor[2]
                rw = math.sqrt(ex * ex + ey * ey + ez * ez)
                rlo = min(rlo, rw)
                rhi = max(rhi, rw)
                sx += ex
                sy += ey
                sz += ez
            if not good or rhi - rlo > 4.0 * noise_px * rhi * rhi:
                continue
            p = v * cols + u  # the strip's first pixel in the row
            dx = sx / strip
            dy = sy / strip
            dz = sz / strip
            h = math.sqrt(dx * dx + dy * dy)
            r = math.sqrt(h * h + dz * dz)
            if not r > 0.0:
                continue
            idx[k] = p
            row[k] = v
            cph[k] = h / r  # the ray's elevation: exact (the noise moves a point along its ray)
            sph[k] = dz / r
            rr[k] = r
            ux[k] = dx / r
            uy[k] = dy / r
            uz[k] = dz / r
            if noise_px * r * r >= min_noise:
                kfar = k
            k += 1
        if k < 2 * m or kfar < 0:
            continue
        for q in range(k):
            phi[q] = sph[q] / cph[q]  # tan of the elevation: as exact, and monotone in it
        for q in range(k - 1):
            ex = ux[q + 1] - ux[q]
            ey = uy[q + 1] - uy[q]
            ez = uz[q + 1] - uz[q]
            angle = math.sqrt(ex * ex + ey * ey + ez * ez)  # between the two rays, rad
            cont[q] = (
                abs(row[q + 1] - row[q]) <= max_rows
                and abs(rr[q + 1] - rr[q]) <= min(rr[q], rr[q + 1]) * angle * inv
            )
        cont[k - 1] = False
        for q in range(k):
            pre[q + 1, 0] = pre[q, 0] + phi[q]
            pre[q + 1, 1] = pre[q, 1] + rr[q]
            pre[q + 1, 2] = pre[q, 2] + phi[q] * phi[q]
            pre[q + 1, 3] = pre[q, 3] + phi[q] * rr[q]
            pre[q + 1, 4] = pre[q, 4] + cph[q]
            pre[q + 1, 5] = pre[q, 5] + sph[q]
            pre[q + 1, 6] = pre[q, 6] + (0.0 if cont[q] else 1.0)
        # only the runs a face test reads: sa - 1 ... b + 1 around each far enough inner pixel a
        need[: k + 1] = 0
        for a in range(m - 1, k - m):
            if noise_px * rr[a] * rr[a] >= min_noise:
                need[a - m if a >= m else 0] += 1
                need[min(a + 3 + max_gap, k)] -= 1
        wanted = 0
        for s in range(k - m + 1):
            wanted += need[s]
            fit[s, _OK] = 0.0
            if wanted == 0:
                continue
            _run_fit(pre, s, m, grade, fit)
            if fit[s, _OK] != 0.0:
                _ends(phi, cph, sph, s, m, fit)
        for a in range(m - 1, k - m):  # the run ending at a, the run starting at b, the face between
            sa = a - m + 1
            if fit[sa, _OK] == 0.0 or noise_px * rr[a] * rr[a] < min_noise:
                continue
            for b in range(a + 1, min(a + 2 + max_gap, k - m + 1)):
                if not cont[b - 1]:
                    break  # the face is one surface with the runs
                if fit[b, _OK] == 0.0:
                    continue
                off, near, far, xf = _stands(phi, fit, sa, a, b, m, noise, min_step, sigmas)
                if off < min_step:
                    continue
                # a step stands whether or not the runs take the pixels next to it; two runs that
                # straddle a bend (a ramp's top) stand apart only there
                if a - 1 < m - 1 or b + 1 > k - m or fit[sa - 1, _OK] == 0.0 or fit[b + 1, _OK] == 0.0:
                    continue
                if _stands(phi, fit, sa - 1, a - 1, b + 1, m, noise, min_step, sigmas)[0] < min_step:
                    continue
                pm = 0.5 * (phi[a] + phi[b])
                cm = 1.0 / math.sqrt(1.0 + pm * pm)  # cos and sin of the face's elevation
                sm = pm * cm
                if not (_on_line(phi, rr, near, m, noise, fit) and _on_line(phi, rr, far, m, noise, fit)):
                    continue
                # the rays between the inner pixels span no more than a rise of off at max_slope would,
                # plus a pixel spacing either side (the exact angles: a steep face, not a slope)
                c2 = cm * cm  # angles from their tangents' differences
                spacing = c2 * (abs(phi[a] - phi[sa]) + abs(phi[b + m - 1] - phi[b])) / (2.0 * (m - 1))
                rm = 0.5 * (rr[a] + rr[b])
                span = off / rm * (cm + abs(sm) / grade) + 2.0 * spacing
                if c2 * abs(phi[b] - phi[a]) > span:
                    continue
                # the face's top edge: the farther line's end on the rays of its edge row's pixels (the
                # fitted range: a pixel's own is off by the noise along the ray, 3 sigma = 0.2 m at 6 m)
                e = b if far == b else a
                for w in range(strip):
                    q = idx[e] + w
                    ex = xyz[q, 0] - sensor[0]
                    ey = xyz[q, 1] - sensor[1]
                    eh = math.sqrt(ex * ex + ey * ey)
                    out[n, 0] = sensor[0] + ex / eh * xf
                    out[n, 1] = sensor[1] + ey / eh * xf
                    n += 1
                break  # one face per inner pixel a
    edges: F64 = out[:n].copy()
    return edges


def image_faces(
    xyz: F32, use: B, shape: tuple[int, int], sensor: tuple[float, float, float], range_noise: float,
    min_step: float, max_slope: float, sigmas: float, min_noise: float = 0.0,
) -> F64:  # fmt: skip
    """(K, 2) horizontal positions (x, y), m, of the top edges of the step faces found along the image
    columns of an organized z-up frame (``xyz`` (H·W, 3) m in image order, ``use`` the pixels to read,
    ``sensor`` its position, m).

    Depth noise (``range_noise`` × range², m) lies along the rays: a grazing ray measures a drivable
    surface's height well (σ × |t_z − grade t_h|) and its position badly (σ × t_h), so far from the
    camera a step is told by the heights of the surfaces either side of it, not by where its face lies.
    The image is read in strips of FACE_STRIP columns (a row of a strip: the mean of its pixels,
    independent noise assumed). Along each strip, each run of FACE_RUN consecutive rows on one surface
    (at most FACE_ROWS rows apart, seen at more than FACE_GRAZING degrees) is a line fitted as range over
    the tangent of the rays' exact elevation angles (no error in the regressor: no regression dilution).
    A run and the next one up to FACE_GAP rows on, each no steeper than ``max_slope`` (degrees) and on
    its line within 3 sigma, make a face when

    * the farther one's line stands at least ``min_step`` m and ``sigmas`` standard deviations (of the
      two lines' heights there) above the nearer's at both ends of the face — two lines that meet at a
      bend do not;
    * so do the runs one row farther out on either side — a step stands whether or not the runs take
      the rows next to it, while runs that straddle a bend (a ramp's top, its foot) are bent lines;
    * the rays between the inner rows span no more than a rise of that height at ``max_slope`` would,
      plus a row either side (exact angles: a steep face, not a slope).

    Faces are sought where the noise at the inner row of the run before is at least ``min_noise`` m
    (nearer, the terrain's own tests see through it). The face's top edge is the farther line's end on
    the rays of its edge row's pixels (the fitted range: a pixel's own is as noisy as any); one face per
    inner row."""
    h, w = shape
    edges: F64 = _image_faces(
        np.ascontiguousarray(xyz, dtype=np.float32), np.ascontiguousarray(use, dtype=np.bool_), int(h), int(w),
        np.asarray(sensor, dtype=np.float64), float(range_noise), float(min_step),
        math.tan(math.radians(max_slope)), float(sigmas), float(min_noise), FACE_RUN, FACE_GAP, FACE_GRAZING,
        FACE_ROWS, FACE_STRIP,
    )  # fmt: skip
    return edges
