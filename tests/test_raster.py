"""Conservative polygon fill, point binning and 2D free-space rays, against plain references."""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
import pytest

from cloud2grid.core.grid import GridSpec
from cloud2grid.kernels.raster import bin_labelled_points, fill_convex, fill_convex_polygons
from cloud2grid.kernels.raycast import cast_free


def rectangle(cx: float, cy: float, length: float, width: float, angle_deg: float) -> npt.NDArray[np.float64]:
    a = math.radians(angle_deg)
    u = np.array([math.cos(a), math.sin(a)]) * length / 2
    v = np.array([-math.sin(a), math.cos(a)]) * width / 2
    c = np.array([cx, cy])
    return np.array([c - u - v, c + u - v, c + u + v, c - u + v])


def touches_closed(poly: npt.NDArray[np.float64], i: int, j: int, eps: float = 1e-9) -> bool:
    """Separating-axis test: does the closed convex polygon meet the closed cell [i, i+1] × [j, j+1]?"""
    cell = np.array([[i, j], [i + 1, j], [i + 1, j + 1], [i, j + 1]], float)
    axes = [np.array([1.0, 0.0]), np.array([0.0, 1.0])]
    k = len(poly)
    for a in range(k):
        e = poly[(a + 1) % k] - poly[a]
        if np.hypot(*e) > 0:
            axes.append(np.array([-e[1], e[0]]))
    if k == 2 or (k > 2 and np.linalg.matrix_rank(poly[1:] - poly[0], tol=1e-12) < 2):
        e = poly.max(axis=0) - poly.min(axis=0)  # degenerate: a segment
        axes.append(np.array([-e[1], e[0]]) if np.hypot(*e) > 0 else np.array([1.0, 1.0]))
    for ax in axes:
        p, q = poly @ ax, cell @ ax
        if p.max() < q.min() - eps or q.max() < p.min() - eps:
            return False
    return True


def inside_samples(
    poly: npt.NDArray[np.float64], shape: tuple[int, int], per_cell: int = 12
) -> set[tuple[int, int]]:
    """Cells holding a supersample strictly inside the polygon (dense supersampling reference)."""
    h, w = shape
    s = (np.arange(per_cell) + 0.5) / per_cell
    gx, gy = np.meshgrid(np.arange(w)[:, None] + s, np.arange(h)[:, None] + s)
    pts = np.stack([gx.ravel(), gy.ravel()], axis=1)
    inside = np.ones(len(pts), bool)
    k = len(poly)
    area = sum(poly[a, 0] * poly[(a + 1) % k, 1] - poly[(a + 1) % k, 0] * poly[a, 1] for a in range(k))
    sign = 1.0 if area > 0 else -1.0
    for a in range(k):
        e = poly[(a + 1) % k] - poly[a]
        cross = e[0] * (pts[:, 1] - poly[a, 1]) - e[1] * (pts[:, 0] - poly[a, 0])
        inside &= sign * cross > 1e-9
    cells = np.floor(pts[inside]).astype(int)
    return {(int(i), int(j)) for i, j in cells}


def _filled(poly: npt.NDArray[np.float64], shape: tuple[int, int] = (40, 50)) -> npt.NDArray[np.bool_]:
    mask = np.zeros(shape, np.bool_)
    fill_convex(mask, np.ascontiguousarray(poly, dtype=np.float64))
    return mask


def _check_conservative_and_tight(poly: npt.NDArray[np.float64], shape: tuple[int, int] = (40, 50)) -> None:
    mask = _filled(poly, shape)
    filled = {(int(i), int(j)) for j, i in zip(*np.nonzero(mask), strict=True)}
    must = inside_samples(poly, shape) if len(poly) > 2 else set()
    assert must <= filled, f"cells inside the polygon left empty: {sorted(must - filled)[:5]}"
    extra = [c for c in filled if not touches_closed(poly, *c)]
    assert not extra, f"cells filled that the polygon does not touch: {extra[:5]}"


@pytest.mark.parametrize("angle", [0.0, 30.0, 45.0, 90.0, 12.5, -60.0, 179.0])
def test_rotated_rectangles_match_supersampling(angle: float) -> None:
    for cx, cy, length, width in [(20.3, 17.7, 14.2, 6.1), (9.9, 8.4, 5.0, 0.7), (25.0, 20.0, 11.0, 11.0)]:
        _check_conservative_and_tight(rectangle(cx, cy, length, width, angle))


def test_axis_aligned_rectangle_on_cell_borders() -> None:
    # the reference divides by zero here; edges exactly on cell borders stay conservative
    poly = np.array([[10.0, 5.0], [18.0, 5.0], [18.0, 9.0], [10.0, 9.0]])
    mask = _filled(poly)
    rows, cols = np.nonzero(mask)
    assert rows.min() == 5 and rows.max() == 9 and cols.min() == 10 and cols.max() == 18
    assert mask[5:9, 10:18].all()
    _check_conservative_and_tight(poly)


def test_random_convex_polygons() -> None:
    rng = np.random.default_rng(3)
    import cv2

    for _ in range(60):
        pts = rng.uniform(0, 1, size=(rng.integers(3, 30), 2)) * rng.uniform(0.5, 30) + rng.uniform(-5, 35, 2)
        hull = cv2.convexHull(pts.astype(np.float32)).reshape(-1, 2).astype(np.float64)
        if len(hull) >= 3:
            _check_conservative_and_tight(hull)


