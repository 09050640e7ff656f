"""Tests of the built-in readers on small real files (tests/data) and on broken files made on the fly."""

from __future__ import annotations

import re
import zipfile
from pathlib import Path

import laspy
import numpy as np
import plyfile
import pytest

from cloud2grid.core.cloud import PointCloud
from cloud2grid.core.errors import (
    CorruptFileError,
    EmptyCloudError,
    InputError,
    InputNotFoundError,
    MissingFieldsError,
    UnknownFormatError,
    UnsupportedDtypeError,
)
from cloud2grid.io.readers import READERS, format_for, read_cloud
from cloud2grid.io.readers._common import pose_from_viewpoint
from cloud2grid.io.readers.las import local_origin
from tests.conftest import SHARED

DATA = Path(__file__).parent / "data"

FASTGICP_FILES = (
    "fastgicp_sub.pcd",
    "fastgicp_sub_ascii.pcd",
    "fastgicp_sub_ascii.ply",
    "fastgicp_sub_le.ply",
    "fastgicp_sub.npy",
    "fastgicp_sub.xyz",
    "fastgicp_sub.bin",
)


def expect(exc_type: type[InputError], path: Path, problem: str, **kwargs: str) -> InputError:
    """read_cloud(path) must raise exc_type with a message '<path>: <problem regex>'."""
    with pytest.raises(exc_type, match="^" + re.escape(f"{path}: ") + problem) as info:
        read_cloud(path, **kwargs)
    assert type(info.value) is exc_type
    assert info.value.path == path
    return info.value


def assert_bounds(cloud: PointCloud, lo: list[float], hi: list[float], atol: float = 1e-4) -> None:
    got_lo, got_hi = cloud.bounds()
    np.testing.assert_allclose(got_lo, lo, atol=atol, rtol=0)
    np.testing.assert_allclose(got_hi, hi, atol=atol, rtol=0)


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


def write(tmp_path: Path, name: str, content: bytes) -> Path:
    path = tmp_path / name
    path.write_bytes(content)
    return path


def write_ply(
    path: Path,
    arr: np.ndarray,
    *,
    text: bool = False,
    byte_order: str = "<",
    extra: list[plyfile.PlyElement] | None = None,
) -> Path:
    elements = [plyfile.PlyElement.describe(arr, "vertex"), *(extra or [])]
    plyfile.PlyData(elements, text=text, byte_order=byte_order).write(str(path))
    return path


# --------------------------------------------------------------------------- registry


def test_builtin_readers_are_registered() -> None:
    format_for(Path("x.pcd"))
    assert set(READERS) >= {"pcd", "ply", "las", "npy", "text", "kitti"}
    suffixes = {s: r.name for r in READERS.values() for s in r.suffixes}
    assert suffixes == {
        ".pcd": "pcd",
        ".ply": "ply",
        ".las": "las",
        ".laz": "las",
        ".npy": "npy",
        ".npz": "npy",
        ".xyz": "text",
        ".csv": "text",
        ".txt": "text",
        ".bin": "kitti",
        ".png": "depth",
        ".tif": "depth",
        ".tiff": "depth",
        ".pgm": "depth",
    }


def test_missing_file_and_unknown_suffix(tmp_path: Path) -> None:
    expect(InputNotFoundError, tmp_path / "nope.pcd", "no such file")
    expect(
        UnknownFormatError,
        write(tmp_path, "scan.foo", b"1 2 3\n"),
        "cannot tell the format from suffix '.foo'",
    )


def test_format_override_reads_other_suffix(tmp_path: Path) -> None:
    path = write(tmp_path, "points.dat", (DATA / "fastgicp_sub.xyz").read_bytes())
    cloud = read_cloud(path, format="xyz")
    assert len(cloud) == 1080
    assert (
        len(read_cloud(write(tmp_path, "cloud.txt", (DATA / "fastgicp_sub.pcd").read_bytes()), format="pcd"))
        == 1080
    )


# --------------------------------------------------------------------------- real files: known answers

FASTGICP_LO = [-3.14148, -2.91550, -2.41478]
FASTGICP_HI = [3.71226, 3.02933, 0.0]


