"""PLY reader: truncated and malformed files, missing or list-typed x, meshes (faces ignored, fields
kept)."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import plyfile
import pytest

from cloud2grid.core.errors import (
    CorruptFileError,
    EmptyCloudError,
    MissingFieldsError,
    UnsupportedDtypeError,
)
from cloud2grid.io.readers import read_cloud
from tests.conftest import DATA, expect, write, xyz_struct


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


def test_ply_truncated_binary(tmp_path: Path) -> None:
    raw = (DATA / "fastgicp_sub_le.ply").read_bytes()
    expect(
        CorruptFileError,
        write(tmp_path, "cut.ply", raw[:-100]),
        re.escape(
            "PLY header says 1080 vertex elements (binary_little_endian, 16 bytes each) but the data holds 1073"
        ),
    )
    be = write_ply(tmp_path / "be.ply", xyz_struct(10), byte_order=">")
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
    path = write_ply(tmp_path / "junk.ply", xyz_struct(5), text=True)
    text = path.read_bytes().splitlines(keepends=True)
    text[-2] = b"3 abc 5\n"
    path.write_bytes(b"".join(text))
    expect(
        CorruptFileError,
        path,
        re.escape("PLY ascii data is malformed at vertex row 3, property 'y': malformed input"),
    )


def test_ply_without_x(tmp_path: Path) -> None:
    path = write_ply(tmp_path / "nox.ply", xyz_struct(4, ("a", "y", "z")))
    expect(
        MissingFieldsError,
        path,
        re.escape("PLY vertex element has no x properties (properties found: a, y, z)"),
    )


def test_ply_without_vertex_element(tmp_path: Path) -> None:
    arr = xyz_struct(3)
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
    expect(EmptyCloudError, write_ply(tmp_path / "none.ply", xyz_struct(0)), "the file holds no points")
    expect(
        EmptyCloudError,
        write_ply(tmp_path / "none_a.ply", xyz_struct(0), text=True),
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
