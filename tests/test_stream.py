"""Streaming: chunked readers give the one-pass cloud, streamed grids are the one-pass grids,
big maps come out as tiles / strips that map_server-style loading puts back together."""

from __future__ import annotations

import io
import math
from pathlib import Path

import laspy
import lzf
import numpy as np
import pytest
import yaml
from pypcd4 import Encoding
from pypcd4 import PointCloud as PcdCloud
from typer.testing import CliRunner

from cloud2grid.cli import app
from cloud2grid.core.errors import CorruptFileError, EmptyCloudError, GridTooLargeError
from cloud2grid.core.grid import GridSpec
from cloud2grid.io.bigmap import index_path, read_tile_index
from cloud2grid.io.mapfile import read_map
from cloud2grid.io.readers import open_chunks, read_chunks, read_cloud
from cloud2grid.io.readers.chunked import lzf_to_file
from cloud2grid.kernels.binning import cell_indices
from cloud2grid.pipelines.convert import Converter, convert_file
from cloud2grid.pipelines.stream import StreamOptions, parse_size, should_stream, stream_convert

from .conftest import DATA, SHARED


def yard(n: int = 60_000, seed: int = 3) -> np.ndarray:
    """A 12 x 8 m yard: noisy ground, boxes, a wall, an overhang, stray far points; a third of
    the coordinates are rounded to 1 cm, so many lie exactly on 5 cm cell borders."""
    rng = np.random.default_rng(seed)
    ground = np.column_stack([rng.uniform(0, 12, n), rng.uniform(0, 8, n), rng.normal(0, 0.02, n)])
    m = n // 6
    box = np.column_stack([rng.uniform(3, 4, m), rng.uniform(2, 3.5, m), rng.uniform(0, 0.8, m)])
    wall = np.column_stack([np.full(m, 9.02), rng.uniform(0, 8, m), rng.uniform(0, 2.5, m)])
    shelf = np.column_stack([rng.uniform(5, 7, m), rng.uniform(5, 7, m), np.full(m, 2.6)])
    far = np.array([[30.0, -4.0, 0.1], [-3.0, 15.0, 0.5]])
    pts = np.concatenate([ground, box, wall, shelf, far])
    k = len(pts) // 3
    pts[:k] = np.round(pts[:k], 2)
    return pts.astype(np.float32)


def write_pcd(
    path: Path, pts: np.ndarray, encoding: Encoding = Encoding.BINARY, intensity: bool = True
) -> Path:
    if intensity:
        arr = np.column_stack([pts, np.arange(len(pts), dtype=np.float32) % 97])
        pc = PcdCloud.from_xyzi_points(arr)
    else:
        pc = PcdCloud.from_xyz_points(pts)
    pc.save(path, encoding=encoding)
    return path


# --------------------------------------------------------------------------- windows


def test_window_bins_points_like_the_whole_grid() -> None:
    pts = yard(20_000)
    spec = GridSpec.fit(pts, 0.05, margin=0.3)
    whole = cell_indices(pts, *spec.raster())
    i, j = whole % spec.width, whole // spec.width
    for i0, j0, w, h in [(0, 0, 17, 23), (40, 61, 100, 37), (spec.width - 5, spec.height - 9, 5, 9)]:
        win = spec.window(i0, j0, w, h)
        got = cell_indices(pts, *win.raster())
        inside = (whole >= 0) & (i >= i0) & (i < i0 + w) & (j >= j0) & (j < j0 + h)
        assert np.array_equal(got >= 0, inside)
        assert np.array_equal(got[inside], (j[inside] - j0) * w + (i[inside] - i0))
        assert win.offset == (i0, j0)
        assert math.isclose(win.origin_x, spec.origin_x + i0 * 0.05)
    nested = spec.window(10, 20, 50, 50).window(5, 7, 10, 10)
    assert nested.offset == (15, 27)
    with pytest.raises(Exception, match="exceeds"):
        spec.window(spec.width - 1, 0, 2, 1)


# --------------------------------------------------------------------------- readers


