"""PCD reader: real files (binary, compressed, organized, ascii) with known answers, the shared files'
MANIFEST numbers, and broken headers and data made on the fly."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from cloud2grid.core.errors import (
    CorruptFileError,
    EmptyCloudError,
    MissingFieldsError,
    UnsupportedDtypeError,
)
from cloud2grid.io.readers import read_cloud
from cloud2grid.io.readers._common import pose_from_viewpoint
from tests.conftest import DATA, SHARED, assert_bounds, expect, write


def pcd_bytes(
    body: bytes,
    *,
    fields: str = "x y z",
    size: str = "4 4 4",
    type_: str = "F F F",
    count: str | None = "1 1 1",
    width: int = 3,
    height: int = 1,
    points: int | None = None,
    data: str | None = "ascii",
    viewpoint: str = "0 0 0 1 0 0 0",
) -> bytes:
    lines = ["# .PCD v0.7", "VERSION 0.7", f"FIELDS {fields}", f"SIZE {size}", f"TYPE {type_}"]
    if count is not None:
        lines.append(f"COUNT {count}")
    lines += [f"WIDTH {width}", f"HEIGHT {height}", f"VIEWPOINT {viewpoint}"]
    lines.append(f"POINTS {width * height if points is None else points}")
    if data is not None:
        lines.append(f"DATA {data}")
    return ("\n".join(lines) + "\n").encode() + body


def test_pcd_binary_fields_keep_their_dtypes() -> None:
    cloud = read_cloud(DATA / "vlp16_sub.pcd")
    assert len(cloud) == 927
    assert_bounds(cloud, [-8.00782, -12.45091, -0.49723], [2.27667, 8.08823, 2.17822])
    dtypes = {k: v.dtype for k, v in cloud.fields.items()}
    assert dtypes == {
        "intensity": np.dtype(np.uint8),
        "return_type": np.dtype(np.uint8),
        "channel": np.dtype(np.uint16),
        "azimuth": np.dtype(np.float32),
        "elevation": np.dtype(np.float32),
        "distance": np.dtype(np.float32),
        "time_stamp": np.dtype(np.uint32),
    }
    assert int(cloud.fields["intensity"].sum()) == 40337
    assert set(np.unique(cloud.fields["channel"]).tolist()) == set(range(2, 16))


def test_pcd_binary_compressed_organized_keeps_shape_nans_and_rgb() -> None:
    cloud = read_cloud(DATA / "office1_crop.pcd")
    assert cloud.shape == (48, 64)
    assert len(cloud) == 3072
    assert cloud.n_valid == 2154
    assert int(np.isnan(cloud.xyz).all(axis=1).sum()) == 918
    assert cloud.dropped_nonfinite == 0
    assert_bounds(cloud, [-0.64390, 0.57515, 2.34300], [-0.26350, 1.48836, 5.28200])
    assert cloud.fields["rgb"].dtype == np.float32  # packed PCL colour stays packed float32
    # office1.pcd's VIEWPOINT is "0 0 0 0 1 0 0": PCL's viewer flip (a half turn about x), not the
    # camera's pose — the camera looks along +z at these points; only the position is kept, with a note
    assert cloud.sensor_pose is not None
    np.testing.assert_allclose(cloud.sensor_pose, np.eye(4), atol=1e-12)
    assert any("viewer flip" in n for n in cloud.notes)
    np.testing.assert_array_equal(cloud.sensor_origin, [0.0, 0.0, 0.0])
    np.testing.assert_allclose(cloud.xyz[0], [-0.431360006, 0.575146675, 2.35899997], rtol=1e-7)
    # row-major (H, W) image layout: in the camera frame x grows along a row, y down the columns
    img = cloud.xyz.reshape(48, 64, 3)
    assert np.nanmedian(np.diff(img[:, :, 0], axis=1)) > 0
    assert np.nanmedian(np.diff(img[:, :, 1], axis=0)) > 0


def test_pcd_organized_lidar_crop() -> None:
    cloud = read_cloud(DATA / "patchwork_crop.pcd")
    assert cloud.shape == (16, 120)
    assert len(cloud) == cloud.n_valid == 1920
    assert_bounds(cloud, [0.0, -32.26186, -2.67773], [175.30981, 6.57281, 1.95492])
    assert int(np.count_nonzero((cloud.xyz == 0).all(axis=1))) == 208
    assert {k: v.dtype.str for k, v in cloud.fields.items()} == {
        "timestamp": "<f8",
        "intensity": "|u1",
        "ring": "<u2",
        "azimuth": "<f4",
    }
    assert float(cloud.fields["timestamp"].max()) == pytest.approx(1629959697.1262, abs=1e-3)
    np.testing.assert_array_equal(cloud.sensor_pose, np.eye(4))


@pytest.mark.shared
@pytest.mark.parametrize(
    ("rel", "n", "shape", "n_valid", "lo", "hi"),
    [
        ("rgbd/pcl_office1.pcd", 307200, (480, 640), 254456, [-2.645, -2.196, 1.833], [1.504, 1.581, 5.364]),
        (
            "lidar/fastgicp_251370668.pcd",
            69088,
            None,
            69088,
            [-23.337, -74.682, -2.957],
            [19.025, 8.92, 10.796],
        ),
        (
            "lidar/pcldata_room_scan1.pcd",
            112586,
            None,
            112586,
            [-13.8, -6.493, -1.352],
            [15.447, 7.98, 1.709],
        ),
        (
            "lidar/patchwork_128beam_000002.pcd",
            240000,
            (128, 1875),
            240000,
            [-235.221, -172.608, -14.484],
            [233.721, 137.268, 64.013],
        ),
        (
            "lidar/nebula_velodyne_vls128_1585897255376374245.pcd",
            208680,
            None,
            208680,
            [-202.16, -214.594, -6.125],
            [209.732, 237.821, 54.785],
        ),
    ],
)
def test_shared_pcd_files_match_manifest(
    rel: str, n: int, shape: tuple[int, int] | None, n_valid: int, lo: list[float], hi: list[float]
) -> None:
    cloud = read_cloud(SHARED / rel)
    assert len(cloud) == n
    assert cloud.shape == shape
    assert cloud.n_valid == n_valid
    assert_bounds(cloud, lo, hi, atol=6e-4)


def test_pcd_truncated_binary_names_counts(tmp_path: Path) -> None:
    raw = (DATA / "fastgicp_sub.pcd").read_bytes()
    expect(
        CorruptFileError,
        write(tmp_path, "cut.pcd", raw[:-100]),
        re.escape(
            "PCD header says 1080 points (binary, 16 bytes each) but the data holds 1073 points and 12 stray bytes"
        ),
    )
    # a cut on a point boundary, which pypcd4 alone would silently accept as a smaller cloud
    expect(
        CorruptFileError,
        write(tmp_path, "cut2.pcd", raw[:-160]),
        re.escape("PCD header says 1080 points (binary, 16 bytes each) but the data holds 1070 points") + "$",
    )


def test_pcd_binary_with_more_data_than_header(tmp_path: Path) -> None:
    raw = (DATA / "fastgicp_sub.pcd").read_bytes()
    expect(
        CorruptFileError,
        write(tmp_path, "long.pcd", raw + bytes(32)),
        r"PCD header says 1080 points .* holds 1082 points",
    )


def test_pcd_truncated_binary_compressed(tmp_path: Path) -> None:
    raw = (DATA / "office1_crop.pcd").read_bytes()
    expect(
        CorruptFileError,
        write(tmp_path, "cut.pcd", raw[: len(raw) // 2]),
        r"PCD binary_compressed data is truncated: the compressed block is \d+ bytes but only \d+ bytes follow",
    )
    start = raw.index(b"DATA binary_compressed\n") + len(b"DATA binary_compressed\n")
    expect(
        CorruptFileError,
        write(tmp_path, "cut2.pcd", raw[: start + 5]),
        "PCD binary_compressed data is truncated: 5 bytes",
    )


def test_pcd_compressed_size_disagrees_with_header(tmp_path: Path) -> None:
    raw = (DATA / "office1_crop.pcd").read_bytes()
    bad = raw.replace(b"HEIGHT 48\n", b"HEIGHT 47\n").replace(b"POINTS 3072\n", b"POINTS 3008\n")
    expect(
        CorruptFileError,
        write(tmp_path, "short.pcd", bad),
        re.escape(
            "PCD header says 3008 points (binary_compressed, 16 bytes each) but the data holds 3072 points"
        ),
    )


def test_pcd_corrupt_compressed_block(tmp_path: Path) -> None:
    raw = bytearray((DATA / "office1_crop.pcd").read_bytes())
    start = raw.index(b"DATA binary_compressed\n") + len(b"DATA binary_compressed\n") + 8
    raw[start + 100 : start + 140] = b"\xff" * 40
    expect(
        CorruptFileError, write(tmp_path, "bad.pcd", bytes(raw)), "PCD binary_compressed data is corrupt: "
    )


def test_pcd_truncated_ascii(tmp_path: Path) -> None:
    lines = (DATA / "fastgicp_sub_ascii.pcd").read_bytes().splitlines(keepends=True)
    expect(
        CorruptFileError,
        write(tmp_path, "cut.pcd", b"".join(lines[:-10])),
        re.escape("PCD header says 1080 points (ascii) but the data holds 1070 points"),
    )
    expect(
        CorruptFileError,
        write(tmp_path, "cut2.pcd", b"".join(lines)[:-20]),
        re.escape("PCD ascii data does not match the header (4 values per point)"),
    )


def test_pcd_header_errors(tmp_path: Path) -> None:
    body = b"1 2 3\n4 5 6\n7 8 9\n"
    expect(
        CorruptFileError,
        write(tmp_path, "points.pcd", pcd_bytes(body, points=5)),
        re.escape("PCD header says POINTS 5 but WIDTH x HEIGHT = 3 x 1 = 3"),
    )
    expect(
        CorruptFileError,
        write(tmp_path, "nodata.pcd", pcd_bytes(body, data=None)),
        r"PCD header has no DATA line \(line 11 is '1 2 3'\)",
    )
    expect(
        MissingFieldsError,
        write(tmp_path, "nox.pcd", pcd_bytes(body, fields="a y z")),
        re.escape("PCD header has no x fields (fields found: a, y, z)"),
    )
    expect(
        UnsupportedDtypeError,
        write(tmp_path, "strx.pcd", pcd_bytes(body, type_="S F F")),
        re.escape("PCD field 'x' has TYPE S SIZE 4"),
    )
    expect(
        UnsupportedDtypeError,
        write(tmp_path, "halfx.pcd", pcd_bytes(body, size="2 4 4")),
        re.escape("PCD field 'x' has TYPE F SIZE 2"),
    )
    expect(
        CorruptFileError,
        write(tmp_path, "lens.pcd", pcd_bytes(body, size="4 4")),
        "PCD header lists 3 FIELDS but 2 SIZE values",
    )
    expect(
        CorruptFileError,
        write(tmp_path, "enc.pcd", pcd_bytes(body, data="foo")),
        "unknown PCD DATA encoding 'foo'",
    )
    expect(
        CorruptFileError,
        write(tmp_path, "vp.pcd", pcd_bytes(body, viewpoint="0 0 0 0 0 0 0")),
        "VIEWPOINT 0 0 0 0 0 0 0 is not a valid pose",
    )
    expect(
        CorruptFileError,
        write(tmp_path, "vp2.pcd", pcd_bytes(body, viewpoint="0 0 0 1")),
        "PCD VIEWPOINT needs 7 numbers",
    )


def test_pcd_zero_bytes_and_garbage(tmp_path: Path) -> None:
    expect(
        CorruptFileError, write(tmp_path, "empty.pcd", b""), re.escape("empty file (0 bytes): no PCD header")
    )
    garbage = bytes(np.random.default_rng(0).integers(0, 256, 2000, dtype=np.uint8))
    expect(CorruptFileError, write(tmp_path, "garbage.pcd", garbage), "not a PCD file: line 1 is ")
    expect(
        CorruptFileError,
        write(tmp_path, "text.pcd", b"hello world\n1 2 3\n"),
        "not a PCD file: line 1 is 'hello world'",
    )


def test_pcd_empty_clouds(tmp_path: Path) -> None:
    for data in ("ascii", "binary", "binary_compressed"):
        path = write(tmp_path, f"empty_{data}.pcd", pcd_bytes(b"", width=0, data=data))
        expect(EmptyCloudError, path, "the file holds no points")


def test_pcd_ascii_organized_keeps_nans_and_multicount_fields(tmp_path: Path) -> None:
    # "_" is PCL padding (one value to skip), "pair" has COUNT 2 -> an (N, 2) field; tabs and double spaces are fine
    body = b"1 2 3 7 8 8\nnan nan nan 0 0 0\n4\t5  6 9 10 10\n-inf 1 1 1 1 1\n"
    path = write(
        tmp_path,
        "org.pcd",
        pcd_bytes(
            body,
            fields="x y z _ pair",
            size="4 4 4 4 2",
            type_="F F F F U",
            count="1 1 1 1 2",
            width=2,
            height=2,
        ),
    )
    cloud = read_cloud(path)
    assert cloud.shape == (2, 2)
    assert len(cloud) == 4
    assert cloud.n_valid == 2
    assert cloud.dropped_nonfinite == 0
    assert list(cloud.fields) == ["pair"]
    assert cloud.fields["pair"].shape == (4, 2)
    np.testing.assert_array_equal(cloud.fields["pair"], [[8, 8], [0, 0], [10, 10], [1, 1]])
    np.testing.assert_array_equal(cloud.xyz[2], [4, 5, 6])


def test_pcd_unorganized_drops_nonfinite(tmp_path: Path) -> None:
    body = b"1 2 3\nnan 0 0\n4 5 inf\n7 8 9\n"
    cloud = read_cloud(write(tmp_path, "nan.pcd", pcd_bytes(body, width=4)))
    assert len(cloud) == 2
    assert cloud.dropped_nonfinite == 2
    np.testing.assert_array_equal(cloud.xyz, [[1, 2, 3], [7, 8, 9]])


def test_pcd_all_nan(tmp_path: Path) -> None:
    body = b"nan nan nan\nnan 1 2\n"
    expect(
        EmptyCloudError, write(tmp_path, "nan.pcd", pcd_bytes(body, width=2)), "all 2 points are non-finite"
    )
    expect(
        EmptyCloudError,
        write(tmp_path, "nan2.pcd", pcd_bytes(body, width=1, height=2)),
        "all 2 points are non-finite",
    )


def test_pcd_viewpoint_becomes_sensor_pose(tmp_path: Path) -> None:
    # 90 degrees about z, sensor at (1, 2, 3)
    s = np.sqrt(0.5)
    path = write(tmp_path, "vp.pcd", pcd_bytes(b"1 0 0\n0 1 0\n0 0 1\n", viewpoint=f"1 2 3 {s} 0 0 {s}"))
    pose = read_cloud(path).sensor_pose
    assert pose is not None
    np.testing.assert_allclose(pose[:3, :3], [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-12)
    np.testing.assert_array_equal(pose[:3, 3], [1, 2, 3])
    np.testing.assert_allclose(pose_from_viewpoint([0, 0, 0, 2, 0, 0, 0]), np.eye(4))  # normalised
