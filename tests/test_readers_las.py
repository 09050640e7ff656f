"""LAS/LAZ reader: known answers on the Autzen and Nebraska cuts, units to metres and the local origin,
the shared files, truncated and garbage files."""

from __future__ import annotations

import re
from pathlib import Path

import laspy
import numpy as np
import pytest

from cloud2grid.core.errors import CorruptFileError, EmptyCloudError
from cloud2grid.io.readers import read_cloud
from cloud2grid.io.readers.las import local_origin
from tests.conftest import DATA, SHARED, assert_bounds, expect, write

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
