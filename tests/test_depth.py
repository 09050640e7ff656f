"""Depth images in: back-projection equals the companion PCD, scales, colour, intrinsics, errors."""

from __future__ import annotations

import re
from pathlib import Path

import cv2
import numpy as np
import pytest

from cloud2grid.core.errors import ConfigError, CorruptFileError, InputNotFoundError, UnsupportedDtypeError
from cloud2grid.frames.camera import INTRINSICS_PRESETS, Intrinsics, load_camera_info, parse_intrinsics
from cloud2grid.io.readers import format_for, read_cloud
from tests.conftest import DATA, SHARED

# the crop is image rows 0-59, columns 80-159 of the PCL grabber frame (see data/make_depth_test_data.py)
CROP_INTRINSICS = "525,525,240,240"


@pytest.mark.parametrize("name", ["grabber_depth_crop.tiff", "grabber_depth_crop.png"])
def test_crop_reproduces_companion_pcd(name: str) -> None:
    ref = np.load(DATA / "grabber_crop_xyz.npy").reshape(-1, 3)
    cloud = read_cloud(DATA / name, intrinsics=CROP_INTRINSICS, depth_scale=0.001)
    assert cloud.shape == (60, 80) and cloud.frame_id == "camera_optical_frame"
    np.testing.assert_array_equal(cloud.sensor_pose, np.eye(4))
    valid = cloud.finite_mask()
    np.testing.assert_array_equal(valid, np.isfinite(ref).all(axis=1))
    assert 0 < valid.sum() < valid.size  # the crop holds invalid (0) pixels, which stay NaN
    np.testing.assert_allclose(cloud.xyz[valid], ref[valid], atol=1e-4, rtol=0)
    assert np.isnan(cloud.xyz[~valid]).all()


def test_depth_suffixes_and_default_scale() -> None:
    assert format_for(DATA / "x.png").name == "depth" and format_for(DATA / "x.tif").name == "depth"
    default = read_cloud(DATA / "grabber_depth_crop.png", intrinsics=CROP_INTRINSICS)  # 0.001 m/unit
    half = read_cloud(DATA / "grabber_depth_crop.png", intrinsics=CROP_INTRINSICS, depth_scale=0.0005)
    ok = default.finite_mask()
    np.testing.assert_allclose(half.xyz[ok], default.xyz[ok] / 2, rtol=1e-6)


def test_float_metres_tiff_and_scaled_intrinsics(tmp_path: Path) -> None:
    depth = np.full((24, 32), 2.0, np.float32)
    depth[0, 0] = 0.0
    depth[1, 1] = np.nan
    path = tmp_path / "d.tiff"
    assert cv2.imwrite(str(path), depth)
    # intrinsics given for 64 x 48 are scaled to the 32 x 24 image
    cloud = read_cloud(path, intrinsics=Intrinsics(50.0, 50.0, 31.5, 23.5, 64, 48))
    assert cloud.n_valid == 24 * 32 - 2
    xyz = cloud.xyz.reshape(24, 32, 3)
    assert np.isnan(xyz[0, 0]).all() and np.isnan(xyz[1, 1]).all()
    # scaled: fx 25, cx 15.5, so pixel (u=31, v=12) is at x = (31 - 15.5) * 2 / 25
    np.testing.assert_allclose(xyz[12, 31], [(31 - 15.5) * 2 / 25, (12 - 11.5) * 2 / 25, 2.0], rtol=1e-6)
    with pytest.raises(ConfigError, match="aspect ratio"):
        read_cloud(path, intrinsics=Intrinsics(50.0, 50.0, 31.5, 23.5, 64, 64))


def test_registered_colour(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 256, (60, 80, 3), dtype=np.uint8)
    cpath = tmp_path / "c.png"
    cv2.imwrite(str(cpath), rgb[:, :, ::-1])  # OpenCV writes BGR
    cloud = read_cloud(DATA / "grabber_depth_crop.png", intrinsics=CROP_INTRINSICS, color=cpath)
    np.testing.assert_array_equal(cloud.fields["rgb"], rgb.reshape(-1, 3))
    small = tmp_path / "small.png"
    cv2.imwrite(str(small), rgb[:30])
    with pytest.raises(CorruptFileError, match=r"colour image is 80 x 30 but the depth image .* is 80 x 60"):
        read_cloud(DATA / "grabber_depth_crop.png", intrinsics=CROP_INTRINSICS, color=small)
    with pytest.raises(InputNotFoundError, match="colour image not found"):
        read_cloud(DATA / "grabber_depth_crop.png", intrinsics=CROP_INTRINSICS, color=tmp_path / "none.png")


