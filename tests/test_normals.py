"""Normal estimation against brute-force references (explicit neighbourhoods + numpy.linalg.eigh)."""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
import pytest
from scipy.ndimage import distance_transform_cdt
from scipy.spatial import cKDTree

from cloud2grid import PointCloud
from cloud2grid.core.errors import ConfigError
from cloud2grid.kernels.normals_organized import estimate_pitch
from cloud2grid.kernels.normals_pca import DEGENERATE, smallest_eigenvector
from cloud2grid.kernels.normals_radius import radius_normals
from cloud2grid.methods.normals import (
    DEFAULT_IMAGE_BLOCK,
    DEFAULT_IMAGE_STRIDE,
    DEFAULT_VOXEL_FRACTION,
    NormalOptions,
    estimate_normals,
    normal_field,
)
from cloud2grid.synthetic import DEFAULT_BOXES, kinect_frame
from tests.conftest import SHARED
from tests.scenes import plane_xy, plane_yz

OFFICE = SHARED / "rgbd" / "pcl_office1.pcd"
needs_office = pytest.mark.skipif(not OFFICE.is_file(), reason="../shared/data not present")


# --------------------------------------------------------------------------- references


def ref_normal(p: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """PCA normal of the points ``p`` (NaN for < 3 points or a degenerate covariance)."""
    if len(p) < 3:
        return np.full(3, np.nan)
    c = np.cov(p.T, bias=True)
    w, v = np.linalg.eigh(c)
    if not w.sum() > 0:
        return np.full(3, np.nan)
    w = w / w.sum()
    if w[0] * w[1] + w[0] * w[2] + w[1] * w[2] < DEGENERATE:
        return np.full(3, np.nan)
    return v[:, 0]


def ref_radius(pts: npt.NDArray[np.float32], r: float, max_nn: int | None = None) -> npt.NDArray[np.float64]:
    """Normals from explicit radius neighbourhoods (cKDTree), optionally the max_nn nearest."""
    p64 = pts.astype(np.float64)
    tree = cKDTree(p64)
    out = np.full((len(pts), 3), np.nan)
    if max_nn is None:
        for i, ids in enumerate(tree.query_ball_point(p64, r)):
            out[i] = ref_normal(p64[ids])
    else:
        d, ids = tree.query(p64, k=max_nn, distance_upper_bound=r)
        for i in range(len(pts)):
            out[i] = ref_normal(p64[ids[i][np.isfinite(d[i])]])
    return out


def ref_voxels(
    xyz: npt.NDArray[np.float32], leaf: float
) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.int64]]:
    """Voxel centroids with np.unique (PCL VoxelGrid: voxel floor(p / leaf))."""
    keys = np.floor(xyz.astype(np.float64) * (1.0 / leaf)).astype(np.int64)
    _, inv, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    inv = inv.ravel()
    sums = np.zeros((len(counts), 3))
    np.add.at(sums, inv, xyz.astype(np.float64))
    return (sums / counts[:, None]).astype(np.float32), inv


