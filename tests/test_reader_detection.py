"""Readers must not guess silently (issue 10 item 4): .bin column layouts, depth encodings,
LAS units from the CRS and the local origin (z included, recorded as ``file_to_cloud``)."""

from __future__ import annotations

import struct
from pathlib import Path

import cv2
import laspy
import numpy as np
import pytest

from cloud2grid.core.errors import ConfigError, CorruptFileError, UnitsError
from cloud2grid.io.readers import read_cloud
from cloud2grid.io.readers._crs import UnitError, crs_units, wkt_tree
from cloud2grid.io.readers.depth import decode_depth
from cloud2grid.io.readers.kitti import column_score, detect_columns
from tests.conftest import DATA, SHARED

# --------------------------------------------------------------------------- .bin layouts


def _lidar(n: int = 4000, seed: int = 0) -> np.ndarray:
    """A scan-ordered ring scan: xyz in metres around the sensor."""
    rng = np.random.default_rng(seed)
    az = np.linspace(0, 8 * np.pi, n)
    r = 5 + 20 * rng.random(n)
    return np.c_[r * np.cos(az), r * np.sin(az), -1.7 + 0.3 * rng.standard_normal(n)].astype(np.float32)


def test_kitti_file_is_read_as_four_columns() -> None:
    cloud = read_cloud(DATA / "fastgicp_sub.bin")  # 17280 bytes: fits N x 4, 5 and 6
    assert len(cloud) == 1080 and set(cloud.fields) == {"intensity"}
    assert any("columns detected as KITTI" in n for n in cloud.notes)
    table = np.fromfile(DATA / "fastgicp_sub.bin", "<f4").reshape(-1, 4)
    np.testing.assert_array_equal(cloud.xyz, table[:, :3])


