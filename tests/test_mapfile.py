"""map_server / Nav2 map files: known pixels, exact round trips, hand-made files, atomicity, errors."""

from __future__ import annotations

import errno
import math
import os
import struct
import zlib
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from cloud2grid.core.errors import ConfigError, CorruptFileError, InputError, InputNotFoundError, OutputError
from cloud2grid.core.grid import GridSpec, OccupancyGrid
from cloud2grid.io.atomic import atomic_group
from cloud2grid.io.mapfile import (
    SCALE_FREE_THRESH,
    SCALE_OCCUPIED_THRESH,
    load_map_yaml,
    read_map,
    write_map,
)

# 4 wide x 3 high; row j = 0 is the lowest y (first row of nav_msgs data).
DATA = np.array(
    [
        [0, 100, -1, 37],
        [100, 0, 0, -1],
        [-1, 37, 100, 0],
    ],
    dtype=np.int8,
)
SPEC = GridSpec(0.05, 4, 3, -1.25, 2.5, 0.3)


def _grid(data: np.ndarray = DATA, spec: GridSpec = SPEC) -> OccupancyGrid:
    return OccupancyGrid(spec, data)


def _pgm(path: Path) -> np.ndarray:
    """Parse our own P5 output strictly: magic, one comment, size, maxval, raster."""
    raw = path.read_bytes()
    lines = raw.split(b"\n", 4)
    assert lines[0] == b"P5"
    assert lines[1].startswith(b"# ")
    w, h = (int(t) for t in lines[2].split())
    assert lines[3] == b"255"
    body = lines[4]
    assert len(body) == w * h
    return np.frombuffer(body, dtype=np.uint8).reshape(h, w)


def _imread(path: Path) -> np.ndarray:
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    assert img is not None
    return np.asarray(img)


