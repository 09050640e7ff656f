"""The height-band baseline on scenes with known answers."""

from __future__ import annotations

import numpy as np
import pytest

from cloud2grid import FREE, OCCUPIED, UNKNOWN, GridSpec, PointCloud, PointLabel
from cloud2grid.core.errors import ConfigError, EmptyCloudError, GridTooLargeError
from cloud2grid.methods import get_method
from cloud2grid.pipelines.convert import convert
from tests.scenes import floor_box_wall_overhang, plane_xy

EXTENT = (0.0, 0.0, 2.0, 1.0)


def test_floor_box_wall_overhang_cell_by_cell() -> None:
    pts, expected = floor_box_wall_overhang()
    grid = convert(PointCloud(pts), "height", resolution=0.1, extent=EXTENT)
    assert grid.spec.shape == (10, 20)
    assert (grid.spec.origin_x, grid.spec.origin_y) == (0.0, 0.0)
    np.testing.assert_array_equal(grid.data, expected)


def test_labels_and_layers() -> None:
    pts, _ = floor_box_wall_overhang()
    grid = convert(PointCloud(pts), "height", resolution=0.1, extent=EXTENT)
    labels = grid.point_labels
    assert labels is not None
    z = pts[:, 2]
    assert np.all(labels[z >= 2.4] == PointLabel.IGNORED)
    assert np.all(labels[z == 0.0] == PointLabel.GROUND)
    assert np.all(labels[(z >= 0.1) & (z <= 2.0)] == PointLabel.OBSTACLE)
    # the box top cell (i 6, j 4) holds 100 top samples plus nothing else; heights known
    assert grid.layers["max_height"][4, 6] == pytest.approx(0.5)
    assert grid.layers["obstacle_points"][4, 6] == 100
    assert grid.layers["ground_points"][4, 6] == 100  # the floor under the box was sampled too
    # ignored shelf points are not counted anywhere; the no-return cells hold nothing
    assert grid.layers["points"][0, 12] == 0
    assert np.isnan(grid.layers["max_height"][0, 12])
    assert grid.layers["points"].sum() == np.count_nonzero(labels != PointLabel.IGNORED)


def test_ground_height_and_band_limits() -> None:
    floor = plane_xy(0.0, 1.0, 0.0, 1.0, -1.9)
    bump = plane_xy(0.0, 0.1, 0.0, 0.1, -1.9 + 0.09)  # below min_obstacle_height: ground
    post = plane_xy(0.9, 1.0, 0.9, 1.0, -1.9 + 0.1)  # exactly at the band's lower edge: obstacle
    cloud = PointCloud(np.concatenate([floor, bump, post]))
    grid = convert(cloud, "height", resolution=0.1, extent=(0, 0, 1, 1), ground_z=-1.9)
    assert grid.data[0, 0] == FREE
    assert grid.data[9, 9] == OCCUPIED
    assert grid.counts() == {"free": 99, "occupied": 1, "unknown": 0, "other": 0}


def test_negative_obstacles_and_min_points() -> None:
    floor = plane_xy(0.0, 1.0, 0.0, 1.0, 0.0)
    pit = plane_xy(0.3, 0.4, 0.3, 0.4, -0.5)
    speck = np.array([[0.75, 0.75, 0.3]], dtype=np.float32)
    cloud = PointCloud(np.concatenate([floor, pit, speck]))
    plain = convert(cloud, "height", resolution=0.1, extent=(0, 0, 1, 1))
    assert plain.data[3, 3] == FREE and plain.data[7, 7] == OCCUPIED
    strict = convert(
        cloud,
        "height",
        resolution=0.1,
        extent=(0, 0, 1, 1),
        negative_obstacle_depth=0.2,
        min_obstacle_points=2,
    )
    assert strict.data[3, 3] == OCCUPIED  # 100 pit points deeper than 0.2 m
    assert strict.data[7, 7] == FREE  # one speck is below min_obstacle_points, floor seen


