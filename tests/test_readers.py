"""Reader registry and the formats side by side: the same real files (tests/data) written as PCD, PLY,
NPY, text and .bin read alike; errors every format shares."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from cloud2grid.core.errors import (
    CorruptFileError,
    EmptyCloudError,
    InputError,
    InputNotFoundError,
    UnknownFormatError,
)
from cloud2grid.io.readers import READERS, format_for, read_cloud
from tests.conftest import DATA, assert_bounds, expect, write

FASTGICP_FILES = (
    "fastgicp_sub.pcd",
    "fastgicp_sub_ascii.pcd",
    "fastgicp_sub_ascii.ply",
    "fastgicp_sub_le.ply",
    "fastgicp_sub.npy",
    "fastgicp_sub.xyz",
    "fastgicp_sub.bin",
)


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