def _png_bytes(width: int, height: int, colour_type: int, rows: list[bytes]) -> bytes:
    """A minimal 8-bit PNG (colour type 0 grey, 2 RGB, 4 grey+alpha, 6 RGBA), no filtering."""

    def chunk(tag: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", zlib.crc32(tag + data))

    ihdr = struct.pack(">IIBBBBB", width, height, 8, colour_type, 0, 0, 0)
    idat = zlib.compress(b"".join(b"\x00" + r for r in rows))
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", idat) + chunk(b"IEND", b"")


def _yaml(path: Path, image: str, *, mode: str | None = None, negate: int = 0, extra: str = "") -> Path:
    text = (
        f"image: {image}\nresolution: 0.1\norigin: [1.0, -2.0, 0.0]\nnegate: {negate}\n"
        f"occupied_thresh: 0.65\nfree_thresh: 0.196\n"
    )
    if mode is not None:
        text += f"mode: {mode}\n"
    path.write_text(text + extra)
    return path


def _same_grid(a: OccupancyGrid, b: OccupancyGrid) -> None:
    np.testing.assert_array_equal(a.data, b.data)
    assert a.data.dtype == b.data.dtype == np.int8
    assert a.spec.resolution == b.spec.resolution
    assert (a.spec.width, a.spec.height) == (b.spec.width, b.spec.height)
    assert (a.spec.origin_x, a.spec.origin_y, a.spec.origin_yaw) == (
        b.spec.origin_x,
        b.spec.origin_y,
        b.spec.origin_yaw,
    )


# --------------------------------------------------------------------------- trinary


def test_trinary_pgm_pixels_known_answer_and_flip(tmp_path: Path) -> None:
    paths = write_map(_grid(), tmp_path / "map.yaml")
    assert paths == [tmp_path / "map.pgm", tmp_path / "map.yaml"]
    px = _pgm(tmp_path / "map.pgm")
    # first image row = highest grid row (j = 2); 37 is between the thresholds -> 205
    expected = np.array(
        [
            [205, 205, 0, 254],
            [0, 254, 254, 205],
            [254, 0, 205, 205],
        ],
        dtype=np.uint8,
    )
    np.testing.assert_array_equal(px, expected)


def test_trinary_yaml_contents(tmp_path: Path) -> None:
    write_map(_grid(), tmp_path / "map.yaml")
    text = (tmp_path / "map.yaml").read_text()
    assert "origin: [-1.25, 2.5, 0.3]\n" in text  # flow list, plain floats
    doc = yaml.safe_load(text)
    assert doc == {
        "image": "map.pgm",
        "mode": "trinary",
        "resolution": 0.05,
        "origin": [-1.25, 2.5, 0.3],
        "negate": 0,
        "occupied_thresh": 0.65,
        "free_thresh": 0.196,
    }


def test_trinary_round_trip(tmp_path: Path) -> None:
    data = np.where(DATA == 37, 100, DATA).astype(np.int8)
    grid = _grid(data)
    write_map(grid, tmp_path / "map.yaml")
    back = read_map(tmp_path / "map.yaml")
    _same_grid(back, grid)
    assert back.spec.frame_id == "map"


def test_trinary_intermediate_values_follow_map_saver_thresholds(tmp_path: Path) -> None:
    values = np.array([[0, 1, 19, 20, 50, 64, 65, 99, 100, -1]], dtype=np.int8)
    spec = GridSpec(1.0, values.shape[1], 1)
    write_map(OccupancyGrid(spec, values), tmp_path / "m.yaml")
    # free_thresh 0.196 -> v <= 19.6 free; occupied_thresh 0.65 -> v >= 65 occupied
    np.testing.assert_array_equal(_pgm(tmp_path / "m.pgm")[0], [254, 254, 254, 205, 205, 205, 0, 0, 0, 205])
    np.testing.assert_array_equal(
        read_map(tmp_path / "m.yaml").data[0], [0, 0, 0, -1, -1, -1, 100, 100, 100, -1]
    )


def test_trinary_custom_thresholds(tmp_path: Path) -> None:
    values = np.array([[10, 11, 69, 70]], dtype=np.int8)
    write_map(
        OccupancyGrid(GridSpec(1.0, 4, 1), values), tmp_path / "m.yaml", occupied_thresh=0.7, free_thresh=0.1
    )
    np.testing.assert_array_equal(_pgm(tmp_path / "m.pgm")[0], [254, 205, 205, 0])
    doc = yaml.safe_load((tmp_path / "m.yaml").read_text())
    assert (doc["occupied_thresh"], doc["free_thresh"]) == (0.7, 0.1)


def test_trinary_thresholds_that_break_unknown_are_refused(tmp_path: Path) -> None:
    # free_thresh 0.25 (Nav2 map_saver's fallback) would load the 205 unknown pixel as free
    with pytest.raises(ConfigError, match="205"):
        write_map(_grid(), tmp_path / "m.yaml", free_thresh=0.25)
    with pytest.raises(ConfigError, match="free_thresh"):
        write_map(_grid(), tmp_path / "m.yaml", free_thresh=0.7, occupied_thresh=0.6)
    assert list(tmp_path.iterdir()) == []


def test_trinary_png(tmp_path: Path) -> None:
    data = np.where(DATA == 37, 0, DATA).astype(np.int8)
    paths = write_map(_grid(data), tmp_path / "m.yaml", image_format="png")
    assert paths[0] == tmp_path / "m.png"
    px = _imread(tmp_path / "m.png")
    assert px.shape == (3, 4)
    np.testing.assert_array_equal(px[0], [205, 254, 0, 254])
    _same_grid(read_map(tmp_path / "m.yaml"), _grid(data))


# --------------------------------------------------------------------------- scale and raw


ALL_VALUES = np.arange(-1, 101, dtype=np.int8).reshape(6, 17)  # every value, non-square


def test_scale_pixels_and_yaml(tmp_path: Path) -> None:
    paths = write_map(_grid(), tmp_path / "s.yaml", mode="scale")
    assert paths[0] == tmp_path / "s.png"  # scale defaults to PNG
    px = _imread(tmp_path / "s.png")
    assert px.shape == (3, 4, 4)
    # top row = grid row 2: [-1, 37, 100, 0]
    np.testing.assert_array_equal(px[0, :, 0], [205, 218, 155, 255])
    np.testing.assert_array_equal(px[0, :, 3], [0, 255, 255, 255])
    doc = yaml.safe_load((tmp_path / "s.yaml").read_text())
    assert doc["mode"] == "scale"
    assert doc["free_thresh"] == SCALE_FREE_THRESH == 0.0
    assert doc["occupied_thresh"] == SCALE_OCCUPIED_THRESH


def test_scale_round_trip_every_value(tmp_path: Path) -> None:
    spec = GridSpec(0.25, 17, 6, 3.5, -7.125, -1.2)
    grid = OccupancyGrid(spec, ALL_VALUES)
    write_map(grid, tmp_path / "s.yaml", mode="scale")
    _same_grid(read_map(tmp_path / "s.yaml"), grid)


def test_scale_thresholds_exact_under_nav2_rule_with_16_bit_quantum() -> None:
    """Independent scalar re-statement of Nav2's scale rule, GraphicsMagick Q16 quantum."""
    occ_t, free_t = SCALE_OCCUPIED_THRESH, SCALE_FREE_THRESH
    for v in range(101):
        pixel = 255 - v
        shade = (pixel * 257) / 65535.0
        occ = 1.0 - shade
        if occ_t < occ:
            got = 100
        elif occ < free_t:
            got = 0
        else:
            got = int(np.rint((occ - free_t) / (occ_t - free_t) * 100.0))
        assert got == v


def test_scale_refuses_pgm_and_explicit_thresholds(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="png"):
        write_map(_grid(), tmp_path / "s.yaml", mode="scale", image_format="pgm")
    with pytest.raises(ConfigError, match="thresholds"):
        write_map(_grid(), tmp_path / "s.yaml", mode="scale", occupied_thresh=0.65)


def test_raw_pixels_and_round_trip_every_value(tmp_path: Path) -> None:
    spec = GridSpec(0.1, 17, 6, 0.0, 0.0, math.pi / 2)
    grid = OccupancyGrid(spec, ALL_VALUES)
    write_map(grid, tmp_path / "r.yaml", mode="raw")
    px = _pgm(tmp_path / "r.pgm")
    expected = np.where(ALL_VALUES < 0, 255, ALL_VALUES.astype(np.int16))[::-1]
    np.testing.assert_array_equal(px, expected)
    _same_grid(read_map(tmp_path / "r.yaml"), grid)
    write_map(grid, tmp_path / "rp.yaml", mode="raw", image_format="png")
    _same_grid(read_map(tmp_path / "rp.yaml"), grid)


def test_odd_sizes_and_tiny_resolution(tmp_path: Path) -> None:
    rng = np.random.default_rng(3)
    data = rng.choice(np.array([-1, 0, 100], dtype=np.int8), size=(7, 5))
    spec = GridSpec(1e-05, 5, 7, -123.456789, 1e-07, -3.0)
    write_map(OccupancyGrid(spec, data), tmp_path / "o.yaml")
    text = (tmp_path / "o.yaml").read_text()
    assert "resolution: 1.0e-05\n" in text  # a YAML 1.1 float, not the string '1e-05'
    _same_grid(read_map(tmp_path / "o.yaml"), OccupancyGrid(spec, data))
    single = OccupancyGrid(GridSpec(0.5, 1, 1), np.array([[100]], dtype=np.int8))
    write_map(single, tmp_path / "one.yaml")
    _same_grid(read_map(tmp_path / "one.yaml"), single)


def test_bad_mode_and_format(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="mode"):
        write_map(_grid(), tmp_path / "m.yaml", mode="binary")  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="format"):
        write_map(_grid(), tmp_path / "m.yaml", image_format="jpg")  # type: ignore[arg-type]