@pytest.mark.parametrize("name", FASTGICP_FILES)
def test_fastgicp_subsample_known_answers(name: str) -> None:
    cloud = read_cloud(DATA / name)
    assert len(cloud) == 1080
    assert cloud.shape is None
    assert cloud.dropped_nonfinite == 0
    assert set(cloud.fields) == {"intensity"}
    assert_bounds(cloud, FASTGICP_LO, FASTGICP_HI)
    assert float(cloud.fields["intensity"].sum()) == 27658.0
    assert int(np.count_nonzero((cloud.xyz == 0).all(axis=1))) == 15  # the scanner's no-return points
    assert cloud.xyz.dtype == np.float32
    assert cloud.xyz.flags.c_contiguous
    assert cloud.frame_id == ""


def test_fastgicp_formats_agree() -> None:
    ref = read_cloud(DATA / "fastgicp_sub.pcd")
    for name in FASTGICP_FILES[1:]:
        other = read_cloud(DATA / name)
        atol = 1e-6 if name == "fastgicp_sub_ascii.pcd" else 0.0  # pypcd4 writes ascii with %.10f
        np.testing.assert_allclose(other.xyz, ref.xyz, atol=atol, rtol=0, err_msg=name)
        np.testing.assert_array_equal(other.fields["intensity"], ref.fields["intensity"], err_msg=name)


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


def test_vlp16_formats_agree() -> None:
    ref = read_cloud(DATA / "vlp16_sub.pcd")
    npy = read_cloud(DATA / "vlp16_sub_structured.npy")
    np.testing.assert_array_equal(npy.xyz, ref.xyz)
    assert npy.fields.keys() == ref.fields.keys()
    for k, v in ref.fields.items():
        assert npy.fields[k].dtype == v.dtype
        np.testing.assert_array_equal(npy.fields[k], v)
    csv = read_cloud(DATA / "vlp16_sub.csv")
    np.testing.assert_array_equal(csv.xyz, ref.xyz)
    assert set(csv.fields) == {"intensity", "channel"}
    np.testing.assert_array_equal(csv.fields["intensity"], ref.fields["intensity"].astype(np.float64))
    np.testing.assert_array_equal(csv.fields["channel"], ref.fields["channel"].astype(np.float64))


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


def test_office1_formats_agree() -> None:
    ref = read_cloud(DATA / "office1_crop.pcd")
    ascii_ = read_cloud(DATA / "office1_crop_ascii.pcd")
    assert ascii_.shape == (48, 64)
    np.testing.assert_array_equal(ascii_.xyz, ref.xyz)  # NaNs in the same places, values exact (%.9g)
    assert ascii_.fields["rgb"].dtype == np.uint32  # PCL writes ascii rgb as TYPE U
    np.testing.assert_array_equal(ascii_.fields["rgb"], ref.fields["rgb"].view(np.uint32))
    assert ascii_.sensor_pose is not None
    assert ref.sensor_pose is not None
    np.testing.assert_allclose(ascii_.sensor_pose, ref.sensor_pose)
    ply = read_cloud(DATA / "office1_crop_rgb_be.ply")
    finite = ref.finite_mask()
    np.testing.assert_array_equal(ply.xyz, ref.xyz[finite])
    packed = ref.fields["rgb"].view(np.uint32)[finite]
    for name, shift in (("red", 16), ("green", 8), ("blue", 0)):
        assert ply.fields[name].dtype == np.uint8
        assert ply.fields[name].dtype.isnative
        np.testing.assert_array_equal(ply.fields[name], (packed >> shift) & 0xFF)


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


FT = 0.3048
US_FT = 1200.0 / 3937.0
#: Autzen's local origin in metres: feet converted first, then x, y floored to 100 m and z to 1 m
AUTZEN_ORIGIN = (193800.0, 258700.0, 123.0)


@pytest.mark.parametrize("name", ["autzen_sub.laz", "autzen_sub.las"])
def test_las_laz_known_answers(name: str) -> None:
    cloud = read_cloud(DATA / name)
    assert len(cloud) == 1100
    assert cloud.frame_id == "las_local(+193800.0,+258700.0,+123.0)"
    # the same bounds as the file's feet (636023.12 .. 637177.98 ft and so on), in metres
    lo = np.array([636023.12, 848941.72, 406.43]) * FT - AUTZEN_ORIGIN
    hi = np.array([637177.98, 849471.25, 513.98]) * FT - AUTZEN_ORIGIN
    assert_bounds(cloud, lo.tolist(), hi.tolist())
    assert {k: v.dtype for k, v in cloud.fields.items()} == {
        "classification": np.dtype(np.uint8),
        "intensity": np.dtype(np.uint16),
        "return_number": np.dtype(np.uint8),
        "number_of_returns": np.dtype(np.uint8),
        "red": np.dtype(np.uint16),
        "green": np.dtype(np.uint16),
        "blue": np.dtype(np.uint16),
    }
    assert np.bincount(cloud.fields["classification"]).tolist() == [0, 836, 264]
    assert np.bincount(cloud.fields["return_number"]).tolist() == [0, 1014, 67, 17, 2]
    assert int(cloud.fields["intensity"].sum()) == 115358
    assert any("international foot" in n for n in cloud.notes)


