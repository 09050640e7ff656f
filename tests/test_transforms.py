"""Rigid transforms: conversions against independent formulas, round trips, parsing, clouds."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cloud2grid.core.cloud import PointCloud
from cloud2grid.core.errors import ConfigError
from cloud2grid.frames.transforms import (
    FRAMES,
    body_frame_id,
    compose,
    convention_of,
    get_frame,
    invert,
    is_rigid,
    make_transform,
    matrix_to_quaternion,
    matrix_to_rpy,
    parse_transform,
    quaternion_to_matrix,
    rotation_between,
    rpy_to_matrix,
    to_body,
    transform_cloud,
)

RNG = np.random.default_rng(7)


def _rx(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _ry(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _rz(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def _qmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of (x, y, z, w) quaternions."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return np.array(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ]
    )


def _quat_from_euler(r: float, p: float, y: float) -> np.ndarray:
    """tf's quaternion_from_euler(r, p, y) (static 'sxyz'): qz(y) * qy(p) * qx(r)."""
    qx = np.array([math.sin(r / 2), 0, 0, math.cos(r / 2)])
    qy = np.array([0, math.sin(p / 2), 0, math.cos(p / 2)])
    qz = np.array([0, 0, math.sin(y / 2), math.cos(y / 2)])
    return _qmul(qz, _qmul(qy, qx))


def test_rpy_is_fixed_axis_xyz() -> None:
    for _ in range(20):
        r, p, y = RNG.uniform(-math.pi, math.pi, 3)
        np.testing.assert_allclose(rpy_to_matrix(r, p, y), _rz(y) @ _ry(p) @ _rx(r), atol=1e-12)


def test_rpy_known_axes_and_degrees() -> None:
    # yaw +90°: x forward turns to +y (left); pitch +90°: x turns to -z (nose down); roll +90°: y to +z
    np.testing.assert_allclose(rpy_to_matrix(0, 0, 90, degrees=True) @ [1, 0, 0], [0, 1, 0], atol=1e-12)
    np.testing.assert_allclose(rpy_to_matrix(0, 90, 0, degrees=True) @ [1, 0, 0], [0, 0, -1], atol=1e-12)
    np.testing.assert_allclose(rpy_to_matrix(90, 0, 0, degrees=True) @ [0, 1, 0], [0, 0, 1], atol=1e-12)
    np.testing.assert_allclose(
        rpy_to_matrix(10, -20, 30, degrees=True), rpy_to_matrix(*np.radians([10, -20, 30])), atol=1e-12
    )


def test_quaternion_matches_tf_quaternion_from_euler() -> None:
    for _ in range(20):
        r, p, y = RNG.uniform(-math.pi, math.pi, 3)
        q = _quat_from_euler(r, p, y)
        np.testing.assert_allclose(quaternion_to_matrix(*q), rpy_to_matrix(r, p, y), atol=1e-12)
        got = np.array(matrix_to_quaternion(rpy_to_matrix(r, p, y)))
        q = q if q[3] >= 0 else -q
        np.testing.assert_allclose(got, q, atol=1e-12)
    # a known value: 90° about z is (0, 0, sin 45°, cos 45°)
    np.testing.assert_allclose(
        matrix_to_quaternion(_rz(math.pi / 2)), [0, 0, math.sqrt(0.5), math.sqrt(0.5)], atol=1e-12
    )
    # half turns exercise every branch of the conversion
    for axis in (_rx, _ry, _rz):
        rot = axis(math.pi)
        np.testing.assert_allclose(quaternion_to_matrix(*matrix_to_quaternion(rot)), rot, atol=1e-12)


def test_quaternion_is_normalised_and_zero_rejected() -> None:
    np.testing.assert_allclose(quaternion_to_matrix(0, 0, 2, 2), _rz(math.pi / 2), atol=1e-12)
    with pytest.raises(ConfigError, match="not a rotation"):
        quaternion_to_matrix(0, 0, 0, 0)


def test_rpy_round_trip_and_gimbal_lock() -> None:
    for _ in range(50):
        r, y = RNG.uniform(-math.pi + 1e-3, math.pi - 1e-3, 2)
        p = RNG.uniform(-math.pi / 2 + 1e-3, math.pi / 2 - 1e-3)
        np.testing.assert_allclose(matrix_to_rpy(rpy_to_matrix(r, p, y)), (r, p, y), atol=1e-9)
    for pitch in (90.0, -90.0):
        rot = rpy_to_matrix(20, pitch, 30, degrees=True)
        r, p, y = matrix_to_rpy(rot, degrees=True)
        assert r == 0.0 and p == pytest.approx(pitch)
        np.testing.assert_allclose(rpy_to_matrix(r, p, y, degrees=True), rot, atol=1e-9)


