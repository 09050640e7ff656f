"""The slope method (Cloud_To_Map) on scenes with known answers, its rules, CLI and config."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import numpy.typing as npt
import pytest
import yaml
from typer.testing import CliRunner

from cloud2grid import FREE, OCCUPIED, UNKNOWN, GridSpec, OccupancyGrid, PointCloud, PointLabel
from cloud2grid.cli import app
from cloud2grid.core.errors import ConfigError, EmptyCloudError, MissingFieldsError
from cloud2grid.io.mapfile import read_map
from cloud2grid.methods import get_method
from cloud2grid.methods.normals import estimate_normals
from cloud2grid.methods.slope import SlopeParams, levelling_rotation
from cloud2grid.pipelines.convert import convert
from cloud2grid.synthetic import kinect_frame
from tests.conftest import SHARED
from tests.scenes import STEP, plane_xy, plane_yz

OFFICE = SHARED / "rgbd" / "pcl_office1.pcd"
needs_office = pytest.mark.skipif(not OFFICE.is_file(), reason="../shared/data not present")
EXTENT = (0.0, 0.0, 2.0, 1.0)
runner = CliRunner()


def plane_xz(y: float, x0: float, x1: float, z0: float, z1: float) -> npt.NDArray[np.float32]:
    """Samples of a vertical wall y = const."""
    xs = np.arange(x0 + STEP / 2, x1, STEP)
    zs = np.arange(z0 + STEP / 2, z1, STEP)
    gx, gz = np.meshgrid(xs, zs)
    return np.stack([gx.ravel(), np.full(gx.size, y), gz.ravel()], axis=1).astype(np.float32)


def box_room() -> tuple[npt.NDArray[np.float32], npt.NDArray[np.int8]]:
    """A 2 x 1 m room at 0.1 m/cell (extent [0, 0, 2, 1]: 20 x 10 cells), floor at z = 0.

    * a 0.2 x 0.2 x 0.4 m box on cells i 5-6, j 3-4: top and four sides seen, the floor
      under it not (occluded);
    * a 1.5 m wall at x = 1.85 (cells i = 18); the floor behind it unseen (i = 19);
    * a patch with no returns (cells i 15-16, j 0-1);
    * a shelf at z = 2.5 m with a 0.2 m lip, over i 10-13, j 6-9 and over the no-return
      patch: above a 2 m clearance band it must be ignored — the patch stays unknown.
    """
    floor = plane_xy(0.0, 1.85, 0.0, 1.0, 0.0)
    x, y = floor[:, 0], floor[:, 1]
    under_box = (x >= 0.5) & (x < 0.7) & (y >= 0.3) & (y < 0.5)
    hole = (x >= 1.5) & (x < 1.7) & (y < 0.2)
    box = [
        plane_xy(0.505, 0.695, 0.305, 0.495, 0.4),
        plane_yz(0.505, 0.305, 0.495, 0.0, 0.4),
        plane_yz(0.695, 0.305, 0.495, 0.0, 0.4),
        plane_xz(0.305, 0.505, 0.695, 0.0, 0.4),
        plane_xz(0.495, 0.505, 0.695, 0.0, 0.4),
    ]
    wall = plane_yz(1.85, 0.0, 1.0, 0.0, 1.5)
    shelf = [
        plane_xy(1.0, 1.4, 0.6, 1.0, 2.5),
        plane_xy(1.45, 1.75, 0.0, 0.25, 2.5),
        plane_yz(1.0, 0.6, 1.0, 2.3, 2.5),
    ]
    pts = np.concatenate([floor[~under_box & ~hole], *box, wall, *shelf])
    expected = np.full((10, 20), FREE, dtype=np.int8)
    expected[3:5, 5:7] = OCCUPIED
    expected[:, 18] = OCCUPIED
    expected[:, 19] = UNKNOWN
    expected[0:2, 15:17] = UNKNOWN
    return pts, expected


def tilted_plane(theta_deg: float) -> npt.NDArray[np.float32]:
    """A 0.8 x 0.8 m plane rising at theta about the y axis, normal (-sin, 0, cos), sampled at 1 cm."""
    t = math.radians(theta_deg)
    s = np.arange(STEP / 2, 0.8, STEP)
    u, v = np.meshgrid(s, s)
    x = 0.1 + u.ravel() * math.cos(t) + (0.0025 if theta_deg == 90 else 0.0)
    return np.stack([x, 0.1 + v.ravel(), u.ravel() * math.sin(t)], axis=1).astype(np.float32)


def occupied_cells(pts: npt.NDArray[np.float32], spec: GridSpec) -> npt.NDArray[np.bool_]:
    """(height, width) True for the cells some point falls in."""
    ij = spec.world_to_cell(pts[:, :2])
    seen = np.zeros(spec.shape, bool)
    seen[ij[:, 1], ij[:, 0]] = True
    return seen


def with_normals(pts: npt.NDArray[np.float32], normals: npt.NDArray[np.float32]) -> PointCloud:
    return PointCloud(pts, {f"normal_{a}": normals[:, k] for k, a in enumerate("xyz")})


# --------------------------------------------------------------------------- known answers


@pytest.mark.parametrize("theta", [10, 30, 44, 46, 60, 90])
@pytest.mark.parametrize("fraction", [0.0, 0.6])
def test_tilted_planes_follow_the_cutoff(theta: float, fraction: float) -> None:
    pts = tilted_plane(theta)
    grid = convert(PointCloud(pts), "slope", resolution=0.1, extent=(0, 0, 1, 1), voxel_fraction=fraction)
    seen = occupied_cells(pts, grid.spec)
    state = OCCUPIED if theta > 45 else FREE
    assert np.all(grid.data[seen] == state)
    assert np.all(grid.data[~seen] == UNKNOWN)
    ok = grid.point_labels == (PointLabel.OBSTACLE if theta > 45 else PointLabel.GROUND)
    assert ok.all()
    assert np.nanmax(np.abs(grid.point_fields["slope_deg"] - theta)) < 1e-3


def test_box_on_a_floor_cell_by_cell() -> None:
    pts, expected = box_room()
    for fraction in (0.0, 0.6):
        grid = convert(
            PointCloud(pts),
            "slope",
            resolution=0.1,
            extent=EXTENT,
            max_obstacle_height=2.0,
            voxel_fraction=fraction,
        )
        assert grid.spec.shape == (10, 20) and (grid.spec.origin_x, grid.spec.origin_y) == (0.0, 0.0)
        np.testing.assert_array_equal(grid.data, expected)


def test_overhang_above_the_clearance_band_is_ignored() -> None:
    pts, _ = box_room()
    banded = convert(PointCloud(pts), "slope", resolution=0.1, extent=EXTENT, max_obstacle_height=2.0)
    assert banded.point_labels is not None
    shelf = pts[:, 2] > 2.0
    assert np.all(banded.point_labels[shelf] == PointLabel.IGNORED)
    assert np.isnan(banded.point_fields["slope_deg"][shelf]).all()
    assert banded.layers["points"][0, 15] == 0
    # without the band the flat shelf votes "traversable" over the cells nobody saw
    open_top = convert(PointCloud(pts), "slope", resolution=0.1, extent=EXTENT)
    assert np.all(open_top.data[0:2, 15:17] == FREE)
    # a ground height moves the band: with the ground at z = 1 m, the 2.5 m shelf is in it
    raised = convert(
        PointCloud(pts), "slope", resolution=0.1, extent=EXTENT, ground_z=1.0, max_obstacle_height=2.0
    )
    assert np.all(raised.data[0:2, 15:17] == FREE)


def test_ramp_below_the_cutoff_stays_free_and_a_steep_one_does_not() -> None:
    def scene(deg: float) -> npt.NDArray[np.float32]:
        t = math.radians(deg)
        floor = plane_xy(0.0, 0.5, 0.0, 0.5, 0.0)
        s = np.arange(STEP / 2, 0.4, STEP)
        u, v = np.meshgrid(s, np.arange(STEP / 2, 0.5, STEP))
        ramp = np.stack([0.5 + u.ravel() * math.cos(t), v.ravel(), u.ravel() * math.sin(t)], axis=1)
        top = plane_xy(0.5 + 0.4 * math.cos(t), 1.5, 0.0, 0.5, 0.4 * math.sin(t))
        return np.concatenate([floor, ramp, top]).astype(np.float32)

    gentle = convert(PointCloud(scene(20.0)), "slope", resolution=0.1, extent=(0, 0, 1.5, 0.5))
    assert np.all(gentle.data == FREE)
    steep = convert(PointCloud(scene(50.0)), "slope", resolution=0.1, extent=(0, 0, 1.5, 0.5))
    assert np.all(steep.data[:, 6:7] == OCCUPIED)  # the ramp's middle (x 0.6-0.7)
    assert np.all(steep.data[:, :4] == FREE) and np.all(steep.data[:, -5:] == FREE)
    loose = convert(PointCloud(scene(50.0)), "slope", resolution=0.1, extent=(0, 0, 1.5, 0.5), deviation=55.0)
    assert np.all(loose.data == FREE)


def test_flipping_every_normal_changes_nothing() -> None:
    pts, expected = box_room()
    n = estimate_normals(pts, 0.06)
    rng = np.random.default_rng(0)
    kw = {"resolution": 0.1, "extent": EXTENT, "max_obstacle_height": 2.0, "normals": "cloud"}
    grids = [
        convert(with_normals(pts, s * n), "slope", **kw)
        for s in (1.0, -1.0, np.where(rng.random(len(n)) < 0.5, -1.0, 1.0)[:, None].astype(np.float32))
    ]
    for g in grids:
        np.testing.assert_array_equal(g.data, expected)
        np.testing.assert_array_equal(g.point_labels, grids[0].point_labels)
        for name, layer in g.layers.items():
            np.testing.assert_array_equal(layer, grids[0].layers[name])


def brute_force_votes(
    pts: npt.NDArray[np.float32],
    normals: npt.NDArray[np.float32],
    spec: GridSpec,
    deviation: float,
    buffer: int,
    min_points: int,
) -> tuple[npt.NDArray[np.int8], npt.NDArray[np.int64]]:
    """The voting rule written out with numpy: (grid data, vote sums)."""
    n = normals.astype(np.float64)
    nz = n[:, 2] / np.linalg.norm(n, axis=1)
    slope = np.degrees(np.arccos(np.minimum(np.abs(nz), 1.0)))
    ij = spec.world_to_cell(pts[:, :2])
    inside = spec.contains(ij) & ~np.isnan(slope)
    cell = ij[inside, 1] * spec.width + ij[inside, 0]
    vote = np.where(slope[inside] > deviation, 1, -1)
    votes = np.bincount(cell, vote, spec.n_cells).astype(np.int64)
    count = np.bincount(cell, minlength=spec.n_cells)
    data = np.full(spec.n_cells, UNKNOWN, np.int8)
    decided = count >= min_points
    data[decided] = np.where(votes[decided] > buffer, OCCUPIED, FREE)
    return data.reshape(spec.shape), votes.reshape(spec.shape)


@pytest.mark.parametrize(("buffer", "min_points"), [(0, 1), (2, 1), (-3, 4), (0, 25)])
def test_votes_equal_a_brute_force_count(buffer: int, min_points: int) -> None:
    rng = np.random.default_rng(7)
    pts = rng.uniform(0.0, 1.0, (4000, 3)).astype(np.float32)
    normals = rng.normal(size=(4000, 3)).astype(np.float32)
    normals[::17] = np.nan
    grid = convert(
        with_normals(pts, normals), "slope", resolution=0.1, extent=(0, 0, 1, 1), normals="cloud",
        buffer=buffer, min_points=min_points, deviation=40.0,
    )  # fmt: skip
    data, votes = brute_force_votes(pts, normals, grid.spec, 40.0, buffer, min_points)
    np.testing.assert_array_equal(grid.data, data)
    np.testing.assert_array_equal(grid.layers["votes"], votes)
    assert grid.point_labels is not None
    assert np.all(grid.point_labels[::17] == PointLabel.NO_NORMAL)


def test_buffer_equality_is_free_and_min_points_leaves_cells_unknown() -> None:
    pts = np.full((6, 3), 0.05, np.float32)
    steep = np.tile([1.0, 0.0, 0.0], (6, 1)).astype(np.float32)
    flat = np.tile([0.0, 0.0, 1.0], (6, 1)).astype(np.float32)

    def cell(n_obstacle: int, n_ground: int, **kw: int) -> int:
        n = np.concatenate([steep[:n_obstacle], flat[:n_ground]])
        g = convert(
            with_normals(pts[: len(n)], n),
            "slope",
            resolution=0.1,
            extent=(0, 0, 0.1, 0.1),
            normals="cloud",
            **kw,
        )
        return int(g.data[0, 0])

    assert cell(3, 3) == FREE  # votes 0 == buffer 0: free (the reference left it unset)
    assert cell(4, 2) == OCCUPIED
    assert cell(3, 3, buffer=-1) == OCCUPIED
    assert cell(4, 2, buffer=2) == FREE  # votes 2 == buffer
    assert cell(4, 2, buffer=1) == OCCUPIED
    assert cell(3, 3, min_points=7) == UNKNOWN
    assert cell(3, 3, min_points=6) == FREE


def test_step_tolerance_keeps_low_kerbs_traversable() -> None:
    floor = plane_xy(0.0, 0.505, 0.0, 0.5, 0.0)
    kerb_face = plane_yz(0.505, 0.0, 0.5, 0.0, 0.12)
    kerb_top = plane_xy(0.505, 1.0, 0.0, 0.5, 0.12)
    pts = np.concatenate([floor, kerb_face, kerb_top])
    kw = {"resolution": 0.05, "extent": (0, 0, 1, 0.5), "voxel_fraction": 0.0, "search_radius": 0.02}
    strict = convert(PointCloud(pts), "slope", **kw)
    assert np.all(strict.data[:, 10] == OCCUPIED)  # the kerb face (x 0.50-0.55) is vertical
    assert np.all(np.delete(strict.data, 10, axis=1) == FREE)
    tolerant = convert(PointCloud(pts), "slope", ground_tolerance=0.15, **kw)
    assert np.all(tolerant.data == FREE)
    assert tolerant.point_labels is not None
    assert np.count_nonzero(tolerant.point_labels == PointLabel.OBSTACLE) == 0
    # a wall is not a kerb: only its lowest 15 cm are forgiven
    wall = plane_yz(0.505, 0.0, 0.5, 0.0, 0.5)
    walled = convert(PointCloud(np.concatenate([floor, wall])), "slope", ground_tolerance=0.15, **kw)
    assert np.all(walled.data[:, 10] == OCCUPIED)


# --------------------------------------------------------------------------- ground normal


def test_camera_style_frame_with_up_minus_y_gives_the_same_grid() -> None:
    pts, expected = box_room()
    # (the floor off the voxel lattice: z = 0 is a voxel border, whose half-open side flips
    # when the axis is negated)
    pts = pts + np.float32([0.0, 0.0, 0.0123])
    to_optical = levelling_rotation((0.0, -1.0, 0.0)).T  # turns +z (up) into -y
    np.testing.assert_array_equal(to_optical @ [0, 0, 1], [0, -1, 0])
    turned = (pts @ to_optical.T.astype(np.float32)).astype(np.float32)
    kw = {"resolution": 0.1, "extent": EXTENT, "max_obstacle_height": 2.0, "ground_z": 0.0123}
    up = convert(PointCloud(pts), "slope", **kw)
    down = convert(PointCloud(turned), "slope", ground_normal=(0, -2, 0), **kw)  # any length
    np.testing.assert_array_equal(down.data, expected)
    np.testing.assert_array_equal(down.data, up.data)
    np.testing.assert_array_equal(down.layers["points"], up.layers["points"])
    np.testing.assert_allclose(down.layers["mean_slope_deg"], up.layers["mean_slope_deg"], atol=1e-3)
    # a voxel exactly at 45° by symmetry may fall either side of the cutoff after float
    # rounding in another axis order; everything else agrees
    assert np.mean(down.point_labels == up.point_labels) > 0.999
    assert down.extras["ground_normal"] == [0.0, -1.0, 0.0]
    np.testing.assert_array_equal(down.extras["levelling_rotation"], to_optical.T)
    # fitted grids agree too
    a = convert(PointCloud(pts), "slope", resolution=0.1)
    b = convert(PointCloud(turned), "slope", resolution=0.1, ground_normal=(0, -1, 0))
    assert a.spec == b.spec
    np.testing.assert_array_equal(a.data, b.data)


def test_tilted_ground_normal_on_an_organized_frame() -> None:
    frame = kinect_frame(width_px=320, height_px=240, fx=262.5, fy=262.5)
    assert frame.sensor_pose is not None
    t = math.radians(20.0)
    rot = np.array([[1, 0, 0], [0, math.cos(t), -math.sin(t)], [0, math.sin(t), math.cos(t)]])
    pose = np.eye(4)
    pose[:3, :] = rot @ frame.sensor_pose[:3, :]
    tilted = PointCloud(
        (frame.xyz.astype(np.float64) @ rot.T).astype(np.float32), shape=frame.shape, sensor_pose=pose
    )
    kw = {"resolution": 0.1, "extent": (0.0, -2.0, 5.0, 2.0)}
    a = convert(frame, "slope", **kw)
    b = convert(tilted, "slope", ground_normal=tuple(rot @ [0, 0, 1]), **kw)
    assert a.extras["normals"] == b.extras["normals"] == "organized"
    assert a.counts()["occupied"] > 50 and a.counts()["free"] > 500
    assert np.mean(a.data == b.data) > 0.995  # the same up to float rounding at cell borders


def test_levelling_rotation() -> None:
    rng = np.random.default_rng(3)
    for g in [*rng.normal(size=(20, 3)), (0, 0, 1), (0, 0, -1), (1, 0, 0)]:
        u = np.asarray(g, float) / np.linalg.norm(g)
        r = levelling_rotation(u)
        np.testing.assert_allclose(r @ u, [0, 0, 1], atol=1e-12)
        np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(r) == pytest.approx(1.0)


# --------------------------------------------------------------------------- defined results on bad input


@pytest.mark.parametrize(("holes", "block", "stride", "agree"), [(0.3, 6, 2, 0.95), (0.6, 4, 1, 0.98)])
def test_organized_frame_full_of_nans(holes: float, block: int, stride: int, agree: float) -> None:
    """Random holes cost data, not correctness: the grid stays close to the full frame's (denser
    sampling, smaller blocks for very holey frames)."""
    frame = kinect_frame(width_px=320, height_px=240, fx=262.5, fy=262.5)
    rng = np.random.default_rng(1)
    xyz = frame.xyz.copy()
    lost = rng.random(len(xyz)) < holes
    xyz[lost] = np.nan
    holey = PointCloud(xyz, shape=frame.shape, sensor_pose=frame.sensor_pose)
    kw = {"resolution": 0.1, "extent": (0.0, -2.0, 5.0, 2.0), "image_block": block, "image_stride": stride}
    full = convert(frame, "slope", **kw)
    grid = convert(holey, "slope", **kw)
    assert grid.point_labels is not None
    np.testing.assert_array_equal(grid.point_labels == PointLabel.INVALID, lost)
    known = (grid.data >= 0) & (full.data >= 0)
    assert known.sum() > 0.8 * np.count_nonzero(full.data >= 0)
    assert np.mean(grid.data[known] == full.data[known]) > agree
    assert np.all(grid.data[grid.layers["points"] == 0] == UNKNOWN)


def test_all_invalid_single_point_and_collinear_clouds() -> None:
    nan = PointCloud(np.full((12, 3), np.nan, np.float32), shape=(3, 4))
    grid = convert(nan, "slope", resolution=0.1, extent=(0, 0, 1, 1))
    assert np.all(grid.data == UNKNOWN)
    assert grid.point_labels is not None and np.all(grid.point_labels == PointLabel.INVALID)
    with pytest.raises(EmptyCloudError):
        convert(nan, "slope")
    one = convert(PointCloud(np.array([[0.5, 0.5, 0.0]], np.float32)), "slope", resolution=0.1)
    assert one.spec.shape == (1, 1) and one.data[0, 0] == UNKNOWN
    assert one.point_labels is not None and one.point_labels[0] == PointLabel.NO_NORMAL
    line = np.stack([np.linspace(0, 1, 300), np.linspace(0, 0.5, 300), np.zeros(300)], axis=1).astype(
        np.float32
    )
    for fraction in (0.0, 0.6):
        g = convert(PointCloud(line), "slope", resolution=0.1, voxel_fraction=fraction)
        assert np.all(g.data == UNKNOWN)
        assert g.point_labels is not None and np.all(g.point_labels == PointLabel.NO_NORMAL)
        assert g.stats["no_normal_points"] == 300


def test_labels_layers_and_stats_agree() -> None:
    frame = kinect_frame()
    grid = convert(frame, "slope", resolution=0.05, max_range=4.5)
    labels = grid.point_labels
    assert labels is not None and len(labels) == len(frame)
    idx = grid.spec.world_to_cell(frame.xyz[:, :2])
    voting = (labels == PointLabel.GROUND) | (labels == PointLabel.OBSTACLE)
    cell = idx[voting, 1] * grid.spec.width + idx[voting, 0]
    pts = np.bincount(cell, minlength=grid.spec.n_cells).reshape(grid.spec.shape)
    obst = np.bincount(cell, labels[voting] == PointLabel.OBSTACLE, grid.spec.n_cells).reshape(
        grid.spec.shape
    )
    np.testing.assert_array_equal(grid.layers["points"], pts)
    np.testing.assert_array_equal(grid.layers["obstacle_points"], obst)
    np.testing.assert_array_equal(grid.layers["votes"], 2 * obst - pts)
    slope = grid.point_fields["slope_deg"]
    assert np.all(np.isnan(slope) == ~voting)
    assert np.all((slope[voting] >= 0) & (slope[voting] <= 90))
    mean = grid.layers["mean_slope_deg"]
    assert np.all(np.isnan(mean) == (pts == 0))
    assert np.all(grid.data[pts == 0] == UNKNOWN)
    assert grid.stats["ignored_points"] > 0  # beyond max_range
    assert sum(
        grid.stats[k] for k in ("ground_points", "obstacle_points", "ignored_points", "no_normal_points")
    ) == len(frame)
    # the synthetic boxes are obstacles, the floor in front of them is free
    near_floor = grid.spec.world_to_cell([[1.2, 0.0]])[0]
    assert grid.data[near_floor[1], near_floor[0]] == FREE
    box_face = grid.spec.world_to_cell([[1.52, -0.4]])[0]
    assert grid.data[box_face[1], box_face[0]] == OCCUPIED


# --------------------------------------------------------------------------- parameters


def test_reference_parameter_names_and_defaults() -> None:
    p = SlopeParams()
    assert (p.search_radius, p.deviation, p.buffer, p.min_points) == (0.06, 45.0, 0, 1)
    assert p.ground_normal == (0.0, 0.0, 1.0) and p.max_obstacle_height is None
    assert SlopeParams(cell_resolution=0.2).resolution == 0.2
    assert SlopeParams(cell_resolution=0.2, resolution=0.2).resolution == 0.2
    assert SlopeParams.model_validate({"ground_normal": [0, 0, -3]}).ground_normal == (0.0, 0.0, -1.0)
    m = get_method("slope")
    with pytest.raises(ConfigError, match="disagree"):
        m.make_params({"cell_resolution": 0.2, "resolution": 0.1})
    with pytest.raises(ConfigError, match="ground_normal"):
        m.make_params({"ground_normal": [0, 0, 0]})
    with pytest.raises(ConfigError, match="deviation"):
        m.make_params({"deviation": 120})
    with pytest.raises(ConfigError, match="image_stride"):
        m.make_params({"image_stride": 5, "image_block": 4})
    with pytest.raises(ConfigError, match="search_radiuss"):
        m.make_params({"search_radiuss": 1})
    with pytest.raises(MissingFieldsError, match="normal_x"):
        convert(PointCloud(plane_xy(0, 1, 0, 1, 0)), "slope", normals="cloud")
    with pytest.raises(ConfigError, match="organized"):
        convert(PointCloud(plane_xy(0, 1, 0, 1, 0)), "slope", normals="organized")


def test_given_spec_and_python_api_through_the_method_object() -> None:
    pts, expected = box_room()
    m = get_method("slope")
    spec = GridSpec(0.1, 20, 10, 0.0, 0.0)
    grid = m(PointCloud(pts), m.make_params({"max_obstacle_height": 2.0}), spec)
    assert isinstance(grid, OccupancyGrid) and grid.spec is spec and grid.method == "slope"
    np.testing.assert_array_equal(grid.data, expected)


# --------------------------------------------------------------------------- command line


def _scene_file(tmp_path: Path) -> Path:
    pts, _ = box_room()
    path = tmp_path / "room.npy"
    np.save(path, pts)
    return path


def test_cli_convert_with_reference_names(tmp_path: Path) -> None:
    src = _scene_file(tmp_path)
    out = tmp_path / "m.yaml"
    args = ["convert", str(src), "-o", str(out), "--method", "slope", "--cell-resolution", "0.1"]
    res = runner.invoke(
        app, [*args, "--extent", "0,0,2,1", "--max-obstacle-height", "2", "--search-radius", "0.06"]
    )
    assert res.exit_code == 0, res.output
    _, expected = box_room()
    np.testing.assert_array_equal(read_map(out).data, expected)
    assert "slope: 20 x 10 cells at 0.1 m" in res.stdout


def test_cli_config_dump_round_trips(tmp_path: Path) -> None:
    dumped = runner.invoke(app, ["config", "dump", "--method", "slope"])
    assert dumped.exit_code == 0, dumped.output
    values = yaml.safe_load(dumped.stdout)
    assert values["method"] == "slope" and values["deviation"] == 45.0 and values["cell_resolution"] is None
    assert "DEGREES" in dumped.stdout
    cfg = tmp_path / "slope.yaml"
    cfg.write_text(dumped.stdout)
    src = _scene_file(tmp_path)
    out = tmp_path / "a.yaml"
    res = runner.invoke(app, ["convert", str(src), "-o", str(out), "-c", str(cfg), "--cell-resolution", "0.1",
                              "--extent", "0,0,2,1", "--max-obstacle-height", "2"])  # fmt: skip
    assert res.exit_code == 0, res.output
    _, expected = box_room()
    np.testing.assert_array_equal(read_map(out).data, expected)
    values.update(cell_resolution=0.1, extent=[0, 0, 2, 1], max_obstacle_height=2.0)
    cfg.write_text(yaml.safe_dump(values))
    res = runner.invoke(app, ["convert", str(src), "-o", str(tmp_path / "b.yaml"), "-c", str(cfg)])
    assert res.exit_code == 0, res.output
    np.testing.assert_array_equal(read_map(tmp_path / "b.yaml").data, expected)


def test_cli_ground_normal_option_and_errors(tmp_path: Path) -> None:
    pts, expected = box_room()
    turned = pts @ levelling_rotation((0.0, -1.0, 0.0)).astype(np.float32)  # up becomes -y
    src = tmp_path / "optical.npy"
    np.save(src, turned)
    out = tmp_path / "o.yaml"
    base = ["convert", str(src), "-o", str(out), "-m", "slope", "-r", "0.1", "--extent", "0,0,2,1"]
    res = runner.invoke(app, [*base, "--ground-normal", "0,-1,0", "--max-obstacle-height", "2"])
    assert res.exit_code == 0, res.output
    np.testing.assert_array_equal(read_map(out).data, expected)
    bad = runner.invoke(app, [*base, "--ground-normal", "0,0,0"])
    assert bad.exit_code == 2 and "ground_normal" in bad.stderr
    clash = runner.invoke(app, [*base, "--cell-resolution", "0.2"])
    assert clash.exit_code == 2 and "disagree" in clash.stderr
    listing = runner.invoke(app, ["methods", "slope"])
    assert listing.exit_code == 0
    for name in ("--search-radius", "--deviation", "--buffer", "--cell-resolution", "--ground-normal"):
        assert name in listing.stdout


# --------------------------------------------------------------------------- a real frame


@pytest.mark.shared
@needs_office
def test_real_office_frame_in_its_optical_frame() -> None:
    from cloud2grid.io.readers import read_cloud

    office = read_cloud(OFFICE)
    grid = convert(office, "slope", resolution=0.05, ground_normal=(0, -1, 0))
    assert grid.extras["normals"] == "organized"
    c = grid.counts()
    assert c["occupied"] > 200 and c["free"] > 500
    labels = grid.point_labels
    assert labels is not None
    assert np.count_nonzero(labels == PointLabel.INVALID) == len(office) - office.n_valid
    # the walls and cabinets of an office: a good share of the points is steep
    assert 0.2 < grid.stats["obstacle_points"] / office.n_valid < 0.9
