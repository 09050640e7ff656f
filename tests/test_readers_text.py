"""Text reader (XYZ/CSV/TXT): headers, comments, column names, broken rows, empty and non-finite files."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from cloud2grid.core.errors import CorruptFileError, EmptyCloudError, MissingFieldsError
from cloud2grid.io.readers import read_cloud
from tests.conftest import expect, write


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