def test_compose_invert_round_trips() -> None:
    a = make_transform([1, 2, 3], rpy=[0.1, 0.2, 0.3])
    b = make_transform([-1, 0.5, 2], quaternion=[0.1, -0.3, 0.2, 0.9])
    p = np.array([0.3, -0.7, 1.1, 1.0])
    np.testing.assert_allclose(compose(a, b) @ p, a @ (b @ p))  # b applies first
    np.testing.assert_allclose(invert(a) @ a, np.eye(4), atol=1e-12)
    np.testing.assert_allclose(invert(compose(a, b)), compose(invert(b), invert(a)), atol=1e-12)
    np.testing.assert_allclose(invert(a), np.linalg.inv(a), atol=1e-12)
    assert is_rigid(a) and is_rigid(compose(a, b))
    assert not is_rigid(np.diag([1.0, 1.0, -1.0, 1.0]))


def test_make_transform_rejects_bad_input() -> None:
    with pytest.raises(ConfigError, match="at most one"):
        make_transform([0, 0, 0], rpy=[0, 0, 0], quaternion=[0, 0, 0, 1])
    with pytest.raises(ConfigError, match="3 finite"):
        make_transform([0, 0])
    with pytest.raises(ConfigError, match="not orthonormal"):
        make_transform(rotation=np.diag([1.0, 2.0, 1.0]))


def test_parse_transform_forms() -> None:
    rot = rpy_to_matrix(0.0, math.radians(15), math.radians(-30))
    expect = make_transform([0.1, 0.0, 1.2], rotation=rot)
    np.testing.assert_allclose(parse_transform("0.1,0,1.2,0,0.2617993877991494,-0.5235987755982988"), expect)
    np.testing.assert_allclose(parse_transform("0.1 0 1.2 0 15 -30 deg"), expect, atol=1e-12)
    np.testing.assert_allclose(parse_transform("0.1,0,1.2,0,15,-30,deg"), expect, atol=1e-12)
    np.testing.assert_allclose(parse_transform([0.1, 0, 1.2, 0, 15, -30, "deg"]), expect, atol=1e-12)
    np.testing.assert_allclose(parse_transform("[0.1, 0, 1.2, 0, 15, -30]", degrees=True), expect, atol=1e-12)
    q = matrix_to_quaternion(rot)
    np.testing.assert_allclose(parse_transform(f"0.1,0,1.2,{q[0]},{q[1]},{q[2]},{q[3]}"), expect, atol=1e-12)
    np.testing.assert_allclose(parse_transform(" ".join(map(str, expect[:3].ravel()))), expect, atol=1e-12)
    np.testing.assert_allclose(parse_transform(list(expect.ravel())), expect)
    np.testing.assert_allclose(parse_transform("1,2,3"), make_transform([1, 2, 3]))
    np.testing.assert_allclose(
        parse_transform({"xyz": [0.1, 0, 1.2], "rpy_deg": [0, 15, -30]}), expect, atol=1e-12
    )
    np.testing.assert_allclose(
        parse_transform({"xyz": [0.1, 0, 1.2], "quaternion": list(q)}), expect, atol=1e-12
    )
    np.testing.assert_allclose(parse_transform({"matrix": expect.tolist()}), expect)


