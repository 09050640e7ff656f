"""PNG preview, NPZ archive, labelled PLY and the writer registry (all-or-nothing outputs)."""

from __future__ import annotations

import dataclasses
import io
import json
import zipfile
from pathlib import Path

import cv2
import numpy as np
import pytest
from plyfile import PlyData

from cloud2grid.core.cloud import PointCloud
from cloud2grid.core.errors import ConfigError, CorruptFileError, InputNotFoundError, OutputError
from cloud2grid.core.grid import GridSpec, OccupancyGrid
from cloud2grid.core.labels import PointLabel
from cloud2grid.io.mapfile import read_map
from cloud2grid.io.npz import read_npz, write_npz
from cloud2grid.io.outputs import WRITERS, write_outputs
from cloud2grid.io.ply import cloud_rgb, write_labelled_ply
from cloud2grid.io.preview import BAR_COLOUR, auto_scale, render_preview, scale_bar_length, write_png

DATA = np.array(
    [
        [0, 100, -1, 37],
        [100, 0, 0, -1],
        [-1, 37, 100, 0],
    ],
    dtype=np.int8,
)
SPEC = GridSpec(0.05, 4, 3, -1.25, 2.5, 0.3, "odom")
RED = np.array(BAR_COLOUR, dtype=np.uint8)


def _grid(**kwargs: object) -> OccupancyGrid:
    return OccupancyGrid(SPEC, DATA, **kwargs)  # type: ignore[arg-type]


def _is_red(img: np.ndarray) -> np.ndarray:
    return np.asarray(np.all(img == RED, axis=-1))


def _cloud() -> PointCloud:
    """Organized 2x3 cloud, one NaN point, PCL packed float rgb, a cluster field."""
    xyz = np.array(
        [[0, 0, 0], [1, 0, 0], [np.nan, np.nan, np.nan], [0, 1, 0.5], [1, 1, 0.25], [2, 2, 2]],
        dtype=np.float32,
    )
    packed = np.array([0xFF0000, 0x00FF00, 0, 0x0000FF, 0x123456, 0xABCDEF], dtype=np.uint32)
    fields: dict[str, np.ndarray] = {
        "rgb": packed.view(np.float32),
        "cluster": np.array([-1, 0, -1, 1, 1, 2], dtype=np.int64),
    }
    return PointCloud(xyz, fields, shape=(2, 3), frame_id="base_link")


LABELS = np.array(
    [PointLabel.GROUND, PointLabel.OBSTACLE, PointLabel.INVALID, PointLabel.GROUND, PointLabel.IGNORED, 2],
    dtype=np.uint8,
)


# --------------------------------------------------------------------------- PNG preview


def test_preview_colours_and_orientation() -> None:
    img = render_preview(_grid(), scale_bar=False)
    assert img.shape == (3, 4, 3)
    assert img.dtype == np.uint8
    assert np.all(img[..., 0] == img[..., 1])
    # row 0 of the image = grid row 2 [-1, 37, 100, 0]; 37 -> 255 - round(94.35) = 161
    np.testing.assert_array_equal(img[0, :, 0], [205, 161, 0, 255])
    np.testing.assert_array_equal(img[2, :, 0], [255, 0, 205, 161])


def test_preview_upscale_is_nearest() -> None:
    img = render_preview(_grid(), scale=3, scale_bar=False)
    assert img.shape == (9, 12, 3)
    small = render_preview(_grid(), scale_bar=False)
    np.testing.assert_array_equal(img[::3, ::3], small)
    np.testing.assert_array_equal(img[1::3, 2::3], small)
    with pytest.raises(ConfigError):
        render_preview(_grid(), scale=0)


def test_small_preview_has_no_scale_bar() -> None:
    assert not _is_red(render_preview(_grid(), scale=8)).any()  # 32 x 24 px: too small


def test_scale_bar_known_answer() -> None:
    grid = OccupancyGrid(GridSpec(0.05, 200, 100), np.zeros((100, 200), dtype=np.int8))
    img = render_preview(grid)
    red = _is_red(img)
    # 20 px/m, quarter width 50 px = 2.5 m -> 2 m bar = 40 px; margin 4, thickness 2
    assert red[94:96, 4:44].all()
    assert not red[94:96, 44:].any()
    assert not red[96:].any()
    assert not red[:50].any()  # label stays in the bottom-left corner
    assert red[60:92, :44].any()  # the "2 m" label above the bar (anti-aliased: red over white)
    label = img[60:92, :44]
    assert np.all(label[..., 2] == 255)
    assert np.all(label[..., 0] == label[..., 1])
    outside = np.ones(red.shape, dtype=bool)
    outside[60:96, :44] = False
    assert np.all(img[outside] == 255)


