"""GridSpec geometry, the cell cap and OccupancyGrid invariants."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cloud2grid import FREE, OCCUPIED, UNKNOWN, GridSpec, OccupancyGrid, PointCloud
from cloud2grid.core.errors import ConfigError, EmptyCloudError, GridTooLargeError, InputError
from cloud2grid.kernels.binning import cell_indices


def test_world_cell_round_trip_with_yaw() -> None:
    spec = GridSpec(0.25, 8, 4, origin_x=1.0, origin_y=-2.0, origin_yaw=math.pi / 2)
    # yaw 90 deg: grid x runs along world +y, grid y along world -x
    centre = spec.cell_to_world([[0, 0]])[0]
    np.testing.assert_allclose(centre, [1.0 - 0.125, -2.0 + 0.125])
    ij = np.array([[i, j] for i in range(8) for j in range(4)])
    np.testing.assert_array_equal(spec.world_to_cell(spec.cell_to_world(ij)), ij)
    assert spec.contains([[7, 3], [8, 0], [0, -1]]).tolist() == [True, False, False]


def test_kernel_binning_matches_world_to_cell() -> None:
    rng = np.random.default_rng(0)
    spec = GridSpec(0.1, 30, 20, origin_x=-1.0, origin_y=0.5, origin_yaw=0.3)
    pts = rng.uniform(-3, 4, size=(5000, 3)).astype(np.float32)
    pts[::97] = np.nan
    idx = cell_indices(pts, *spec.raster())
    ij = spec.world_to_cell(pts[:, :2].astype(np.float64))
    inside = spec.contains(ij) & np.isfinite(pts).all(axis=1)
    expected = np.where(inside, ij[:, 1] * spec.width + ij[:, 0], -1)
    np.testing.assert_array_equal(idx, expected)


@pytest.mark.parametrize("res", [0.05, 0.1, 0.3, 1.0])
def test_fit_contains_every_point(res: float) -> None:
    rng = np.random.default_rng(1)
    pts = rng.uniform(-7.3, 5.1, size=(20000, 3)).astype(np.float32)
    pts[0, :2] = (-7.3, -7.3)
    pts[1, :2] = (5.1, 5.1)
    spec = GridSpec.fit(pts, res)
    assert np.all(cell_indices(pts, *spec.raster()) >= 0)
    assert spec.origin_x == pytest.approx(round(spec.origin_x / res) * res)
    xs = pts[:, 0].astype(np.float64)
    assert spec.origin_x <= xs.min() and spec.origin_x + spec.width * res > xs.max()


def test_fit_margin_and_frame() -> None:
    spec = GridSpec.fit(np.array([[0.05, 0.05, 0], [0.95, 0.45, 0]]), 0.1, margin=0.5, frame_id="map")
    assert (spec.origin_x, spec.origin_y) == pytest.approx((-0.5, -0.5))
    assert (spec.width, spec.height) == (20, 15)
    assert spec.frame_id == "map"


def test_from_extent_is_half_open() -> None:
    spec = GridSpec.from_extent(0.0, 0.0, 2.0, 1.0, 0.1)
    assert (spec.width, spec.height) == (20, 10)
    assert spec.size_m == pytest.approx((2.0, 1.0))


def test_cap_names_extent_and_resolution() -> None:
    pts = np.array([[0, 0, 0], [1000, 1000, 0]], dtype=np.float32)
    with pytest.raises(GridTooLargeError) as info:
        GridSpec.fit(pts, 0.05)
    msg = str(info.value)
    assert "x [0.00, 1000.00] m, y [0.00, 1000.00] m" in msg
    assert "0.05 m/cell" in msg and "20001 x 20001" in msg
    assert isinstance(info.value, InputError) and info.value.exit_code == 3
    assert GridSpec.fit(pts, 1.0).n_cells == 1001 * 1001
    with pytest.raises(GridTooLargeError, match="cap of 1,000"):
        GridSpec.fit(pts, 1.0, max_cells=1000)


def test_bad_specs() -> None:
    with pytest.raises(ConfigError, match="resolution"):
        GridSpec(0.0, 1, 1)
    with pytest.raises(ConfigError, match="at least one cell"):
        GridSpec(0.1, 0, 1)
    with pytest.raises(ConfigError, match="empty grid extent"):
        GridSpec.from_extent(1, 0, 0, 1, 0.1)
    with pytest.raises(InputError, match="no finite points"):
        GridSpec.fit(np.full((3, 3), np.nan), 0.1)


def test_occupancy_grid_invariants() -> None:
    spec = GridSpec(1.0, 3, 2)
    g = OccupancyGrid(spec, np.array([[UNKNOWN, FREE, 50], [OCCUPIED, FREE, FREE]]))
    assert g.data.dtype == np.int8
    assert g.counts() == {"free": 3, "occupied": 1, "unknown": 1, "other": 1}
    assert g.flat_data().tolist() == [-1, 0, 50, 100, 0, 0]  # row-major from cell (0, 0)
    with pytest.raises(ValueError, match="shape"):
        OccupancyGrid(spec, np.zeros((3, 2)))
    with pytest.raises(ValueError, match="-1"):
        OccupancyGrid(spec, np.full((2, 3), 101, dtype=np.int16))
    assert OccupancyGrid.unknown(spec).counts()["unknown"] == 6


def test_point_cloud_model() -> None:
    xyz = np.array([[0, 0, 0], [np.nan, 1, 1], [1, 2, 3], [np.inf, 0, 0]], dtype=np.float64)
    c = PointCloud(xyz, {"intensity": np.arange(4)}, shape=(2, 2), frame_id="cam")
    assert c.xyz.dtype == np.float32 and c.is_organized and c.n_valid == 2
    v = c.valid()
    assert len(v) == 2 and v.shape is None and v.fields["intensity"].tolist() == [0, 2]
    lo, hi = c.bounds()
    assert lo.tolist() == [0, 0, 0] and hi.tolist() == [1, 2, 3]
    with pytest.raises(InputError, match="rows"):
        PointCloud(xyz, {"i": np.arange(3)})
    with pytest.raises(InputError, match=r"\(N, 3\)"):
        PointCloud(np.zeros((4, 2)))
    with pytest.raises(InputError, match="organized shape"):
        PointCloud(xyz, shape=(3, 3))
    with pytest.raises(EmptyCloudError):
        PointCloud(np.full((2, 3), np.nan)).bounds()
    pose = np.eye(4)
    pose[:3, 3] = (1, 2, 3)
    assert PointCloud(xyz, sensor_pose=pose).sensor_origin.tolist() == [1, 2, 3]  # type: ignore[union-attr]