def ref_organized(
    xyz: npt.NDArray[np.float32],
    shape: tuple[int, int],
    origin: npt.NDArray[np.float64],
    *,
    block: int,
    stride: int,
    radius: float,
    pitch: tuple[float, float],
    jump: float,
) -> npt.NDArray[np.float64]:
    """Block normals of an organized cloud with every neighbourhood rule spelt out in numpy."""
    h, w = shape
    hb, wb = -(-h // block), -(-w // block)
    img = xyz.reshape(h, w, 3)
    sampled = np.zeros((h, w), bool)
    sampled[::stride, ::stride] = True
    valid = np.isfinite(img).all(axis=2) & sampled
    rel = img.astype(np.float64) - origin
    rho = np.sqrt(rel[..., 0] * rel[..., 0] + rel[..., 1] * rel[..., 1] + rel[..., 2] * rel[..., 2])
    edge = np.zeros((hb, wb), bool)
    for axis in (0, 1):  # rows, then columns: consecutive valid samples, NaN gaps skipped
        lines = valid if axis == 0 else valid.T
        ranges = rho if axis == 0 else rho.T
        for line in range(lines.shape[0]):
            pos = np.flatnonzero(lines[line])
            if len(pos) < 2:
                continue
            ra, rb = ranges[line, pos[:-1]], ranges[line, pos[1:]]
            jumps = np.abs(rb - ra) > jump * np.minimum(ra, rb) * (pos[1:] - pos[:-1])
            for a, b in zip(pos[:-1][jumps], pos[1:][jumps], strict=True):
                for p in (a, b):
                    if axis == 0:
                        edge[line // block, p // block] = True
                    else:
                        edge[p // block, line // block] = True
    dist = distance_transform_cdt(~edge, metric="chessboard") if edge.any() else np.full(edge.shape, 1 << 30)
    out = np.full((hb * wb, 3), np.nan)
    for i in range(hb):
        for j in range(wb):
            own = valid[i * block : (i + 1) * block, j * block : (j + 1) * block]
            if edge[i, j] or not own.any():
                continue
            centroid = rel[i * block : (i + 1) * block, j * block : (j + 1) * block][own].mean(axis=0)
            r = float(np.linalg.norm(centroid))
            ku, kv = (min(int(radius / (r * p * block)), dist[i, j] - 1) for p in pitch)
            rows = slice(max(i - kv, 0) * block, min(i + kv + 1, hb) * block)
            cols = slice(max(j - ku, 0) * block, min(j + ku + 1, wb) * block)
            out[i * wb + j] = ref_normal(img[rows, cols][valid[rows, cols]].astype(np.float64))
    return out


def angle_deg(a: npt.NDArray[np.floating], b: npt.NDArray[np.floating]) -> npt.NDArray[np.float64]:
    """Angle between the lines of a and b (sign-free), degrees; atan2 stays exact near 0°."""
    a64 = a.astype(np.float64)
    b64 = b.astype(np.float64)
    cross = np.linalg.norm(np.cross(a64, b64), axis=1)
    return np.degrees(np.arctan2(cross, np.abs(np.einsum("ij,ij->i", a64, b64))))


def assert_matches(
    ours: npt.NDArray[np.floating], ref: npt.NDArray[np.floating], share: float = 0.99
) -> None:
    """NaN where the reference is NaN, and within 1° of it on at least ``share`` of the points."""
    nan_ours = np.isnan(ours).any(axis=1)
    nan_ref = np.isnan(ref).any(axis=1)
    assert np.mean(nan_ours == nan_ref) >= 0.999, (nan_ours.sum(), nan_ref.sum())
    both = ~nan_ours & ~nan_ref
    assert both.sum() > 0.5 * len(ref)
    ang = angle_deg(ours[both], ref[both])
    assert np.mean(ang < 1.0) >= share, np.percentile(ang, [50, 99, 100])


def noisy_scene(seed: int = 0) -> npt.NDArray[np.float32]:
    """Floor, box and wall with 2 mm noise, randomly thinned: irregular, noisy neighbourhoods."""
    rng = np.random.default_rng(seed)
    pts = np.concatenate(
        [
            plane_xy(0.0, 1.5, 0.0, 1.0, 0.0),
            plane_xy(0.4, 0.7, 0.3, 0.6, 0.3),
            plane_yz(0.4, 0.3, 0.6, 0.0, 0.3),
            plane_yz(1.45, 0.0, 1.0, 0.0, 0.8),
        ]
    )
    pts = pts[rng.random(len(pts)) < 0.6]
    return (pts + rng.normal(0.0, 0.002, pts.shape)).astype(np.float32)


# --------------------------------------------------------------------------- eigen solver


def test_solver_matches_eigh_on_random_covariances() -> None:
    rng = np.random.default_rng(1)
    for _ in range(3000):
        a = rng.normal(size=(3, 3)) * 10.0 ** rng.uniform(-4, 0, size=3)
        c = a @ a.T
        w, v = np.linalg.eigh(c)
        n = np.array(smallest_eigenvector(c[0, 0], c[0, 1], c[0, 2], c[1, 1], c[1, 2], c[2, 2]))
        wn = w / w.sum()
        if wn[0] * wn[1] + wn[0] * wn[2] + wn[1] * wn[2] < DEGENERATE:
            assert np.isnan(n).all()
            continue
        assert abs(np.linalg.norm(n) - 1.0) < 1e-9
        if w[1] > 1.01 * w[0]:  # an eigenvector is only defined up to its eigenspace
            assert angle_deg(n[None], v[:, :1].T)[0] < 1e-3


def test_solver_degenerate_inputs_give_nan_or_any_eigenvector() -> None:
    assert np.isnan(smallest_eigenvector(0, 0, 0, 0, 0, 0)).all()
    assert np.isnan(smallest_eigenvector(1, 0, 0, 0, 0, 0)).all()  # a line
    assert np.isnan(smallest_eigenvector(np.nan, 0, 0, 1, 0, 1)).all()
    # an isotropic blob: every vector is an eigenvector; the answer must be a unit vector
    n = np.array(smallest_eigenvector(1, 0, 0, 1, 0, 1))
    assert abs(np.linalg.norm(n) - 1) < 1e-12
    # a perfect plane z = 0 with isotropic spread: the normal is exactly ±z
    assert np.allclose(np.abs(smallest_eigenvector(1, 0, 0, 1, 0, 0)), [0, 0, 1])


# --------------------------------------------------------------------------- radius path


@pytest.mark.parametrize("max_nn", [None, 8])
def test_radius_normals_match_brute_force(max_nn: int | None) -> None:
    pts = noisy_scene()
    ours, counts = radius_normals(pts, 0.05, max_nn)
    ref = ref_radius(pts, 0.05, max_nn)
    assert_matches(ours, ref)
    if max_nn is None:
        ref_counts = cKDTree(pts.astype(np.float64)).query_ball_point(
            pts.astype(np.float64), 0.05, return_length=True
        )
        assert np.mean(counts == ref_counts) > 0.999


def test_voxelized_normals_match_brute_force_on_the_voxel_centroids() -> None:
    pts = noisy_scene(3)
    ours = estimate_normals(pts, 0.06, voxel_fraction=0.5)
    cent, point_voxel = ref_voxels(pts, 0.03)
    ref = ref_radius(cent, 0.06)[point_voxel]  # every point takes its voxel's normal
    assert_matches(ours, ref)


def test_unorganized_camera_frame_matches_brute_force() -> None:
    frame = kinect_frame(width_px=320, height_px=240, fx=262.5, fy=262.5).valid()
    ours = estimate_normals(frame, 0.06)
    cent, point_voxel = ref_voxels(frame.xyz, 0.06 * DEFAULT_VOXEL_FRACTION)
    assert_matches(ours, ref_radius(cent, 0.06)[point_voxel])


@pytest.mark.parametrize("theta", [0.0, 10.0, 44.0, 46.0, 90.0])
def test_tilted_plane_has_the_exact_normal(theta: float) -> None:
    t = math.radians(theta)
    u, v = np.meshgrid(np.arange(-0.5, 0.5, 0.01), np.arange(-0.5, 0.5, 0.01))
    # plane through the origin with normal (sin t, 0, cos t)
    pts = np.stack([u.ravel() * math.cos(t), v.ravel(), -u.ravel() * math.sin(t)], axis=1).astype(np.float32)
    expected = np.array([math.sin(t), 0.0, math.cos(t)])
    for fraction in (0.0, 0.5):
        n = estimate_normals(pts, 0.05, voxel_fraction=fraction)
        assert not np.isnan(n).any()
        assert angle_deg(n, np.broadcast_to(expected, n.shape)).max() < 1e-3


def test_single_point_collinear_and_coincident_points_have_no_normal() -> None:
    assert np.isnan(estimate_normals(np.zeros((1, 3)), 0.1)).all()
    assert np.isnan(estimate_normals(np.zeros((2, 3)), 0.1)).all()
    line = np.stack([np.linspace(0, 1, 200), np.linspace(0, 2, 200), np.full(200, 0.5)], axis=1)
    for fraction in (0.0, 0.5):
        assert np.isnan(estimate_normals(line, 0.1, voxel_fraction=fraction)).all()
    assert np.isnan(estimate_normals(np.ones((50, 3)), 0.1, voxel_fraction=0)).all()
    empty = estimate_normals(np.empty((0, 3)), 0.1)
    assert empty.shape == (0, 3)


def test_isolated_points_have_no_normal_and_nonfinite_points_are_skipped() -> None:
    pts = np.concatenate([plane_xy(0, 0.2, 0, 0.2, 0.0), [[5.0, 5.0, 5.0], [np.nan, 0.0, 0.0]]]).astype(
        np.float32
    )
    n = estimate_normals(pts, 0.03, voxel_fraction=0)
    assert np.isnan(n[-2:]).all()
    assert np.allclose(np.abs(n[:-2, 2]), 1.0)


def test_mask_removes_points_as_queries_and_as_neighbours() -> None:
    floor = plane_xy(0, 0.3, 0, 0.3, 0.0)
    wall = plane_yz(0.15, 0.0, 0.3, 0.0, 0.3)
    pts = np.concatenate([floor, wall])
    mask = np.r_[np.ones(len(floor), bool), np.zeros(len(wall), bool)]
    n = estimate_normals(pts, 0.05, voxel_fraction=0, mask=mask)
    assert np.isnan(n[len(floor) :]).all()
    assert np.allclose(np.abs(n[: len(floor), 2]), 1.0, atol=1e-6)  # the wall no longer tilts the floor


def test_viewpoint_orients_normals() -> None:
    pts = noisy_scene()
    n = estimate_normals(pts, 0.05, voxel_fraction=0, viewpoint=(0.7, 0.5, 3.0))
    ok = ~np.isnan(n).any(axis=1)
    facing = np.einsum("ij,ij->i", n[ok], np.array([0.7, 0.5, 3.0]) - pts[ok])
    assert np.all(facing >= 0)


def test_rotating_the_cloud_rotates_the_normals() -> None:
    pts = noisy_scene(5)
    rot = np.array([[0.36, 0.48, -0.8], [-0.8, 0.6, 0.0], [0.48, 0.64, 0.6]])
    a = estimate_normals(pts, 0.05, voxel_fraction=0)
    b = estimate_normals((pts.astype(np.float64) @ rot.T).astype(np.float32), 0.05, voxel_fraction=0)
    ok = ~np.isnan(a).any(axis=1) & ~np.isnan(b).any(axis=1)
    assert ok.mean() > 0.99
    assert np.mean(angle_deg(a[ok] @ rot.T, b[ok]) < 0.01) > 0.99


# --------------------------------------------------------------------------- organized path


def _organized_case(cloud: PointCloud, **kw: int) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.float64]]:
    """(our block normals, reference block normals); estimate_normals' defaults unless given."""
    block, stride = kw.get("block", DEFAULT_IMAGE_BLOCK), kw.get("stride", DEFAULT_IMAGE_STRIDE)
    assert cloud.shape is not None
    origin = cloud.sensor_origin if cloud.sensor_origin is not None else np.zeros(3)
    pitch = estimate_pitch(cloud.xyz, cloud.finite_mask(), cloud.shape, origin)
    field = normal_field(
        cloud, NormalOptions(0.06, image_block=block, image_stride=stride, pixel_pitch=pitch)
    )
    ref = ref_organized(
        cloud.xyz, cloud.shape, origin, block=block, stride=stride, radius=0.06, pitch=pitch, jump=0.05
    )
    return field.normals, ref


@pytest.mark.parametrize(("block", "stride"), [(DEFAULT_IMAGE_BLOCK, DEFAULT_IMAGE_STRIDE), (4, 2), (3, 1)])
def test_organized_normals_match_brute_force(block: int, stride: int) -> None:
    frame = kinect_frame(width_px=320, height_px=240, fx=262.5, fy=262.5, noise=0.004)
    ours, ref = _organized_case(frame, block=block, stride=stride)
    assert_matches(ours, ref)


def test_organized_frame_full_of_nans() -> None:
    frame = kinect_frame(width_px=320, height_px=240, fx=262.5, fy=262.5)
    rng = np.random.default_rng(0)
    xyz = frame.xyz.copy()
    xyz[rng.random(len(xyz)) < 0.6] = np.nan
    xyz[:, :][np.arange(len(xyz)) % 320 < 40] = np.nan  # and a solid band of no returns
    holey = PointCloud(xyz, shape=frame.shape, sensor_pose=frame.sensor_pose)
    ours, ref = _organized_case(holey)
    assert_matches(ours, ref)
    n = estimate_normals(holey)
    assert np.isnan(n[~holey.finite_mask()]).all()
    floor = holey.finite_mask() & (np.abs(holey.xyz[:, 2]) < 0.01) & (holey.xyz[:, 0] < 1.4)
    ok = floor & ~np.isnan(n).any(axis=1)
    assert ok.sum() > 0.5 * floor.sum()
    assert np.median(np.abs(n[ok, 2])) > 0.99


def test_all_nan_and_tiny_organized_frames() -> None:
    nan = PointCloud(np.full((12, 3), np.nan, np.float32), shape=(3, 4))
    assert np.isnan(estimate_normals(nan)).all()
    one = PointCloud(
        np.array([[0, 0, 1], [np.nan] * 3, [np.nan] * 3, [np.nan] * 3], np.float32), shape=(2, 2)
    )
    assert np.isnan(estimate_normals(one)).all()
    row = PointCloud(np.stack([np.arange(5.0), np.zeros(5), np.ones(5)], axis=1), shape=(1, 5))
    assert np.isnan(estimate_normals(row, organized=True)).all()  # collinear: no plane


def test_organized_synthetic_frame_knows_floor_and_wall() -> None:
    frame = kinect_frame(noise=0.0)
    n = estimate_normals(frame)
    ok = ~np.isnan(n).any(axis=1)
    x = frame.xyz
    # floor and wall pixels away from the creases (where windows straddle two faces)
    away = x[:, 0] < 3.85
    for b in DEFAULT_BOXES:
        dx = np.maximum(np.maximum(b[0] - x[:, 0], x[:, 0] - b[3]), 0)
        dy = np.maximum(np.maximum(b[1] - x[:, 1], x[:, 1] - b[4]), 0)
        away &= np.hypot(dx, dy) > 0.15
    floor = ok & away & (np.abs(x[:, 2]) < 1e-4)
    wall = ok & (np.abs(x[:, 0] - 4.0) < 1e-4) & (x[:, 2] > 0.15)
    assert floor.sum() > 90_000 and wall.sum() > 50_000
    assert np.mean(np.abs(n[floor, 2]) > 0.9998) > 0.98  # within 1.1° of vertical
    assert np.mean(np.abs(n[wall, 0]) > 0.9998) > 0.98
    assert ok.sum() > 0.95 * frame.n_valid  # only a thin band along occluding contours has none


def test_depth_jumps_keep_windows_on_one_surface() -> None:
    # a fronto-parallel board 1 m in front of a wall 3 m away: no window mixes the two
    v, u = np.mgrid[0:120, 0:160].astype(np.float64)
    z = np.where((u >= 40) & (u < 100), 1.0, 3.0)
    xyz = np.stack([(u - 80) / 200 * z, (v - 60) / 200 * z, z], axis=-1).reshape(-1, 3)
    cloud = PointCloud(xyz.astype(np.float32), shape=(120, 160))
    n = estimate_normals(cloud, 0.2, image_stride=1)
    ok = ~np.isnan(n).any(axis=1)
    assert ok.mean() > 0.8
    assert np.allclose(np.abs(n[ok, 2]), 1.0, atol=1e-6)
    mixed = estimate_normals(cloud, 0.2, image_stride=1, max_depth_jump=10.0)  # jumps not detected
    assert np.mean(np.abs(mixed[:, 2]) < 0.99) > 0.05


def test_fixed_window_and_rotation_invariance() -> None:
    frame = kinect_frame(width_px=160, height_px=120, fx=131.25, fy=131.25, noise=0.003)
    a = estimate_normals(frame, image_window=6, image_stride=1, image_block=2)
    rot = np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])  # up (+z) becomes -y
    pose = np.eye(4)
    assert frame.sensor_pose is not None
    pose[:3, :] = rot @ frame.sensor_pose[:3, :]
    turned = PointCloud(
        (frame.xyz.astype(np.float64) @ rot.T).astype(np.float32), shape=frame.shape, sensor_pose=pose
    )
    b = estimate_normals(turned, image_window=6, image_stride=1, image_block=2)
    ok = ~np.isnan(a).any(axis=1) & ~np.isnan(b).any(axis=1)
    assert ok.mean() > 0.9
    assert np.mean(angle_deg(a[ok] @ rot.T, b[ok]) < 0.01) > 0.999


