"""Known answers for the depth-camera noise model: the normals' tilt noise
(``organized_normals_spread``, the slope method's ``normal_sigmas``) and the image-column face test
(``kernels.image_faces``, ``image_faces``).

A depth camera 1.5 m up, pitched 30° down (240 × 320 px over 110°, like the known-answer scene's),
looks along +x at a profile z(x) — level ground with a 0.15 m curb at 6 m, a 15° hillside, a 30°
ramp onto a platform — with depth noise 0.002 × range² along the rays (6-7 cm at 6 m: more than a
third of the curb)."""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
import pytest

from cloud2grid.kernels.image_faces import image_faces
from cloud2grid.kernels.normals_organized import organized_normals_spread, pixel_blocks

F64 = npt.NDArray[np.float64]
HEIGHT = 1.5
NOISE = 0.002
CURB_X, CURB_H = 6.0, 0.15
FOOT = 4.0  # where the hillside and the ramp start, m


def _rays(rows: int = 240, cols: int = 320, fov: float = 110.0, pitch: float = 30.0) -> F64:
    """(rows·cols, 3) unit rays in image order, world axes (x forward, z up)."""
    f = (cols / 2) / math.tan(math.radians(fov) / 2)
    v, u = np.mgrid[0:rows, 0:cols].astype(np.float64)
    fwd = np.ones_like(u)
    left = -(u - (cols - 1) / 2) / f
    up = -(v - (rows - 1) / 2) / f
    t = math.radians(pitch)
    d = np.stack([fwd * math.cos(t) + up * math.sin(t), left, -fwd * math.sin(t) + up * math.cos(t)], -1)
    d = d.reshape(-1, 3)
    out: F64 = d / np.linalg.norm(d, axis=1, keepdims=True)
    return out


def _hit(d: F64, profile: str) -> F64:
    """(N,) range along each ray to the profile z(x) (inf for none): level ground, then ``curb`` (a
    vertical face at CURB_X up to CURB_H), ``hill`` (15° up from FOOT) or ``ramp`` (30° from FOOT to
    a platform 0.69 m up)."""
    dx, dz = d[:, 0], d[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(dz < 0, HEIGHT / -dz, np.inf)  # the level ground
        x = t * dx
        if profile == "curb":
            tf = CURB_X / dx  # the face, then the top
            face = (x >= CURB_X) & (HEIGHT + tf * dz <= CURB_H)
            t = np.where(x >= CURB_X, np.where(face, tf, (HEIGHT - CURB_H) / -dz), t)
        else:
            g = math.tan(math.radians(15.0 if profile == "hill" else 30.0))
            ts = (HEIGHT + g * FOOT) / (g * dx - dz)  # the slope
            t = np.where(x >= FOOT, ts, t)
            if profile == "ramp":
                top = g * 1.2
                t = np.where((x >= FOOT) & (ts * dx >= FOOT + 1.2), (HEIGHT - top) / -dz, t)
    out: F64 = np.where(np.isfinite(t) & (t > 0), t, np.inf)
    return out


def _frame(profile: str, seed: int) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.bool_]]:
    d = _rays()
    r = _hit(d, profile)
    ok = np.isfinite(r) & (r <= 8.0)
    rng = np.random.default_rng(seed)
    r = r + rng.normal(0.0, 1.0, len(r)) * NOISE * np.where(ok, r, 0.0) ** 2
    xyz = np.full((len(d), 3), np.nan, dtype=np.float32)
    xyz[ok] = (d[ok] * r[ok, None] + [0.0, 0.0, HEIGHT]).astype(np.float32)
    return xyz, ok


def test_normal_spread_is_the_scatter_the_depth_noise_gives() -> None:
    """The predicted tilt noise of the block normals of a level floor matches the scatter of their
    tilts over the blocks at 5–7 m (k = 0 windows: the block's own 9 sampled pixels)."""
    xyz, ok = _frame("curb", 0)
    with np.errstate(invalid="ignore"):
        ok &= xyz[:, 0] < CURB_X - 0.5  # the level road only
    normals, spread = organized_normals_spread(
        xyz, ok, (240, 320), np.array([0.0, 0.0, HEIGHT]), block=6, stride=2, radius=0.06,
        pitch=(0.0089, 0.0089), window=None, max_depth_jump=0.05, range_noise=NOISE,
    )  # fmt: skip
    idx = pixel_blocks(ok, 240, 320, 6)
    n = np.bincount(idx[idx >= 0], minlength=len(normals))
    rsum = np.bincount(idx[idx >= 0], np.linalg.norm(xyz[idx >= 0] - [0, 0, HEIGHT], axis=1), len(normals))
    with np.errstate(invalid="ignore", divide="ignore"):
        rng = rsum / n
    sel = np.isfinite(normals[:, 2]) & (rng > 5.0) & (rng < 7.0) & (n == 36)
    tilt = np.arccos(np.minimum(np.abs(normals[sel, 2]), 1.0))
    assert np.count_nonzero(sel) > 50
    # the tilt's rms over the blocks against the predicted sd (a 2-D tilt: between 1 and √2 of the
    # larger component's sd)
    ratio = float(np.sqrt(np.mean(tilt**2)) / np.median(spread[sel]))
    assert 0.8 <= ratio <= 1.8, ratio


def _faces(profile: str, seed: int) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float32]]:
    xyz, ok = _frame(profile, seed)
    edges = image_faces(xyz, ok, (240, 320), (0.0, 0.0, HEIGHT), NOISE, 0.08, 35.0, 4.0, 0.015)
    return edges, xyz


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_a_far_curb_is_found_along_it_and_nowhere_else(seed: int) -> None:
    """At 6-6.3 m the noise along a ray is 7-8 cm, half the curb, but the level ground either side
    of it is seen at a grazing angle, its height to 2 cm: at least 85 % of the 0.1 m stretches of the
    curb in view (|y| <= 2 m) hold a face edge within 0.25 m of it (measured 0.875-1.0 over draws
    0-5), and no face edge lies farther from it."""
    edges, xyz = _faces("curb", seed)
    with np.errstate(invalid="ignore"):
        top = xyz[(xyz[:, 0] > CURB_X + 0.3) & (xyz[:, 0] < 7.5) & (np.abs(xyz[:, 1]) <= 2.0)]
    seen = np.unique(np.floor(top[:, 1] / 0.1))
    near = np.abs(edges[:, 0] - CURB_X) <= 0.25
    found = np.isin(seen, np.unique(np.floor(edges[near, 1] / 0.1)))
    assert len(seen) >= 35
    assert found.mean() >= 0.85, f"{found.mean():.3f} of {len(seen)} stretches"
    assert np.count_nonzero(~near) == 0, edges[~near]


@pytest.mark.parametrize("profile", ["hill", "ramp"])
@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_hills_and_ramps_have_no_faces(profile: str, seed: int) -> None:
    """A 15° hillside and a 30° ramp onto a 0.69 m platform (seen head-on at 4-5 m) are drivable,
    their bends included: no face, although the noise along a ray there is larger than the rise over a
    few pixels (runs that straddle the ramp's top fit bent lines that stand apart only there: the
    test of the runs one row farther out rejects them)."""
    edges, _ = _faces(profile, seed)
    assert len(edges) == 0, edges