@pytest.mark.parametrize(
    ("value", "message"),
    [
        ("1,2,3,4,5", "has 5 numbers"),
        ("1,2,x", "'x' is not a number"),
        ("0,0,0,0,0,0,0", "not a rotation"),
        ("1,0,0,0, 0,2,0,0, 0,0,1,0", "not rigid"),
        ({"xyz": [0, 0, 0], "rpy": [0, 0, 0], "quaternion": [0, 0, 0, 1]}, "give one of"),
        ({"translation": [0, 0, 0]}, "unknown keys"),
    ],
)
def test_parse_transform_errors(value: object, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        parse_transform(value)  # type: ignore[arg-type]


def test_optical_to_body_convention() -> None:
    optical = get_frame("optical")
    # x right 1, y down 2, z forward 3  ->  forward 3, left -1, up -2
    np.testing.assert_allclose(optical.to_body @ [1, 2, 3], [3, -1, -2])
    np.testing.assert_allclose(optical.to_body @ np.asarray(optical.up), [0, 0, 1])
    # the ROS static transform camera_link -> camera_optical_frame (rpy -90°, 0, -90°) is the pose of
    # the optical frame in the body frame, i.e. this very rotation
    np.testing.assert_allclose(rpy_to_matrix(-math.pi / 2, 0, -math.pi / 2), optical.to_body, atol=1e-12)
    for conv in FRAMES.values():
        assert is_rigid(conv.transform)
        np.testing.assert_allclose(conv.to_body @ np.asarray(conv.up), [0, 0, 1])
    with pytest.raises(ConfigError, match="unknown frame convention"):
        get_frame("camera")


def test_convention_from_frame_names() -> None:
    assert convention_of("camera_depth_optical_frame") == "optical"
    assert convention_of("camera_optical") == "optical"
    assert convention_of("base_link") is None and convention_of("") is None
    assert body_frame_id("camera_depth_optical_frame") == "camera_depth_link"
    assert body_frame_id("velodyne") == "velodyne"


def test_rotation_between() -> None:
    for _ in range(20):
        a, b = RNG.normal(size=(2, 3))
        rot = rotation_between(a, b)
        np.testing.assert_allclose(rot @ (a / np.linalg.norm(a)), b / np.linalg.norm(b), atol=1e-12)
        assert is_rigid(make_transform(rotation=rot))
    np.testing.assert_allclose(rotation_between([0, 0, 1], [0, 0, -1]) @ [0, 0, 1], [0, 0, -1], atol=1e-12)
    np.testing.assert_allclose(rotation_between([1, 0, 0], [2, 0, 0]), np.eye(3))


def test_transform_cloud_keeps_structure_and_composes_pose() -> None:
    xyz = RNG.normal(size=(12, 3)).astype(np.float32)
    xyz[[2, 7]] = np.nan
    normals = RNG.normal(size=(12, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    pose = make_transform([0.5, 0, 0], rpy=[0, 0, 0.3])
    cloud = PointCloud(
        xyz,
        {
            "intensity": np.arange(12.0),
            "normal_x": normals[:, 0],
            "normal_y": normals[:, 1],
            "normal_z": normals[:, 2],
        },
        shape=(3, 4),
        frame_id="sensor",
        stamp_ns=42,
        sensor_pose=pose,
    )
    t = make_transform([1, -2, 0.5], rpy=[0.2, -0.1, 1.0])
    out = transform_cloud(cloud, t, "base_link")
    assert out.shape == (3, 4) and out.frame_id == "base_link" and out.stamp_ns == 42
    assert np.isnan(out.xyz[[2, 7]]).all() and out.n_valid == 10
    ok = cloud.finite_mask()
    expect = xyz[ok].astype(np.float64) @ t[:3, :3].T + t[:3, 3]
    np.testing.assert_allclose(out.xyz[ok], expect, atol=1e-6)
    np.testing.assert_allclose(out.sensor_pose, t @ pose)
    np.testing.assert_array_equal(out.fields["intensity"], cloud.fields["intensity"])
    got_n = np.stack([out.fields[k] for k in ("normal_x", "normal_y", "normal_z")], axis=1)
    np.testing.assert_allclose(got_n, normals @ t[:3, :3].T, atol=1e-12)
    # no pose: the sensor was at the frame origin, so its pose becomes the transform itself
    bare = transform_cloud(PointCloud(xyz), t)
    np.testing.assert_allclose(bare.sensor_pose, t)
    np.testing.assert_allclose(bare.sensor_origin, t[:3, 3])
    # inverse brings the points back
    back = transform_cloud(out, invert(t))
    np.testing.assert_allclose(back.xyz[ok], xyz[ok], atol=1e-5)
    np.testing.assert_allclose(back.sensor_pose, pose, atol=1e-12)


def test_to_body_from_optical() -> None:
    cloud = PointCloud(np.array([[1, 2, 3], [np.nan, 0, 0]], np.float32), frame_id="cam_optical_frame")
    body = to_body(cloud, "optical", "cam_link")
    np.testing.assert_allclose(body.xyz[0], [3, -1, -2])
    assert body.frame_id == "cam_link" and np.isnan(body.xyz[1]).all()
    assert to_body(cloud, "body") is cloud
