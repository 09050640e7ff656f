"""Floor estimation and alignment: synthetic floors recovered exactly, lowest-plane preference,
no-floor reporting, and the real frames of ../shared/data against MANIFEST figures."""

from __future__ import annotations

import math
from importlib import resources

import numpy as np
import numpy.typing as npt
import pytest

from cloud2grid.core.cloud import PointCloud
from cloud2grid.frames.floor import (
    CAMERA_GROUND,
    LIDAR_GROUND,
    GroundEstimate,
    GroundParams,
    align_ground,
    estimate_ground,
)
from cloud2grid.frames.transforms import get_frame, make_transform, transform_cloud
from cloud2grid.io.readers import read_cloud
from cloud2grid.synthetic import kinect_frame
from tests.conftest import SHARED


def optical_frame(height: float, tilt_deg: float, noise: float = 0.0, **kw: object) -> PointCloud:
    """A synthetic Kinect frame (floor, wall, boxes) expressed in the camera optical frame, as a
    camera driver would publish it: sensor at the origin, no pose."""
    world = kinect_frame(height=height, tilt_deg=tilt_deg, noise=noise, **kw)  # type: ignore[arg-type]
    assert world.sensor_pose is not None
    to_cam = np.linalg.inv(world.sensor_pose)
    body_to_optical = get_frame("optical").transform.T
    cam = transform_cloud(world, body_to_optical @ to_cam, "camera_optical_frame")
    return PointCloud(cam.xyz, shape=cam.shape, frame_id=cam.frame_id)


def _floor_residuals(cloud: PointCloud, est: GroundEstimate) -> npt.NDArray[np.float64]:
    p = cloud.xyz[cloud.finite_mask()].astype(np.float64)
    return p @ est.normal + est.offset


@pytest.mark.parametrize(("height", "tilt"), [(1.0, 15.0), (1.3, 28.0), (0.45, 5.0)])
def test_synthetic_tilted_floor_recovered_exactly(height: float, tilt: float) -> None:
    cloud = optical_frame(height, tilt)
    est = estimate_ground(cloud, CAMERA_GROUND, "optical")
    assert est.found, est.reason
    # sub-millimetre: only the box faces touching the floor pull on the final weighted fit
    assert est.sensor_height == pytest.approx(height, abs=1e-3)
    assert est.tilt_deg == pytest.approx(tilt, abs=0.05)
    roll, pitch, _ = est.sensor_rpy_deg or (math.nan, math.nan, math.nan)
    assert pitch == pytest.approx(tilt, abs=0.05) and roll == pytest.approx(0.0, abs=0.05)
    # the normal is the world's up seen from the camera: -y rotated back by the pitch
    t = math.radians(tilt)
    np.testing.assert_allclose(est.normal, [0.0, -math.cos(t), -math.sin(t)], atol=1e-3)


def test_align_ground_puts_floor_at_zero_and_keeps_heading() -> None:
    world = kinect_frame(height=1.1, tilt_deg=20.0, noise=0.0)
    cloud = optical_frame(1.1, 20.0)
    aligned, est = align_ground(cloud, CAMERA_GROUND, "optical", "base_footprint")
    assert est.found and aligned.frame_id == "base_footprint" and aligned.shape == cloud.shape
    # the aligned frame is the synthetic world frame: floor z = 0, camera above the origin, x forward
    ok = world.finite_mask()
    np.testing.assert_array_equal(aligned.finite_mask(), ok)
    np.testing.assert_allclose(aligned.xyz[ok], world.xyz[ok], atol=1.5e-3)  # 4 m wall: < 0.02°
    np.testing.assert_allclose(aligned.sensor_origin, [0.0, 0.0, 1.1], atol=1e-3)
    assert est.transform is not None and np.allclose(est.transform[3], [0, 0, 0, 1])


def test_noisy_floor_within_a_centimetre() -> None:
    cloud = optical_frame(1.2, 12.0, noise=0.003)
    est = estimate_ground(cloud, CAMERA_GROUND, "optical")
    assert est.found
    assert est.sensor_height == pytest.approx(1.2, abs=0.01)
    assert est.tilt_deg == pytest.approx(12.0, abs=0.3)


