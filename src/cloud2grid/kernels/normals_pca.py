"""Covariance → surface normal, shared by both normal estimators.

``normal_from_moments`` turns the moment sums of a neighbourhood (count, Σp,
Σppᵀ about any common origin) into the unit eigenvector of the smallest
eigenvalue of its covariance — PCL's ``computePointNormal`` — or NaNs when
there are fewer than 3 points or the covariance is degenerate (points
coincident or on one line: second invariant of the trace-normalized covariance,
λ1λ2 + λ1λ3 + λ2λ3, below ``DEGENERATE``).
"""

from __future__ import annotations

import math

import numba as nb

__all__ = ["DEGENERATE", "centred_moments", "normal_from_moments", "smallest_eigenvector"]

#: a trace-normalized covariance whose second invariant (λ1λ2 + λ1λ3 + λ2λ3) is
#: below this is degenerate (points coincident or collinear): no normal.
DEGENERATE = 1e-8

_HALLEY_STEPS = 32
_CONVERGED = 1e-15  # Halley step on the trace-normalized eigenvalue
_THIN = 1e-5  # second invariant below this (λ2/λ1 ≲ 1e-5, a near-line): Jacobi
_VANISHED = 1e-24  # squared norm of the adjugate's largest column: λ2 − λ3 below ~1e-12, use Jacobi


@nb.njit(cache=True, nogil=True)
def _rotate(app: float, aqq: float, apq: float) -> tuple[float, float]:
    """Jacobi rotation (cos, sin) that zeroes the (p, q) element of a symmetric matrix."""
    theta = (aqq - app) / (2.0 * apq)
    t = 1.0 / (abs(theta) + math.sqrt(theta * theta + 1.0))
    if theta < 0.0:
        t = -t
    cs = 1.0 / math.sqrt(t * t + 1.0)
    return cs, t * cs


@nb.njit(cache=True, nogil=True)
def _jacobi_smallest(
    a: float, b: float, c: float, d: float, e: float, f: float
) -> tuple[float, float, float]:
    """Eigenvector of the smallest eigenvalue of [[a, b, c], [b, d, e], [c, e, f]] by cyclic Jacobi
    rotations: slower, but exact for any symmetric matrix (the fallback when λ2 ≈ λ3)."""
    # matrix entries m_ij and eigenvector matrix v (columns), all scalars
    m00, m01, m02, m11, m12, m22 = a, b, c, d, e, f
    v00, v01, v02 = 1.0, 0.0, 0.0
    v10, v11, v12 = 0.0, 1.0, 0.0
    v20, v21, v22 = 0.0, 0.0, 1.0
    for _ in range(50):
        off = m01 * m01 + m02 * m02 + m12 * m12
        if off <= 1e-36 * (m00 * m00 + m11 * m11 + m22 * m22) or off == 0.0:
            break
        if m01 != 0.0:  # rotate in the (0, 1) plane
            cs, sn = _rotate(m00, m11, m01)
            m00, m11, m01 = (
                cs * cs * m00 - 2.0 * sn * cs * m01 + sn * sn * m11,
                sn * sn * m00 + 2.0 * sn * cs * m01 + cs * cs * m11,
                0.0,
            )
            m02, m12 = cs * m02 - sn * m12, sn * m02 + cs * m12
            v00, v01 = cs * v00 - sn * v01, sn * v00 + cs * v01
            v10, v11 = cs * v10 - sn * v11, sn * v10 + cs * v11
            v20, v21 = cs * v20 - sn * v21, sn * v20 + cs * v21
        if m02 != 0.0:  # (0, 2)
            cs, sn = _rotate(m00, m22, m02)
            m00, m22, m02 = (
                cs * cs * m00 - 2.0 * sn * cs * m02 + sn * sn * m22,
                sn * sn * m00 + 2.0 * sn * cs * m02 + cs * cs * m22,
                0.0,
            )
            m01, m12 = cs * m01 - sn * m12, sn * m01 + cs * m12
            v00, v02 = cs * v00 - sn * v02, sn * v00 + cs * v02
            v10, v12 = cs * v10 - sn * v12, sn * v10 + cs * v12
            v20, v22 = cs * v20 - sn * v22, sn * v20 + cs * v22
        if m12 != 0.0:  # (1, 2)
            cs, sn = _rotate(m11, m22, m12)
            m11, m22, m12 = (
                cs * cs * m11 - 2.0 * sn * cs * m12 + sn * sn * m22,
                sn * sn * m11 + 2.0 * sn * cs * m12 + cs * cs * m22,
                0.0,
            )
            m01, m02 = cs * m01 - sn * m02, sn * m01 + cs * m02
            v01, v02 = cs * v01 - sn * v02, sn * v01 + cs * v02
            v11, v12 = cs * v11 - sn * v12, sn * v11 + cs * v12
            v21, v22 = cs * v21 - sn * v22, sn * v21 + cs * v22
    if m00 <= m11 and m00 <= m22:
        return v00, v10, v20
    if m11 <= m22:
        return v01, v11, v21
    return v02, v12, v22