@pytest.mark.parametrize(
    "poly",
    [
        np.array([[7.5, 3.25]]),  # a point
        np.array([[7.5, 3.5], [7.5, 3.5], [7.5, 3.5], [7.5, 3.5]]),  # a zero-size rectangle
        np.array([[2.2, 6.0], [19.7, 6.0]]),  # horizontal segment on a cell border
        np.array([[4.0, 1.3], [4.0, 22.9]]),  # vertical segment on a cell border
        np.array([[1.1, 1.7], [30.4, 20.2]]),  # diagonal segment
        rectangle(15.2, 12.1, 10.0, 0.0, 33.0),  # zero-width rectangle (collinear corners)
    ],
)
def test_degenerate_footprints(poly: npt.NDArray[np.float64]) -> None:
    mask = _filled(poly)
    assert mask.any()
    # every cell the segment / point passes through is filled (dense samples along it)
    d = np.linalg.norm(poly[:, None] - poly[None], axis=2)
    a, b = np.unravel_index(np.argmax(d), d.shape)  # the segment's ends
    line = poly[a] + np.linspace(0, 1, 5001)[:, None] * (poly[b] - poly[a])
    cells = np.floor(line).astype(int)
    assert mask[cells[:, 1], cells[:, 0]].all()
    extra = [(i, j) for j, i in zip(*np.nonzero(mask), strict=True) if not touches_closed(poly, i, j)]
    assert not extra


def test_clipping_and_batch() -> None:
    big = rectangle(25, 20, 200, 200, 10)  # covers the whole grid
    assert _filled(big).all()
    outside = rectangle(-40, -40, 5, 5, 0)
    assert not _filled(outside).any()
    polys = [rectangle(10, 10, 4, 2, 0), np.array([[30.5, 30.5]]), rectangle(40, 5, 3, 3, 45)]
    mask = np.zeros((40, 50), np.bool_)
    starts = np.cumsum([0] + [len(p) for p in polys]).astype(np.int64)
    fill_convex_polygons(mask, np.concatenate(polys), starts)
    expect = _filled(polys[0]) | _filled(polys[1]) | _filled(polys[2])
    np.testing.assert_array_equal(mask, expect)


def test_bin_labelled_points_counts_and_clusters() -> None:
    spec = GridSpec(0.5, 4, 3, origin_x=-1.0, origin_y=0.0)
    xyz = np.array(
        [[-0.9, 0.1, 0], [0.2, 1.2, 0.5], [0.3, 1.4, 0.6], [0.9, 0.2, 0.3], [5.0, 0.0, 0.3], [np.nan, 0, 0]],
        np.float32,
    )
    labels = np.array([1, 2, 2, 2, 2, 0], np.uint8)
    point_voxel = np.array([-1, 0, 1, 2, 3, -1], np.int32)
    voxel_cluster = np.array([4, 4, -1, 7], np.int32)
    c = bin_labelled_points(xyz, labels, point_voxel, voxel_cluster, *spec.raster())
    assert c.cluster.tolist() == [-1, 4, 4, -1, 7, -1]
    assert c.ground.reshape(3, 4)[0, 0] == 1
    assert c.obstacle.reshape(3, 4)[2, 2] == 2
    assert c.noise.reshape(3, 4)[0, 3] == 1
    assert c.n_outside == 1 and labels.tolist() == [1, 2, 2, 2, 3, 0]


def _trace_reference(
    blocked: npt.NDArray[np.bool_], origin: tuple[float, float], target: int
) -> set[tuple[int, int]]:
    """Cells crossed by the segment origin → target centre (dense sampling) before the first blocked one."""
    h, w = blocked.shape
    tx, ty = target % w + 0.5, target // w + 0.5
    out: list[tuple[int, int]] = []
    for t in np.linspace(0, 1, 20001):
        x, y = origin[0] + t * (tx - origin[0]), origin[1] + t * (ty - origin[1])
        i, j = math.floor(x), math.floor(y)
        if not (0 <= i < w and 0 <= j < h):
            continue
        if out and out[-1] == (i, j):
            continue
        if blocked[j, i]:
            break
        out.append((i, j))
    return set(out)


def test_rays_stop_at_first_blocked_cell() -> None:
    blocked = np.zeros((20, 30), np.bool_)
    blocked[5:15, 12] = True  # a wall
    origin = (2.3, 9.6)
    targets = np.array([9 * 30 + 25, 2 * 30 + 28, 18 * 30 + 5, 9 * 30 + 8], np.int64)
    free, steps = cast_free(blocked, targets, origin)
    assert steps > 0
    assert not free[blocked].any()
    assert not free[9, 13:].any()  # behind the wall: never reached
    for t in targets:
        ref = _trace_reference(blocked, origin, int(t))
        got = {(i, j) for j, i in zip(*np.nonzero(free), strict=True)}
        # the ray's cells (minus corner-grazing ones the sampling may catch) are all marked free
        missing = [c for c in ref if c not in got]
        assert len(missing) <= 2
    assert free[9, 8] and free[9, 3]


def test_rays_from_outside_the_grid_and_diagonals() -> None:
    blocked = np.zeros((10, 10), np.bool_)
    free, _ = cast_free(blocked, np.array([5 * 10 + 5], np.int64), (-3.5, 5.5))
    assert free[5, :6].all() and free.sum() == 6
    free, _ = cast_free(blocked, np.array([9 * 10 + 9], np.int64), (0.5, 0.5))  # exact diagonal
    assert free[9, 9] and free[0, 0] and free.sum() <= 19
    rows, cols = np.nonzero(free)
    assert np.all(np.abs(rows - cols) <= 1)  # never strays from the diagonal
    free, _ = cast_free(blocked, np.array([0], np.int64), (-5.0, 20.0))  # misses: enters elsewhere
    assert free[0, 0]