def test_scale_bar_length_nice_numbers() -> None:
    assert scale_bar_length(200, 20.0) == 2.0
    assert scale_bar_length(1000, 1.0) == 200.0
    assert scale_bar_length(64, 100.0) == 0.1
    assert scale_bar_length(400, 10.0) == 10.0
    assert scale_bar_length(64, 1.5) == 10.0  # 15 px
    assert scale_bar_length(64, 3.3) is None  # the 2 m bar that fits would be 6.6 px


def test_auto_scale() -> None:
    assert auto_scale(GridSpec(1.0, 60, 30)) == 8
    assert auto_scale(GridSpec(1.0, 100, 30)) == 5
    assert auto_scale(GridSpec(1.0, 4000, 30)) == 1


def test_write_png_file(tmp_path: Path) -> None:
    path = write_png(_grid(), tmp_path / "p.png", scale=2)
    back = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    np.testing.assert_array_equal(back, render_preview(_grid(), scale=2))


# --------------------------------------------------------------------------- NPZ


def test_npz_round_trip_exact(tmp_path: Path) -> None:
    layers = {
        "points": np.arange(12, dtype=np.float32).reshape(3, 4),
        "max_height": np.where(DATA >= 0, DATA / 7.0, np.nan).astype(np.float32),
    }
    labels = np.array([0, 1, 2, 3, 4, 1, 1], dtype=np.uint8)
    grid = _grid(layers=layers, point_labels=labels, method="height", stats={"points": 7, "ms": 1.25})
    write_npz(grid, tmp_path / "g.npz")
    back = read_npz(tmp_path / "g.npz")
    assert back.spec == grid.spec
    np.testing.assert_array_equal(back.data, grid.data)
    assert back.data.dtype == np.int8
    assert list(back.layers) == ["points", "max_height"]
    for name, layer in layers.items():
        assert back.layers[name].dtype == np.float32
        np.testing.assert_array_equal(back.layers[name], layer)  # NaN == NaN here
    assert back.point_labels is not None
    np.testing.assert_array_equal(back.point_labels, labels)
    assert back.point_labels.dtype == np.uint8
    assert back.method == "height"
    assert back.stats == {"points": 7, "ms": 1.25}


def test_npz_without_labels_or_layers(tmp_path: Path) -> None:
    write_npz(_grid(), tmp_path / "g.npz")
    back = read_npz(tmp_path / "g.npz")
    assert back.point_labels is None
    assert back.layers == {}


