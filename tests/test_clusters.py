"""Euclidean clustering kernel against a brute-force reference (scipy cKDTree pairs + csgraph)."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
import pytest
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from cloud2grid.kernels import KernelLimitError
from cloud2grid.kernels.clusters import euclidean_clusters, group_by_label


def brute_force(pts: npt.NDArray[np.float32], tol: float) -> npt.NDArray[np.int32]:
    """Components of the graph joining points at most ``tol`` apart (float64 distances, as the kernel)."""
    pairs = cKDTree(pts.astype(np.float64)).query_pairs(tol, output_type="ndarray")
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(len(pts), len(pts)))
    return connected_components(graph, directed=False)[1].astype(np.int32)


def assert_same_partition(a: npt.NDArray[np.int32], b: npt.NDArray[np.int32]) -> None:
    """Equal partitions: the label pairs form a bijection."""
    pairs = np.unique(np.stack([a, b], axis=1), axis=0)
    assert len(pairs) == len(np.unique(a)) == len(np.unique(b))


def _blobs(rng: np.random.Generator, n: int) -> npt.NDArray[np.float32]:
    """Gaussian blobs, a plane patch and uniform noise: components of very different sizes."""
    centres = rng.uniform(-2, 2, size=(8, 3))
    blobs = np.concatenate([c + rng.normal(0, 0.05, size=(n // 16, 3)) for c in centres])
    gx, gy = np.meshgrid(np.arange(0, 0.6, 0.02), np.arange(0, 0.4, 0.02))
    plane = np.stack([gx.ravel() + 3, gy.ravel(), np.full(gx.size, 0.5)], axis=1)
    noise = rng.uniform(-3, 4, size=(n // 2, 3))
    return np.concatenate([blobs, plane, noise]).astype(np.float32)


@pytest.mark.parametrize(
    ("seed", "n", "tol"),
    [(0, 2000, 0.05), (1, 3000, 0.08), (2, 5000, 0.03), (3, 800, 0.25), (4, 4000, 0.12)],
)
def test_partition_equals_brute_force_on_random_clouds(seed: int, n: int, tol: float) -> None:
    rng = np.random.default_rng(seed)
    for pts in (rng.uniform(0, 1, size=(n, 3)).astype(np.float32), _blobs(rng, n)):
        comps = euclidean_clusters(pts, tol)
        ref = brute_force(pts, tol)
        assert_same_partition(comps.labels, ref)
        assert comps.sizes.sum() == len(pts)
        np.testing.assert_array_equal(np.bincount(comps.labels), comps.sizes)


def test_labels_numbered_by_first_point_and_exact_threshold() -> None:
    # points on a line 0.1 apart: chains join at tol >= 0.1, nothing joins below
    pts = np.array([[0.0, 0, 0], [5, 5, 5], [0.1, 0, 0], [0.2, 0, 0], [5.05, 5, 5]], np.float32)
    comps = euclidean_clusters(pts, 0.1001)
    assert comps.labels.tolist() == [0, 1, 0, 0, 1]
    assert comps.sizes.tolist() == [3, 2]
    comps = euclidean_clusters(pts, 0.06)
    assert comps.labels.tolist() == [0, 1, 2, 3, 1]


def test_duplicates_vertical_stacks_and_wide_extent() -> None:
    rng = np.random.default_rng(7)
    # many identical points, long vertical columns (one xy column, long z-sorted runs)
    stack = np.zeros((300, 3), np.float32)
    stack[:, 2] = np.repeat(np.arange(100) * 0.02, 3)
    stack[150:, 2] += 10.0  # a gap splits the column
    # spread over 2 km in x, y: the column index falls back to its hashed form
    far = rng.uniform(-1000, 1000, size=(500, 3)).astype(np.float32)
    far[::2] = far[1::2] + rng.normal(0, 0.01, size=(250, 3)).astype(np.float32)
    pts = np.concatenate([stack, far])
    comps = euclidean_clusters(pts, 0.05)
    assert_same_partition(comps.labels, brute_force(pts, 0.05))
    assert comps.labels[0] == comps.labels[149] != comps.labels[150]


def test_empty_and_errors() -> None:
    comps = euclidean_clusters(np.empty((0, 3), np.float32), 0.1)
    assert len(comps.labels) == 0 and len(comps.sizes) == 0
    with pytest.raises(KernelLimitError, match="positive"):
        euclidean_clusters(np.zeros((3, 3), np.float32), 0.0)
    with pytest.raises(KernelLimitError, match="too small"):
        euclidean_clusters(np.array([[1e6, 0, 0]], np.float32), 1e-6)


def test_group_by_label() -> None:
    labels = np.array([2, -1, 0, 2, 1, 0, -1, 2], np.int32)
    order, starts = group_by_label(labels, 3)
    assert starts.tolist() == [0, 2, 3, 6]
    assert order[0:2].tolist() == [2, 5] and order[2:3].tolist() == [4] and order[3:6].tolist() == [0, 3, 7]


def _reference_hull(xy: npt.NDArray[np.float64]) -> set[tuple[float, float]]:
    """Vertices of the convex hull by a plain monotone chain over every point (collinear dropped)."""
    pts = sorted(set(map(tuple, xy.tolist())))
    if len(pts) <= 2:
        return set(pts)

    def half(seq: list[tuple[float, float]]) -> list[tuple[float, float]]:
        out: list[tuple[float, float]] = []
        for p in seq:
            while (
                len(out) >= 2
                and (
                    (out[-1][0] - out[-2][0]) * (p[1] - out[-2][1])
                    - (out[-1][1] - out[-2][1]) * (p[0] - out[-2][0])
                )
                <= 0
            ):
                out.pop()
            out.append(p)
        return out

    return set(half(pts)[:-1] + half(pts[::-1])[:-1])


@pytest.mark.parametrize("seed", range(6))
def test_convex_hull_and_footprints_against_a_plain_chain(seed: int) -> None:
    """The hull drops the points inside the polygon of the extreme points before sorting
    (Akl–Toussaint); blobs, thin walls, lines, duplicates and grid-aligned sets give the
    same vertices as a monotone chain over every point, and the per-group footprints agree."""
    from cloud2grid.kernels.clusters import cluster_footprints, convex_hull

    rng = np.random.default_rng(seed)
    wall = np.stack([np.full(3000, 2.0) + rng.normal(0, 0.01, 3000), rng.uniform(-2, 2, 3000)], axis=1)
    grid = np.stack(np.meshgrid(np.arange(20) * 0.03, np.arange(15) * 0.03), axis=-1).reshape(-1, 2)
    line = np.stack([np.linspace(0, 1, 50), np.linspace(0, 2, 50)], axis=1)
    sets = [
        rng.normal(0, 1, size=(5000, 2)),
        wall,
        grid,
        line,
        np.repeat(rng.uniform(0, 1, size=(30, 2)), 5, axis=0),
        np.array([[1.0, 1.0]] * 4),
        rng.uniform(0, 1, size=(3, 2)),
    ]
    for xy in sets:
        hull = convex_hull(xy)
        assert set(map(tuple, hull.tolist())) == _reference_hull(xy)
        assert len(hull) == len(_reference_hull(xy))
    xyz = np.concatenate([np.column_stack([s, np.full(len(s), float(i))]) for i, s in enumerate(sets)])
    labels = np.concatenate([np.full(len(s), i, np.int32) for i, s in enumerate(sets)])
    order, starts = group_by_label(labels, len(sets))
    weights = np.arange(len(xyz), dtype=np.int32) % 3
    hulls, hull_start, rects, stats = cluster_footprints(xyz.astype(np.float32), order, starts, weights, 0.5)
    for i, s in enumerate(sets):
        got = hulls[hull_start[i] : hull_start[i + 1]]
        assert set(map(tuple, got.tolist())) == _reference_hull(s.astype(np.float32).astype(np.float64))
        members = labels == i
        assert stats[i].tolist() == [weights[members].sum(), i - 0.5, i - 0.5]
        # the rectangle holds every point, and no rectangle on a hull edge is smaller
        cx, cy, lu, lv, ux, uy = rects[i]
        q = s.astype(np.float32).astype(np.float64) - [cx, cy]
        assert np.all(np.abs(q @ [ux, uy]) <= lu / 2 + 1e-9) and np.all(
            np.abs(q @ [-uy, ux]) <= lv / 2 + 1e-9
        )
        best = np.inf
        for a, b in zip(got, np.roll(got, -1, axis=0), strict=True):
            e = b - a
            if np.hypot(*e) == 0:
                continue
            u = e / np.hypot(*e)
            pu, pv = got @ u, got @ [-u[1], u[0]]
            best = min(best, np.ptp(pu) * np.ptp(pv))
        if len(got) >= 3:
            assert lu * lv == pytest.approx(best, rel=1e-9, abs=1e-12)