def _same_cloud(path: Path, chunk: int) -> None:
    one = read_cloud(path)
    reader = open_chunks(path)
    parts = list(read_chunks(reader, chunk))
    assert max(len(p) for p in parts) <= chunk
    fin = one.finite_mask()
    assert np.array_equal(np.concatenate([p.xyz for p in parts]), one.xyz[fin])
    for name, values in one.fields.items():
        assert np.array_equal(np.concatenate([p.fields[name] for p in parts]), values[fin]), name
    assert parts[0].frame_id == one.frame_id
    if one.sensor_pose is not None:
        assert np.array_equal(parts[0].sensor_pose, one.sensor_pose)
    again = list(read_chunks(reader, chunk, ()))  # a second pass, coordinates only
    assert sum(len(p) for p in again) == int(fin.sum()) and not again[0].fields
    reader.close()


@pytest.mark.parametrize("encoding", [Encoding.BINARY, Encoding.BINARY_COMPRESSED, Encoding.ASCII])
def test_pcd_chunks_are_the_cloud(tmp_path: Path, encoding: Encoding) -> None:
    pts = yard(30_000)
    pts[100] = np.nan  # dropped like the one-pass reader does
    _same_cloud(write_pcd(tmp_path / "y.pcd", pts, encoding), 7_001)


def test_npy_npz_text_las_chunks_are_the_cloud(tmp_path: Path) -> None:
    pts = yard(20_000).astype(np.float64)
    np.save(tmp_path / "a.npy", np.column_stack([pts, pts[:, 2] * 2]))
    np.savez_compressed(tmp_path / "b.npz", points=pts, labels=np.arange(len(pts)).reshape(-1, 1))
    rec = np.zeros(len(pts), dtype=[("x", "<f8"), ("y", "<f8"), ("z", "<f8"), ("ring", "u2")])
    rec["x"], rec["y"], rec["z"], rec["ring"] = pts[:, 0], pts[:, 1], pts[:, 2], 7
    np.save(tmp_path / "c.npy", rec)
    with (tmp_path / "d.csv").open("w") as f:
        f.write("# a comment\nx,y,z,intensity\n")
        for r in pts[:5000]:
            f.write(f"{r[0]:.3f},{r[1]:.3f},{r[2]:.3f},1.5\n")
    header = laspy.LasHeader(point_format=3, version="1.2")
    header.offsets = [500_000.0, 4_000_000.0, 0.0]
    header.scales = [0.001, 0.001, 0.001]
    las = laspy.LasData(header)
    las.x, las.y, las.z = pts[:, 0] + 500_123.0, pts[:, 1] + 4_000_456.0, pts[:, 2]
    las.classification = (np.arange(len(pts)) % 7).astype(np.uint8)
    las.write(tmp_path / "e.las")
    las.write(tmp_path / "f.laz")
    for name in ("a.npy", "b.npz", "c.npy", "d.csv", "e.las", "f.laz"):
        _same_cloud(tmp_path / name, 3_333)


@pytest.mark.shared
def test_real_files_in_chunks(shared: Path) -> None:
    for rel in (
        "lidar/pcldata_room_scan1.pcd",  # binary_compressed
        "lidar/fastgicp_251370668.pcd",  # binary with intensity
        "rgbd/pcl_office1.pcd",  # organized, NaN holes
        "als/laspy_autzen_trim.laz",  # LAZ, local origin
    ):
        _same_cloud(shared / rel, 25_000)
    info = open_chunks(shared / "rgbd/pcl_office1.pcd").info
    assert info.organized == (480, 640) and info.points == 307_200


def test_copc_by_spatial_queries(tmp_path: Path) -> None:
    path = DATA / "yard.copc.laz"
    one = read_cloud(path)
    parts = list(read_chunks(open_chunks(path), 1000))
    assert len(parts) > 4  # one spatial query per tile of the octree's bounds
    xyz = np.concatenate([p.xyz for p in parts])
    a, b = np.lexsort(one.xyz.T), np.lexsort(xyz.T)  # octree order, not file order
    assert np.array_equal(xyz[b], one.xyz[a])  # every point exactly once
    assert np.array_equal(
        np.concatenate([p.fields["intensity"] for p in parts])[b], one.fields["intensity"][a]
    )
    assert parts[0].frame_id == one.frame_id == "las_local(+500000.0,+4000000.0,-1.0)"
    conv = Converter.from_options("height", params={"resolution": 0.1})
    res = stream_convert(path, tmp_path / "s.yaml", conv, options=StreamOptions(chunk_points=1000), png=False)
    whole = convert_file(path, tmp_path / "o.yaml", params={"resolution": 0.1}, png=False).grid
    _grids_equal(res.grid, whole)  # counts and extremes do not depend on the order