# --------------------------------------------------------------------------- hand-made files


def test_map_saver_style_pgm_with_comment(tmp_path: Path) -> None:
    # exactly what ROS 1 map_saver writes: P5, a CREATOR comment, %f floats in the yaml
    header = b"P5\n# CREATOR: map_saver.cpp 0.050 m/pix\n3 2\n255\n"
    (tmp_path / "map.pgm").write_bytes(header + bytes([254, 0, 205, 205, 254, 0]))
    (tmp_path / "map.yaml").write_text(
        "image: map.pgm\nresolution: 0.050000\norigin: [-10.000000, -10.000000, 0.000000]\n"
        "negate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n\n"
    )
    g = read_map(tmp_path / "map.yaml")
    np.testing.assert_array_equal(g.data, [[-1, 0, 100], [0, 100, -1]])
    assert (g.spec.resolution, g.spec.origin_x, g.spec.origin_y, g.spec.origin_yaw) == (0.05, -10, -10, 0)


def test_negate_file(tmp_path: Path) -> None:
    (tmp_path / "n.pgm").write_bytes(b"P5 3 1 255 " + bytes([254, 0, 205]))
    _yaml(tmp_path / "n.yaml", "n.pgm", negate=1)
    # negate: occ = shade -> white occupied, black free, 205 (occ 0.80) occupied
    np.testing.assert_array_equal(read_map(tmp_path / "n.yaml").data, [[100, 0, 100]])
    _yaml(tmp_path / "n2.yaml", "n.pgm", negate=0, extra="")
    np.testing.assert_array_equal(read_map(tmp_path / "n2.yaml").data, [[0, 100, -1]])