@nb.njit(cache=True, nogil=True)
def smallest_eigenvector(
    a: float, b: float, c: float, d: float, e: float, f: float
) -> tuple[float, float, float]:
    """Unit eigenvector of the smallest eigenvalue of the covariance [[a, b, c], [b, d, e], [c, e, f]]
    (positive semi-definite); NaNs when the covariance is degenerate (see ``DEGENERATE``).

    With the trace scaled to 1, the smallest eigenvalue λ3 is the smallest root of
    q(λ) = λ³ − λ² + I2·λ − I3 (I2, I3 the second and third invariants). q is negative,
    increasing and concave on [0, λ3], so Halley's iteration from 0 climbs to λ3 without
    overshooting, cubically (3-5 steps). The normal is then the largest column of the
    adjugate of C − λ3·I (rank one: (λ1 − λ3)(λ2 − λ3)·n·nᵀ). Near-lines (λ2 ≪ λ1,
    where det(C) loses the digits λ3 needs) and λ2 ≈ λ3 (no dominant plane: the
    adjugate vanishes) go to the exact Jacobi solver instead.
    """
    tr = a + d + f
    if not tr > 0.0:
        return math.nan, math.nan, math.nan
    s = 1.0 / tr
    a *= s
    b *= s
    c *= s
    d *= s
    e *= s
    f *= s
    m00 = d * f - e * e
    i2 = m00 + (a * f - c * c) + (a * d - b * b)
    if not i2 >= DEGENERATE:
        return math.nan, math.nan, math.nan
    if i2 < _THIN:  # nearly collinear: det(C) too inexact for λ3, rotate instead
        return _jacobi_smallest(a, b, c, d, e, f)
    i3 = a * m00 - b * (b * f - e * c) + c * (b * e - d * c)
    lam = 0.0
    for _ in range(_HALLEY_STEPS):
        q = ((lam - 1.0) * lam + i2) * lam - i3
        dq = (3.0 * lam - 2.0) * lam + i2
        step = 2.0 * q * dq / (2.0 * dq * dq - q * (6.0 * lam - 2.0))
        lam -= step
        if abs(step) <= _CONVERGED:
            break
    a -= lam
    d -= lam
    f -= lam
    a00 = d * f - e * e
    a01 = c * e - b * f
    a02 = b * e - c * d
    a11 = a * f - c * c
    a12 = b * c - a * e
    a22 = a * d - b * b
    if a00 >= a11 and a00 >= a22:
        x, y, z = a00, a01, a02
    elif a11 >= a22:
        x, y, z = a01, a11, a12
    else:
        x, y, z = a02, a12, a22
    nn = x * x + y * y + z * z
    if not nn > _VANISHED:
        return _jacobi_smallest(a + lam, b, c, d + lam, e, f + lam)
    inv = 1.0 / math.sqrt(nn)
    return x * inv, y * inv, z * inv


@nb.njit(cache=True, inline="always")
def centred_moments(
    n: float, sx: float, sy: float, sz: float, sxx: float, sxy: float, sxz: float, syy: float, syz: float,
    szz: float,
) -> tuple[float, float, float, float, float, float, float, float, float]:  # fmt: skip
    """Mean (mx, my, mz) and covariance (xx, xy, xz, yy, yz, zz) of ``n`` points from their first and
    second moment sums (any common origin; units of the coordinates and their squares)."""
    inv = 1.0 / n
    mx = sx * inv
    my = sy * inv
    mz = sz * inv
    return (
        mx, my, mz, sxx * inv - mx * mx, sxy * inv - mx * my, sxz * inv - mx * mz, syy * inv - my * my,
        syz * inv - my * mz, szz * inv - mz * mz,
    )  # fmt: skip


@nb.njit(cache=True, nogil=True)
def normal_from_moments(
    n: float,
    sx: float,
    sy: float,
    sz: float,
    sxx: float,
    sxy: float,
    sxz: float,
    syy: float,
    syz: float,
    szz: float,
) -> tuple[float, float, float]:
    """Normal of ``n`` points from their first and second moment sums (any common origin);
    NaNs for fewer than 3 points or a degenerate covariance."""
    if n < 3.0:
        return math.nan, math.nan, math.nan
    _mx, _my, _mz, cxx, cxy, cxz, cyy, cyz, czz = centred_moments(n, sx, sy, sz, sxx, sxy, sxz, syy, syz, szz)
    return smallest_eigenvector(cxx, cxy, cxz, cyy, cyz, czz)