def test_pitch_estimate_matches_the_camera() -> None:
    frame = kinect_frame()
    assert frame.sensor_origin is not None
    pu, pv = estimate_pitch(frame.xyz, frame.finite_mask(), (480, 640), frame.sensor_origin)
    # pinhole pitch is cos²θ / f: 1/525 at the centre, less towards the corners
    assert 0.8 / 525 < pu <= 1 / 525 and 0.8 / 525 < pv <= 1 / 525


def test_bad_arguments() -> None:
    pts = plane_xy(0, 1, 0, 1, 0)
    with pytest.raises(ConfigError, match="organized"):
        estimate_normals(pts, 0.05, organized=True)
    with pytest.raises(ConfigError, match="radius"):
        estimate_normals(pts, 0.0)
    with pytest.raises(ConfigError, match="max_nn"):
        estimate_normals(pts, 0.05, max_nn=2)
    with pytest.raises(ConfigError, match="voxel_fraction"):
        estimate_normals(pts, 0.05, voxel_fraction=-1)
    with pytest.raises(ConfigError, match="image_stride"):
        estimate_normals(kinect_frame(width_px=8, height_px=8), image_block=2, image_stride=3)
    with pytest.raises(ConfigError, match="mask"):
        estimate_normals(pts, 0.05, mask=np.ones(3, bool))
    with pytest.raises(ConfigError, match="too small"):
        estimate_normals(np.array([[1e5, 0, 0], [0, 0, 0]]), 1e-3, voxel_fraction=0)


# --------------------------------------------------------------------------- a real frame


@pytest.mark.shared
@needs_office
def test_real_frame_organized_matches_brute_force() -> None:
    from cloud2grid.io.readers import read_cloud

    office = read_cloud(OFFICE)
    ours, ref = _organized_case(office)
    assert_matches(ours, ref)


@pytest.mark.shared
@needs_office
def test_real_frame_unorganized_matches_brute_force() -> None:
    from cloud2grid.io.readers import read_cloud

    office = read_cloud(OFFICE).valid()
    ours = estimate_normals(office, 0.06)
    cent, point_voxel = ref_voxels(office.xyz, 0.06 * DEFAULT_VOXEL_FRACTION)
    assert_matches(ours, ref_radius(cent, 0.06)[point_voxel])
