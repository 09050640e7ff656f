"""NPY/NPZ reader: dtypes, shapes, structured arrays, organized arrays, non-finite rows, archives and
their members."""

from __future__ import annotations

import re
import zipfile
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
from tests.conftest import DATA, expect, write, xyz_struct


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
        _save(tmp_path, "s.npy", xyz_struct(3, ("x", "y", "h"))),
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