def test_negate_true_and_scale_negate(tmp_path: Path) -> None:
    (tmp_path / "n.pgm").write_bytes(b"P5\n2 1\n255\n" + bytes([0, 100]))
    path = tmp_path / "n.yaml"
    path.write_text(
        "image: n.pgm\nmode: scale\nresolution: 1\norigin: [0, 0, 0]\nnegate: true\n"
        "occupied_thresh: 1.0\nfree_thresh: 0.0\n"
    )
    # scale, negate: occ = pixel/255 -> 0 and rint(100/255*100) = 39
    np.testing.assert_array_equal(read_map(path).data, [[0, 39]])


def test_plain_p2_pgm_and_absolute_path(tmp_path: Path) -> None:
    img = tmp_path / "sub" / "p2.pgm"
    img.parent.mkdir()
    img.write_bytes(b"P2\n# plain\n2 2\n# max\n15\n15 0\n# row two\n7 14\n")
    y = _yaml(tmp_path / "p2.yaml", str(img))  # absolute image path
    # shade = v/15: 15 -> free, 0 -> occupied, 7 (occ 0.53) unknown, 14 (occ 0.067) free
    np.testing.assert_array_equal(read_map(y).data, [[-1, 0], [0, 100]])


def test_16_bit_pgm(tmp_path: Path) -> None:
    (tmp_path / "w.pgm").write_bytes(b"P5\n2 1\n65535\n" + struct.pack(">HH", 65535, 0))
    np.testing.assert_array_equal(read_map(_yaml(tmp_path / "w.yaml", "w.pgm")).data, [[0, 100]])


def test_grey_alpha_png_trinary_averages_alpha_and_scale_uses_it(tmp_path: Path) -> None:
    # (grey, alpha) pairs: (254,255) (0,255) (205,0) (0,0)
    row = bytes([254, 255, 0, 255, 205, 0, 0, 0])
    (tmp_path / "ga.png").write_bytes(_png_bytes(4, 1, 4, [row]))
    # trinary: mean of r, g, b, a -> 254.25, 63.75, 153.75, 0 -> occ .003, .75, .397, 1
    np.testing.assert_array_equal(read_map(_yaml(tmp_path / "t.yaml", "ga.png")).data, [[0, 100, -1, 100]])
    # scale: alpha < 255 -> unknown, otherwise the grey alone
    got = read_map(_yaml(tmp_path / "s.yaml", "ga.png", mode="scale")).data
    np.testing.assert_array_equal(got, [[0, 100, -1, -1]])