def test_las_feet_become_metres_and_the_transform_says_how() -> None:
    las = laspy.read(str(DATA / "autzen_sub.laz"))
    feet = np.column_stack([np.asarray(las.x), np.asarray(las.y), np.asarray(las.z)])  # float64, file units
    cloud = read_cloud(DATA / "autzen_sub.laz")
    expected = np.diag([FT, FT, FT, 1.0])
    expected[:3, 3] = np.negative(AUTZEN_ORIGIN)
    np.testing.assert_allclose(cloud.file_to_cloud, expected, rtol=0, atol=0)
    mapped = (np.c_[feet, np.ones(len(feet))] @ cloud.file_to_cloud.T)[:, :3]
    err = np.abs(cloud.xyz.astype(np.float64) - mapped).max()
    assert err < 1e-4  # 0.1 mm: the 3 mm (0.01 ft) scale survives the float32 cast after the shift
    # z moved too: the lowest point is within a metre above z = 0
    assert 0.0 <= float(cloud.xyz[:, 2].min()) < 1.0
    naive = np.abs(feet.astype(np.float32).astype(np.float64) - feet).max()
    assert naive > 1e-3  # without the local origin float32 would lose the 0.01 ft scale


def test_local_origin_rule() -> None:
    small = np.array([-50.0, 99999.0])
    np.testing.assert_array_equal(local_origin(small, small, small), [0.0, 0.0, 0.0])
    x = np.array([636001.76, 637179.22])
    y = np.array([-848935.2, -848000.0])
    np.testing.assert_array_equal(local_origin(x, y, np.array([406.7, 520.0])), [636000.0, -849000.0, 406.0])
    np.testing.assert_array_equal(local_origin(x, y, np.array([-3.2, 5.0])), [636000.0, -849000.0, -4.0])


def test_autzen_formats_agree() -> None:
    laz = read_cloud(DATA / "autzen_sub.laz")
    las = read_cloud(DATA / "autzen_sub.las")
    np.testing.assert_array_equal(las.xyz, laz.xyz)
    for k, v in laz.fields.items():
        np.testing.assert_array_equal(las.fields[k], v)
    npz = read_cloud(DATA / "autzen_sub.npz")  # feet minus (636000, 848900, 0), as cut from the file
    assert set(npz.fields) == {"labels", "intensity"}  # "origin" (3,) is not per-point and is ignored
    metres = (npz.xyz.astype(np.float64) + np.array([636000.0, 848900.0, 0.0])) * FT - AUTZEN_ORIGIN
    np.testing.assert_allclose(metres, laz.xyz, atol=1e-4, rtol=0)
    np.testing.assert_array_equal(npz.fields["labels"], laz.fields["classification"])
    np.testing.assert_array_equal(npz.fields["intensity"], laz.fields["intensity"])


def test_las14_and_text_agree() -> None:
    las = read_cloud(DATA / "nebraska_sub.las")
    assert len(las) == 1271
    origin = (745200.0, 184100.0, 412.0)  # US survey feet to metres, then the local origin
    assert las.frame_id == "las_local(+745200.0,+184100.0,+412.0)"
    assert any("US survey foot" in n for n in las.notes)  # the vertical unit key (4099)
    assert "red" not in las.fields  # point format 6 has no colour
    classes, counts = np.unique(las.fields["classification"], return_counts=True)
    assert dict(zip(classes.tolist(), counts.tolist(), strict=True)) == {2: 482, 3: 10, 4: 33, 5: 550, 6: 196}
    txt = read_cloud(DATA / "nebraska_sub.txt")  # header "X Y Z Classification" after a comment; US feet
    assert set(txt.fields) == {"classification"}
    metres = (txt.xyz.astype(np.float64) + np.array([2445100.0, 604300.0, 0.0])) * US_FT - origin
    np.testing.assert_allclose(metres, las.xyz, atol=1e-4, rtol=0)
    np.testing.assert_array_equal(txt.fields["classification"], las.fields["classification"])


# --------------------------------------------------------------------------- full shared files (MANIFEST numbers)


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


