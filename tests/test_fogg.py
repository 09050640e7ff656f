"""The fogg method on scenes with known answers (ray-cast depth frames), and through the CLI."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt
import pytest
import yaml
from plyfile import PlyData
from typer.testing import CliRunner

from cloud2grid import FREE, OCCUPIED, UNKNOWN, OccupancyGrid, PointCloud, PointLabel
from cloud2grid.cli import app
from cloud2grid.core.errors import ConfigError, EmptyCloudError
from cloud2grid.io.mapfile import read_map
from cloud2grid.pipelines.convert import convert

# ---------------------------------------------------------------- scenes


@dataclass(frozen=True)
class OBox:
    """A box standing on the floor: centre x, y (m), length along its yaw, width, height, yaw (deg)."""

    cx: float
    cy: float
    length: float
    width: float
    height: float
    yaw_deg: float = 0.0


@dataclass(frozen=True)
class Cylinder:
    """A vertical cylinder standing on the floor (m)."""

    cx: float
    cy: float
    radius: float
    height: float


@dataclass(frozen=True)
class Ramp:
    """A ramp over [x0, x1] x [y0, y1] rising along +x from the floor at ``slope_deg`` (m, deg)."""

    x0: float
    x1: float
    y0: float
    y1: float
    slope_deg: float


def depth_frame(
    objects: tuple[OBox | Cylinder | Ramp, ...] = (),
    *,
    cam_height: float = 1.0,
    tilt_deg: float = 20.0,
    size: tuple[int, int] = (320, 240),
    f: float = 262.5,
    max_depth: float = 5.0,
) -> PointCloud:
    """Ray-cast an organized depth camera at (0, 0, cam_height), looking along +x pitched down,
    over the floor z = 0 and ``objects``; z-up world frame, body-convention sensor pose, no noise."""
    w, h = size
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    d_opt = np.stack([(u - (w - 1) / 2) / f, (v - (h - 1) / 2) / f, np.ones_like(u)], axis=-1).reshape(-1, 3)
    d_body = np.stack([d_opt[:, 2], -d_opt[:, 0], -d_opt[:, 1]], axis=1)
    t = math.radians(tilt_deg)
    pitch = np.array([[math.cos(t), 0, math.sin(t)], [0, 1, 0], [-math.sin(t), 0, math.cos(t)]])
    d = d_body @ pitch.T
    o = np.array([0.0, 0.0, cam_height])
    with np.errstate(divide="ignore", invalid="ignore"):
        best = np.where(d[:, 2] < 0, -cam_height / d[:, 2], np.inf)
        for ob in objects:
            best = np.minimum(best, _hit(ob, o, d))
    pts = o + d * best[:, None]
    depth = best * (d @ pitch[:, 0])
    pts[~np.isfinite(best) | (depth > max_depth)] = np.nan
    pose = np.eye(4)
    pose[:3, :3] = pitch
    pose[:3, 3] = o
    return PointCloud(pts.astype(np.float32), shape=(h, w), frame_id="odom", sensor_pose=pose)


def _hit(
    ob: OBox | Cylinder | Ramp, o: npt.NDArray[np.float64], d: npt.NDArray[np.float64]
) -> npt.NDArray[np.float64]:
    """Ray parameter of the first hit with ``ob`` (inf where none)."""
    if isinstance(ob, Ramp):
        k = math.tan(math.radians(ob.slope_deg))
        t = (o[2] - (o[0] - ob.x0) * k) / (d[:, 0] * k - d[:, 2])
        x, y = o[0] + t * d[:, 0], o[1] + t * d[:, 1]
        return np.where((t > 0) & (x >= ob.x0) & (x <= ob.x1) & (y >= ob.y0) & (y <= ob.y1), t, np.inf)
    if isinstance(ob, OBox):
        a = math.radians(ob.yaw_deg)
        rot = np.array([[math.cos(a), math.sin(a), 0], [-math.sin(a), math.cos(a), 0], [0, 0, 1]])
        lo_ = o - np.array([ob.cx, ob.cy, 0.0])
        ol, dl = rot @ lo_, d @ rot.T
        lo = np.array([-ob.length / 2, -ob.width / 2, 0.0])
        hi = np.array([ob.length / 2, ob.width / 2, ob.height])
        t1, t2 = (lo - ol) / dl, (hi - ol) / dl
        near = np.nanmax(np.minimum(t1, t2), axis=1)
        far = np.nanmin(np.maximum(t1, t2), axis=1)
        return np.where((far >= near) & (near > 0), near, np.inf)
    px, py = o[0] - ob.cx, o[1] - ob.cy
    qa = d[:, 0] ** 2 + d[:, 1] ** 2
    qb = 2 * (px * d[:, 0] + py * d[:, 1])
    qc = px**2 + py**2 - ob.radius**2
    disc = qb**2 - 4 * qa * qc
    tside = (-qb - np.sqrt(np.maximum(disc, 0))) / (2 * qa)
    z = o[2] + tside * d[:, 2]
    side = np.where((disc >= 0) & (tside > 0) & (z >= 0) & (z <= ob.height), tside, np.inf)
    ttop = (ob.height - o[2]) / d[:, 2]
    xt, yt = px + ttop * d[:, 0], py + ttop * d[:, 1]
    top = np.where((ttop > 0) & (xt**2 + yt**2 <= ob.radius**2), ttop, np.inf)
    return np.minimum(side, top)


def box_corners(b: OBox) -> npt.NDArray[np.float64]:
    a = math.radians(b.yaw_deg)
    u = np.array([math.cos(a), math.sin(a)]) * b.length / 2
    v = np.array([-math.sin(a), math.cos(a)]) * b.width / 2
    c = np.array([b.cx, b.cy])
    return np.array([c - u - v, c + u - v, c + u + v, c - u + v])


def cell_value(grid: OccupancyGrid, x: float, y: float) -> int:
    i, j = grid.spec.world_to_cell([[x, y]])[0]
    return int(grid.data[j, i])


def cells_inside(grid: OccupancyGrid, inside: object, margin: float) -> npt.NDArray[np.bool_]:
    """Cells whose every supersample lies inside the shape shrunk by ``margin`` m (``inside(x, y, m)``)."""
    s = grid.spec
    jj, ii = np.mgrid[0 : s.height, 0 : s.width]
    out = np.ones(s.shape, bool)
    for fx in (0.1, 0.5, 0.9):
        for fy in (0.1, 0.5, 0.9):
            w = s.cell_to_world(np.stack([ii.ravel() + fx - 0.5, jj.ravel() + fy - 0.5], axis=1))
            out &= inside(w[:, 0], w[:, 1], margin).reshape(s.shape)  # type: ignore[operator]
    return out


def in_box(b: OBox) -> object:
    a = math.radians(b.yaw_deg)

    def inside(x: npt.NDArray[np.float64], y: npt.NDArray[np.float64], m: float) -> npt.NDArray[np.bool_]:
        dx, dy = x - b.cx, y - b.cy
        lu = np.abs(dx * math.cos(a) + dy * math.sin(a))
        lv = np.abs(-dx * math.sin(a) + dy * math.cos(a))
        return (lu <= b.length / 2 - m) & (lv <= b.width / 2 - m)  # type: ignore[no-any-return]

    return inside


def angle_diff(a: float, b: float, period: float) -> float:
    d = (a - b) % period
    return min(d, period - d)


FAST = {"depth_max": 4.5, "min_cluster_size": 40, "cluster_tolerance": 0.05, "resolution": 0.05}


def obstacle_cells(grid: OccupancyGrid) -> npt.NDArray[np.bool_]:
    return (grid.layers["obstacle_points"] + grid.layers["noise_points"]) > 0


# ---------------------------------------------------------------- known answers


def test_two_boxes_on_a_floor() -> None:
    b1 = OBox(1.8, -0.5, 0.4, 0.4, 0.4)
    b2 = OBox(2.5, 0.6, 0.6, 0.3, 0.5, yaw_deg=30.0)
    cloud = depth_frame((b1, b2))
    grid = convert(cloud, "fogg", **FAST)
    clusters = grid.extras["clusters"]
    assert len(clusters) == 2 and grid.stats["clusters"] == 2
    by_x = sorted(clusters, key=lambda r: r["centre"][0])
    res = grid.spec.resolution
    for rec, box in zip(by_x, (b1, b2), strict=True):
        assert np.hypot(rec["centre"][0] - box.cx, rec["centre"][1] - box.cy) <= res
        assert abs(rec["size"][0] - max(box.length, box.width)) <= res
        assert abs(rec["size"][1] - min(box.length, box.width)) <= res
        assert not rec["oversize"] and rec["footprint"] == "rectangle"
    assert angle_diff(by_x[0]["angle_deg"], 0.0, 90.0) <= 4.0  # a square: angle modulo 90
    assert angle_diff(by_x[1]["angle_deg"], 30.0, 180.0) <= math.degrees(math.atan(res / 0.6))
    # each box's true footprint is occupied (cells well inside it)
    for box in (b1, b2):
        inner = cells_inside(grid, in_box(box), 0.01)
        assert inner.sum() >= 20 and (grid.data[inner] == OCCUPIED).all()
    # the floor in front of and beside the boxes is free, the shadows behind them unknown
    for x, y in [(1.3, 0.0), (1.5, 0.6), (2.2, -1.0), (3.2, 0.0)]:
        assert cell_value(grid, x, y) == FREE, (x, y)
    for box, back in ((b1, 0.45), (b2, 0.55)):
        r = math.hypot(box.cx, box.cy)
        sx, sy = box.cx / r * (r + back), box.cy / r * (r + back)
        assert cell_value(grid, sx, sy) == UNKNOWN, (sx, sy)
    assert not (grid.data[obstacle_cells(grid)] == FREE).any()
    # per-point outputs
    cl = grid.point_fields["cluster"]
    labels = grid.point_labels
    assert cl.dtype == np.int32 and len(cl) == len(cloud)
    assert set(np.unique(cl).tolist()) == {-1, 0, 1}
    assert np.all(cl[labels != PointLabel.OBSTACLE] == -1)
    assert np.count_nonzero(cl >= 0) == sum(r["raw_points"] for r in clusters)
    json.dumps(grid.extras)  # JSON-serializable


def square_polygon_gap(poly: np.ndarray, height: int, width: int) -> np.ndarray:
    """(height, width) separation of cell (i, j)'s square [i, i+1] x [j, j+1] from the convex polygon
    ``poly`` (K, 2, grid units) by the separating axis theorem: > 0 apart, <= 0 touching or overlapping."""
    edges = np.roll(poly, -1, axis=0) - poly
    axes = np.vstack([[1.0, 0.0], [0.0, 1.0], np.stack([-edges[:, 1], edges[:, 0]], axis=1)])
    axes = axes[np.hypot(axes[:, 0], axes[:, 1]) > 1e-12]
    axes /= np.hypot(axes[:, 0], axes[:, 1])[:, None]
    jj, ii = np.mgrid[0:height, 0:width]
    gap = np.full((height, width), -np.inf)
    for n in axes:
        proj = poly @ n
        centre = (ii + 0.5) * n[0] + (jj + 0.5) * n[1]
        half = 0.5 * (abs(n[0]) + abs(n[1]))
        gap = np.maximum(gap, np.maximum(centre - half - proj.max(), proj.min() - centre - half))
    return gap


@pytest.mark.parametrize("yaw", [0.0, 30.0, 45.0, 90.0])
def test_rotated_box_rectangle_and_raster(yaw: float) -> None:
    box = OBox(2.1, 0.1, 0.7, 0.35, 0.4, yaw_deg=yaw)
    grid = convert(depth_frame((box,)), "fogg", **FAST)
    (rec,) = grid.extras["clusters"]
    res = grid.spec.resolution
    assert np.hypot(rec["centre"][0] - box.cx, rec["centre"][1] - box.cy) <= res
    assert abs(rec["size"][0] - box.length) <= res and abs(rec["size"][1] - box.width) <= res
    assert angle_diff(rec["angle_deg"], yaw, 180.0) <= math.degrees(math.atan(res / box.length))
    inner = cells_inside(grid, in_box(box), 0.01)
    assert (grid.data[inner] == OCCUPIED).all()
    # no over-prediction beyond one cell around the true footprint
    grown = ~cells_inside(grid, lambda x, y, m: ~in_box(box)(x, y, m), -1.5 * res)  # type: ignore[operator]
    occupied = grid.data == OCCUPIED
    assert not (occupied & ~grown).any()
    # the footprint layer is the rasterized rectangle, checked cell by cell over the whole grid: a
    # cell is set exactly when its closed square meets the polygon (conservative rasterization)
    poly = grid.spec.world_to_grid(np.array(rec["polygon"]))
    gap = square_polygon_gap(poly, *grid.spec.shape)
    fp = grid.layers["footprint"]
    assert np.count_nonzero(gap < 0) > 10
    sure = np.abs(gap) > 1e-4  # the record's polygon is rounded to 1e-6 m: leave exact touches alone
    np.testing.assert_array_equal(fp[sure] == 1, gap[sure] < 0)


def test_person_sized_cylinder_is_never_free() -> None:
    person = Cylinder(2.2, 0.3, 0.25, 1.7)
    grid = convert(depth_frame((person,), cam_height=1.3, tilt_deg=10.0), "fogg", **FAST)
    (rec,) = grid.extras["clusters"]
    res = grid.spec.resolution
    assert rec["height_range"][1] == pytest.approx(1.7, abs=0.03)
    assert abs(rec["size"][0] - 2 * person.radius) <= res  # the visible front half: 0.5 x 0.25 m
    assert abs(rec["size"][1] - person.radius) <= res

    # no cell mostly covered by the person is free (a cell it only clips may hold visible floor)
    sp = grid.spec
    jj, ii = np.mgrid[0 : sp.height, 0 : sp.width]
    frac = np.zeros(sp.shape)
    for fx in (np.arange(10) + 0.5) / 10:
        for fy in (np.arange(10) + 0.5) / 10:
            w = sp.cell_to_world(np.stack([ii.ravel() + fx - 0.5, jj.ravel() + fy - 0.5], axis=1))
            frac += (np.hypot(w[:, 0] - person.cx, w[:, 1] - person.cy) <= person.radius).reshape(
                sp.shape
            ) / 100
    assert (frac >= 0.5).sum() >= 50
    assert not (grid.data[frac >= 0.5] == FREE).any()
    assert not (grid.data[obstacle_cells(grid)] == FREE).any()
    r = math.hypot(person.cx, person.cy)
    front = 1.0 - 0.08 / r  # 8 cm in front of the centre (the visible half is extrapolated, not the back)
    assert cell_value(grid, person.cx * front, person.cy * front) == OCCUPIED
    assert cell_value(grid, person.cx + 0.4, person.cy + 0.07) == UNKNOWN  # behind the person


def test_min_and_max_cluster_size() -> None:
    big, small = OBox(2.0, -0.4, 0.6, 0.5, 0.5), OBox(1.7, 0.5, 0.12, 0.12, 0.12)
    cloud = depth_frame((big, small))
    base = convert(cloud, "fogg", **{**FAST, "min_cluster_size": 30})
    sizes = sorted(r["points"] for r in base.extras["clusters"])
    assert len(sizes) == 2 and sizes[0] < 200 < sizes[1]
    mid = (sizes[0] + sizes[1]) // 2
    grid = convert(cloud, "fogg", **{**FAST, "min_cluster_size": mid})
    (rec,) = grid.extras["clusters"]
    assert rec["points"] == sizes[1] and grid.stats["small_clusters"] >= 1
    # the small box is noise: no cluster id, but its cells are still occupied ...
    assert cell_value(grid, small.cx, small.cy) == OCCUPIED
    noise_pts = (grid.point_labels == PointLabel.OBSTACLE) & (grid.point_fields["cluster"] < 0)
    assert noise_pts.sum() > 0 and grid.stats["noise_points"] == noise_pts.sum()
    # ... or unknown, never free, with noise: unknown
    unk = convert(cloud, "fogg", **{**FAST, "min_cluster_size": mid, "noise": "unknown"})
    noise_cells = unk.layers["noise_points"] > 0
    assert (
        noise_cells.any() and (unk.data[noise_cells & (unk.layers["obstacle_points"] == 0)] == UNKNOWN).all()
    )
    # above max_cluster_size: reported and flagged, never dropped
    over = convert(cloud, "fogg", **{**FAST, "min_cluster_size": 30, "max_cluster_size": mid})
    flags = sorted((r["points"], r["oversize"], r["footprint"]) for r in over.extras["clusters"])
    assert flags == [(sizes[0], False, "rectangle"), (sizes[1], True, "cells")]
    assert over.stats["oversize_clusters"] == 1
    assert cell_value(over, big.cx, big.cy) == OCCUPIED
    # oversize "cells": no extrapolated footprint for it; "footprint": its rectangle
    assert over.layers["footprint"].sum() < base.layers["footprint"].sum()
    fp = convert(
        cloud, "fogg", **{**FAST, "min_cluster_size": 30, "max_cluster_size": mid, "oversize": "footprint"}
    )
    np.testing.assert_array_equal(fp.layers["footprint"], base.layers["footprint"])


def test_floor_only_and_floor_without_ground_cut() -> None:
    cloud = depth_frame(())
    grid = convert(cloud, "fogg", **FAST)
    assert grid.extras["clusters"] == [] and grid.stats["clusters"] == 0
    assert not (grid.data == OCCUPIED).any()
    ground = grid.layers["ground_points"] > 0
    assert ground.sum() > 200 and (grid.data[ground] == FREE).all()
    assert grid.stats["obstacle_points"] == 0
    # the reference's situation: no ground cut (ground far below) -> the floor is one cluster,
    # far above max_cluster_size: reported as oversize and still occupied, not silently dropped
    raw = convert(cloud, "fogg", **{**FAST, "ground_z": -3.0, "max_obstacle_height": 5.0})
    assert raw.stats["oversize_clusters"] >= 1 and (raw.data == OCCUPIED).sum() > 200


def test_all_nan_frame_is_a_typed_error() -> None:
    cloud = PointCloud(np.full((480 * 640, 3), np.nan, np.float32), shape=(480, 640))
    with pytest.raises(EmptyCloudError, match="no finite points"):
        convert(cloud, "fogg")
    far = PointCloud(np.array([[10.0, 0.0, 0.5]], np.float32))
    with pytest.raises(EmptyCloudError, match="no points left"):
        convert(far, "fogg")


def test_range_modes_and_depth_axis() -> None:
    # forward 1.0 m, 1.5 m to the left: depth 1.0 m, range 1.80 m
    pts = np.array([[1.0, 1.5, 0.0], [1.0, 0.0, 0.0], [2.5, 0.0, 0.0]], np.float32)
    body = PointCloud(pts, sensor_pose=np.eye(4))
    g = convert(body, "fogg", depth_max=1.2, raycast=False)
    assert g.point_labels.tolist() == [PointLabel.GROUND, PointLabel.GROUND, PointLabel.IGNORED]
    g = convert(body, "fogg", depth_max=1.2, range_mode="euclidean", raycast=False)
    assert g.point_labels.tolist() == [PointLabel.IGNORED, PointLabel.GROUND, PointLabel.IGNORED]
    # the same sensor with an optical-convention pose (z forward): depth_axis z
    optical = np.eye(4)
    optical[:3, :3] = np.array([[0, 0, 1], [-1, 0, 0], [0, -1, 0]])  # columns: x right, y down, z fwd
    g = convert(PointCloud(pts, sensor_pose=optical), "fogg", depth_max=1.2, depth_axis="z", raycast=False)
    assert g.point_labels.tolist() == [PointLabel.GROUND, PointLabel.GROUND, PointLabel.IGNORED]
    # min_range / max_range (Euclidean) apply as well
    g = convert(body, "fogg", depth_max=None, max_range=2.0, raycast=False)
    assert g.point_labels.tolist() == [PointLabel.GROUND, PointLabel.GROUND, PointLabel.IGNORED]


def test_clearance_band_and_below_ground() -> None:
    pts = np.array([[1.0, 0, 0.01], [1.1, 0, 0.5], [1.2, 0, 2.5], [1.3, 0, -0.2]], np.float32)
    g = convert(PointCloud(pts), "fogg", min_cluster_size=1, raycast=False)
    assert g.point_labels.tolist() == [
        PointLabel.GROUND, PointLabel.OBSTACLE, PointLabel.IGNORED, PointLabel.IGNORED,
    ]  # fmt: skip
    assert cell_value(g, 1.1, 0.0) == OCCUPIED and cell_value(g, 1.0, 0.0) == FREE


def test_sensor_grid_occ_width_height_and_occ_resolution() -> None:
    pose = np.eye(4)
    a = math.radians(90.0)
    pose[:3, :3] = np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])
    pose[:3, 3] = [1.0, 2.0, 0.5]
    pts = np.array([[0.95, 3.05, 0.0]], np.float32)  # 1.05 m ahead of the sensor, 0.05 m to its left
    g = convert(PointCloud(pts, sensor_pose=pose), "fogg", occ_width=2.0, occ_height=3.0, occ_resolution=0.1)
    s = g.spec
    assert (s.width, s.height, s.resolution) == (30, 20, 0.1)
    assert s.origin_yaw == pytest.approx(a)
    assert (s.origin_x, s.origin_y) == (pytest.approx(2.0), pytest.approx(2.0))
    i, j = s.world_to_cell([[0.95, 3.05]])[0]
    assert (i, j) == (10, 10) and g.data[j, i] == FREE
    assert g.data[10, 5] == FREE and g.data[10, 15] == UNKNOWN  # ray to the point, nothing beyond
    with pytest.raises(ConfigError, match="disagree"):
        convert(PointCloud(pts), "fogg", resolution=0.2, occ_resolution=0.1)
    with pytest.raises(ConfigError, match="together"):
        convert(PointCloud(pts), "fogg", occ_width=2.0)


def test_ground_by_normals_frees_a_ramp() -> None:
    ramp = Ramp(1.5, 6.0, -0.4, 0.4, 6.0)  # rises 6 deg: 0.18 m high 1.7 m up the ramp
    box = OBox(2.2, -0.9, 0.4, 0.4, 0.4)
    cloud = depth_frame((ramp, box))
    params = {**FAST, "depth_max": 3.4}
    plane = convert(cloud, "fogg", **params)
    normals = convert(cloud, "fogg", **params, ground_test="normals")
    on_ramp = [(2.6, 0.0), (3.0, 0.1), (3.1, -0.1)]  # 0.12 .. 0.17 m up the ramp
    assert all(cell_value(plane, x, y) == OCCUPIED for x, y in on_ramp)  # the plane test: an obstacle
    assert all(cell_value(normals, x, y) == FREE for x, y in on_ramp)  # level enough: traversable
    assert normals.stats["ground_points"] > plane.stats["ground_points"]
    for g in (plane, normals):  # the box stays an obstacle: steep sides, top above ground_max_height
        inner = cells_inside(g, in_box(box), 0.01)
        assert (g.data[inner] == OCCUPIED).all()
        assert not (g.data[obstacle_cells(g)] == FREE).any()
    # a steeper limit than the ramp: the ramp is an obstacle again
    steep = convert(cloud, "fogg", **params, ground_test="normals", ground_max_slope=3.0)
    assert cell_value(steep, 3.0, 0.1) == OCCUPIED


def test_voxel_frames_and_min_points_per_voxel() -> None:
    cloud = depth_frame((OBox(2.0, 0.0, 0.5, 0.5, 0.4),))
    sensor = convert(cloud, "fogg", **FAST)
    cloud_lattice = convert(cloud, "fogg", **FAST, voxel_frame="cloud")
    assert sensor.stats["voxels"] != cloud_lattice.stats["voxels"]
    for g in (sensor, cloud_lattice):
        assert len(g.extras["clusters"]) == 1
    thin = convert(cloud, "fogg", **FAST, min_points_per_voxel=3)
    assert thin.stats["voxels"] < sensor.stats["voxels"]
    assert cell_value(thin, 2.0, 0.0) == OCCUPIED


def test_synthetic_kinect_frame_never_free_where_obstacle_points_fall() -> None:
    from cloud2grid.synthetic import kinect_frame

    frame = kinect_frame()
    grid = convert(frame, "fogg", depth_max=6.0)
    assert grid.stats["valid_points"] == frame.n_valid
    assert not (grid.data[obstacle_cells(grid)] == FREE).any()
    recs = grid.extras["clusters"]
    assert any(r["oversize"] for r in recs)  # the wall: flagged, occupied by its cells
    assert cell_value(grid, 4.0, 0.0) == OCCUPIED
    # the three boxes are separate clusters (the floor does not merge them)
    centres = np.array([r["centre"] for r in recs if not r["oversize"]])
    for x, y in [(1.7, -0.4), (2.35, 0.6), (3.1, -1.05)]:
        assert np.min(np.hypot(centres[:, 0] - x, centres[:, 1] - y)) < 0.1


# ---------------------------------------------------------------- CLI


runner = CliRunner()


def _scene_file(tmp_path: Path) -> Path:
    cloud = depth_frame((OBox(1.8, -0.4, 0.4, 0.4, 0.4), OBox(2.4, 0.5, 0.5, 0.3, 0.5, yaw_deg=20.0)))
    path = tmp_path / "scene.npy"
    np.save(path, cloud.xyz[cloud.finite_mask()])  # unorganized, no pose: no rays
    return path


def test_cli_fogg_clusters_out_and_labelled_cloud(tmp_path: Path) -> None:
    src = _scene_file(tmp_path)
    out = tmp_path / "m.yaml"
    clusters = tmp_path / "c.json"
    res = runner.invoke(
        app,
        ["convert", str(src), "-o", str(out), "--method", "fogg", "--depth-max", "4.5",
         "--min-cluster-size", "40", "--cluster-tolerance", "0.05", "--clusters-out", str(clusters), "--labelled-cloud", "--no-png"],
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    doc = json.loads(clusters.read_text())
    assert doc["method"] == "fogg" and len(doc["clusters"]) == 2
    assert {"id", "centre", "size", "angle_deg", "points", "oversize", "height_range"} <= set(
        doc["clusters"][0]
    )
    ply = PlyData.read(str(tmp_path / "m_labelled.ply"))
    names = [p.name for p in ply["vertex"].properties]
    assert "label" in names and "cluster" in names
    cl = np.asarray(ply["vertex"]["cluster"])
    assert set(np.unique(cl).tolist()) == {-1, 0, 1}
    grid = read_map(out)
    assert (grid.data == OCCUPIED).any() and (grid.data == FREE).any()


def test_cli_occ_resolution_and_config_round_trip(tmp_path: Path) -> None:
    src = _scene_file(tmp_path)
    out = tmp_path / "m.yaml"
    res = runner.invoke(
        app, ["convert", str(src), "-o", str(out), "-m", "fogg", "--occ-resolution", "0.1", "--no-png"]
    )
    assert res.exit_code == 0, res.output
    assert yaml.safe_load(out.read_text())["resolution"] == 0.1
    dumped = runner.invoke(app, ["config", "dump", "--method", "fogg"])
    assert dumped.exit_code == 0
    values = yaml.safe_load(dumped.stdout)
    assert values["method"] == "fogg" and values["leaf_z"] == 0.01 and values["max_cluster_size"] == 5000
    cfg = tmp_path / "fogg.yaml"
    cfg.write_text(dumped.stdout)
    res = runner.invoke(app, ["convert", str(src), "-o", str(out), "-c", str(cfg), "--no-png"])
    assert res.exit_code == 0, res.output
    values.update(occ_resolution=0.1)
    cfg.write_text(yaml.safe_dump(values))
    res = runner.invoke(app, ["convert", str(src), "-o", str(out), "-c", str(cfg), "--no-png"])
    assert res.exit_code == 0, res.output
    assert yaml.safe_load(out.read_text())["resolution"] == 0.1
    res = runner.invoke(app, ["convert", str(src), "-o", str(out), "-m", "fogg", "--min-cluster-size", "0"])
    assert res.exit_code == 2 and "min_cluster_size" in res.output