def test_rgb_png_channels_are_averaged(tmp_path: Path) -> None:
    row = bytes([255, 0, 0, 255, 255, 0, 255, 255, 255, 10, 10, 10])
    (tmp_path / "c.png").write_bytes(_png_bytes(4, 1, 2, [row]))
    # means 85 (occ .667), 170 (occ .333), 255, 10 (occ .96)
    np.testing.assert_array_equal(read_map(_yaml(tmp_path / "c.yaml", "c.png")).data, [[100, -1, 0, 100]])
    raw = read_map(_yaml(tmp_path / "r.yaml", "c.png", mode="raw")).data
    np.testing.assert_array_equal(raw, [[85, -1, -1, 10]])


def test_mode_defaults_to_trinary(tmp_path: Path) -> None:
    (tmp_path / "m.pgm").write_bytes(b"P5\n1 1\n255\n\x00")
    meta = load_map_yaml(_yaml(tmp_path / "m.yaml", "m.pgm"))
    assert meta.mode == "trinary"
    assert meta.image == tmp_path / "m.pgm"
    assert meta.origin == (1.0, -2.0, 0.0)


# --------------------------------------------------------------------------- corrupt files


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("image: [unclosed\n", "YAML"),
        ("just a string\n", "mapping"),
        (
            "resolution: 0.1\norigin: [0, 0, 0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.2\n",
            "'image'",
        ),
        (
            "image: m.pgm\norigin: [0, 0, 0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.2\n",
            "resolution",
        ),
        (
            "image: m.pgm\nresolution: -0.1\norigin: [0,0,0]\nnegate: 0\noccupied_thresh: 0.6\nfree_thresh: 0.2\n",
            "> 0",
        ),
        (
            "image: m.pgm\nresolution: abc\norigin: [0,0,0]\nnegate: 0\noccupied_thresh: 0.6\nfree_thresh: 0.2\n",
            "number",
        ),
        (
            "image: m.pgm\nresolution: 0.1\norigin: [0, 0]\nnegate: 0\noccupied_thresh: 0.6\nfree_thresh: 0.2\n",
            "origin",
        ),
        (
            "image: m.pgm\nresolution: 0.1\norigin: [0,0,0]\noccupied_thresh: 0.6\nfree_thresh: 0.2\n",
            "negate",
        ),
        ("image: m.pgm\nresolution: 0.1\norigin: [0,0,0]\nnegate: 0\nfree_thresh: 0.2\n", "occupied_thresh"),
        (
            "image: m.pgm\nmode: fancy\nresolution: 0.1\norigin: [0,0,0]\nnegate: 0\noccupied_thresh: 0.6\nfree_thresh: 0.2\n",
            "mode",
        ),
        (
            "image: ''\nresolution: 0.1\norigin: [0,0,0]\nnegate: 0\noccupied_thresh: 0.6\nfree_thresh: 0.2\n",
            "image",
        ),
    ],
)
def test_bad_yaml(tmp_path: Path, text: str, match: str) -> None:
    (tmp_path / "m.pgm").write_bytes(b"P5\n1 1\n255\n\x00")
    y = tmp_path / "bad.yaml"
    y.write_text(text)
    with pytest.raises(CorruptFileError, match=match) as info:
        read_map(y)
    assert info.value.path == y
    assert str(y) in str(info.value)


def test_missing_yaml_and_missing_image(tmp_path: Path) -> None:
    with pytest.raises(InputNotFoundError, match="does not exist"):
        read_map(tmp_path / "nope.yaml")
    y = _yaml(tmp_path / "m.yaml", "gone.pgm")
    with pytest.raises(InputNotFoundError, match=r"gone\.pgm") as info:
        read_map(y)
    assert "m.yaml" in str(info.value)
    assert isinstance(info.value, InputError)