@pytest.mark.shared
def test_shared_las_files_match_manifest() -> None:
    autzen = read_cloud(SHARED / "als" / "laspy_autzen_trim.laz")
    assert len(autzen) == 110000
    assert autzen.frame_id == "las_local(+193800.0,+258700.0,+123.0)"
    lo, hi = autzen.bounds()  # MANIFEST bounds are in feet
    np.testing.assert_allclose((lo + AUTZEN_ORIGIN) / FT, [636001.76, 848935.2, 406.26], atol=1e-2, rtol=0)
    np.testing.assert_allclose((hi + AUTZEN_ORIGIN) / FT, [637179.22, 849497.9, 520.51], atol=1e-2, rtol=0)
    assert int(np.count_nonzero(autzen.fields["classification"] == 2)) == 26107
    nebraska = read_cloud(SHARED / "als" / "laspy_nebraska_wkt_geotiff.las")
    assert len(nebraska) == 25408
    counts = np.bincount(nebraska.fields["classification"], minlength=8)
    assert counts[[2, 3, 4, 5, 6, 7]].tolist() == [9808, 158, 724, 10956, 3737, 25]


# --------------------------------------------------------------------------- PCD errors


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


# --------------------------------------------------------------------------- PLY errors and cases


def _xyz_struct(n: int, names: tuple[str, ...] = ("x", "y", "z")) -> np.ndarray:
    arr = np.zeros(n, dtype=[(c, "<f4") for c in names])
    for i, c in enumerate(names):
        arr[c] = np.arange(n) + i
    return arr


def test_ply_truncated_binary(tmp_path: Path) -> None:
    raw = (DATA / "fastgicp_sub_le.ply").read_bytes()
    expect(
        CorruptFileError,
        write(tmp_path, "cut.ply", raw[:-100]),
        re.escape(
            "PLY header says 1080 vertex elements (binary_little_endian, 16 bytes each) but the data holds 1073"
        ),
    )
    be = write_ply(tmp_path / "be.ply", _xyz_struct(10), byte_order=">")
    be.write_bytes(be.read_bytes()[:-13])
    expect(
        CorruptFileError,
        be,
        re.escape(
            "PLY header says 10 vertex elements (binary_big_endian, 12 bytes each) but the data holds 8"
        ),
    )


def test_ply_truncated_ascii(tmp_path: Path) -> None:
    lines = (DATA / "fastgicp_sub_ascii.ply").read_bytes().splitlines(keepends=True)
    expect(
        CorruptFileError,
        write(tmp_path, "cut.ply", b"".join(lines[:-5])),
        re.escape("PLY header says 1080 vertex elements (ascii) but the data holds 1075"),
    )


def test_ply_malformed_ascii(tmp_path: Path) -> None:
    path = write_ply(tmp_path / "junk.ply", _xyz_struct(5), text=True)
    text = path.read_bytes().splitlines(keepends=True)
    text[-2] = b"3 abc 5\n"
    path.write_bytes(b"".join(text))
    expect(
        CorruptFileError,
        path,
        re.escape("PLY ascii data is malformed at vertex row 3, property 'y': malformed input"),
    )


def test_ply_without_x(tmp_path: Path) -> None:
    path = write_ply(tmp_path / "nox.ply", _xyz_struct(4, ("a", "y", "z")))
    expect(
        MissingFieldsError,
        path,
        re.escape("PLY vertex element has no x properties (properties found: a, y, z)"),
    )


def test_ply_without_vertex_element(tmp_path: Path) -> None:
    arr = _xyz_struct(3)
    plyfile.PlyData([plyfile.PlyElement.describe(arr, "point")]).write(str(tmp_path / "pt.ply"))
    expect(
        MissingFieldsError,
        tmp_path / "pt.ply",
        re.escape("PLY has no 'vertex' element (elements found: point)"),
    )


def test_ply_list_x_is_unsupported(tmp_path: Path) -> None:
    arr = np.empty(2, dtype=[("x", object), ("y", "<f4"), ("z", "<f4")])
    arr["x"] = [np.array([1.0], np.float32), np.array([2.0], np.float32)]
    arr["y"] = arr["z"] = 0
    el = plyfile.PlyElement.describe(arr, "vertex", val_types={"x": "f4"})
    plyfile.PlyData([el], text=True).write(str(tmp_path / "list.ply"))
    expect(UnsupportedDtypeError, tmp_path / "list.ply", re.escape("PLY vertex property 'x' is a list"))


