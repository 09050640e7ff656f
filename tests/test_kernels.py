"""Shared kernels against plain-numpy references."""

from __future__ import annotations

import numpy as np
import pytest

from cloud2grid.kernels import KernelLimitError
from cloud2grid.kernels.spatial_hash import bucket_of, build, pack_key
from cloud2grid.kernels.voxel import BandFilter, VoxelFrame, classify_voxelize, voxelize


def _cloud(n: int = 20000, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    pts = rng.uniform(-2.0, 3.0, size=(n, 3)).astype(np.float32)
    pts[::50] = np.nan
    return pts


@pytest.mark.parametrize("leaf", [0.1, (0.3, 0.2, 0.05)])
def test_voxelize_matches_numpy_unique(leaf: float | tuple[float, float, float]) -> None:
    pts = _cloud()
    vox = voxelize(pts, leaf)
    finite = np.isfinite(pts).all(axis=1)
    keys = np.floor(pts[finite].astype(np.float64) / np.asarray(leaf)).astype(np.int64)
    uniq, inv, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    assert len(vox.centroids) == len(uniq)
    sums = np.zeros((len(uniq), 3))
    np.add.at(sums, inv.ravel(), pts[finite])
    ref = sums / counts[:, None]
    # match voxels by the first point that fell in them
    ours = vox.centroids[vox.point_voxel[finite]]
    np.testing.assert_allclose(ours, ref[inv.ravel()], atol=1e-5)
    assert np.all(vox.point_voxel[~finite] == -1)
    assert vox.counts.sum() == finite.sum()


def test_voxelize_min_points_and_mask() -> None:
    pts = np.array([[0.01, 0.01, 0.01], [0.02, 0.02, 0.02], [0.55, 0.55, 0.55], [0.9, 0.9, 0.9]], np.float32)
    vox = voxelize(pts, 0.1, min_points=2)
    np.testing.assert_allclose(vox.centroids, [[0.015, 0.015, 0.015]], atol=1e-7)
    assert vox.point_voxel.tolist() == [0, 0, -1, -1]
    vox = voxelize(pts, 0.1, mask=np.array([False, True, True, False]))
    assert len(vox.centroids) == 2 and vox.point_voxel.tolist() == [-1, 0, 1, -1]
    with pytest.raises(KernelLimitError, match="positive"):
        voxelize(pts, 0.0)
    with pytest.raises(KernelLimitError, match="overflow"):
        voxelize(np.array([[1e6, 0, 0]], np.float32), 0.001)


def test_spatial_hash_finds_every_neighbour() -> None:
    pts = _cloud(3000, seed=2)
    r = 0.25
    h = build(pts, r)
    finite = np.isfinite(pts).all(axis=1)
    assert np.all(h.point_bucket[~finite] == -1)
    for p in np.flatnonzero(finite)[:200]:
        i, j, k = h.cell_ijk[p]
        found: list[int] = []
        for di in (-1, 0, 1):
            for dj in (-1, 0, 1):
                for dk in (-1, 0, 1):
                    b = bucket_of(h.table_keys, h.table_bucket, pack_key(i + di, j + dj, k + dk))
                    if b >= 0:
                        found.extend(h.order[h.starts[b] : h.starts[b + 1]].tolist())
        cand = np.array(found)
        d = np.linalg.norm(pts[cand] - pts[p], axis=1)
        ref = np.flatnonzero(np.linalg.norm(pts - pts[p], axis=1) <= r)
        assert set(cand[d <= r].tolist()) == set(ref.tolist())


def test_voxelize_grows_its_table() -> None:
    # every point in its own voxel: more voxels than the first capacity guess
    pts = np.random.default_rng(5).uniform(0, 100, size=(5000, 3)).astype(np.float32)
    vox = voxelize(pts, 0.001)
    assert len(vox.centroids) == 5000
    np.testing.assert_allclose(vox.centroids[vox.point_voxel], pts, atol=1e-5)


def _band_reference(pts: np.ndarray, band: BandFilter) -> tuple[np.ndarray, np.ndarray]:
    """Labels (PointLabel values) and the obstacle mask, in plain numpy float64."""
    p = pts.astype(np.float64)
    finite = np.isfinite(p).all(axis=1)
    d = p - np.asarray(band.origin)
    r = np.linalg.norm(d, axis=1)
    depth = d @ np.asarray(band.axis) if any(band.axis) else r
    with np.errstate(invalid="ignore"):
        keep = (
            (depth >= band.depth_min)
            & (depth <= band.depth_max)
            & (r >= band.range_min)
            & (r <= band.range_max)
        )
        h = p[:, 2] - band.ground_z
        keep &= (h >= -band.ground_tolerance) & (h <= band.max_height)
        ground = keep & (h <= band.ground_tolerance)
    obstacle = keep & ~ground
    labels = np.where(~finite, 0, np.where(ground, 1, np.where(obstacle, 2, 3)))
    return labels, obstacle


@pytest.mark.parametrize("axis", [(1.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.6, 0.8, 0.0)])
def test_classify_voxelize_matches_numpy(axis: tuple[float, float, float]) -> None:
    pts = _cloud(30000, seed=3)
    band = BandFilter((0.5, -0.2, 1.0), axis, 0.3, 3.5, 0.2, 4.0, -0.5, 0.1, 2.0)
    c, s = np.cos(0.4), np.sin(0.4)
    axes = ((c, s, 0.0), (0.0, 0.0, -1.0), (-s, c, 0.0))  # a rotated, shifted lattice
    frame = VoxelFrame((0.5, -0.2, 1.0), axes)
    res = classify_voxelize(pts, (0.1, 0.07, 0.05), band, frame=frame)
    labels, obstacle = _band_reference(pts, band)
    np.testing.assert_array_equal(res.labels, labels)
    assert res.n_finite == np.isfinite(pts).all(axis=1).sum()
    assert (res.n_ground, res.n_obstacle) == ((labels == 1).sum(), obstacle.sum())
    assert np.all(res.point_voxel[~obstacle] == -1)
    q = (pts[obstacle].astype(np.float64) - frame.origin) @ np.asarray(axes).T
    keys = np.floor(q / np.array([0.1, 0.07, 0.05])).astype(np.int64)
    _, inv, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    sums = np.zeros((counts.size, 3))
    np.add.at(sums, inv.ravel(), pts[obstacle])
    ours = res.centroids[res.voxel_kept[res.point_voxel[obstacle]]]
    np.testing.assert_allclose(ours, (sums / counts[:, None])[inv.ravel()], atol=1e-5)
    assert len(res.centroids) == counts.size and res.counts.sum() == obstacle.sum()
    band_pts = pts[(labels == 1) | (labels == 2)]
    np.testing.assert_allclose(res.lo, band_pts[:, :2].min(axis=0), atol=1e-6)
    np.testing.assert_allclose(res.hi, band_pts[:, :2].max(axis=0), atol=1e-6)


def test_classify_voxelize_min_points() -> None:
    pts = np.array([[1.01, 0, 0.5], [1.02, 0, 0.5], [1.5, 0, 0.5], [1.0, 0, 0.0], [np.nan, 0, 0]], np.float32)
    band = BandFilter((0, 0, 0), (1, 0, 0), 0.0, 10.0, 0.0, 10.0, 0.0, 0.05, 2.0)
    res = classify_voxelize(pts, 0.1, band, min_points=2)
    assert res.labels.tolist() == [2, 2, 2, 1, 0]
    assert len(res.centroids) == 1 and res.counts.tolist() == [2]
    kept = res.voxel_kept[res.point_voxel[:3]]
    assert kept.tolist() == [0, 0, -1]


def test_bounds_on_the_integer_order_of_floats() -> None:
    """finite_bounds / range_bounds reduce float32 bit patterns as integers (and range_rows keeps
    the rows range_bounds bounds): negatives, −0.0,
    infinities, NaN rows, a mask and the range limits all as a plain-numpy reference."""
    from cloud2grid.kernels.points import finite_bounds, finite_rows, range_bounds, range_rows

    pts = _cloud(5000, seed=3)
    pts[7] = [np.inf, 0.0, 0.0]
    pts[8] = [-0.0, -np.inf, 1.0]
    pts[9] = [-0.0, -0.0, 0.0]
    finite = np.isfinite(pts).all(axis=1)
    np.testing.assert_array_equal(finite_rows(pts), finite)
    lo, hi, n = finite_bounds(pts)
    assert n == finite.sum()
    np.testing.assert_array_equal(lo, pts[finite, :2].min(axis=0))
    np.testing.assert_array_equal(hi, pts[finite, :2].max(axis=0))
    mask = np.zeros(len(pts), bool)
    mask[100:110] = True
    lo, hi, n = finite_bounds(pts, mask)
    sel = pts[finite & mask]
    assert n == len(sel)
    np.testing.assert_array_equal(lo, sel[:, :2].min(axis=0))
    np.testing.assert_array_equal(hi, sel[:, :2].max(axis=0))
    origin = np.array([0.5, -0.25, 0.1])
    d = pts - origin.astype(np.float32)
    r2 = np.einsum("ij,ij->i", d, d)
    for rmin, rmax in ((1.0, 2.5), (0.0, 1.5), (2.0, np.inf)):
        with np.errstate(invalid="ignore"):
            keep = finite & (r2 >= np.float32(rmin) ** 2) & (r2 <= np.float32(rmax) ** 2)
        np.testing.assert_array_equal(range_rows(pts, origin, rmin, rmax), keep)
        lo, hi, n = range_bounds(pts, origin, rmin, rmax)
        assert n == keep.sum()
        np.testing.assert_array_equal(lo, pts[keep, :2].min(axis=0))
        np.testing.assert_array_equal(hi, pts[keep, :2].max(axis=0))
    np.testing.assert_array_equal(range_rows(pts, None, 0.0, np.inf), finite)  # no limits: finite rows
    lo, hi, n = finite_bounds(np.full((4, 3), np.nan, np.float32))
    assert n == 0 and np.all(np.isinf(lo)) and np.all(np.isinf(hi))


def test_height_grid_matches_numpy() -> None:
    """The two height passes (labels + cells, then per-cell scatter) against numpy, with range
    limits, a grid smaller than the cloud (points outside it ignored) and the hole test."""
    from cloud2grid.kernels.height import height_grid

    pts = _cloud(20000, seed=4)
    origin = np.array([0.2, 0.1, 0.5])
    geom = np.array([-1.0, -1.5, 1.0, 0.0, 1 / 0.25, 0.0, 0.0])  # 0.25 m cells from (-1, -1.5)
    w, h = 12, 10
    cells = height_grid(
        pts, geom, w, h, origin=origin, range_min=0.5, range_max=3.0,
        ground_z=0.2, min_obstacle_height=0.3, max_obstacle_height=1.5, hole_depth=1.0,
    )  # fmt: skip
    finite = np.isfinite(pts).all(axis=1)
    d = pts - origin.astype(np.float32)
    with np.errstate(invalid="ignore"):
        r2 = np.einsum("ij,ij->i", d, d)
        in_range = finite & (r2 >= np.float32(0.5) ** 2) & (r2 <= np.float32(3.0) ** 2)
        i = np.floor((pts[:, 0] + 1.0) / 0.25)
        j = np.floor((pts[:, 1] + 1.5) / 0.25)
    inside = (i >= 0) & (i < w) & (j >= 0) & (j < h)
    hh = pts[:, 2].astype(np.float64) - 0.2
    counted = in_range & inside & (hh <= 1.5)
    obstacle = counted & ((hh >= 0.3) | (hh < -1.0))
    ground = counted & ~obstacle
    labels = np.where(finite, 3, 0)
    labels[ground] = 1
    labels[obstacle] = 2
    np.testing.assert_array_equal(cells.labels, labels)
    flat = np.where(counted, j * w + i, -1).astype(np.int64)
    np.testing.assert_array_equal(cells.obstacle, np.bincount(flat[obstacle], minlength=w * h))
    np.testing.assert_array_equal(cells.ground, np.bincount(flat[ground], minlength=w * h))
    top = np.full(w * h, np.nan, np.float32)
    np.fmax.at(top, flat[counted], hh[counted].astype(np.float32))
    bottom = np.full(w * h, np.nan, np.float32)
    np.fmin.at(bottom, flat[counted], hh[counted].astype(np.float32))
    np.testing.assert_array_equal(cells.max_height, top)
    np.testing.assert_array_equal(cells.min_height, bottom)
    assert cells.per_label.tolist() == [np.count_nonzero(labels == v) for v in range(5)]
    assert cells.in_range == in_range.sum()


def test_bucket_sort_is_a_stable_counting_sort() -> None:
    from cloud2grid.io.pointstore import PointStore
    from cloud2grid.kernels.binning import bucket_sort

    rng = np.random.default_rng(4)
    dt = np.dtype([("xyz", np.float32, (3,)), ("seq", np.int64)])
    rec = np.empty(5000, dt)
    rec["xyz"] = rng.normal(size=(5000, 3))
    rec["seq"] = np.arange(5000)
    ids = rng.integers(-1, 7, 5000)  # -1: dropped
    out = np.empty((6000, dt.itemsize), np.uint8)
    counts = bucket_sort(rec.view(np.uint8).reshape(5000, -1), ids, 7, out)
    keep = ids >= 0
    ref = rec[keep][np.argsort(ids[keep], kind="stable")]
    assert np.array_equal(counts, np.bincount(ids[keep], minlength=7))
    assert np.array_equal(out[: counts.sum()].reshape(-1).view(dt), ref)
    with pytest.raises(ValueError, match="at least as many rows"):
        bucket_sort(rec.view(np.uint8).reshape(5000, -1), ids, 7, out[:10])
    # the store gathers runs of several adds (and chunks bigger than a run) in arrival order
    with PointStore(dt, 1, 7, run_points=700) as store:
        for a, b in [(0, 300), (300, 650), (650, 1900), (1900, 5000)]:
            store.add(rec[a:b], ids[a:b])
        store.finish()
        for j in range(7):
            assert np.array_equal(store.read(0, j, 1, j + 1)["seq"], rec["seq"][ids == j])