def _plane(
    n: int, x: tuple[float, float], y: tuple[float, float], z: float, rng: np.random.Generator
) -> np.ndarray:
    return np.column_stack([rng.uniform(*x, n), rng.uniform(*y, n), np.full(n, z)])


def test_lowest_large_plane_beats_the_largest() -> None:
    """A desk much larger than the visible floor: the floor (nothing below it) must win."""
    rng = np.random.default_rng(1)
    desk = _plane(12000, (0.5, 2.5), (-1.0, 1.0), 0.75, rng)
    floor = np.concatenate(
        [_plane(2000, (2.6, 3.5), (-1.5, 1.5), 0.0, rng), _plane(1500, (0.5, 2.5), (1.1, 1.6), 0.0, rng)]
    )
    legs = np.column_stack([np.full(600, 0.6), rng.uniform(-0.9, 0.9, 600), rng.uniform(0.0, 0.75, 600)])
    pts = np.concatenate([desk, floor, legs]).astype(np.float32)
    # sensor 1.5 m above the floor, scene tilted 3° about x (roll)
    t = make_transform([0.0, 0.0, -1.5], rpy=[math.radians(3.0), 0.0, 0.0])
    cloud = transform_cloud(PointCloud(pts), t)
    cloud = PointCloud(cloud.xyz)  # sensor at the frame origin, no pose
    est = estimate_ground(cloud, LIDAR_GROUND.model_copy(update={"distance": 0.03}), "body")
    assert est.found, est.reason
    assert est.sensor_height == pytest.approx(1.5, abs=0.01)
    assert est.tilt_deg == pytest.approx(3.0, abs=0.2)
    # with a rule "largest plane wins" the desk would be taken: it holds far more points
    desk_only = estimate_ground(cloud, GroundParams(max_below_fraction=1.0, distance=0.03), "body")
    assert desk_only.sensor_height == pytest.approx(0.75, abs=0.01)


def test_tabletop_without_floor_reports_and_falls_back() -> None:
    """A table with the wall behind it continuing below the table top: no plausible floor."""
    rng = np.random.default_rng(2)
    table = _plane(8000, (0.6, 1.6), (-0.7, 0.7), -0.5, rng)
    wall = np.column_stack([np.full(5000, 1.8), rng.uniform(-1.0, 1.0, 5000), rng.uniform(-1.4, 0.6, 5000)])
    cloud = PointCloud(np.concatenate([table, wall]).astype(np.float32), frame_id="sensor")
    aligned, est = align_ground(cloud, CAMERA_GROUND, "body")
    assert not est.found and est.transform is None and est.reason
    assert est.describe().startswith("no plausible floor: ")
    assert aligned is cloud  # body frame in, body frame out: left as given
    # with the tilt bound tight enough to leave the table as the only candidate, the reason is
    # the wall below it, and the rejected candidate is reported
    est = estimate_ground(cloud, CAMERA_GROUND.model_copy(update={"max_tilt": 5.0}), "body")
    assert not est.found and "below it" in est.reason and "not a floor" in est.reason
    assert est.sensor_height == pytest.approx(0.5, abs=0.01)


def test_wall_only_has_no_plane_and_ground_frame_clouds_are_recognised() -> None:
    rng = np.random.default_rng(3)
    wall = np.column_stack([np.full(3000, 2.0), rng.uniform(-2, 2, 3000), rng.uniform(-1, 1, 3000)])
    est = estimate_ground(PointCloud(wall.astype(np.float32)), CAMERA_GROUND, "body")
    assert not est.found and est.reason.startswith("no plane within 35° of up")
    assert math.isnan(est.sensor_height) and est.transform is None
    # a cloud already in a ground frame: the floor is at the origin's height
    floor = _plane(6000, (-5, 5), (-5, 5), 0.0, rng).astype(np.float32)
    est = estimate_ground(PointCloud(floor), LIDAR_GROUND.model_copy(update={"min_range": 0.0}), "body")
    assert not est.found and "already in a ground frame" in est.reason