def test_ply_zero_bytes_garbage_and_empty(tmp_path: Path) -> None:
    expect(
        CorruptFileError, write(tmp_path, "empty.ply", b""), re.escape("empty file (0 bytes): no PLY header")
    )
    expect(
        CorruptFileError,
        write(tmp_path, "garbage.ply", b"\x00\x01garbage" * 50),
        "bad PLY header: .*expected 'ply'",
    )
    expect(EmptyCloudError, write_ply(tmp_path / "none.ply", _xyz_struct(0)), "the file holds no points")
    expect(
        EmptyCloudError,
        write_ply(tmp_path / "none_a.ply", _xyz_struct(0), text=True),
        "the file holds no points",
    )


@pytest.mark.parametrize("text", [False, True])
def test_ply_mesh_faces_ignored_and_fields_kept(tmp_path: Path, text: bool) -> None:
    vert = np.zeros(
        4, dtype=[("x", ">f8"), ("y", ">f8"), ("z", ">f8"), ("intensity", ">u2"), ("label", "u1")]
    )
    vert["x"] = [0, 1, 0, 1]
    vert["y"] = [0, 0, 1, 1]
    vert["z"] = 0.5
    vert["intensity"] = [10, 20, 30, 40]
    vert["label"] = [1, 2, 1, 2]
    faces = np.empty(2, dtype=[("vertex_indices", object)])
    faces["vertex_indices"] = [np.array([0, 1, 2], np.int32), np.array([1, 3, 2], np.int32)]
    path = write_ply(
        tmp_path / "mesh.ply",
        vert,
        text=text,
        byte_order=">",
        extra=[plyfile.PlyElement.describe(faces, "face")],
    )
    cloud = read_cloud(path)
    assert len(cloud) == 4
    assert cloud.fields["intensity"].dtype == np.dtype("=u2")
    np.testing.assert_array_equal(cloud.fields["intensity"], [10, 20, 30, 40])
    np.testing.assert_array_equal(cloud.fields["label"], [1, 2, 1, 2])
    np.testing.assert_array_equal(cloud.xyz[:, 2], 0.5)


# --------------------------------------------------------------------------- LAS errors


def test_las_truncated(tmp_path: Path) -> None:
    raw = (DATA / "nebraska_sub.las").read_bytes()
    expect(
        CorruptFileError,
        write(tmp_path, "cut.las", raw[:-1000]),
        re.escape(
            "LAS header says 1271 points (point format 6, 30 bytes each) but the data holds 1237 points and 20 stray bytes"
        ),
    )
    start = laspy.open(str(DATA / "nebraska_sub.las")).header.offset_to_point_data
    expect(
        CorruptFileError,
        write(tmp_path, "hdr.las", raw[:start]),
        r"LAS header says 1271 points .* holds 0 points",
    )