def test_lzf_stream_decoder_matches_lzf(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    data = np.concatenate([rng.integers(0, 4, 300_000), np.repeat(rng.integers(0, 255, 3000), 97)]).astype(
        np.uint8
    )
    raw = data.tobytes() * 3
    comp = lzf.compress(raw)
    out = tmp_path / "o.bin"
    lzf_to_file(io.BytesIO(comp), len(comp), len(raw), out)
    assert out.read_bytes() == raw
    with pytest.raises(CorruptFileError, match="truncated"):
        lzf_to_file(io.BytesIO(comp[:-5]), len(comp) - 5, len(raw), out)
    with pytest.raises(CorruptFileError, match="decompresses"):
        lzf_to_file(io.BytesIO(comp), len(comp), len(raw) + 1, out)
    bad = bytearray(comp)
    bad[0] = 0xFF  # a back-reference as the first instruction reaches before the start
    with pytest.raises(CorruptFileError, match="corrupt"):
        lzf_to_file(io.BytesIO(bytes(bad)), len(bad), len(raw), out)


def test_chunked_reader_errors_name_the_file(tmp_path: Path) -> None:
    p = write_pcd(tmp_path / "t.pcd", yard(5000))
    data = p.read_bytes()
    (tmp_path / "cut.pcd").write_bytes(data[:-100])
    with pytest.raises(CorruptFileError, match=r"cut\.pcd: PCD header says 7501 points"):
        open_chunks(tmp_path / "cut.pcd")
    p2 = write_pcd(tmp_path / "n.pcd", np.full((10, 3), np.nan, np.float32), intensity=False)
    with pytest.raises(EmptyCloudError, match=r"n\.pcd: all 10 points are non-finite"):
        list(read_chunks(open_chunks(p2)))


# --------------------------------------------------------------------------- streamed grids


def _grids_equal(a, b) -> None:  # type: ignore[no-untyped-def]
    assert a.spec == b.spec
    assert np.array_equal(a.data, b.data)
    for name, layer in b.layers.items():
        assert np.array_equal(a.layers[name], layer, equal_nan=True), name


@pytest.mark.parametrize(
    ("params", "source"),
    [
        ({"resolution": 0.05}, {}),
        ({"resolution": 0.1, "min_range": 1.0, "max_range": 9.0, "negative_obstacle_depth": 0.05}, {}),
        ({"resolution": 0.05, "extent": (1.0, 1.0, 7.0, 5.0)}, {"sensor_pose": "0.5,0.2,1.2,0,0,0.3"}),
    ],
)
def test_streamed_height_is_the_one_pass_grid(tmp_path: Path, params: dict, source: dict) -> None:
    path = write_pcd(tmp_path / "y.pcd", yard())
    one = convert_file(path, tmp_path / "one.yaml", method="height", params=params, source=source, png=False)
    conv = Converter.from_options("height", params=params, source=source)
    for partition in (False, True):
        opts = StreamOptions(chunk_points=9_999, tile_cells=64, partition=partition)
        res = stream_convert(path, tmp_path / "s.yaml", conv, options=opts, png=False)
        assert res.grid is not None and res.mode == ("tiles" if partition else "memory")
        _grids_equal(res.grid, one.grid)
        assert res.stats == one.grid.stats
        assert np.array_equal(read_map(tmp_path / "s.yaml").data, read_map(tmp_path / "one.yaml").data)
        text = (tmp_path / "s.yaml").read_text().replace("image: s.pgm", "image: one.pgm")
        assert text == (tmp_path / "one.yaml").read_text()  # geometry and frame metadata too


@pytest.mark.shared
def test_streamed_floor_alignment_finds_the_one_pass_floor(tmp_path: Path, shared: Path) -> None:
    path = shared / "lidar/pcldata_room_scan1.pcd"
    params = {"min_range": 0.5}
    one = convert_file(path, tmp_path / "one.yaml", params=params, source={"align_ground": True}, png=False)
    conv = Converter.from_options("height", params=params, source={"align_ground": True})
    res = stream_convert(
        path, tmp_path / "s.yaml", conv, options=StreamOptions(chunk_points=10_000), png=False
    )
    assert res.preparation.aligned and res.passes == 3
    assert np.array_equal(res.preparation.input_to_map, one.preparation.input_to_map)
    _grids_equal(res.grid, one.grid)


@pytest.mark.parametrize("layout", ["tiles", "strips"])
def test_big_maps_as_tiles_or_strips(tmp_path: Path, layout: str) -> None:
    path = write_pcd(tmp_path / "y.pcd", yard())
    params = {"resolution": 0.05, "max_cells": 4096}
    with pytest.raises(GridTooLargeError, match="--map-layout tiles"):
        convert_file(path, tmp_path / "one.yaml", params=params)
    whole = convert_file(path, tmp_path / "one.yaml", params={"resolution": 0.05}, png=False).grid
    conv = Converter.from_options("height", params=params)
    for partition in (False, True):
        opts = StreamOptions(chunk_points=20_000, layout=layout, tile_cells=64, partition=partition)  # type: ignore[arg-type]
        res = stream_convert(path, tmp_path / "big.yaml", conv, options=opts)
        assert res.grid is None and res.spec == whole.spec
        assert any("no PNG preview" in n for n in res.notes)
        if layout == "strips":
            back = read_map(tmp_path / "big.yaml")
            assert np.array_equal(back.data, whole.data)
            continue
        index = read_tile_index(index_path(tmp_path / "big.yaml"))
        assert (index["width"], index["height"], index["tile_cells"]) == (
            whole.spec.width,
            whole.spec.height,
            64,
        )
        full = np.full(whole.spec.shape, -1, np.int8)
        for t in index["tiles"]:
            tile = read_map(tmp_path / t["yaml"])  # each tile is a map of its own
            assert tile.spec.width <= 64 and tile.spec.height <= 64
            assert math.isclose(tile.spec.origin_x, whole.spec.origin_x + t["i0"] * 0.05, abs_tol=1e-9)
            assert math.isclose(tile.spec.origin_y, whole.spec.origin_y + t["j0"] * 0.05, abs_tol=1e-9)
            full[t["j0"] : t["j0"] + t["height"], t["i0"] : t["i0"] + t["width"]] = tile.data
        assert np.array_equal(full, whole.data)
        cols = math.ceil(whole.spec.width / 64)
        listed = {(t["row"], t["col"]) for t in index["tiles"]}
        assert len(listed) < cols * math.ceil(whole.spec.height / 64)  # all-unknown tiles are left out


def test_streamed_slope_tiles_are_the_one_pass_grid(tmp_path: Path) -> None:
    path = write_pcd(tmp_path / "y.pcd", yard(40_000))
    for params in (
        {"search_radius": 0.15, "ground_tolerance": 0.05},
        {"search_radius": 0.2, "max_nn": 12, "ground_normal": (0.05, -0.03, 1.0), "max_obstacle_height": 2.0},
    ):
        one = convert_file(path, tmp_path / "one.yaml", method="slope", params=params, png=False).grid
        conv = Converter.from_options("slope", params=params)
        res = stream_convert(
            path, tmp_path / "s.yaml", conv, options=StreamOptions(chunk_points=7_000, tile_cells=40)
        )
        assert res.tiles > 20
        _grids_equal(res.grid, one)
        for key in ("points", "ground_points", "obstacle_points", "ignored_points", "no_normal_points"):
            assert res.stats[key] == one.stats[key], key


@pytest.mark.parametrize("footprint", ["rectangle", "convex_hull"])
def test_streamed_fogg_grows_windows_to_whole_clusters(tmp_path: Path, footprint: str) -> None:
    """The 8 m wall and the box cross many 2 m tiles: each tile's window grows until their clusters
    are whole, so footprints, noise, rays and the fitted grid are the one-pass ones."""
    path = write_pcd(tmp_path / "y.pcd", yard(40_000))
    params = {
        "depth_max": 50.0, "leaf_x": 0.05, "leaf_y": 0.05, "leaf_z": 0.05, "cluster_tolerance": 0.12,
        "min_cluster_size": 5, "max_cluster_size": 100_000, "footprint": footprint, "voxel_frame": "cloud",
        "ground_tolerance": 0.05,
    }  # fmt: skip
    one = convert_file(path, tmp_path / "one.yaml", method="fogg", params=params, png=False).grid
    assert one.stats["clusters"] == 2 and one.stats["noise_points"] > 0 and one.layers["ray_free"].any()
    conv = Converter.from_options("fogg", params=params)
    res = stream_convert(
        path, tmp_path / "s.yaml", conv, options=StreamOptions(chunk_points=7_000, tile_cells=40)
    )
    assert res.grid is not None
    _grids_equal(res.grid, one)
    mine = sorted((c["points"], c["polygon"]) for c in res.grid.extras["clusters"])
    assert mine == sorted((c["points"], c["polygon"]) for c in one.extras["clusters"])


def test_tiny_budget_splits_dense_tiles(tmp_path: Path) -> None:
    path = write_pcd(tmp_path / "y.pcd", yard(40_000))
    params = {"search_radius": 0.15}
    one = convert_file(path, tmp_path / "one.yaml", method="slope", params=params, png=False).grid
    conv = Converter.from_options("slope", params=params)
    import cloud2grid.pipelines.tiles as tiles

    old = tiles.TILE_BYTES_PER_POINT
    tiles.TILE_BYTES_PER_POINT = 2_500  # pretend each point needs 2.5 kB: the 256-cell tile must split
    try:
        res = stream_convert(
            path,
            tmp_path / "s.yaml",
            conv,
            options=StreamOptions(chunk_points=5_000, tile_cells=256, memory=64 << 20),
        )
    finally:
        tiles.TILE_BYTES_PER_POINT = old
    assert res.grid is not None
    _grids_equal(res.grid, one)


def test_should_stream_compares_one_pass_memory_with_the_budget(tmp_path: Path) -> None:
    path = write_pcd(tmp_path / "y.pcd", yard(20_000))
    conv = Converter.from_options("height")
    assert should_stream(path, conv, options=StreamOptions(memory=64 << 20))[0] is False
    import cloud2grid.pipelines.stream as stream

    old = stream.ONE_PASS_BYTES_PER_POINT
    stream.ONE_PASS_BYTES_PER_POINT = 10_000  # 20k points x 10 kB = 200 MB > 64 MB
    try:
        go, why = should_stream(path, conv, options=StreamOptions(memory=64 << 20))
    finally:
        stream.ONE_PASS_BYTES_PER_POINT = old
    assert go and "30,001 points" in why
    assert parse_size("2G") == 2 << 30 and parse_size("512MiB") == 512 << 20


def test_cli_convert_stream_and_tiles(tmp_path: Path) -> None:
    path = write_pcd(tmp_path / "y.pcd", yard(30_000))
    runner = CliRunner()
    r = runner.invoke(
        app, ["convert", str(path), "-o", str(tmp_path / "s.yaml"), "--stream", "--chunk-points", "5000"]
    )
    assert r.exit_code == 0, r.output
    assert "streamed 45,002 points in 2 passes" in r.output
    one = runner.invoke(app, ["convert", str(path), "-o", str(tmp_path / "o.yaml")])
    assert one.exit_code == 0
    assert np.array_equal(read_map(tmp_path / "s.yaml").data, read_map(tmp_path / "o.yaml").data)
    r = runner.invoke(
        app,
        [
            "convert",
            str(path),
            "-o",
            str(tmp_path / "t.yaml"),
            "--map-layout",
            "tiles",
            "--tile-cells",
            "64",
            "--max-cells",
            "5000",
        ],
    )
    assert r.exit_code == 0, r.output
    index = yaml.safe_load((tmp_path / "t_index.yaml").read_text())
    assert index["cloud2grid_tiled_map"] == 1 and index["tiles"]
    r = runner.invoke(
        app, ["convert", str(path), "-o", str(tmp_path / "x.yaml"), "--stream", "--labelled-cloud"]
    )
    assert r.exit_code == 2 and "--no-stream" in r.output
    r = runner.invoke(app, ["convert", str(path), "-o", str(tmp_path / "x.yaml"), "--max-cells", "5000"])
    assert r.exit_code == 3 and "--map-layout tiles" in r.output


def test_failed_tiled_write_leaves_nothing(tmp_path: Path) -> None:
    path = write_pcd(tmp_path / "y.pcd", yard(20_000))
    conv = Converter.from_options("height", params={"max_cells": 4096})
    (tmp_path / "big_tiles").write_text("not a directory")
    with pytest.raises(Exception, match="not a directory"):
        stream_convert(
            path, tmp_path / "big.yaml", conv, options=StreamOptions(layout="tiles", tile_cells=64)
        )
    assert sorted(p.name for p in tmp_path.iterdir()) == ["big_tiles", "y.pcd"]


def test_shared_dir_is_where_conftest_says() -> None:
    assert SHARED.name == "data"


# --------------------------------------------------------------------------- the terrain streamed


def _same_maps(res, one, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    _grids_equal(res.grid, one.grid)
    timeless = {k: v for k, v in res.stats.items() if not k.startswith("time_")}
    assert timeless == {k: v for k, v in one.grid.stats.items() if not k.startswith("time_")}
    assert res.grid.extras.get("ground") == one.grid.extras.get("ground")
    text = (tmp_path / "s.yaml").read_text().replace("image: s.pgm", "image: one.pgm")
    assert text == (tmp_path / "one.yaml").read_text()


def _strips(res) -> int:  # type: ignore[no-untyped-def]
    note = next(n for n in res.info if n.startswith("terrain:"))
    return int(note.split(" from ")[1].split(" strip")[0])


@pytest.mark.parametrize(
    ("sensor", "source", "params"),
    [
        ("lidar", {"preset": "ouster_os1"}, {}),  # floor alignment found on the stream, terrain preset
        (
            "lidar",
            {"preset": "ouster_os1", "align_ground": False, "sensor_pose": "0,0,1.2,0,0,0"},
            {"min_range": 2.0},
        ),
        ("camera", {"preset": "tum_fr3", "align_ground": False}, {"ground_model": "terrain"}),  # range noise
    ],
)
def test_streamed_terrain_height_is_the_one_pass_grid(
    tmp_path: Path, sensor: str, source: dict, params: dict
) -> None:
    """The rough-terrain scene (hill, rocks, crater, curb, box, ramp, overhang) streamed in small
    chunks with the terrain estimated strip by strip: the one-pass map cell for cell, layers, stats."""
    from cloud2grid.synthetic.terrain import camera_pose, terrain_scene

    cloud, _ = terrain_scene(sensor)
    if sensor == "camera":
        source = {**source, "sensor_pose": camera_pose().tolist()}
    path = write_pcd(tmp_path / "t.pcd", cloud.xyz[cloud.finite_mask()], intensity=False)
    one = convert_file(path, tmp_path / "one.yaml", method="height", params=params, source=source, png=False)
    st = one.grid.stats
    assert one.grid.extras.get("ground") == "terrain"
    assert st["step_cells"] > 50 and st["negative_cells"] > 50 and st["overhang_points"] > 100
    conv = Converter.from_options("height", params=params, source=source)
    res = stream_convert(
        path, tmp_path / "s.yaml", conv, options=StreamOptions(chunk_points=7_777, tile_cells=40), png=False
    )
    assert res.mode == "terrain" and res.passes == (4 if source.get("align_ground", True) else 3)
    assert _strips(res) >= 5
    _same_maps(res, one, tmp_path)
    if sensor == "lidar" and not params:
        assert st["outlier_points"] > 0 and res.preparation.aligned


def test_streamed_airborne_terrain_is_the_one_pass_grid(tmp_path: Path) -> None:
    """The als preset (lowest-surface filter: a GLOBAL step on the lattice) streamed strip by
    strip: a 25° hillside with a flat roof on it, 1 point per m², the one-pass map cell for cell."""
    rng = np.random.default_rng(5)
    xy = rng.uniform(0.0, 80.0, (6400, 2))
    roof = (xy[:, 0] > 30) & (xy[:, 0] < 40) & (xy[:, 1] > 20) & (xy[:, 1] < 50)
    z = np.tan(np.radians(25.0)) * np.where(roof, 40.0, xy[:, 0]) + np.where(roof, 4.0, 0.0)
    pts = np.column_stack([xy, z + rng.normal(0, 0.03, len(xy))]).astype(np.float32)
    path = write_pcd(tmp_path / "a.pcd", pts, intensity=False)
    source = {"preset": "als"}
    one = convert_file(path, tmp_path / "one.yaml", method="height", source=source, png=False)
    i, j = one.grid.spec.world_to_cell([[35.0, 35.0]])[0]
    assert one.grid.data[j, i] == 100  # the roof: no terrain on it
    conv = Converter.from_options("height", source=source)
    res = stream_convert(
        path, tmp_path / "s.yaml", conv, options=StreamOptions(chunk_points=1_111, tile_cells=16), png=False
    )
    assert res.mode == "terrain" and _strips(res) >= 4
    _same_maps(res, one, tmp_path)


def test_streamed_terrain_needs_its_halo(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Strips run without the halo ring (their border cells' patches lack neighbours) give another
    terrain: the halo is what makes the stream exact."""
    import cloud2grid.pipelines.terrain as streamed
    from cloud2grid.synthetic.terrain import terrain_scene

    cloud, _ = terrain_scene("lidar")
    path = write_pcd(tmp_path / "t.pcd", cloud.xyz, intensity=False)
    source = {"preset": "ouster_os1", "align_ground": False, "sensor_pose": "0,0,1.2,0,0,0"}
    one = convert_file(path, tmp_path / "one.yaml", method="height", source=source, png=False).grid
    conv = Converter.from_options("height", source=source)
    opts = StreamOptions(chunk_points=5_000, tile_cells=40)
    monkeypatch.setattr(streamed, "terrain_halo", lambda params: 0)
    res = stream_convert(path, tmp_path / "s.yaml", conv, options=opts, png=False)
    assert res.grid is not None and _strips(res) >= 5
    assert not np.array_equal(res.grid.layers["terrain_height"], one.layers["terrain_height"], equal_nan=True)


def test_streamed_terrain_auto_takes_the_floor_plane_like_one_pass(tmp_path: Path) -> None:
    pts = yard()
    pts[:, 2] -= 1.2  # seen from 1.2 m above the floor
    path = write_pcd(tmp_path / "y.pcd", pts)
    params = {"resolution": 0.05, "ground_model": "auto"}
    source = {"align_ground": True}
    one = convert_file(path, tmp_path / "one.yaml", method="height", params=params, source=source, png=False)
    assert "ground" not in one.grid.extras  # the flat yard: the plane fits the terrain found
    conv = Converter.from_options("height", params=params, source=source)
    res = stream_convert(
        path, tmp_path / "s.yaml", conv, options=StreamOptions(chunk_points=9_999), png=False
    )
    assert any("auto" in n for n in res.info)
    _same_maps(res, one, tmp_path)


def test_cli_stream_terrain(tmp_path: Path) -> None:
    from cloud2grid.synthetic.terrain import terrain_scene

    cloud, _ = terrain_scene("lidar")
    path = write_pcd(tmp_path / "t.pcd", cloud.xyz, intensity=False)
    runner = CliRunner()
    base = ["convert", str(path), "--preset", "ouster_os1", "--ground-model", "terrain"]
    r = runner.invoke(app, [*base, "-o", str(tmp_path / "s.yaml"), "--stream", "--chunk-points", "4000"])
    assert r.exit_code == 0, r.output
    assert "terrain:" in r.output
    r = runner.invoke(app, [*base, "-o", str(tmp_path / "o.yaml"), "--no-stream"])
    assert r.exit_code == 0, r.output
    assert np.array_equal(read_map(tmp_path / "s.yaml").data, read_map(tmp_path / "o.yaml").data)
    for method in ("slope", "fogg"):  # not streamed on the terrain yet: refused, nothing written
        r = runner.invoke(app, [*base, "-m", method, "-o", str(tmp_path / f"{method}.yaml"), "--stream"])
        assert r.exit_code == 2 and "--no-stream" in r.output, r.output
        assert not (tmp_path / f"{method}.yaml").exists()


@pytest.mark.parametrize("method", ["slope", "fogg"])
@pytest.mark.parametrize("model", ["terrain", "auto"])
def test_neighbourhood_methods_refuse_to_stream_on_the_terrain(
    tmp_path: Path, method: str, model: str
) -> None:
    """slope / fogg tiles would each see a piece of the terrain: a stream refuses them up front
    (typed, before reading), nothing is written, and the automatic choice converts in one pass."""
    from cloud2grid.core.errors import ConfigError

    path = write_pcd(tmp_path / "y.pcd", yard(6_000))
    conv = Converter.from_options(method, params={"resolution": 0.1, "ground_model": model})
    with pytest.raises(ConfigError, match=r"cannot stream.*--no-stream"):
        stream_convert(path, tmp_path / "s.yaml", conv, options=StreamOptions(chunk_points=1_000), png=False)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["y.pcd"]
    go, why = should_stream(path, conv, options=StreamOptions(memory=64 << 20))
    assert go is False and "on the terrain in one pass only" in why
    plane = Converter.from_options(method, params={"resolution": 0.1, "ground_model": "plane"})
    assert "one pass would need" in should_stream(path, plane, options=StreamOptions(memory=64 << 20))[1]