def test_unknown_where_nothing_seen_and_nonfinite_points() -> None:
    pts = np.array([[0.05, 0.05, 0.0], [np.nan, 0.0, 0.0], [0.95, 0.95, 0.5]], dtype=np.float32)
    grid = convert(PointCloud(pts, shape=(1, 3)), "height", resolution=0.1, extent=(0, 0, 1, 1))
    assert grid.data[0, 0] == FREE and grid.data[9, 9] == OCCUPIED
    assert np.count_nonzero(grid.data == UNKNOWN) == 98
    assert grid.point_labels is not None
    assert list(grid.point_labels) == [PointLabel.GROUND, PointLabel.INVALID, PointLabel.OBSTACLE]


def test_fitted_grid_covers_points_and_snaps_origin() -> None:
    pts = np.array([[0.123, -0.456, 0.0], [1.987, 0.5, 1.0]], dtype=np.float32)
    grid = convert(PointCloud(pts), "height", resolution=0.1)
    s = grid.spec
    assert (s.origin_x, s.origin_y) == pytest.approx((0.1, -0.5))
    assert (s.width, s.height) == (19, 11)  # y = 0.5 lies on a border: it opens row 10
    assert grid.data[0, 0] == FREE and grid.data[10, 18] == OCCUPIED


def test_range_limits_about_sensor_origin() -> None:
    floor = plane_xy(-1.0, 1.0, -1.0, 1.0, 0.0)
    mount = plane_xy(-0.1, 0.1, -0.1, 0.1, 0.5)  # self returns around the sensor
    pose = np.eye(4)
    pose[:3, 3] = (0.0, 0.0, 0.5)
    cloud = PointCloud(np.concatenate([floor, mount]), sensor_pose=pose)
    grid = convert(cloud, "height", resolution=0.1, min_range=0.55, max_range=1.0)
    assert grid.counts()["occupied"] == 0
    assert grid.point_labels is not None
    assert np.all(grid.point_labels[len(floor) :] == PointLabel.IGNORED)


def test_stray_point_far_away_hits_the_cap() -> None:
    pts = np.concatenate([plane_xy(0, 1, 0, 1, 0.0), [[1000.0, 1000.0, 0.0]]]).astype(np.float32)
    with pytest.raises(GridTooLargeError, match=r"^1 of \d+ points lie far from the rest.*--max-range"):
        convert(PointCloud(pts), "height")  # a FarOutliersError: the stray point is named, with the fix
    # cropping with max_range keeps the stray point out of the fitted grid
    grid = convert(PointCloud(pts), "height", max_range=10.0)
    assert grid.spec.width == 20


def test_given_spec_is_used_and_points_outside_ignored() -> None:
    spec = GridSpec(0.5, 2, 2, -1.0, -1.0)
    pts = np.array([[-0.75, -0.75, 0.0], [-0.25, -0.25, 1.0], [5.0, 5.0, 1.0]], dtype=np.float32)
    m = get_method("height")
    grid = m(PointCloud(pts), m.make_params(), spec)
    assert grid.spec is spec
    np.testing.assert_array_equal(grid.data, [[FREE, UNKNOWN], [UNKNOWN, OCCUPIED]])
    assert grid.point_labels is not None and grid.point_labels[2] == PointLabel.IGNORED


def test_bad_parameters_are_config_errors() -> None:
    cloud = PointCloud(plane_xy(0, 1, 0, 1, 0))
    with pytest.raises(ConfigError, match="max_obstacle_height must be greater"):
        convert(cloud, "height", min_obstacle_height=1.0, max_obstacle_height=0.5)
    with pytest.raises(ConfigError, match="resolution"):
        convert(cloud, "height", resolution=-1)
    with pytest.raises(ConfigError, match="ground_zz"):
        convert(cloud, "height", ground_zz=1)
    with pytest.raises(ConfigError, match=r"unknown method 'nope'; available: .*height"):
        convert(cloud, "nope")


def test_all_points_out_of_range() -> None:
    cloud = PointCloud(plane_xy(5, 6, 5, 6, 0))
    with pytest.raises(EmptyCloudError, match="no points left within the range limits"):
        convert(cloud, "height", max_range=1.0)