def test_estimate_uses_sensor_origin_and_is_deterministic() -> None:
    cloud = optical_frame(1.0, 10.0)
    moved = transform_cloud(cloud, make_transform([5.0, -2.0, 3.0], rpy=[0.0, 0.0, 0.0]))
    a = estimate_ground(cloud, CAMERA_GROUND, "optical")
    b = estimate_ground(moved, CAMERA_GROUND, "optical")
    assert a.sensor_height == pytest.approx(b.sensor_height, abs=1e-5)
    assert b.offset == pytest.approx(a.offset - float(a.normal @ [5.0, -2.0, 3.0]), abs=1e-4)
    again = estimate_ground(cloud, CAMERA_GROUND, "optical")
    assert again.sensor_height == a.sensor_height and np.array_equal(again.normal, a.normal)


def test_too_few_points() -> None:
    pts = np.tile(np.array([[0.0, 0.0, -1.0]], np.float32), (10, 1))
    est = estimate_ground(PointCloud(pts), CAMERA_GROUND, "body")
    assert not est.found and "valid points" in est.reason


def test_packaged_room_scan_floor() -> None:
    """PCL's room scan (z up): floor at about z = -1.3 m (its points span -1.36 .. -1.22 m)."""
    with resources.as_file(resources.files("cloud2grid") / "data" / "room_scan1.pcd") as path:
        cloud = read_cloud(path)
    est = estimate_ground(cloud, LIDAR_GROUND, "body")
    assert est.found
    assert 1.22 <= est.sensor_height <= 1.36 and est.tilt_deg < 2.0


# --------------------------------------------------------------------------- real frames (../shared/data)


def _rgbd(name: str) -> PointCloud:
    if name.endswith(".png"):
        return read_cloud(SHARED / "rgbd" / name, intrinsics="535.4,539.2,320.1,247.6", depth_scale=1 / 5000)
    return read_cloud(SHARED / "rgbd" / name)


@pytest.mark.shared
def test_tum_frame_matches_manifest() -> None:
    """MANIFEST: camera 1.698 m above the floor, tilt 28.0° (TUM fr3 intrinsics, depth / 5000)."""
    est = estimate_ground(_rgbd("open3d_TUM_depth.png"), CAMERA_GROUND, "optical")
    assert est.found
    assert est.sensor_height == pytest.approx(1.698, abs=0.03)
    assert est.tilt_deg == pytest.approx(28.0, abs=1.0)


@pytest.mark.shared
def test_pairwise_frame_floor_is_the_lower_envelope() -> None:
    """pcldata_pairwise_capture0001: the floor is a short strip at the bottom of the image.

    MANIFEST gives 1.006 m / 10.9° from a RANSAC fit. That plane is not the floor's lower
    envelope: about 9% of the valid points lie more than 5 cm *below* it (2% for the best
    roll), and it is 8–9° off perpendicular to the room's walls. The floor that has no
    points under it is 0.84 m below the camera, tilted 3.4°; that is what is asserted here
    (see the frames-and-ground report).
    """
    cloud = _rgbd("pcldata_pairwise_capture0001.pcd")
    est = estimate_ground(cloud, CAMERA_GROUND, "optical")
    assert est.found
    res = _floor_residuals(cloud, est)
    assert np.mean(res < -0.05) < 0.001  # nothing below the floor
    assert np.mean(np.abs(res) < 0.03) > 0.08  # and it is a large plane
    assert est.sensor_height == pytest.approx(0.84, abs=0.03)
    assert est.tilt_deg == pytest.approx(3.4, abs=1.0)


@pytest.mark.shared
def test_office_floor_not_desk() -> None:
    """pcl_office1: the dominant horizontal plane 0.67 m below the camera is a desk."""
    cloud = _rgbd("pcl_office1.pcd")
    est = estimate_ground(cloud, CAMERA_GROUND, "optical")
    assert est.found
    assert est.sensor_height > 1.2  # well below the desk
    assert np.mean(_floor_residuals(cloud, est) < -0.05) < 0.001


@pytest.mark.shared
@pytest.mark.parametrize(
    "name", ["pcl_table_scene_mug_stereo_textured.pcd", "pcl_grabber_frame_20121214T142255.814212.pcd"]
)
def test_tabletop_frames_report_no_floor(name: str) -> None:
    est = estimate_ground(_rgbd(name), CAMERA_GROUND, "optical")
    assert not est.found and est.reason
    assert est.transform is None


