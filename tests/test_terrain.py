"""Terrain model: kernels with known answers, the model on synthetic ground, the methods on it."""

from __future__ import annotations

import math

import numpy as np
import pytest

import cloud2grid.frames.terrain as terrain_module
from cloud2grid.core.cloud import PointCloud
from cloud2grid.core.errors import ConfigError
from cloud2grid.core.grid import FREE, OCCUPIED, UNKNOWN
from cloud2grid.core.labels import PointLabel
from cloud2grid.frames.terrain import (
    TerrainCells,
    TerrainParams,
    estimate_terrain,
    terrain_cells,
    terrain_from_cells,
    terrain_halo,
    terrain_lattice,
)
from cloud2grid.kernels.terrain import (
    bin_points,
    cell_statistics,
    continue_planes,
    envelope_reject,
    lattice_bands,
    lattice_cells,
    lowest_surface,
    pit_rims,
    remove_dips,
    slope_envelope,
    step_cells,
    stream_statistics,
    supported_cells,
    terrain_drops,
)
from cloud2grid.methods import get_method

RNG = np.random.default_rng(7)


def _ground(f, extent: float = 8.0, step: float = 0.05, noise: float = 0.005) -> np.ndarray:  # type: ignore[no-untyped-def]
    """A dense sampling of the surface z = f(x, y) over [-extent, extent]², with noise."""
    c = np.arange(-extent, extent, step) + step / 2
    x, y = np.meshgrid(c, c)
    z = f(x, y) + RNG.normal(0, noise, x.shape)
    return np.stack([x.ravel(), y.ravel(), z.ravel()], axis=1).astype(np.float32)


def _box(x0: float, y0: float, x1: float, y1: float, h: float, step: float = 0.03) -> np.ndarray:
    """Top and sides of an axis-aligned box standing on z = 0."""
    xs = np.arange(x0, x1, step)
    ys = np.arange(y0, y1, step)
    zs = np.arange(0.0, h, step)
    top = np.array([(x, y, h) for x in xs for y in ys])
    sides = [(x, y, z) for z in zs for x in xs for y in (y0, y1)] + [
        (x, y, z) for z in zs for y in ys for x in (x0, x1)
    ]
    return np.vstack([top, np.array(sides)]).astype(np.float32)


# ------------------------------------------------------------------ kernels


def test_robust_low_ignores_an_isolated_return_below_the_rest() -> None:
    # one cell: a stray return 1 m below six ground returns at z = 0 ± 1 cm
    pts = np.array(
        [[0.1, 0.1, -1.0]] + [[0.05 * k, 0.1, 0.01 * (k % 3) - 0.01] for k in range(6)], np.float32
    )
    keep = np.ones(len(pts), bool)
    _, start, _, sx = bin_points(pts, keep, (0.0, 0.0, 0.4), (1, 1))
    zlow, *_ = cell_statistics(
        sx, start, (0.0, 0.0, 0.4), (1, 1), gap=0.05, band=0.2, min_consistent=2, clear=1.0
    )
    assert zlow[0] == pytest.approx(-0.01, abs=1e-6)
    # a lone cell far below three neighbours is a dip the envelope must not follow
    z = np.array([0.0, 0.0, 0.0, -2.0], np.float32)
    assert np.isnan(remove_dips(z, np.arange(4, dtype=np.int32), (2, 2), 0.3)[3])


@pytest.mark.parametrize("offset", [(0, 0), (2, 1)])
def test_streamed_statistics_are_the_sorted_ones_bit_for_bit(offset: tuple[int, int]) -> None:
    """``stream_statistics`` (no sorted copy) gives ``bin_points`` + ``cell_statistics`` exactly —
    float64 moments included — also in cells whose lowest point is an isolated return (the robust
    low is another point) and for a window of the lattice; its runs hold every point once."""
    n = 4000
    xy = RNG.uniform(0.0, 2.0, (n, 2))
    z = 0.02 * RNG.standard_normal(n) + 0.3 * (xy[:, 0] > 1.2)
    z[RNG.choice(n, 30, replace=False)] -= 0.8  # strays below the rest
    pts = np.column_stack([xy, z]).astype(np.float32)
    pts[::97, 2] = np.nan
    keep = RNG.uniform(size=n) > 0.1
    lattice, shape = (0.0, 0.0, 0.25), (6, 5)
    args = (0.05, 0.2, 2, 1.0, offset)
    _, start, _, sx = bin_points(pts, keep, lattice, shape, offset)
    ref = cell_statistics(sx, start, lattice, shape, *args)
    run, run_cell, count, *got = stream_statistics(pts, keep, lattice, shape, *args)
    assert np.array_equal(count, np.diff(start))
    for a, b in zip(ref, got, strict=True):
        assert a.dtype == b.dtype and np.array_equal(a, b, equal_nan=True)
    lowest = np.array([sx[start[c] : start[c + 1], 2].min() for c in ref[2]])
    assert (ref[0][ref[2]] > lowest).sum() >= 3  # cells whose lowest point is no robust low
    lens = np.diff(run)
    used = run_cell >= 0
    assert lens.sum() == n and np.array_equal(np.bincount(run_cell[used], lens[used], 30), count)


def test_slope_envelope_is_the_highest_slope_limited_surface_below_the_points() -> None:
    # a 1 x 5 row: ground at 0, then a 1 m post in the middle cell, unknown at the ends
    z = np.array([np.nan, 0.0, 1.0, 0.0, np.nan], np.float32)
    env = slope_envelope(z, (1, 5), rise=0.25)
    np.testing.assert_allclose(env, [0.25, 0.0, 0.25, 0.0, 0.25])


