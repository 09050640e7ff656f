"""Headerless float32 .bin reader (KITTI layout and its cousins): sizes no layout fits, garbage, non-
finite rows."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from cloud2grid.core.errors import CorruptFileError, EmptyCloudError
from cloud2grid.io.readers import read_cloud
from tests.conftest import DATA, expect, write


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