def test_laz_truncated(tmp_path: Path) -> None:
    raw = (DATA / "autzen_sub.laz").read_bytes()
    expect(
        CorruptFileError,
        write(tmp_path, "cut.laz", raw[: len(raw) // 2]),
        r"LAZ file is truncated or corrupt: header says 1100 points and the chunk table should start at byte \d+, "
        rf"but the point data spans bytes \d+ to {len(raw) // 2} of {len(raw) // 2}",
    )


def test_las_zero_bytes_garbage_and_empty(tmp_path: Path) -> None:
    expect(
        CorruptFileError, write(tmp_path, "empty.las", b""), re.escape("empty file (0 bytes): no LAS header")
    )
    expect(
        CorruptFileError,
        write(tmp_path, "garbage.laz", b"\x00\x01garbage" * 50),
        re.escape("not a LAS file: starts with b'\\x00\\x01ga', expected b'LASF'"),
    )
    las = laspy.create(point_format=3, file_version="1.2")
    las.write(str(tmp_path / "none.las"))
    expect(EmptyCloudError, tmp_path / "none.las", "the file holds no points")


# --------------------------------------------------------------------------- NPY / NPZ


def _save(tmp_path: Path, name: str, arr: np.ndarray, allow_pickle: bool = False) -> Path:
    path = tmp_path / name
    np.save(path, arr, allow_pickle=allow_pickle)
    return path


@pytest.mark.parametrize(
    ("arr", "problem"),
    [
        (np.array([["a", "b", "c"]]), re.escape("NPY array has dtype <U1 (text)")),
        (np.ones((4, 3), dtype=np.complex64), re.escape("NPY array has dtype complex64 (complex)")),
        (np.ones((4, 3), dtype=bool), re.escape("NPY array has dtype bool (boolean)")),
        (np.array([[1, None, 3]], dtype=object), re.escape("NPY array holds Python objects (dtype object)")),
    ],
)
def test_npy_wrong_dtype(tmp_path: Path, arr: np.ndarray, problem: str) -> None:
    expect(UnsupportedDtypeError, _save(tmp_path, "bad.npy", arr, allow_pickle=True), problem)


@pytest.mark.parametrize("shape", [(5, 2), (7,), (2, 2, 2, 3)])
def test_npy_wrong_shape(tmp_path: Path, shape: tuple[int, ...]) -> None:
    path = _save(tmp_path, "shape.npy", np.zeros(shape, np.float32))
    expect(
        MissingFieldsError,
        path,
        re.escape(f"NPY array has shape {shape}; need (N, k) or (H, W, k) with k >= 3"),
    )


def test_npy_structured_without_z(tmp_path: Path) -> None:
    expect(
        MissingFieldsError,
        _save(tmp_path, "s.npy", _xyz_struct(3, ("x", "y", "h"))),
        re.escape("NPY array has no z fields (fields found: x, y, h)"),
    )


def test_npy_truncated_zero_garbage_empty(tmp_path: Path) -> None:
    raw = (DATA / "fastgicp_sub.npy").read_bytes()
    expect(
        CorruptFileError,
        write(tmp_path, "cut.npy", raw[:-1000]),
        re.escape(
            "NPY header says shape (1080, 4) of float32 (17280 bytes) but the file holds 16280 bytes (1017 of 1080 rows)"
        ),
    )
    expect(CorruptFileError, write(tmp_path, "empty.npy", b""), re.escape("empty file (0 bytes)"))
    expect(
        CorruptFileError,
        write(tmp_path, "garbage.npy", b"garbage!" * 10),
        "not an NPY or NPZ file: starts with b'garbag'",
    )
    expect(
        EmptyCloudError, _save(tmp_path, "none.npy", np.zeros((0, 3), np.float32)), "the file holds no points"
    )


def test_npy_columns_and_organized(tmp_path: Path) -> None:
    arr = np.arange(30, dtype=np.float64).reshape(5, 6)
    cloud = read_cloud(_save(tmp_path, "six.npy", arr))
    assert list(cloud.fields) == ["intensity", "c4", "c5"]
    np.testing.assert_array_equal(cloud.fields["c5"], arr[:, 5])
    assert cloud.fields["intensity"].dtype == np.float64
    img = np.zeros((2, 3, 3), np.float32)
    img[0, 1] = np.nan
    org = read_cloud(_save(tmp_path, "img.npy", img))
    assert org.shape == (2, 3)
    assert org.n_valid == 5
    ints = read_cloud(_save(tmp_path, "int.npy", np.array([[1, 2, 3]], dtype=">i4")))
    np.testing.assert_array_equal(ints.xyz, [[1, 2, 3]])


def test_npy_nonfinite_rows_dropped_with_fields(tmp_path: Path) -> None:
    arr = np.array(
        [[0, 0, 0, 1], [np.nan, 0, 0, 2], [1, np.inf, 1, 3], [2, 2, 2, 4], [3, 3, -np.inf, 5]], np.float32
    )
    cloud = read_cloud(_save(tmp_path, "nan.npy", arr))
    assert cloud.dropped_nonfinite == 3
    np.testing.assert_array_equal(cloud.xyz, [[0, 0, 0], [2, 2, 2]])
    np.testing.assert_array_equal(cloud.fields["intensity"], [1, 4])
    expect(
        EmptyCloudError, _save(tmp_path, "allnan.npy", np.full((5, 3), np.nan)), "all 5 points are non-finite"
    )


def test_npz_points_and_fields(tmp_path: Path) -> None:
    pts = np.arange(12, dtype=np.float32).reshape(4, 3)
    path = tmp_path / "c.npz"
    np.savez(
        path,
        points=pts,
        labels=np.array([[1], [2], [3], [4]], np.int32),
        pose=np.eye(4),
        names=np.array(["a", "b", "c", "d"]),
    )
    cloud = read_cloud(path)
    np.testing.assert_array_equal(cloud.xyz, pts)
    assert set(cloud.fields) == {"labels", "pose"}  # pose happens to have 4 rows; names are text and skipped
    np.testing.assert_array_equal(cloud.fields["labels"], [1, 2, 3, 4])
    single = tmp_path / "one.npz"
    np.savez(single, whatever=pts)
    assert len(read_cloud(single)) == 4


def test_npz_errors(tmp_path: Path) -> None:
    path = tmp_path / "two.npz"
    np.savez(path, a=np.zeros((3, 3)), b=np.zeros((3, 3)))
    expect(
        MissingFieldsError, path, re.escape("NPZ archive has no 'xyz' or 'points' array (arrays found: a, b)")
    )
    raw = (DATA / "autzen_sub.npz").read_bytes()
    expect(CorruptFileError, write(tmp_path, "cut.npz", raw[: len(raw) // 2]), "not a valid NPZ archive")
    obj = tmp_path / "obj.npz"
    np.savez(obj, xyz=np.array([[1, 2, None]], dtype=object))
    expect(UnsupportedDtypeError, obj, re.escape("NPZ array 'xyz' holds Python objects"))
    with zipfile.ZipFile(tmp_path / "empty.npz", "w"):
        pass
    expect(MissingFieldsError, tmp_path / "empty.npz", "NPZ archive holds no arrays")
    short = tmp_path / "short.npz"
    np.savez(short, xyz=np.zeros((0, 3)))
    expect(EmptyCloudError, short, "the file holds no points")


# --------------------------------------------------------------------------- text


def test_text_header_comments_and_names(tmp_path: Path) -> None:
    path = write(
        tmp_path,
        "c.csv",
        b"# exported\n\nintensity, Z, y, x\n1, 3, 2, 1 # inline comment\n# mid\n2, 6, 5, 4\n",
    )
    cloud = read_cloud(path)
    np.testing.assert_array_equal(cloud.xyz, [[1, 2, 3], [4, 5, 6]])
    np.testing.assert_array_equal(cloud.fields["intensity"], [1, 2])
    cc = read_cloud(write(tmp_path, "cc.txt", b"//X,Y,Z,R,G,B\n1,2,3,255,0,0\n"))
    assert set(cc.fields) == {"r", "g", "b"}
    plain = read_cloud(write(tmp_path, "p.xyz", b"1 2 3 9 8 7\n"))
    assert list(plain.fields) == ["intensity", "c4", "c5"]
    # a header of other names is not taken as x, y, z (issue 13 item 7): refused, or named with fields
    expect(
        MissingFieldsError,
        write(tmp_path, "u.txt", b"a b c d\n1 2 3 4\n"),
        re.escape("the text header names the columns a, b, c, d, none of them x, y or z"),
    )
    named = read_cloud(tmp_path / "u.txt", fields="x,y,z,_")
    np.testing.assert_array_equal(named.xyz, [[1, 2, 3]])
    assert named.fields == {}
    csv = read_cloud(write(tmp_path, "abc.csv", b"a,b,c\n1,2,3\n"), fields="y,x,z")
    np.testing.assert_array_equal(csv.xyz, [[2, 1, 3]])


def test_text_errors(tmp_path: Path) -> None:
    expect(
        CorruptFileError,
        write(tmp_path, "junk.xyz", b"1 2 3\n4 5 6\n7 abc 9\n"),
        re.escape("non-numeric value in the text data (could not convert string 'abc'"),
    )
    expect(
        CorruptFileError,
        write(tmp_path, "ragged.xyz", b"1 2 3\n4 5\n"),
        r"malformed rows in the text data \(the number of columns changed",
    )
    expect(
        CorruptFileError, write(tmp_path, "mixed.txt", b"x y 3\n1 2 3\n"), "line 1 mixes numbers and names"
    )
    expect(
        CorruptFileError,
        write(tmp_path, "bin.txt", b"1 2 3\n\x00\x01\x02"),
        re.escape("not a text file: binary data (NUL byte at offset 6)"),
    )
    expect(
        CorruptFileError,
        write(tmp_path, "latin.txt", b"1 2 3\n\xff\xfe\n"),
        "not a text file: invalid UTF-8 at byte 6",
    )
    expect(
        MissingFieldsError,
        write(tmp_path, "two.csv", b"1,2\n3,4\n"),
        re.escape("text data has 2 columns (x, y); need at least 3"),
    )
    expect(
        MissingFieldsError,
        write(tmp_path, "noz.csv", b"x,y,h\n1,2,3\n"),
        re.escape("text header has no z column (columns found: x, y, h)"),
    )
    expect(
        CorruptFileError,
        write(tmp_path, "hdr.csv", b"x,y,z,i\n1,2,3\n"),
        "the header names 4 columns but the data rows have 3",
    )


@pytest.mark.parametrize("content", [b"", b"# only a comment\n\n", b"x y z\n", b"\n\n"])
def test_text_empty(tmp_path: Path, content: bytes) -> None:
    expect(EmptyCloudError, write(tmp_path, "empty.txt", content), "the file holds no points")


def test_text_nonfinite(tmp_path: Path) -> None:
    cloud = read_cloud(write(tmp_path, "nan.xyz", b"1 2 3\nnan 1 1\ninf 0 0\n4 5 6\n"))
    assert cloud.dropped_nonfinite == 2
    assert len(cloud) == 2
    expect(EmptyCloudError, write(tmp_path, "allnan.xyz", b"nan nan nan\n"), "all 1 points are non-finite")


# --------------------------------------------------------------------------- KITTI


def test_kitti_size_not_multiple_of_any_layout(tmp_path: Path) -> None:
    raw = (DATA / "fastgicp_sub.bin").read_bytes()
    expect(
        CorruptFileError,
        write(tmp_path, "cut.bin", raw[:1003]),
        re.escape(".bin size 1003 bytes is not a whole number of float32 records of 4 (KITTI Velodyne), 5 ("),
    )
    expect(
        CorruptFileError,
        write(tmp_path, "cut2.bin", raw[:1004]),
        re.escape(".bin size 1004 bytes is not a multiple of 16 (4 float32 columns x,y,z,intensity)"),
        fields="x,y,z,intensity",
    )


def test_kitti_zero_bytes_and_garbage(tmp_path: Path) -> None:
    expect(EmptyCloudError, write(tmp_path, "empty.bin", b""), "the file holds no points")
    garbage = bytes(np.random.default_rng(1).integers(0, 256, 1024, dtype=np.uint8))
    expect(
        CorruptFileError,
        write(tmp_path, "garbage.bin", garbage),
        r"not point data: \d+ of 64 points lie beyond 1e\+08 m",
        fields="x,y,z,intensity",
    )
    odd = bytes(np.random.default_rng(2).integers(0, 256, 1000, dtype=np.uint8))  # 50 x 5 floats
    expect(CorruptFileError, write(tmp_path, "odd.bin", odd), r"not point data: \d+ of 50 points lie beyond")


def test_kitti_nonfinite_dropped(tmp_path: Path) -> None:
    rec = np.array([[1, 2, 3, 0.5], [np.nan, 0, 0, 0.1], [4, 5, 6, 0.25]], "<f4")
    path = tmp_path / "nan.bin"
    rec.tofile(path)
    # 48 bytes fit N x 4 and N x 6 and three points cannot tell them apart: refused, not guessed
    expect(CorruptFileError, path, r"cannot tell the columns of this \.bin: 48 bytes fit N x 4 .*N x 6")
    cloud = read_cloud(path, fields="x,y,z,intensity")
    assert cloud.dropped_nonfinite == 1
    np.testing.assert_array_equal(cloud.fields["intensity"], np.array([0.5, 0.25], np.float32))


# --------------------------------------------------------------------------- every format: zero bytes, truncation


@pytest.mark.parametrize(
    ("name", "error"),
    [
        ("a.pcd", CorruptFileError),
        ("a.ply", CorruptFileError),
        ("a.las", CorruptFileError),
        ("a.laz", CorruptFileError),
        ("a.npy", CorruptFileError),
        ("a.npz", CorruptFileError),
        ("a.xyz", EmptyCloudError),
        ("a.csv", EmptyCloudError),
        ("a.txt", EmptyCloudError),
        ("a.bin", EmptyCloudError),
    ],
)
def test_zero_byte_file_every_format(tmp_path: Path, name: str, error: type[InputError]) -> None:
    problem = "the file holds no points" if error is EmptyCloudError else re.escape("empty file (0 bytes)")
    expect(error, write(tmp_path, name, b""), problem)


@pytest.mark.parametrize(
    "name",
    [
        "fastgicp_sub.pcd",
        "office1_crop.pcd",
        "fastgicp_sub_le.ply",
        "office1_crop_rgb_be.ply",
        "nebraska_sub.las",
        "autzen_sub.laz",
        "fastgicp_sub.npy",
        "vlp16_sub_structured.npy",
        "autzen_sub.npz",
    ],
)
def test_every_binary_file_cut_short_is_corrupt(tmp_path: Path, name: str) -> None:
    raw = (DATA / name).read_bytes()
    path = write(tmp_path, name, raw[: len(raw) * 3 // 4])
    with pytest.raises(CorruptFileError, match="^" + re.escape(f"{path}: ")):
        read_cloud(path)