def test_envelope_ignores_stray_returns_side_by_side_far_under_bare_ground() -> None:
    # 9 x 9 lattice of bare ground at 0.3 m; two neighbouring cells hold one return each 14 m
    # below it (a reflection): they shield each other from the 3 x 3 dip test, and without the
    # 5 x 5 test the envelope sinks under them and rejects every candidate for 20 m around
    zlow = np.full(81, 0.3, np.float32)
    zlow[40] = zlow[41] = -14.4
    zc = np.where(zlow > 0, np.float32(0.3), np.float32(np.nan)).astype(np.float32)
    occ = np.arange(81, dtype=np.int32)
    old = zc.copy()
    envelope_reject(old, zlow, occ, (9, 9), 0.3, 0.28, 0.08)
    assert np.isfinite(old).sum() == 0
    new = zc.copy()
    envelope_reject(new, zlow, occ, (9, 9), 0.3, 0.28, 0.08, narrow=1.5)
    assert np.isfinite(new).sum() == 79
    # a pit 5 cells wide with ground on its floor still shapes the envelope: every cell of the rim
    # stands on something as seen from the floor (its own ground, inside, stays)
    pit = np.full((9, 9), 0.3, np.float32)
    pit[2:7, 2:7] = -14.4
    zc2 = pit.ravel().copy()
    envelope_reject(zc2, pit.ravel(), occ, (9, 9), 0.3, 0.28, 0.08, narrow=1.5)
    assert np.isfinite(zc2).sum() == 25 and np.all(zc2[np.isfinite(zc2)] < 0)


def test_step_cells_mark_a_ledge_not_a_ramp() -> None:
    # a row of 0.1 m cells: level, then a 30° ramp (rises 0.058 per cell), level top
    ramp = np.concatenate([np.zeros(3), np.tan(np.radians(30)) * 0.1 * np.arange(1, 6), np.full(3, 0.289)])
    grade = np.concatenate([np.zeros(3), np.full(5, np.tan(np.radians(30))), np.zeros(3)]).astype(np.float32)
    z = ramp.astype(np.float32)
    assert not step_cells(z, z + 0.01, np.ones(11, bool), grade, 11, 1, 0.1, 0.12).any()
    # the same rise as a 0.15 m curb between two level stretches
    curb = np.array([0, 0, 0, 0, 0.15, 0.15, 0.15], np.float32)
    out = step_cells(curb, curb + 0.01, np.ones(7, bool), np.zeros(7, np.float32), 7, 1, 0.1, 0.12)
    np.testing.assert_array_equal(np.flatnonzero(out), [4, 5])  # the upper side, within 2 cells


def test_pit_rims_are_the_envelope_drops_with_lower_ground_only_beyond() -> None:
    # a row of cells outward from the sensor at x = -0.5: level ground, then a 0.5 m deep pit
    # (cells 6-9); the envelope (0.07 m per cell) drops the rim cells before the pit, which are rims
    # (lower ground only beyond); a lid (cells 13-15, 0.4 m) with floor on both sides is none
    n = 20
    low = np.zeros(n, dtype=np.float32)
    low[6:10] = -0.5
    low[13:16] = 0.4
    pre = low.copy()
    zc = pre.copy()
    zc[[3, 4, 5, 13, 14, 15]] = np.nan  # what envelope_reject drops
    rim = pit_rims(pre, zc, low, (0.0, 0.0, 0.1), (1, n), (-0.5, 0.05, 1.5), 0.1, 0.07, 0.03, 0.3, 10)
    assert np.isfinite(rim[[3, 4, 5]]).all() and np.allclose(rim[[3, 4, 5]], 0.0)
    assert np.isnan(rim[13:16]).all()  # lower ground before it: it stands on something
    assert np.isnan(rim[[0, 1, 2, 10, 11, 12]]).all()  # kept by the envelope (or no pit)
    # scan lines farther apart than a cell (a sparse far ring): no rim
    far = pit_rims(pre, zc, low, (100.0, 0.0, 0.1), (1, n), (-0.5, 0.05, 1.5), 0.1, 0.07, 0.03, 0.3, 10)
    assert np.isnan(far).all()


def test_drops_do_not_flood_the_plain_the_sensor_stands_on() -> None:
    # a floor (t = 0) with a 0.5 m platform (columns 10-14) and a 0.6 m deep pit (columns 22-25),
    # sensor above the floor left of the lattice: the cells right behind the platform's far face
    # drop from it, but the floor beyond is the sensor's own level, no hole; the pit's floor is
    rows, cols, s = 10, 30, 0.2
    t = np.zeros((rows, cols), dtype=np.float32)
    t[:, 10:15] = 0.5
    t[:, 22:26] = -0.6
    ev = np.ones((rows, cols), dtype=np.bool_)
    count = np.full((rows, cols), 10, dtype=np.int32)
    depth = terrain_drops(
        t, ev, count, t + 0.02, t, (0.0, 0.0, s), (rows, cols), (-1.0, 1.0, 1.5), 0.3, 0.2, 0.0, 0.0
    ).reshape(rows, cols)
    assert (depth[:, 15] > 0).all()  # the foot of the platform's far face, seen from its top
    assert (depth[:, 18:21] == 0).all()  # the floor beyond: the sensor's own level
    assert (depth[:, 22:26] > 0.5).all()  # the pit's floor, below its rim
    assert (depth[:, :10] == 0).all()


def test_supported_cells_between_agreeing_ground_not_across_a_step() -> None:
    # a 6 x 6 lattice (0.4 m cells) of confident ground evidence on a 10 % grade along x, with
    # three sparse cells that fit no plane of their own (no evidence)
    rows, cols, s = 6, 6, 0.4
    _j, i = np.mgrid[0:rows, 0:cols]
    t = (0.1 * s * i).astype(np.float32).ravel()
    ev = np.ones(rows * cols, np.bool_)
    conf = np.ones(rows * cols, np.float32)
    gx = np.full(rows * cols, 0.1, np.float32)
    gy = np.zeros(rows * cols, np.float32)
    nband = np.full(rows * cols, 2, np.int32)
    holes = [2 * cols + 2, 3 * cols + 4, 0]
    ev[holes] = False
    gx[holes] = np.nan
    gy[holes] = np.nan
    out = supported_cells(t, ev, conf, gx, gy, nband, (rows, cols), s, 0.5, 0.08, 2, 5)
    assert out.all()  # every neighbour's plane predicts the hole's terrain: observed ground
    # a dense cell that failed on its own points is no ground; low-confidence neighbours do not count
    dense = nband.copy()
    dense[holes[0]] = 5
    assert not supported_cells(t, ev, conf, gx, gy, dense, (rows, cols), s, 0.5, 0.08, 2, 5)[holes[0]]
    weak = np.where(ev, 0.25, 0.0).astype(np.float32)
    assert (supported_cells(t, ev, weak, gx, gy, nband, (rows, cols), s, 0.5, 0.08, 2, 5) == ev).all()
    # the corner hole has 3 neighbours: with 4 required it stays unseen; 0 = the evidence alone
    assert not supported_cells(t, ev, conf, gx, gy, nband, (rows, cols), s, 0.5, 0.08, 4, 5)[0]
    assert (supported_cells(t, ev, conf, gx, gy, nband, (rows, cols), s, 0.5, 0.08, 0, 5) == ev).all()
    # a curb: the cells beyond column 3 stand 0.15 m up; a hole on the face has neighbours on both
    # levels, whose planes disagree: not observed ground — while one inside the sidewalk is
    step = (t + np.where(i.ravel() >= 3, 0.15, 0.0)).astype(np.float32)
    face = 2 * cols + 3
    side = 2 * cols + 5
    ev2 = np.ones(rows * cols, np.bool_)
    ev2[[face, side]] = False
    step[face] = 0.5 * (step[face - 1] + step[face + 1])
    out = supported_cells(step, ev2, conf, gx, gy, nband, (rows, cols), s, 0.5, 0.08, 2, 5)
    assert not out[face] and out[side]