def test_depth_errors(tmp_path: Path) -> None:
    src = DATA / "grabber_depth_crop.png"
    with pytest.raises(ConfigError, match=re.escape(f"{src}: a depth image needs camera intrinsics")):
        read_cloud(src)
    colour = tmp_path / "rgb.png"
    cv2.imwrite(str(colour), np.zeros((4, 4, 3), np.uint8))
    with pytest.raises(UnsupportedDtypeError, match="8-bit colour image, not a depth image"):
        read_cloud(colour, intrinsics="primesense")
    gray8 = tmp_path / "g.png"
    cv2.imwrite(str(gray8), np.zeros((4, 4), np.uint8))
    with pytest.raises(UnsupportedDtypeError, match="8-bit images cannot hold depth"):
        read_cloud(gray8, intrinsics="primesense")
    broken = tmp_path / "b.png"
    broken.write_bytes(b"\x89PNG\r\n\x1a\nnot really")
    with pytest.raises(CorruptFileError, match="cannot decode"):
        read_cloud(broken, intrinsics="primesense")
    with pytest.raises(ConfigError, match="depth scale must be a positive"):
        read_cloud(src, intrinsics="primesense", depth_scale=-1.0)
    with pytest.raises(ConfigError, match="expected four numbers"):
        read_cloud(src, intrinsics="525,525,320")
    # an option a reader does not take
    with pytest.raises(ConfigError, match=r"the npy reader has no option intrinsics \(it takes no options\)"):
        read_cloud(DATA / "fastgicp_sub.npy", intrinsics="primesense")


def test_parse_intrinsics() -> None:
    assert parse_intrinsics("525, 525, 319.5, 239.5") == Intrinsics(525, 525, 319.5, 239.5)
    assert parse_intrinsics([1, 2, 3, 4]).as_list() == [1, 2, 3, 4]
    assert parse_intrinsics("tum_fr3") is INTRINSICS_PRESETS["tum_fr3"]
    assert parse_intrinsics({"fx": 1, "fy": 2, "cx": 3, "cy": 4, "width": 8, "height": 6}).width == 8
    with pytest.raises(ConfigError, match="positive"):
        Intrinsics(0, 1, 0, 0)
    with pytest.raises(ConfigError, match="missing"):
        parse_intrinsics({"fx": 1})


CAMERA_CALIBRATION = """\
image_width: 640
image_height: 480
camera_name: depth
camera_matrix:
  rows: 3
  cols: 3
  data: [535.4, 0, 320.1, 0, 539.2, 247.6, 0, 0, 1]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [0.1, -0.2, 0, 0, 0]
rectification_matrix: {rows: 3, cols: 3, data: [1, 0, 0, 0, 1, 0, 0, 0, 1]}
projection_matrix: {rows: 3, cols: 4, data: [535.4, 0, 320.1, 0, 0, 539.2, 247.6, 0, 0, 0, 1, 0]}
"""

CAMERA_INFO_MSG = """\
height: 480
width: 640
distortion_model: plumb_bob
D: [0.0, 0.0, 0.0, 0.0, 0.0]
K: [525.0, 0.0, 319.5, 0.0, 525.0, 239.5, 0.0, 0.0, 1.0]
depth_scale: 0.001
"""


def test_camera_info_files(tmp_path: Path) -> None:
    a = tmp_path / "calib.yaml"
    a.write_text(CAMERA_CALIBRATION)
    info = load_camera_info(a)
    assert info.intrinsics == Intrinsics(535.4, 539.2, 320.1, 247.6, 640, 480)
    assert info.name == "depth" and info.depth_scale is None
    assert any("distortion (plumb_bob) ignored" in n for n in info.notes)
    b = tmp_path / "msg.yaml"
    b.write_text(CAMERA_INFO_MSG)
    info = load_camera_info(b)
    assert info.intrinsics == INTRINSICS_PRESETS["primesense"] and info.depth_scale == 0.001
    assert info.notes == ()
    bad = tmp_path / "bad.yaml"
    bad.write_text("camera_matrix: {rows: 3, cols: 3, data: [1, 2, 3]}\n")
    with pytest.raises(ConfigError, match="is 3 x 3 but holds 3 numbers"):
        load_camera_info(bad)
    bad.write_text("image_width: 640\n")
    with pytest.raises(ConfigError, match="no camera_matrix"):
        load_camera_info(bad)
    with pytest.raises(ConfigError, match="camera file not found"):
        load_camera_info(tmp_path / "none.yaml")


@pytest.mark.shared
def test_full_grabber_tiff_reproduces_companion_pcd() -> None:
    """MANIFEST: fx = fy = 525, cx = 320, cy = 240, 0.001 m/unit reproduces the PCD (PackBits TIFF)."""
    stem = SHARED / "rgbd" / "pcl_grabber_frame_20121214T142255.814212"
    ref = read_cloud(stem.with_name(stem.name + ".pcd"))
    cloud = read_cloud(
        stem.with_name(stem.name + "_depth.tiff"), intrinsics="525,525,320,240", depth_scale=0.001
    )
    assert cloud.shape == ref.shape == (480, 640)
    assert cloud.n_valid == ref.n_valid == 271575
    ok = ref.finite_mask()
    np.testing.assert_array_equal(cloud.finite_mask(), ok)
    np.testing.assert_allclose(cloud.xyz[ok], ref.xyz[ok], atol=1e-4, rtol=0)


@pytest.mark.shared
def test_tum_png_matches_manifest_bounds() -> None:
    cloud = read_cloud(
        SHARED / "rgbd" / "open3d_TUM_depth.png",
        intrinsics="tum_fr3",
        depth_scale=1 / 5000,
        color=SHARED / "rgbd" / "open3d_TUM_color.png",
    )
    assert cloud.n_valid == 248250
    lo, hi = cloud.bounds()
    np.testing.assert_allclose(lo, [-5.404, -3.956, 1.464], atol=2e-3)
    np.testing.assert_allclose(hi, [4.052, 0.877, 9.331], atol=2e-3)
    assert cloud.fields["rgb"].shape == (480 * 640, 3) and cloud.fields["rgb"].dtype == np.uint8