def test_nuscenes_five_columns_detected(tmp_path: Path) -> None:
    xyz = _lidar(4000)  # 4000 x 20 bytes = 80000: also a whole number of 16-byte records
    rng = np.random.default_rng(1)
    rec = np.c_[xyz, rng.integers(0, 256, len(xyz)), np.arange(len(xyz)) % 32].astype("<f4")
    rec.tofile(tmp_path / "scan.pcd.bin")
    cloud = read_cloud(tmp_path / "scan.pcd.bin")
    assert set(cloud.fields) == {"intensity", "ring"}
    np.testing.assert_array_equal(cloud.xyz, rec[:, :3])
    np.testing.assert_array_equal(cloud.fields["ring"], rec[:, 4])
    # read as KITTI it would have been garbage: bounds up to 255 from the intensity column
    wrong = rec.reshape(-1)[: (rec.size // 4) * 4].reshape(-1, 4)
    assert np.abs(wrong[:, :3]).max() > 200


def test_scannet_six_columns_detected_even_shuffled(tmp_path: Path) -> None:
    rng = np.random.default_rng(2)
    xyz = rng.random((4000, 3)).astype(np.float32) * [8, 6, 3]  # a room, all coordinates positive
    rgb = rng.integers(0, 256, (4000, 3)).astype(np.float32)
    rec = np.c_[xyz, rgb].astype("<f4")  # 4000 x 24 = 96000 bytes: also N x 4 (and not N x 5)
    rec.tofile(tmp_path / "scene.bin")
    cloud = read_cloud(tmp_path / "scene.bin")
    assert set(cloud.fields) == {"red", "green", "blue"}
    np.testing.assert_array_equal(cloud.xyz, rec[:, :3])


def test_ambiguous_bin_is_refused_with_candidates(tmp_path: Path) -> None:
    flat = np.random.default_rng(3).standard_normal(6000).astype("<f4")  # noise: no layout stands out
    flat.tofile(tmp_path / "noise.bin")
    with pytest.raises(CorruptFileError) as info:
        read_cloud(tmp_path / "noise.bin")
    msg = str(info.value)
    assert "cannot tell the columns" in msg and "N x 4 (KITTI" in msg and "N x 5 (nuScenes" in msg
    assert "N x 6" in msg and "--fields" in msg


def test_fields_option_names_the_columns(tmp_path: Path) -> None:
    xyz = _lidar(1000)
    rec = np.c_[np.arange(1000), xyz, np.ones(1000)].astype("<f4")  # t x y z i: not a standard layout
    rec.tofile(tmp_path / "odd.bin")
    cloud = read_cloud(tmp_path / "odd.bin", fields="time,x,y,z,_")
    np.testing.assert_array_equal(cloud.xyz, xyz)
    assert set(cloud.fields) == {"time"}
    with pytest.raises(ConfigError, match="has no z column"):
        read_cloud(tmp_path / "odd.bin", fields="x,y,intensity")
    with pytest.raises(ConfigError, match="names a column twice"):
        read_cloud(tmp_path / "odd.bin", fields="x,y,z,x,_")


def test_column_score_prefers_the_true_layout() -> None:
    xyz = _lidar(6000)
    four = np.c_[xyz, np.random.default_rng(4).random(6000)].astype("<f4").reshape(-1)
    assert column_score(four, 4) > 2 * column_score(four, 6)
    k, scores = detect_columns(four, four.nbytes)  # 96000 bytes: 4, 5 and 6 columns all fit
    assert k == 4 and set(scores) == {4, 5, 6}


# --------------------------------------------------------------------------- depth encodings


def _mm() -> np.ndarray:
    return cv2.imread(str(DATA / "grabber_depth_crop.png"), cv2.IMREAD_UNCHANGED)


def test_sunrgbd_bit_rotation_decodes_to_millimetres(tmp_path: Path) -> None:
    mm = _mm().astype(np.uint32)
    rotated = (((mm << 3) | (mm >> 13)) & 0xFFFF).astype(np.uint16)
    cv2.imwrite(str(tmp_path / "sun.png"), rotated)
    ref = read_cloud(DATA / "grabber_depth_crop.png", intrinsics="primesense")
    sun = read_cloud(tmp_path / "sun.png", intrinsics="primesense", depth_encoding="sunrgbd")
    np.testing.assert_allclose(sun.xyz, ref.xyz, rtol=1e-6, atol=1e-6)
    assert not sun.warnings
    # read linearly it is 8x too deep, and the warning says what it looks like
    plain = read_cloud(tmp_path / "sun.png", intrinsics="primesense")
    np.testing.assert_allclose(np.nanmedian(plain.xyz[:, 2]), 8 * np.nanmedian(ref.xyz[:, 2]), rtol=1e-3)
    assert len(plain.warnings) == 1 and "--depth-encoding sunrgbd" in plain.warnings[0]


def test_sunrgbd_drops_depths_beyond_8_m() -> None:
    mm = np.array([[1000, 9000, 0]], dtype=np.uint32)
    img = (((mm << 3) | (mm >> 13)) & 0xFFFF).astype(np.uint16)
    z, scale, notes = decode_depth(img, "sunrgbd", None)
    assert scale == 1.0 and z[0, 0] == pytest.approx(1.0) and np.isnan(z[0, 1]) and np.isnan(z[0, 2])
    assert notes == ["1 pixels beyond SUN RGB-D's 8 m limit dropped"]


def test_nyu_raw_pgm_without_format_and_with_encoding(tmp_path: Path) -> None:
    z_true = np.linspace(0.8, 4.0, 48 * 64).reshape(48, 64)
    raw = np.rint(1092.5 - 351.3 / z_true).astype(np.uint16)
    raw[0, :5] = 2047  # no return
    # NYU's PGMs hold the raw value little-endian although the PGM format says big-endian
    body = b"P5\n64 48\n65535\n" + raw.astype("<u2").tobytes()
    (tmp_path / "d-1.pgm").write_bytes(body)
    cloud = read_cloud(tmp_path / "d-1.pgm", intrinsics="primesense", depth_encoding="nyu")
    z = cloud.xyz[:, 2].reshape(48, 64)
    assert np.isnan(z[0, :5]).all()
    expect = 351.3 / (1092.5 - raw.astype(np.float64))
    np.testing.assert_allclose(z[1:], expect[1:], rtol=1e-6)
    assert np.abs(z[1:] - z_true[1:]).max() < 0.03  # the quantisation of the raw disparity
    plain = read_cloud(tmp_path / "d-1.pgm", intrinsics="primesense")  # .pgm is a depth image now
    assert len(plain.warnings) == 1 and "--depth-encoding nyu" in plain.warnings[0]


def test_tum_encoding_and_scale_conflicts() -> None:
    img = np.full((4, 4), 5000, np.uint16)
    z, scale, _ = decode_depth(img, "tum", None)
    assert scale == 0.0002 and float(z[0, 0]) * scale == pytest.approx(1.0)
    with pytest.raises(ConfigError, match="do not also pass depth scale"):
        decode_depth(img, "tum", 0.001)
    with pytest.raises(ConfigError, match="fixes its own units"):
        decode_depth(img, "nyu", 0.001)
    with pytest.raises(ConfigError, match=r"unknown depth encoding 'kinect'.*sunrgbd"):
        decode_depth(img, "kinect", None)


@pytest.mark.shared
@pytest.mark.skipif(not (SHARED / "rgbd" / "open3d_TUM_depth.png").exists(), reason="../shared/data absent")
def test_tum_file_warns_without_its_encoding() -> None:
    plain = read_cloud(SHARED / "rgbd" / "open3d_TUM_depth.png", intrinsics="tum_fr3")
    assert plain.warnings and "--depth-encoding tum" in plain.warnings[0]
    tum = read_cloud(SHARED / "rgbd" / "open3d_TUM_depth.png", intrinsics="tum_fr3", depth_encoding="tum")
    assert not tum.warnings
    lo, hi = tum.bounds()  # MANIFEST: min [-5.404, -3.956, 1.464] max [4.052, 0.877, 9.331]
    np.testing.assert_allclose(lo, [-5.404, -3.956, 1.464], atol=2e-3)
    np.testing.assert_allclose(hi, [4.052, 0.877, 9.331], atol=2e-3)


def test_preset_range_plausibility_in_the_pipeline(tmp_path: Path) -> None:
    from cloud2grid.pipelines.convert import Converter, load_cloud

    img = np.full(
        (48, 64), 9500, np.uint16
    )  # 9.5 m: possible for some depth camera, not for a Kinect (4.5 m)
    cv2.imwrite(str(tmp_path / "far.png"), img)
    src = Converter.from_options(None, None, None, (), {"preset": "kinect"})
    raw, _, prep = load_cloud(tmp_path / "far.png", src, strict=False)  # a flat image has no floor
    assert not raw.warnings  # the reader's own check (any depth camera) passes it
    assert any("implausible depths for preset kinect" in w for w in prep.warnings)
    near = np.full((48, 64), 2000, np.uint16)
    cv2.imwrite(str(tmp_path / "near.png"), near)
    _, _, prep = load_cloud(tmp_path / "near.png", src, strict=False)
    assert not any("implausible" in w for w in prep.warnings)


# --------------------------------------------------------------------------- LAS units and origin


def _las(tmp_path: Path, name: str, vlrs: list[laspy.VLR], xyz: np.ndarray, version: str = "1.2") -> Path:
    header = laspy.LasHeader(point_format=3, version=version)
    header.scales = np.array([0.01, 0.01, 0.01])
    header.offsets = np.floor(xyz.min(axis=0))
    for v in vlrs:
        header.vlrs.append(v)
    las = laspy.LasData(header)
    las.x, las.y, las.z = xyz[:, 0], xyz[:, 1], xyz[:, 2]
    path = tmp_path / name
    las.write(str(path))
    return path


def _geokeys(*keys: tuple[int, int]) -> laspy.VLR:
    words = [1, 1, 0, len(keys)]
    for key, value in keys:
        words += [key, 0, 1, value]
    return laspy.VLR(
        "LASF_Projection", 34735, "GeoTIFF GeoKeyDirectoryTag", struct.pack(f"<{len(words)}H", *words)
    )


def _wkt(text: str) -> laspy.VLR:
    return laspy.VLR("LASF_Projection", 2112, "OGC WKT", text.encode() + b"\x00")


XYZ = np.array([[500000.0, 4000000.0, 100.0], [500100.0, 4000050.0, 130.0]])


def test_metric_utm_file_keeps_metres_and_moves_z(tmp_path: Path) -> None:
    path = _las(tmp_path, "utm.las", [_geokeys((1024, 1), (3072, 32633))], XYZ)
    cloud = read_cloud(path)
    np.testing.assert_allclose(cloud.xyz, XYZ - [500000.0, 4000000.0, 100.0], atol=1e-3)
    assert cloud.frame_id == "las_local(+500000.0,+4000000.0,+100.0)"
    assert any("EPSG:32633" in n for n in cloud.notes)


def test_us_feet_from_wkt_with_vertical_crs(tmp_path: Path) -> None:
    wkt = (
        'COMPD_CS["x",PROJCS["NAD83 / x (ftUS)",GEOGCS["NAD83",DATUM["D",SPHEROID["GRS",6378137,298.25]],'
        'PRIMEM["Greenwich",0],UNIT["degree",0.0174532925199433]],PROJECTION["Lambert_Conformal_Conic_2SP"],'
        'UNIT["US survey foot",0.304800609601219]],VERT_CS["NAVD88",VERT_DATUM["N",2005],UNIT["metre",1]]]'
    )
    path = _las(tmp_path, "ft.las", [_wkt(wkt)], XYZ)
    cloud = read_cloud(path)
    ft = 0.304800609601219
    expect = XYZ * [ft, ft, 1.0]  # x, y in US feet, z in metres (the vertical CRS says so)
    np.testing.assert_allclose(cloud.xyz + cloud.file_to_cloud[:3, 3] * -1, expect, atol=2e-3)
    assert cloud.file_to_cloud[0, 0] == pytest.approx(ft) and cloud.file_to_cloud[2, 2] == 1.0


def test_geographic_and_unknown_units_are_refused(tmp_path: Path) -> None:
    geo = _las(
        tmp_path, "geo.las", [_geokeys((1024, 2))], np.array([[10.0, 50.0, 100.0], [10.1, 50.1, 120.0]])
    )
    with pytest.raises(UnitsError, match=r"geographic CRS .* degrees.*--units"):
        read_cloud(geo)
    odd = _las(tmp_path, "odd.las", [_geokeys((1024, 1), (3076, 9999))], XYZ)
    with pytest.raises(UnitsError, match="EPSG unit 9999"):
        read_cloud(odd)
    state = _las(tmp_path, "state.las", [_geokeys((1024, 1), (3072, 2229))], XYZ)  # no unit key, not UTM
    with pytest.raises(UnitsError, match="EPSG:2229 and the file does not state its unit"):
        read_cloud(state)
    cloud = read_cloud(state, units="us-ft")  # the user says what they are
    assert cloud.file_to_cloud[0, 0] == pytest.approx(1200 / 3937)
    assert cloud.notes[0].startswith("units as given")
    with pytest.raises(UnitsError, match="unknown unit 'furlong'"):
        read_cloud(state, units="furlong")


def test_disagreeing_crs_records_are_refused(tmp_path: Path) -> None:
    wkt = 'PROJCS["x",GEOGCS["g",DATUM["d",SPHEROID["s",1,1]],PRIMEM["p",0],UNIT["degree",0.01745]],UNIT["metre",1]]'
    path = _las(tmp_path, "both.las", [_geokeys((1024, 1), (3076, 9002)), _wkt(wkt)], XYZ)
    with pytest.raises(UnitsError, match="disagree"):
        read_cloud(path)


def test_no_crs_is_metres_with_a_note(tmp_path: Path) -> None:
    small = np.array([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]])
    cloud = read_cloud(_las(tmp_path, "plain.las", [], small))
    np.testing.assert_allclose(cloud.xyz, small, atol=1e-3)
    assert cloud.frame_id == "" and cloud.file_to_cloud is None
    assert cloud.notes == ("the file states no CRS: coordinates taken as metres",)


def test_wkt_parser_handles_wkt2_and_limits() -> None:
    wkt2 = (
        'PROJCRS["WGS 84 / UTM zone 33N",BASEGEOGCRS["WGS 84",DATUM["World Geodetic System 1984",'
        'ELLIPSOID["WGS 84",6378137,298.257223563]]],CONVERSION["UTM zone 33N",METHOD["Transverse Mercator"]],'
        'CS[Cartesian,2],AXIS["easting",east,ORDER[1],LENGTHUNIT["metre",1]],'
        'AXIS["northing",north,ORDER[2],LENGTHUNIT["metre",1]]]'
    )
    units = crs_units(None, [], wkt2, True)
    assert units is not None and units.horizontal == 1.0
    with pytest.raises(ValueError, match="deeper than"):
        wkt_tree("A[" * 100 + "]" * 100)
    with pytest.raises(UnitError, match="geographic"):
        crs_units(None, [], 'GEOGCS["WGS 84",DATUM["d",SPHEROID["s",1,1]],UNIT["degree",0.0174]]', True)