@pytest.mark.parametrize(
    ("content", "match"),
    [
        (b"P5\n4 3\n255\n" + bytes(7), "truncated PGM: header says 4x3 pixels \\(12 bytes\\), file holds 7"),
        (b"P5\n4 3\n", "truncated PGM header: no maxval"),
        (b"P5\n4 x\n255\n", "height"),
        (b"P5\n2 1\n0\n\x00\x00", "max value"),
        (b"P2\n2 2\n255\n1 2 3\n", "truncated PGM"),
        (b"P5\n2 1\n100\n\x00\xff", "above its max value"),
        (b"\x89PNG\r\n\x1a\n garbage", "cannot decode"),
        (b"", "empty"),
    ],
)
def test_corrupt_image(tmp_path: Path, content: bytes, match: str) -> None:
    (tmp_path / "m.pgm").write_bytes(content)
    with pytest.raises(CorruptFileError, match=match) as info:
        read_map(_yaml(tmp_path / "m.yaml", "m.pgm"))
    assert info.value.path == tmp_path / "m.pgm"


def test_truncated_png(tmp_path: Path) -> None:
    write_map(_grid(), tmp_path / "m.yaml", image_format="png")
    png = tmp_path / "m.png"
    png.write_bytes(png.read_bytes()[:-20])
    with pytest.raises(CorruptFileError, match=r"m\.png"):
        read_map(tmp_path / "m.yaml")


# --------------------------------------------------------------------------- atomicity


def _old_pair(tmp_path: Path) -> dict[str, bytes]:
    old = {"map.pgm": b"old image", "map.yaml": b"old yaml"}
    for name, content in old.items():
        (tmp_path / name).write_bytes(content)
    return old


def test_yaml_target_is_directory(tmp_path: Path) -> None:
    (tmp_path / "map.pgm").write_bytes(b"old image")
    (tmp_path / "map.yaml").mkdir()
    with pytest.raises(OutputError, match="directory") as info:
        write_map(_grid(), tmp_path / "map.yaml")
    assert info.value.path == tmp_path / "map.yaml"
    assert (tmp_path / "map.pgm").read_bytes() == b"old image"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["map.pgm", "map.yaml"]
    assert list((tmp_path / "map.yaml").iterdir()) == []


def test_yaml_write_failure_leaves_nothing(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The disk fills up while the yaml (the second file) is flushed: neither file changes."""
    old = _old_pair(tmp_path)
    real_fsync = os.fsync
    calls = []

    def failing_fsync(fd: int) -> None:
        calls.append(fd)
        if len(calls) == 2:
            raise OSError(errno.ENOSPC, "No space left on device")
        real_fsync(fd)

    monkeypatch.setattr(os, "fsync", failing_fsync)  # the os module cloud2grid.io.atomic uses
    with pytest.raises(OutputError, match="No space left") as info:
        write_map(_grid(), tmp_path / "map.yaml")
    assert info.value.path == tmp_path / "map.yaml"
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == old  # no temp files either


def test_unwritable_directory(tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(OutputError) as info:
        write_map(_grid(), blocker / "map.yaml")
    assert info.value.path is not None
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]


def test_shared_group_commits_with_the_group(tmp_path: Path) -> None:
    with atomic_group() as g:
        paths = write_map(_grid(), tmp_path / "map.yaml", group=g)
        assert not any(p.exists() for p in paths)
    assert all(p.exists() for p in paths)
    old = {p.name: p.read_bytes() for p in tmp_path.iterdir()}

    def write_then_fail() -> None:
        with atomic_group() as g:
            write_map(OccupancyGrid.unknown(SPEC), tmp_path / "map.yaml", group=g)
            raise RuntimeError("a later output failed")

    with pytest.raises(RuntimeError, match="later output"):
        write_then_fail()
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == old