@pytest.mark.shared
def test_lidar_ground_heights() -> None:
    """VLS-128 street scan: ground about 1.9 m below the sensor (within 5 cm); KITTI HDL-64: 1.73 m."""
    vls = read_cloud(SHARED / "lidar" / "nebula_velodyne_vls128_1585897255376374245.pcd")
    est = estimate_ground(vls, LIDAR_GROUND, "body")
    assert est.found and est.sensor_height == pytest.approx(1.9, abs=0.05) and est.tilt_deg < 2.0
    kitti = read_cloud(SHARED / "lidar_labeled" / "o3dml_semkitti_seq01_000000_points.npy")
    est = estimate_ground(kitti, LIDAR_GROUND, "body")
    assert est.found and est.sensor_height == pytest.approx(1.73, abs=0.05)
    # the patchwork scan is already in a ground frame (ground near z = 0): not re-aligned
    pw = read_cloud(SHARED / "lidar" / "patchwork_128beam_000002.pcd")
    assert not estimate_ground(pw, LIDAR_GROUND, "body").found


def _spinning_scan(
    height: float, beams: int = 16, fov: tuple[float, float] = (-15.0, 15.0), room: float = 12.0
) -> PointCloud:
    """A level spinning LiDAR ``height`` m above a floor (z = -height) in a square room of half-size
    ``room`` m with 2.5 m walls: the points of every beam and azimuth (0.2° steps)."""
    el = np.radians(np.linspace(fov[0], fov[1], beams))[:, None]
    az = np.radians(np.arange(0.0, 360.0, 0.2))[None, :]
    d = np.stack(
        np.broadcast_arrays(np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)), -1
    ).reshape(-1, 3)
    with np.errstate(divide="ignore", invalid="ignore"):
        t_floor = np.where(d[:, 2] < 0, -height / d[:, 2], np.inf)
        t_ceil = np.where(d[:, 2] > 0, (2.5 - height) / d[:, 2], np.inf)
        t_wall = np.min(np.abs(room / np.where(np.abs(d[:, :2]) > 1e-9, d[:, :2], np.nan)), axis=1)
    t = np.fmin(np.fmin(t_floor, t_ceil), t_wall)
    rng = np.random.default_rng(3)
    pts = d * (t + rng.normal(0, 0.01, len(t)))[:, None]
    return PointCloud(pts.astype(np.float32), frame_id="lidar")


@pytest.mark.parametrize("height", [0.15, 0.4, 1.8])
def test_lidar_floor_is_found_for_low_and_high_mounts(height: float) -> None:
    """Small indoor robots carry their LiDAR ~0.15 m above the floor: such a mount is a floor, not
    'the sensor sits on it'."""
    est = estimate_ground(_spinning_scan(height), LIDAR_GROUND, "body")
    assert est.found, est.reason
    assert est.sensor_height == pytest.approx(height, abs=0.03)
    assert est.tilt_deg < 1.0


def test_lidar_standing_on_a_surface_explains_itself() -> None:
    """The floor search refuses a surface at the sensor's own height and says why."""
    scan = _spinning_scan(0.03)
    est = estimate_ground(scan, LIDAR_GROUND, "body")
    assert not est.found and "the sensor stands on that surface" in est.reason


def test_a_scan_already_in_a_ground_frame_is_named_as_such() -> None:
    """An organized scan whose origin lies on the floor (a base frame at ground level, the
    sensor 1.8 m above it): the floor passes through the origin out to the walls, which no
    sensor at the origin could see; the refusal says the cloud is in a ground frame."""
    scan = _spinning_scan(1.8, beams=64, fov=(-25.0, 5.0))
    pts = scan.xyz + np.float32([0.0, 0.0, 1.8])
    ground_frame = PointCloud(pts, frame_id="base_footprint", shape=(64, 1800))
    est = estimate_ground(ground_frame, LIDAR_GROUND, "body")
    assert not est.found and "already in a ground frame (its origin on the ground" in est.reason
    on_desk = estimate_ground(PointCloud(_spinning_scan(0.03).xyz, shape=(16, 1800)), LIDAR_GROUND, "body")
    assert not on_desk.found and "the sensor stands on that surface" in on_desk.reason