def _noisy_hillside(step: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """A 15° hillside 6-8 m from a depth camera 1.5 m up, some 5 points per 0.1 m cell, depth noise
    0.002 x range² along the rays (7-13 cm); ``step`` m higher beyond y = 0 (a curb up the hill)."""
    rng = np.random.default_rng(seed)
    sensor = np.array([0.0, 0.0, 1.5])
    x, y = np.meshgrid(np.arange(6.0, 8.0, 0.045), np.arange(-1.0, 1.0, 0.045), indexing="ij")
    x = x.ravel() + rng.uniform(-0.02, 0.02, x.size)
    y = y.ravel() + rng.uniform(-0.02, 0.02, y.size)
    z = np.tan(np.radians(15.0)) * (x - 6.0) + np.where(y > 0.0, step, 0.0)
    ray = np.stack([x, y, z], axis=1) - sensor
    r = np.linalg.norm(ray, axis=1, keepdims=True)
    return (sensor + ray * (1.0 + 0.002 * r * rng.normal(size=r.shape))).astype(np.float32), sensor


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_pooled_step_test_tells_a_noisy_slope_from_a_step_as_high_as_the_noise(
    seed: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Per cell the depth noise (7-13 cm) hides a 0.15 m step; pooled over 5 x 5 cells the slope's
    windows fit one plane within the noise (their planes within 3 cm of the truth) and no window
    across the step does, shifted ones included. Both LOCAL paths (points sorted by cell, streamed in runs) read the same
    points."""
    p = TerrainParams(cell_size=0.1, tolerance=0.03, gap=0.03, max_rms=0.015, own_count=30, clearance=1.0,
                      range_noise=0.002)  # fmt: skip
    lattice, shape = terrain_lattice((6.0, -1.0, 8.0, 1.0), 0.1)
    j, i = np.mgrid[0 : shape[0], 0 : shape[1]]
    cx, cy = 6.05 + 0.1 * i.ravel(), -0.95 + 0.1 * j.ravel()
    inner = (cx > 6.3) & (cx < 7.7)
    for step in (0.0, 0.15):
        pts, sensor = _noisy_hillside(step, seed)
        level = terrain_cells(pts, p, lattice, shape, sensor=sensor).level
        truth = np.tan(np.radians(15.0)) * (cx - 6.0) + np.where(cy > 0.0, step, 0.0)
        apart = inner & (np.abs(cy) > 0.35) & (np.abs(cy) < 0.7)  # no window reaches the step
        assert np.isfinite(level[apart]).mean() >= 0.95
        # (3 cm: a cell whose own window failed by chance takes a shifted window's plane, one cell out)
        assert np.nanmax(np.abs(level[apart] - truth[apart])) < 0.03
        across = inner & (np.abs(cy) < 0.1)
        if step == 0.0:
            assert np.isfinite(level[across]).all()
        else:  # no own window across the step is one surface; by chance a shifted one may be (1 in 28)
            assert np.isfinite(level[across]).mean() <= 0.1
        # without range noise (LiDAR) there is no pooled test
        bare = terrain_cells(pts, p.model_copy(update={"range_noise": 0.0}), lattice, shape, sensor=sensor)
        assert not np.isfinite(bare.level).any()
        with monkeypatch.context() as m:
            m.setattr(terrain_module, "STREAM_POINTS_PER_CELL", 0)
            streamed = terrain_cells(pts, p, lattice, shape, sensor=sensor)
        assert streamed.runs is not None
        assert np.array_equal(streamed.level, level, equal_nan=True)


def _noisy_ground_with_rock(seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Level ground 6-8 m from a depth camera 1.5 m up (some 5 points per 0.1 m cell, depth noise
    0.002 x range² along the rays: 8-13 cm) with a 0.3 m rock on the 2 x 2 cells at x 6.9-7.1, y ±0.1."""
    rng = np.random.default_rng(seed)
    sensor = np.array([0.0, 0.0, 1.5])
    x, y = np.meshgrid(np.arange(6.0, 8.0, 0.045), np.arange(-1.0, 1.0, 0.045), indexing="ij")
    x = x.ravel() + rng.uniform(-0.02, 0.02, x.size)
    y = y.ravel() + rng.uniform(-0.02, 0.02, y.size)
    z = np.where((np.abs(x - 7.0) < 0.1) & (np.abs(y) < 0.1), 0.3, 0.0)
    ray = np.stack([x, y, z], axis=1) - sensor
    r = np.linalg.norm(ray, axis=1, keepdims=True)
    return (sensor + ray * (1.0 + 0.002 * r * rng.normal(size=r.shape))).astype(np.float32), sensor


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_shifted_pooled_windows_give_the_ground_beside_a_rock_its_plane(seed: int) -> None:
    """Two cells from a rock every 5 x 5 window centred on the cell holds it (not one surface); the
    window shifted one cell away from the rock does not: with pool_shift 1 the cell takes its plane
    (within 3 cm of the ground), with 0 it has none. The rock's cells and the cells next to it, whose
    shifted windows all hold the rock, get no level either way."""
    p = TerrainParams(cell_size=0.1, tolerance=0.03, gap=0.03, max_rms=0.015, own_count=30, clearance=1.0,
                      range_noise=0.002)  # fmt: skip
    lattice, shape = terrain_lattice((6.0, -1.0, 8.0, 1.0), 0.1)
    j, i = np.mgrid[0 : shape[0], 0 : shape[1]]
    # Chebyshev distance in cells from the rock's cells (i 9-10, j 9-10)
    d = np.maximum(np.maximum(9 - i, i - 10), np.maximum(9 - j, j - 10)).clip(min=0).ravel()
    pts, sensor = _noisy_ground_with_rock(seed)
    fixed = terrain_cells(pts, p.model_copy(update={"pool_shift": 0}), lattice, shape, sensor=sensor).level
    level = terrain_cells(pts, p, lattice, shape, sensor=sensor).level
    assert p.pool_shift == 1
    assert not np.isfinite(fixed[d <= 2]).any() and not np.isfinite(level[d <= 1]).any()
    # (a shifted window must fit within 0.9 x the noise: some of the few beside the rock's flank do not)
    ring = d == 2
    assert np.isfinite(level[ring]).mean() >= 0.5
    assert np.nanmax(np.abs(level[ring])) < 0.03
    # a cell whose own window is one surface keeps its plane
    own = np.isfinite(fixed)
    assert np.array_equal(level[own], fixed[own])


def test_continue_planes_takes_back_a_ramp_cell_not_a_lid() -> None:
    # a 30° ramp rising along +x (0.4 m cells): the middle cell lost its candidate to the envelope
    rows, cols, s = 3, 4, 0.4
    g = math.tan(math.radians(30.0))
    i = np.arange(rows * cols) % cols
    t = (g * s * i).astype(np.float32)
    gx = np.full(rows * cols, g, np.float32)
    gy = np.zeros(rows * cols, np.float32)
    nband = np.full(rows * cols, 20.0, np.float32)
    ev = np.ones(rows * cols, np.bool_)
    hole = cols + 2
    ev[hole] = False
    cand = np.where(ev, np.nan, t).astype(np.float32)
    args = (nband, (rows, cols), s, 0.08, math.tan(math.radians(35.0)) * s, 4.0, 5)

    def run(t0: np.ndarray, ev0: np.ndarray, c0: np.ndarray, gx0: np.ndarray) -> np.ndarray:
        tt, conf, e = t0.copy(), np.ones(rows * cols, np.float32), ev0.copy()
        continue_planes(tt, conf, e, np.zeros(rows * cols, np.bool_), c0, gx0, gy, *args)
        return e

    assert run(np.where(ev, t, np.float32(0.0)), ev, cand, gx)[hole]
    # a level lid 0.4 m above level ground: no neighbour's plane meets it
    flat = np.zeros(rows * cols, np.float32)
    lid = np.where(ev, np.nan, np.float32(0.4)).astype(np.float32)
    assert not run(flat, ev, lid, flat)[hole]
    # the same ramp cell standing more above observed ground beside it than the slope allows
    low = np.where(ev, t, np.float32(0.0))
    low[hole + cols] = t[hole] - 0.5
    assert not run(low, ev, cand, gx)[hole]
    # a sparse cell (fewer than own_count band points) is not taken back
    sparse = (nband.copy(), *args[1:])
    sparse[0][hole] = 2.0
    tt, conf, e = t.copy(), np.ones(rows * cols, np.float32), ev.copy()
    continue_planes(tt, conf, e, np.zeros(rows * cols, np.bool_), cand, gx, gy, *sparse)
    assert not e[hole]


def test_lowest_surface_keeps_any_plane_and_cuts_a_roof() -> None:
    # a 40° hillside sampled with gaps (every third cell empty): opening keeps a plane of any slope
    rows, cols = 30, 40
    j, i = np.mgrid[0:rows, 0:cols]
    hill = (np.tan(np.radians(40.0)) * i + 0.1 * j).astype(np.float32)
    z = hill.copy()
    z[(i + 2 * j) % 3 == 0] = np.nan
    objects, opened = lowest_surface(z.ravel(), (rows, cols), 0.15, 12)
    assert not objects.any()
    fin = np.isfinite(z.ravel())
    np.testing.assert_allclose(opened[fin], z.ravel()[fin], atol=1e-5)
    assert np.isnan(opened[~fin]).all()
    # near the edge a window reaching past it cuts the rising plane by its grade per step: allowed
    grade = np.full(rows * cols, np.tan(np.radians(40.0)) + 0.1, np.float32)
    assert not lowest_surface(z.ravel(), (rows, cols), 0.15, 12, grade)[0].any()
    # a flat roof cut by the lattice's edge is still a roof
    edge = z.copy()
    edge[20:, 30:] = float(np.nanmax(hill)) + 5.0
    flat = np.where((j >= 20) & (i >= 30), 0.0, grade.reshape(rows, cols)).ravel()
    cut = lowest_surface(edge.ravel(), (rows, cols), 0.15, 12, flat)[0].reshape(rows, cols)
    assert cut[20:, 30:][np.isfinite(edge[20:, 30:])].all() and not cut[:20].any() and not cut[:, :30].any()
    # a flat roof 16 cells long across the slope, 4 along it, 5 m above the ground at its uphill
    # eaves: every roof cell is an object, no hillside cell is, and the opened surface lies far
    # below the roof
    roof = (j >= 8) & (j < 24) & (i >= 10) & (i < 14)
    z[roof] = float(hill[23, 13]) + 5.0
    objects, opened = lowest_surface(z.ravel(), (rows, cols), 0.15, 12)
    on = roof.ravel() & fin
    assert objects[on].all() and not objects[~roof.ravel()].any()
    assert np.all(opened[on] < z[roof][0] - 3.0)
    # with windows narrower than half the roof's width it is a plateau: not cut
    assert not lowest_surface(z.ravel(), (rows, cols), 0.15, 1)[0][roof.ravel()].any()


def test_lowest_surface_keeps_the_terrain_off_wide_roofs() -> None:
    # airborne view (no sensor) of a 25° hillside with a flat roof 10 m along the slope and 30 m
    # across, 4 m above the ground at its uphill eaves; 1 point per m²
    rng = np.random.default_rng(3)
    xy = rng.uniform(0.0, 80.0, (6400, 2))
    hill = np.tan(np.radians(25.0)) * xy[:, 0]
    roof = (xy[:, 0] > 30) & (xy[:, 0] < 40) & (xy[:, 1] > 20) & (xy[:, 1] < 50)
    z = np.where(roof, np.tan(np.radians(25.0)) * 40.0 + 4.0, hill) + rng.normal(0, 0.03, len(xy))
    pts = np.column_stack([xy, z]).astype(np.float32)
    base = {"cell_size": 1.0, "max_slope": 50.0, "tolerance": 0.3, "gap": 0.3, "max_rms": 0.15,
            "full_count": 1.0, "own_count": 4, "clearance": 40.0, "max_step": 0.5}  # fmt: skip
    centre = np.array([[35.0, 35.0], [31.5, 22.0], [38.5, 48.0]])
    truth = np.tan(np.radians(25.0)) * centre[:, 0]
    on = estimate_terrain(pts, TerrainParams(**base))
    assert on.at(centre[:1])[0] > truth[0] + 3.0  # without the filter the terrain climbs onto the roof
    ter = estimate_terrain(pts, TerrainParams(**base, object_window=18.0))
    # under the roof the ground is carried in from the hillside around it (mean of the neighbours
    # outward, so within a metre or so on this slope), several metres below the roof
    roof_z = np.tan(np.radians(25.0)) * 40.0 + 4.0
    np.testing.assert_allclose(ter.at(centre), truth, atol=1.5)
    assert np.all(ter.at(centre) < roof_z - 3.0)
    assert not ter.evidence.ravel()[ter.cells_of(centre)[0]].any()
    off_roof = ~roof & (xy[:, 0] > 5) & (xy[:, 0] < 75) & (xy[:, 1] > 5) & (xy[:, 1] < 75)
    assert np.sqrt(np.mean(ter.height_above(pts[off_roof]) ** 2)) < 0.1  # the hillside itself


# ------------------------------------------------------------------ the model


def test_terrain_follows_a_hill_and_not_a_box() -> None:
    hill = _ground(lambda x, y: 0.2 * x)  # 11.3° slope
    box = _box(2.0, -0.5, 2.6, 0.1, 0.45)
    box[:, 2] += 0.2 * box[:, 0]
    pts = np.vstack([hill, box])
    ter = estimate_terrain(pts, TerrainParams(cell_size=0.3), sensor=(0.0, 0.0, 1.0))
    xy = np.array([[-4.0, 3.0], [0.0, 0.0], [5.0, -6.0]])
    np.testing.assert_allclose(ter.at(xy), 0.2 * xy[:, 0], atol=0.02)
    # under the box the ground is carried in from around it (within a tenth), never its lid
    assert abs(float(ter.at(np.array([[2.3, -0.2]]))[0]) - 0.46) < 0.12
    h = ter.height_above(box)
    lid = box[:, 2] - 0.2 * box[:, 0] > 0.44
    assert np.all(h[lid] > 0.4)
    # RMSE over the hill itself
    assert np.sqrt(np.mean(ter.height_above(hill) ** 2)) < 0.015  # 5 mm noise, planes per 0.3 m cell


def test_terrain_drops_impossible_returns_below_seen_ground() -> None:
    # flat ground seen from 1.7 m; five returns 1.5 m "below" the ground at 6 m (a puddle's mirror)
    ground = _ground(lambda x, y: 0.0 * x, extent=8.0, step=0.1)
    ghost = np.array([[6.0 + 0.02 * k, 0.3, -1.5] for k in range(5)], np.float32)
    pts = np.vstack([ground, ghost])
    ter = estimate_terrain(pts, TerrainParams(), sensor=(0.0, 0.0, 1.7))
    assert ter.outliers[-5:].all() and not ter.outliers[:-5].any()
    assert abs(float(ter.at(np.array([[6.0, 0.3]]))[0])) < 0.02
    # without a sensor there is no line of sight: nothing can be called impossible
    assert not estimate_terrain(pts, TerrainParams()).outliers.any()


def test_terrain_confidence_falls_off_away_from_evidence() -> None:
    ground = _ground(lambda x, y: 0.0 * x, extent=3.0, step=0.05)
    ground = ground[(np.abs(ground[:, 0]) < 1.0) | (ground[:, 0] > 2.5)]  # a 1.5 m gap without returns
    ter = estimate_terrain(ground, TerrainParams(reach=3), sensor=(0.0, 0.0, 1.0))
    flat, _ = ter.cells_of(np.array([[0.0, 0.0], [1.2, 0.0], [1.6, 0.0]]))
    conf = ter.confidence.ravel()[flat]
    assert conf[0] == pytest.approx(1.0) and conf[0] > conf[1] > conf[2] > 0


def _rough_yard() -> np.ndarray:
    """A hill with a box, a curb and a pit, half the coordinates rounded to 0.1 m (exactly on
    lattice borders at 0.1 / 0.2 / 0.4 m cells), in a shuffled order."""
    hill = _ground(
        lambda x, y: np.where(x > 1.0, np.tan(np.radians(12)) * (x - 1.0), 0.0), extent=6.0, step=0.07
    )
    hill[(np.abs(hill[:, 0] + 3) < 0.8) & (np.abs(hill[:, 1] - 2) < 0.8), 2] -= 0.5  # a pit
    hill[hill[:, 1] < -3.0, 2] += 0.15  # a curb up to a sidewalk
    pts = np.vstack([hill, _box(-1.0, -1.5, -0.2, -0.6, 0.5)])
    k = len(pts) // 2
    pts[:k] = np.round(pts[:k], 1)
    return pts[RNG.permutation(len(pts))]


@pytest.mark.parametrize("sensor", [None, (0.3, -0.2, 1.6)])
def test_local_stage_on_tiles_with_the_halo_is_the_whole_lattice(sensor) -> None:  # type: ignore[no-untyped-def]
    """The LOCAL stage run on each tile's points plus the halo ring gives the tile's cells bit for bit
    as on the whole cloud; without the halo, border cells differ (the halo is needed)."""
    pts = _rough_yard()
    p = TerrainParams(cell_size=0.4, range_noise=0.001)
    keep = np.ones(len(pts), dtype=bool)
    lo, hi = pts[:, :2].min(axis=0), pts[:, :2].max(axis=0)
    lattice, shape = terrain_lattice((float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])), p.cell_size)
    whole = terrain_cells(pts, p, lattice, shape, keep=keep, sensor=sensor)
    assert np.isfinite(whole.candidate).sum() > 200
    halo = terrain_halo(p)
    cell = lattice_cells(pts, keep, lattice, shape)
    ci, cj = cell % shape[1], cell // shape[1]
    assert np.array_equal(lattice_bands(pts, keep, lattice, shape, 3), np.where(cell >= 0, cj // 3, -1))
    merged = TerrainCells.empty(shape)
    bare = TerrainCells.empty(shape)
    tile = 7
    for j0 in range(0, shape[0], tile):
        for i0 in range(0, shape[1], tile):
            cols, rows = min(tile, shape[1] - i0), min(tile, shape[0] - j0)
            a0, b0 = max(i0 - halo, 0), max(j0 - halo, 0)
            a1, b1 = min(i0 + cols + halo, shape[1]), min(j0 + rows + halo, shape[0])
            mine = (ci >= a0) & (ci < a1) & (cj >= b0) & (cj < b1)
            part = terrain_cells(
                pts[mine], p, lattice, shape, sensor=sensor, window=(a0, b0, a1 - a0, b1 - b0)
            )
            merged.paste(part.crop(i0, j0, cols, rows))
            own = (ci >= i0) & (ci < i0 + cols) & (cj >= j0) & (cj < j0 + rows)
            bare.paste(terrain_cells(pts[own], p, lattice, shape, sensor=sensor, window=(i0, j0, cols, rows)))
    for f in TerrainCells.FIELDS:
        assert np.array_equal(getattr(merged, f), getattr(whole, f), equal_nan=True), f
    assert not np.array_equal(bare.candidate, whole.candidate, equal_nan=True)
    # the global stage on the merged tiles is the one-pass terrain; CLASSIFY is pointwise (chunks)
    one = estimate_terrain(pts, p, sensor=sensor, sensor_ground=0.0 if sensor else None, ego_radius=0.5)
    ter = terrain_from_cells(
        merged, p, lattice, sensor=sensor, sensor_ground=0.0 if sensor else None, ego_radius=0.5
    )
    for name in ("height", "confidence", "evidence", "points", "low", "top", "gradient", "outlier_cells"):
        assert np.array_equal(getattr(ter, name), getattr(one, name), equal_nan=True), name
    flags = np.concatenate([ter.outliers_of(c) for c in np.array_split(pts, 5)])
    assert np.array_equal(flags, one.outliers)


def test_outliers_of_classifies_points_of_flagged_cells() -> None:
    ground = _ground(lambda x, y: 0.0 * x, extent=8.0, step=0.1)
    ghost = np.array([[6.0 + 0.02 * k, 0.3, -1.5] for k in range(5)], np.float32)
    ter = estimate_terrain(np.vstack([ground, ghost]), TerrainParams(), sensor=(0.0, 0.0, 1.7))
    assert ter.outlier_cells.sum() >= 1
    probe = np.array(
        [[6.05, 0.3, -1.0], [6.05, 0.3, 0.0], [-6.0, 0.3, -1.0], [6.05, 0.3, np.nan]], np.float32
    )
    assert ter.outliers_of(probe).tolist() == [True, False, False, False]
    assert not ter.outliers_of(probe, np.zeros(4, dtype=bool)).any()


# ------------------------------------------------------------------ the methods on it


def _hill_scene() -> PointCloud:
    """A 15° hillside rising along +x from x = 2 m with a 0.4 m box on it, seen from 1 m up."""

    def surface(x, y):  # type: ignore[no-untyped-def]
        return np.tan(np.radians(15.0)) * np.maximum(x - 2.0, 0.0)

    pts = _ground(surface, extent=6.0, step=0.04, noise=0.003)
    box = _box(3.0, 1.0, 3.5, 1.5, 0.4, step=0.02)
    box[:, 2] += surface(3.0, 0.0)
    pose = np.eye(4)
    pose[2, 3] = 1.0
    return PointCloud(np.vstack([pts, box]), sensor_pose=pose)


def _state(grid, x: float, y: float) -> int:  # type: ignore[no-untyped-def]
    i, j = grid.spec.world_to_cell([[x, y]])[0]
    return int(grid.data[j, i])


@pytest.mark.parametrize("method", ["height", "slope", "fogg"])
def test_methods_on_the_terrain_free_hill_occupied_box(method: str) -> None:
    cloud = _hill_scene()
    extra = {"fogg": {"range_mode": "euclidean", "depth_max": 10.0, "ground_tolerance": 0.05, "leaf_x": 0.05,
                      "leaf_y": 0.05, "leaf_z": 0.05, "cluster_tolerance": 0.1, "min_cluster_size": 5},
             "slope": {"search_radius": 0.2}}.get(method, {})  # fmt: skip
    m = get_method(method)
    grid = m.run(cloud, m.make_params({"resolution": 0.1, "ground_model": "terrain", **extra}))
    for x, y in ((4.5, -2.0), (5.0, 3.0), (1.0, -4.0)):  # the hill and the flat ground at its foot
        assert _state(grid, x, y) == FREE, (method, x, y)
    assert _state(grid, 3.25, 1.25) == OCCUPIED  # the box lid: flat, 0.4 m above the hill
    for name in ("terrain_height", "terrain_confidence", "height_above_terrain", "step", "drop"):
        assert grid.layers[name].shape == grid.spec.shape
    i, j = grid.spec.world_to_cell([[5.0, 0.0]])[0]
    assert grid.layers["terrain_height"][j, i] == pytest.approx(np.tan(np.radians(15)) * 3.0, abs=0.03)
    if method != "slope":  # against one flat plane the hill is an obstacle from about 0.4 m up
        plane = m.run(cloud, m.make_params({"resolution": 0.1, **extra}))
        assert _state(plane, 5.0, 3.0) != FREE


def test_height_labels_overhang_negative_and_ignored() -> None:
    ground = _ground(lambda x, y: 0.0 * x, extent=4.0, step=0.05)
    slab = np.array([[1.0 + 0.05 * i, 0.05 * j, 2.5] for i in range(10) for j in range(10)], np.float32)
    post = np.array([[-2.0, -2.0, 0.05 * k] for k in range(1, 20)], np.float32)
    pts = np.vstack([ground, slab, post])
    pose = np.eye(4)
    pose[2, 3] = 1.0
    m = get_method("height")
    grid = m.run(
        PointCloud(pts, sensor_pose=pose), m.make_params({"resolution": 0.1, "ground_model": "terrain"})
    )
    lab = grid.point_labels
    assert lab is not None
    n = len(ground)
    assert np.all(lab[n : n + len(slab)] == PointLabel.OVERHANG)
    assert np.all(lab[n + len(slab) + 3 :] == PointLabel.OBSTACLE)  # the post above 0.1 m
    assert _state(grid, 1.2, 0.2) == FREE  # under the slab
    assert _state(grid, -2.0, -2.0) == OCCUPIED


def test_negative_obstacle_a_pit_seen_from_its_edge_and_the_flag() -> None:
    # flat ground with a 0.5 m deep pit at x in [2, 4], |y| < 1, seen from 2 m up: the first
    # 0.5 m behind its near edge lie in its shadow, the rest of its floor is seen
    def surface(x, y):  # type: ignore[no-untyped-def]
        return np.where((x > 2.0) & (x < 4.0) & (np.abs(y) < 1.0), -0.5, 0.0)

    h = 2.0
    pts = _ground(surface, extent=6.0, step=0.04, noise=0.003)
    pit = (pts[:, 0] > 2.0) & (pts[:, 0] < 4.0) & (np.abs(pts[:, 1]) < 1.0)
    with np.errstate(divide="ignore"):
        above_edge = h + (pts[:, 2] - h) * (2.0 / pts[:, 0]) > 0.0  # the ray clears the near edge
    pose = np.eye(4)
    pose[2, 3] = h
    cloud = PointCloud(pts[~pit | above_edge], sensor_pose=pose)
    m = get_method("height")
    params = {"resolution": 0.1, "ground_model": "terrain", "terrain": {"scan_resolution": 0.3}}
    grid = m.run(cloud, m.make_params(params))
    assert _state(grid, 2.2, 0.0) == OCCUPIED  # missing ground behind the edge
    assert _state(grid, 3.5, 0.0) == OCCUPIED  # the pit's visible floor, 0.5 m below the edge
    assert _state(grid, 1.0, 0.0) == FREE and _state(grid, 5.0, 0.0) == FREE
    off = m.run(cloud, m.make_params({**params, "negative_obstacles": False}))
    assert _state(off, 2.2, 0.0) == UNKNOWN and _state(off, 3.5, 0.0) == FREE


def test_points_inside_the_ego_radius_neither_mark_nor_block() -> None:
    # a ring of vehicle returns at 0.6 m around the sensor, a wall at 5 m; fogg with the ego radius
    ground = _ground(lambda x, y: 0.0 * x, extent=6.0, step=0.05)
    a = np.linspace(0, 2 * math.pi, 400, endpoint=False)
    body = np.stack([0.6 * np.cos(a), 0.6 * np.sin(a), np.full_like(a, 0.5)], axis=1).astype(np.float32)
    wall = np.array([[5.0, y, z] for y in np.arange(-1, 1, 0.03) for z in np.arange(0, 1, 0.05)], np.float32)
    pose = np.eye(4)
    pose[2, 3] = 1.2
    cloud = PointCloud(np.vstack([ground, body, wall]), sensor_pose=pose)
    m = get_method("fogg")
    values = {"resolution": 0.1, "ground_model": "terrain", "min_range": 1.0, "range_mode": "euclidean",
              "depth_max": 10.0, "ground_tolerance": 0.05, "leaf_x": 0.05, "leaf_y": 0.05, "leaf_z": 0.05,
              "cluster_tolerance": 0.1, "min_cluster_size": 5}  # fmt: skip
    grid = m.run(cloud, m.make_params(values))
    assert _state(grid, 0.6, 0.0) != OCCUPIED and _state(grid, 0.0, 0.6) != OCCUPIED  # the body ring
    assert _state(grid, 3.0, 0.0) == FREE  # rays from the sensor cross the ring
    assert _state(grid, 5.0, 0.0) == OCCUPIED
    inside = m.run(cloud, m.make_params({**values, "min_range": 0.0}))
    assert _state(inside, 0.6, 0.0) == OCCUPIED  # without the radius the body is an obstacle


def test_no_missing_ground_beyond_the_range_limit() -> None:
    # flat ground seen from 2 m up with returns kept to 4 m: the ground beyond is missing because
    # the range filter dropped it, not because the terrain drops — no negative obstacle there
    pts = _ground(lambda x, y: 0.0 * x, extent=6.0, step=0.04, noise=0.003)
    pose = np.eye(4)
    pose[2, 3] = 2.0
    m = get_method("height")
    params = {
        "resolution": 0.1,
        "ground_model": "terrain",
        "max_range": 4.0,
        "terrain": {"scan_resolution": 0.3},
    }
    grid = m.run(PointCloud(pts, sensor_pose=pose), m.make_params(params))
    assert np.count_nonzero(grid.data == OCCUPIED) == 0
    assert np.count_nonzero(grid.data == FREE) > 0.9 * np.pi * (4.0**2 - 2.0**2) / 0.01


@pytest.mark.parametrize("method", ["height", "slope", "fogg"])
def test_airborne_preset_low_vegetation_is_an_obstacle_for_every_method(method: str) -> None:
    # an airborne-like tile (0.5 m spacing) on a 20° hillside; 6 cells hold one return 0.35 m
    # above the ground among their ground returns (shrubs): above the preset's obstacle height
    # (0.25 m) but below the terrain's max_step (0.5 m). Every method marks them, as height does.
    from cloud2grid.frames.presets import PRESETS

    def surface(x, y):  # type: ignore[no-untyped-def]
        return np.tan(np.radians(20.0)) * x

    pts = _ground(surface, extent=20.0, step=0.5, noise=0.02)
    shrubs = np.array([[x + 0.5, y + 0.5, 0.0] for x in (-6.0, 0.0, 6.0) for y in (-5.0, 5.0)], np.float32)
    shrubs[:, 2] = surface(shrubs[:, 0], shrubs[:, 1]) + 0.35
    m = get_method(method)
    values = PRESETS["als"].method_values(method, set(m.params.model_fields))
    grid = m.run(PointCloud(np.vstack([pts, shrubs])), m.make_params(values))
    for x, y, _ in shrubs:
        assert _state(grid, x, y) == OCCUPIED, (method, x, y)
    for x, y in ((-3.0, 0.0), (3.0, 2.0), (9.0, -8.0)):
        assert _state(grid, x + 0.5, y + 0.5) == FREE, (method, x, y)


def test_fogg_ground_below_keeps_returns_under_the_ground() -> None:
    # flat ground at z = 0 with a patch of returns 0.3 m below it: outside the ground band's
    # tolerance (unknown cells) unless ground_below reaches them
    ground = _ground(lambda x, y: 0.0 * x, extent=3.0, step=0.05)
    low = (ground[:, 0] > 1.0) & (ground[:, 0] < 2.0)
    ground[low, 2] -= 0.3
    m = get_method("fogg")
    values = {"resolution": 0.1, "range_mode": "euclidean", "depth_max": None, "raycast": False,
              "ground_tolerance": 0.1, "leaf_x": 0.1, "leaf_y": 0.1, "leaf_z": 0.1, "min_cluster_size": 3}  # fmt: skip
    plain = m.run(PointCloud(ground), m.make_params(values))
    assert _state(plain, 1.5, 0.0) == UNKNOWN and _state(plain, -1.5, 0.0) == FREE
    deep = m.run(PointCloud(ground), m.make_params({**values, "ground_below": 0.5}))
    assert _state(deep, 1.5, 0.0) == FREE and _state(deep, -1.5, 0.0) == FREE
    assert deep.stats["out_of_band_points"] == 0
    with pytest.raises(ConfigError, match="ground_below"):
        m.make_params({**values, "ground_below": 0.05})


def _camera_frame(
    occluder: tuple[float, float, float, float, float] | None = None,
    dropout: tuple[float, float, float, float] | None = None,
) -> PointCloud:
    """A depth camera 1.5 m up, pitched 45° down, 60° x 47° field of view, 240 x 320 rays on a flat
    floor; optionally a horizontal slab (x0, y0, x1, y1, z: a chair seat) in the way and a floor
    patch (x0, y0, x1, y1) that returns nothing (far floor at a grazing angle)."""
    rows, cols = 240, 320
    f = (cols / 2) / math.tan(math.radians(30.0))
    v, u = np.mgrid[0:rows, 0:cols].astype(np.float64)
    body = np.stack([np.ones_like(u), -(u - (cols - 1) / 2) / f, -(v - (rows - 1) / 2) / f], -1).reshape(
        -1, 3
    )
    t = math.radians(45.0)
    rot = np.array([[math.cos(t), 0.0, math.sin(t)], [0.0, 1.0, 0.0], [-math.sin(t), 0.0, math.cos(t)]])
    d = body @ rot.T
    o = np.array([0.0, 0.0, 1.5])
    with np.errstate(divide="ignore", invalid="ignore"):
        r = np.where(d[:, 2] < 0, -o[2] / d[:, 2], np.inf)
        if occluder is not None:
            x0, y0, x1, y1, z = occluder
            rs = (z - o[2]) / d[:, 2]
            px, py = o[0] + rs * d[:, 0], o[1] + rs * d[:, 1]
            hit = (rs > 0) & (px >= x0) & (px <= x1) & (py >= y0) & (py <= y1)
            r = np.where(hit & (rs < r), rs, r)
    p = o + d * r[:, None]
    if dropout is not None:
        x0, y0, x1, y1 = dropout
        p[
            (p[:, 0] >= x0) & (p[:, 0] <= x1) & (p[:, 1] >= y0) & (p[:, 1] <= y1) & (np.abs(p[:, 2]) < 1e-6)
        ] = np.nan
    p[~np.isfinite(r) | (r > 8.0)] = np.nan
    pose = np.eye(4)
    pose[:3, :3] = rot
    pose[:3, 3] = o
    return PointCloud(p.astype(np.float32), shape=(rows, cols), sensor_pose=pose)


@pytest.mark.parametrize(
    ("occluder", "dropout", "needs_floor"),
    [
        (None, None, False),  # the frustum's sides and far edge: never looked at
        ((1.8, -0.3, 2.2, 0.3, 0.45), None, False),  # the shadow of a seat: hidden by it, not a hole
        (None, (2.5, -0.4, 3.1, 0.4), True),  # no return from a floor patch: a depth camera dropout
    ],
    ids=["frustum", "occluder-shadow", "dropout"],
)
def test_no_missing_ground_outside_the_view_behind_occluders_or_at_dropouts(
    occluder: tuple[float, float, float, float, float] | None,
    dropout: tuple[float, float, float, float] | None,
    needs_floor: bool,
) -> None:
    cloud = _camera_frame(occluder, dropout)
    m = get_method("height")
    terrain = {"cell_size": 0.1, "scan_resolution": 0.11, "hole_needs_floor": needs_floor}
    grid = m.run(cloud, m.make_params({"resolution": 0.05, "ground_model": "terrain", "terrain": terrain}))
    assert np.count_nonzero(grid.layers["drop"] > 0) == 0
    if occluder is not None:  # the seat itself is an obstacle, its shadow unknown
        assert _state(grid, 2.0, 0.0) == OCCUPIED and _state(grid, 2.9, 0.0) == UNKNOWN
    if dropout is not None:
        assert _state(grid, 2.8, 0.0) == UNKNOWN
        lidar_like = m.run(  # without the far-side rule the dropout reads as a hole (what LiDAR presets do)
            cloud,
            m.make_params(
                {
                    "resolution": 0.05,
                    "ground_model": "terrain",
                    "terrain": {**terrain, "hole_needs_floor": False},
                }
            ),
        )
        assert _state(lidar_like, 2.8, 0.0) == OCCUPIED


def test_no_missing_ground_between_the_rings_of_a_32_beam_lidar() -> None:
    # flat ground scanned by 32 beams 1.33° apart from 2 m up (HDL-32E): the rings lie 0.8 m
    # apart at 8 m and 2 m apart at 12 m — the gaps between them are no holes
    from cloud2grid.frames.presets import PRESETS

    el = np.radians(np.arange(-30.67, -5.0, 1.33))
    az = np.radians(np.arange(0.0, 360.0, 0.2))
    e, a = np.meshgrid(el, az)
    r = 2.0 / np.tan(-e)
    keep = r < 25.0
    pts = np.stack([r * np.cos(a), r * np.sin(a), np.zeros_like(r)], axis=-1)[keep].astype(np.float32)
    pose = np.eye(4)
    pose[2, 3] = 2.0
    m = get_method("height")
    values = PRESETS["velodyne_hdl32"].method_values("height", set(m.params.model_fields))
    grid = m.run(PointCloud(pts, sensor_pose=pose), m.make_params(values))
    assert np.count_nonzero(grid.layers["drop"]) == 0
    assert np.count_nonzero(grid.data == OCCUPIED) == 0