def test_npz_errors(tmp_path: Path) -> None:
    with pytest.raises(InputNotFoundError):
        read_npz(tmp_path / "missing.npz")
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(CorruptFileError, match=r"junk\.npz"):
        read_npz(tmp_path / "junk.npz")
    np.savez(tmp_path / "other.npz", a=np.zeros(3))
    with pytest.raises(CorruptFileError, match="no 'data'"):
        read_npz(tmp_path / "other.npz")
    write_npz(_grid(), tmp_path / "g.npz")
    whole = (tmp_path / "g.npz").read_bytes()
    (tmp_path / "cut.npz").write_bytes(whole[: len(whole) // 2])
    with pytest.raises(CorruptFileError, match=r"cut\.npz"):
        read_npz(tmp_path / "cut.npz")


def test_npz_refuses_pickles(tmp_path: Path) -> None:
    buf = io.BytesIO()
    np.savez(buf, data=np.zeros((1, 1), np.int8), meta=np.array([{"x": 1}], dtype=object))
    (tmp_path / "p.npz").write_bytes(buf.getvalue())
    with pytest.raises(CorruptFileError):
        read_npz(tmp_path / "p.npz")


# --------------------------------------------------------------------------- labelled PLY


def test_labelled_ply_round_trip(tmp_path: Path) -> None:
    cloud = _cloud()
    path = write_labelled_ply(cloud, LABELS, tmp_path / "c.ply", extra={"cluster": cloud.fields["cluster"]})
    raw = path.read_bytes()
    assert b"format binary_little_endian 1.0" in raw[:200]
    ply = PlyData.read(str(path))
    v = ply["vertex"].data
    assert len(v) == 5  # the NaN point is skipped
    assert [p.name for p in ply["vertex"].properties] == [
        "x",
        "y",
        "z",
        "label",
        "red",
        "green",
        "blue",
        "cluster",
    ]
    assert v.dtype["x"] == np.dtype("<f4")
    assert v.dtype["label"] == np.dtype("u1")
    assert v.dtype["cluster"] == np.dtype("<i4")
    np.testing.assert_array_equal(v["z"], [0, 0, 0.5, 0.25, 2])
    np.testing.assert_array_equal(v["label"], [1, 2, 1, 3, 2])
    np.testing.assert_array_equal(v["red"], [255, 0, 0, 0x12, 0xAB])
    np.testing.assert_array_equal(v["green"], [0, 255, 0, 0x34, 0xCD])
    np.testing.assert_array_equal(v["blue"], [0, 0, 255, 0x56, 0xEF])
    np.testing.assert_array_equal(v["cluster"], [-1, 0, 1, 1, 2])
    assert "frame_id base_link" in ply.comments


def test_labelled_ply_without_colour_and_bad_inputs(tmp_path: Path) -> None:
    cloud = PointCloud(np.zeros((3, 3), np.float32))
    ply = PlyData.read(str(write_labelled_ply(cloud, [1, 1, 2], tmp_path / "c.ply")))
    assert [p.name for p in ply["vertex"].properties] == ["x", "y", "z", "label"]
    with pytest.raises(ValueError, match="labels"):
        write_labelled_ply(cloud, [1, 2], tmp_path / "d.ply")
    with pytest.raises(ValueError, match="reserved"):
        write_labelled_ply(cloud, [1, 1, 1], tmp_path / "d.ply", extra={"label": [1, 2, 3]})
    with pytest.raises(ValueError, match="int32"):
        write_labelled_ply(cloud, [1, 1, 1], tmp_path / "d.ply", extra={"big": np.array([0, 0, 2**40])})
    assert not (tmp_path / "d.ply").exists()


def test_cloud_rgb_variants() -> None:
    xyz = np.zeros((2, 3), np.float32)
    packed = np.array([0x010203, 0xFFFEFD], dtype=np.uint32)
    np.testing.assert_array_equal(cloud_rgb(PointCloud(xyz, {"rgb": packed})), [[1, 2, 3], [255, 254, 253]])
    np.testing.assert_array_equal(
        cloud_rgb(PointCloud(xyz, {"rgba": (packed | 0xFF000000).astype(np.uint32)})),
        [[1, 2, 3], [255, 254, 253]],
    )
    triples = np.array([[0.0, 0.5, 1.0], [1.0, 1.0, 1.0]])
    np.testing.assert_array_equal(
        cloud_rgb(PointCloud(xyz, {"rgb": triples})), [[0, 128, 255], [255, 255, 255]]
    )
    sep = {"red": np.array([1, 2]), "green": np.array([3, 4]), "blue": np.array([5, 6])}
    np.testing.assert_array_equal(cloud_rgb(PointCloud(xyz, sep)), [[1, 3, 5], [2, 4, 6]])
    assert cloud_rgb(PointCloud(xyz)) is None


# --------------------------------------------------------------------------- registry


def test_registry_contents() -> None:
    assert set(WRITERS) == {"map", "png", "npz", "ply", "clusters"}
    assert WRITERS["map"].suffix == ".yaml"
    assert WRITERS["map"].files(Path("a/m.yaml")) == [Path("a/m.pgm"), Path("a/m.yaml")]
    assert WRITERS["ply"].needs_cloud
    assert all(w.description for w in WRITERS.values())


def test_write_outputs_all(tmp_path: Path) -> None:
    cloud = _cloud()
    grid = _grid(point_labels=LABELS, method="height")
    outputs = {n: tmp_path / f"out{WRITERS[n].suffix}" for n in WRITERS if n != "clusters"}
    written = write_outputs(grid, outputs, cloud)
    assert written == [
        tmp_path / "out.pgm",
        tmp_path / "out.yaml",
        tmp_path / "out.png",
        tmp_path / "out.npz",
        tmp_path / "out.ply",
    ]
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(p.name for p in written)
    expected = np.where(DATA == 37, -1, DATA)  # trinary map
    np.testing.assert_array_equal(read_map(tmp_path / "out.yaml").data, expected)
    np.testing.assert_array_equal(read_npz(tmp_path / "out.npz").data, DATA)
    ply = PlyData.read(str(tmp_path / "out.ply"))
    np.testing.assert_array_equal(ply["vertex"].data["cluster"], [-1, 0, 1, 1, 2])
    png = np.asarray(cv2.imread(str(tmp_path / "out.png"), cv2.IMREAD_UNCHANGED))
    assert png.shape == (3 * 8, 4 * 8, 3)  # auto upscale of a tiny grid


def test_write_outputs_config_errors_write_nothing(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="unknown output 'jpg'"):
        write_outputs(_grid(), {"map": tmp_path / "m.yaml", "jpg": tmp_path / "x.jpg"})
    with pytest.raises(ConfigError, match="needs the input cloud"):
        write_outputs(_grid(point_labels=LABELS), {"map": tmp_path / "m.yaml", "ply": tmp_path / "c.ply"})
    with pytest.raises(ConfigError, match="per-point labels"):
        write_outputs(_grid(), {"ply": tmp_path / "c.ply"}, _cloud())
    with pytest.raises(ConfigError, match="same file"):
        write_outputs(_grid(), {"map": tmp_path / "m.yaml", "npz": tmp_path / "m.pgm"})
    assert list(tmp_path.iterdir()) == []


def test_write_outputs_all_or_nothing(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    (tmp_path / "m.yaml").write_text("old")

    def boom(grid: object, cloud: object, path: Path, group: object) -> None:
        raise OutputError("simulated failure", path)

    monkeypatch.setitem(WRITERS, "npz", dataclasses.replace(WRITERS["npz"], write=boom))
    with pytest.raises(OutputError, match="simulated"):
        write_outputs(
            _grid(), {"map": tmp_path / "m.yaml", "png": tmp_path / "p.png", "npz": tmp_path / "g.npz"}
        )
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.yaml"]  # no pgm, png or temp files
    assert (tmp_path / "m.yaml").read_text() == "old"


def test_write_outputs_directory_target(tmp_path: Path) -> None:
    (tmp_path / "g.npz").mkdir()
    with pytest.raises(OutputError, match="directory") as info:
        write_outputs(_grid(), {"map": tmp_path / "m.yaml", "npz": tmp_path / "g.npz"})
    assert info.value.path == tmp_path / "g.npz"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["g.npz"]


def test_zip_layout_has_no_pickles(tmp_path: Path) -> None:
    write_npz(_grid(point_labels=LABELS), tmp_path / "g.npz")
    with zipfile.ZipFile(tmp_path / "g.npz") as z:
        assert sorted(z.namelist()) == ["data.npy", "meta.npy", "point_labels.npy"]


def test_point_fields_and_extras_round_trip_and_clusters_json(tmp_path: Path) -> None:
    spec = GridSpec(0.5, 2, 2)
    labels = np.array([1, 2, 2], dtype=np.uint8)
    clusters = [{"id": 0, "centre": [0.5, 0.5], "size": [0.2, 0.1], "angle_deg": 30.0, "points": 2}]
    grid = OccupancyGrid(
        spec,
        np.zeros((2, 2), np.int8),
        point_labels=labels,
        method="fogg",
        point_fields={"cluster": np.array([-1, 0, 0], dtype=np.int32)},
        extras={"clusters": clusters},
    )
    cloud = PointCloud(np.array([[0.1, 0.1, 0], [0.5, 0.5, 0.2], [0.6, 0.5, 0.3]], np.float32))
    outs = {"npz": tmp_path / "g.npz", "clusters": tmp_path / "c.json", "ply": tmp_path / "p.ply"}
    write_outputs(grid, outs, cloud=cloud)
    back = read_npz(tmp_path / "g.npz")
    assert back.extras == {"clusters": clusters}
    np.testing.assert_array_equal(back.point_fields["cluster"], [-1, 0, 0])
    doc = json.loads((tmp_path / "c.json").read_text())
    assert doc["method"] == "fogg" and doc["clusters"] == clusters
    ply = PlyData.read(str(tmp_path / "p.ply"))
    assert ply["vertex"]["cluster"].tolist() == [-1, 0, 0]
    with pytest.raises(ConfigError, match="reports no clusters"):
        write_outputs(OccupancyGrid(spec, np.zeros((2, 2), np.int8)), {"clusters": tmp_path / "x.json"})
    assert not (tmp_path / "x.json").exists()


def test_npz_format_tag_is_stable() -> None:
    """The archive's format tag is a name, not a module path: moving modules must not change it
    (archives written by 0.1 must still load)."""
    from cloud2grid.io.npz import FORMAT

    assert FORMAT == "cloud2grid.grid"
