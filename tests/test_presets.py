"""Presets, config precedence and the frame/ground CLI end to end (typer's CliRunner)."""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from cloud2grid import FREE, OCCUPIED
from cloud2grid.cli import app
from cloud2grid.core.cloud import PointCloud
from cloud2grid.frames.floor import CAMERA_GROUND, LIDAR_GROUND
from cloud2grid.frames.prepare import prepare_cloud
from cloud2grid.frames.presets import PRESETS, get_preset
from cloud2grid.frames.transforms import get_frame, invert, transform_cloud
from cloud2grid.io.mapfile import read_map
from cloud2grid.methods import available, get_method
from cloud2grid.pipelines.config import resolve_config
from cloud2grid.pipelines.convert import convert_file
from cloud2grid.synthetic import kinect_frame
from tests.conftest import SHARED

runner = CliRunner()

HEIGHT, TILT = 1.0, 15.0  # the synthetic camera: 1 m above the floor, pitched 15° down


def _world() -> PointCloud:
    return kinect_frame(height=HEIGHT, tilt_deg=TILT, noise=0.0, wall_x=4.025)  # wall off cell borders


def _depth_png(path: Path) -> Path:
    """The synthetic scene as a raw 16-bit depth image in mm (Kinect intrinsics 525/525/319.5/239.5)."""
    world = _world()
    assert world.sensor_pose is not None
    cam = transform_cloud(world, get_frame("optical").transform.T @ invert(world.sensor_pose))
    z = cam.xyz[:, 2].reshape(480, 640)
    mm = np.where(np.isfinite(z), np.rint(z * 1000.0), 0).astype(np.uint16)
    assert cv2.imwrite(str(path), mm)
    return path


def _cell(grid_yaml: Path, x: float, y: float) -> int:
    m = read_map(grid_yaml)
    i = math.floor((x - m.spec.origin_x) / m.spec.resolution)
    j = math.floor((y - m.spec.origin_y) / m.spec.resolution)
    return int(m.data[j, i])


# --------------------------------------------------------------------------- presets


def test_presets_validate_for_every_method() -> None:
    assert {"kinect", "xtion", "realsense_d435", "tum_fr1", "tum_fr2", "tum_fr3"} <= set(PRESETS)
    assert {"velodyne_vlp16", "velodyne_hdl64", "ouster_os1", "hesai_xt32"} <= set(PRESETS)
    for p in PRESETS.values():
        assert p.max_range is None or p.min_range < p.max_range
        assert (p.max_range is None) == (p.kind == "als")  # an airborne scan has no sensor to range from
        get_frame(p.frame)
        if p.kind == "rgbd":
            assert p.frame == "optical" and p.intrinsics is not None and p.depth_scale is not None
            assert p.ground == CAMERA_GROUND
        else:
            assert p.frame == "body" and p.intrinsics is None
            assert p.ground.distance == LIDAR_GROUND.distance and p.ground.min_range >= p.min_range
        for name in available():
            m = get_method(name)
            values = p.method_values(name, set(m.params.model_fields))
            params = m.make_params(values)  # ConfigError if a preset value does not validate
            assert params.min_range == p.min_range and params.max_range == p.max_range
    assert get_preset("tum_fr3").depth_scale == pytest.approx(1 / 5000)


def test_preset_precedence_defaults_preset_config_options(tmp_path: Path) -> None:
    r = resolve_config("height", source={"preset": "velodyne_vlp16"})
    assert r.params.resolution == 0.1 and r.params.min_obstacle_height == 0.1  # type: ignore[attr-defined]
    assert r.source.align_ground and r.source.preset is not None and r.source.frame is None
    cfg = tmp_path / "c.yaml"
    cfg.write_text("preset: velodyne_vlp16\nresolution: 0.2\nframe: optical\nalign_ground: false\n")
    r = resolve_config(None, cfg)
    assert r.params.resolution == 0.2 and r.params.max_range == 100.0
    assert r.source.frame == "optical" and not r.source.align_ground
    # explicit options beat the config file, which beats the preset
    r = resolve_config(
        None,
        cfg,
        {"resolution": 0.3},
        ("--min-obstacle-height", "0.4"),
        {"preset": "kinect", "frame": "body"},
    )
    assert r.params.resolution == 0.3 and r.params.min_obstacle_height == 0.4  # type: ignore[attr-defined]
    assert r.params.max_range == 4.5 and r.source.frame == "body"  # kinect's range, the option's frame
    assert r.source.reader_options(("intrinsics", "depth_scale"))["intrinsics"].fx == 525.0
    assert r.source.reader_options(()) == {}  # preset intrinsics only go to readers that take them


def test_config_input_keys_are_validated(tmp_path: Path) -> None:
    cfg = tmp_path / "c.yaml"
    cfg.write_text("ground: {max_tilit: 20}\n")
    with pytest.raises(Exception, match="did you mean max_tilt"):
        resolve_config(None, cfg)
    cfg.write_text("sensor_pose: [1, 2]\n")
    with pytest.raises(Exception, match="has 2 numbers"):
        resolve_config(None, cfg)
    cfg.write_text("preset: kinnect\n")
    with pytest.raises(Exception, match="unknown preset 'kinnect'"):
        resolve_config(None, cfg)
    cam = tmp_path / "cam.yaml"
    cam.write_text("K: [500, 0, 300, 0, 500, 200, 0, 0, 1]\ndepth_scale: 0.0002\n")
    cfg.write_text("camera_info: cam.yaml\nground: {max_tilt: 20}\n")  # relative to the config file
    r = resolve_config(None, cfg)
    assert (
        r.source.intrinsics is not None and r.source.intrinsics.fx == 500 and r.source.depth_scale == 0.0002
    )
    assert (
        r.source.ground_params("optical").max_tilt == 20
        and r.source.ground_params("optical").distance == 0.02
    )


def test_config_dump_round_trips(tmp_path: Path) -> None:
    for args in (["config", "dump"], ["config", "dump", "--preset", "tum_fr3"]):
        res = runner.invoke(app, args)
        assert res.exit_code == 0, res.output
        cfg = tmp_path / "dump.yaml"
        cfg.write_text(res.stdout)
        r = resolve_config(None, cfg)
        if "--preset" in args:
            assert r.source.preset is not None and r.source.preset.name == "tum_fr3" and r.source.align_ground
            assert r.source.frame == "optical" and r.source.depth_scale is None  # the preset's, a comment
            opts = r.source.reader_options(["intrinsics", "depth_scale"])  # a depth image's reader gets it
            assert opts["depth_scale"] == pytest.approx(1 / 5000) and opts["intrinsics"].fx == 535.4
            assert r.params.max_range == 8.0
        else:
            assert r.source.preset is None and not r.source.align_ground  # input keys are comments
            assert r.params == get_method("height").params()


# --------------------------------------------------------------------------- end to end


def test_raw_depth_image_gives_level_grid(tmp_path: Path) -> None:
    """Issue item 5: a raw optical-frame depth image, one flag, a level grid — the height method
    with its default ground_z = 0 works because the pipeline aligned the floor first."""
    src = _depth_png(tmp_path / "scene.png")
    out = tmp_path / "map.yaml"
    res = runner.invoke(app, ["convert", str(src), "--preset", "kinect", "-o", str(out)])
    assert res.exit_code == 0, res.output
    text = " ".join(res.stdout.split())
    assert "frame: optical (from frame id)" in text
    found = [float(v) for v in text.split("aligned to the floor: sensor ")[1].split(" m above it, tilt ")[:1]]
    assert found[0] == pytest.approx(HEIGHT, abs=0.01)
    tilt = float(text.split(" m above it, tilt ")[1].split("°")[0])
    assert tilt == pytest.approx(TILT, abs=0.3)
    # floor free, the three boxes and the wall occupied (positions of synthetic.DEFAULT_BOXES)
    for x, y in ((1.4, 0.3), (2.9, 0.1), (2.0, 1.0)):
        assert _cell(out, x, y) == FREE, (x, y)
    # (the 1.2 m box is taller than the camera: only its front face at x = 3.0 is seen)
    for x, y in ((1.7, -0.4), (2.35, 0.6), (3.02, -1.05), (4.03, 0.0)):
        assert _cell(out, x, y) == OCCUPIED, (x, y)
    # without the alignment the same image stays in the tilted camera frame, floor 1 m below z = 0:
    # against a flat plane the 0.4 m box lies below the obstacle band and its cells come out free;
    # the preset's ground model falls back to the terrain there, which follows the tilted floor
    pose = _world().sensor_pose
    assert pose is not None
    xc, yc, _, _ = invert(pose) @ [1.7, -0.4, 0.2, 1.0]
    for model, state in (("plane", FREE), ("auto", OCCUPIED)):
        args = ["convert", str(src), "--preset", "kinect", "--no-align-ground", "-o", str(out)]
        res = runner.invoke(app, [*args, "--", "--ground-model", model])
        assert res.exit_code == 0, res.output and "aligned" not in res.stdout
        assert _cell(out, xc, yc) == state, model


def test_sensor_pose_places_a_camera_frame_cloud(tmp_path: Path) -> None:
    """The extrinsic alone (no ground search) levels the cloud when it is known."""
    world = _world()
    assert world.sensor_pose is not None
    cam_body = transform_cloud(world, invert(world.sensor_pose))  # the camera's own body frame
    path = tmp_path / "cam.npy"
    np.save(path, cam_body.xyz)
    ref = convert_file_map(tmp_path, world)
    out = tmp_path / "posed.yaml"
    res = runner.invoke(
        app,
        [
            "convert",
            str(path),
            "--sensor-pose",
            f"0,0,{HEIGHT},0,{TILT},0,deg",
            "-o",
            str(out),
            "--extent",
            "0,-2,5,2",
        ],
    )
    assert res.exit_code == 0, res.output
    assert "sensor pose: xyz 0.000 0.000 1.000 m, rpy 0.0 15.0 0.0°" in " ".join(res.stdout.split())
    np.testing.assert_array_equal(read_map(out).data, ref)


def convert_file_map(tmp_path: Path, world: PointCloud) -> np.ndarray:
    path = tmp_path / "world.npy"
    np.save(path, world.xyz)
    res = convert_file(path, tmp_path / "world.yaml", params={"extent": [0, -2, 5, 2]})
    return res.grid.data


def test_prepare_cloud_no_floor_warns_and_keeps_frame() -> None:
    rng = np.random.default_rng(4)
    wall = np.column_stack([rng.uniform(-1, 1, 4000), rng.uniform(-1, 1, 4000), np.full(4000, 2.0)])
    cloud = PointCloud(wall.astype(np.float32), frame_id="cam_optical_frame")
    out, prep = prepare_cloud(cloud, align_ground=True)
    assert prep.convention == "optical" and prep.convention_from == "frame_id" and not prep.aligned
    assert prep.ground is not None and not prep.ground.found
    assert len(prep.warnings) == 1 and "no plausible floor" in prep.warnings[0]
    assert out.frame_id == "cam_link"
    np.testing.assert_allclose(out.xyz[:, 0], 2.0)  # optical z forward became body x


# --------------------------------------------------------------------------- CLI


def test_presets_command() -> None:
    res = runner.invoke(app, ["presets"], terminal_width=200)
    assert res.exit_code == 0, res.output
    for name in PRESETS:
        assert name in res.stdout
    res = runner.invoke(app, ["presets", "tum_fr3"], terminal_width=200)
    assert res.exit_code == 0 and "535.4" in res.stdout and "0.0002 m/unit" in res.stdout
    res = runner.invoke(app, ["presets", "nope"])
    assert res.exit_code == 2 and "unknown preset 'nope'" in res.stderr


def test_info_ground(tmp_path: Path) -> None:
    src = _depth_png(tmp_path / "scene.png")
    res = runner.invoke(app, ["info", str(src), "--intrinsics", "primesense", "--ground", "--json"])
    assert res.exit_code == 0, res.output
    data = yaml.safe_load(res.stdout)
    assert data["frame_convention"] == "optical" and data["ground"]["found"]
    assert data["ground"]["sensor_height_m"] == pytest.approx(HEIGHT, abs=0.01)
    assert data["ground"]["tilt_deg"] == pytest.approx(TILT, abs=0.3)
    res = runner.invoke(app, ["info", str(src), "--preset", "kinect", "--ground"], terminal_width=200)
    assert res.exit_code == 0 and "floor" in res.stdout and "m above it, tilt 15." in res.stdout
    # a wall seen head-on: no plausible floor, said plainly
    wall = np.zeros((48, 64), np.uint16) + 1500
    wpath = tmp_path / "wall.png"
    cv2.imwrite(str(wpath), wall)
    res = runner.invoke(
        app, ["info", str(wpath), "--intrinsics", "60,60,31.5,23.5", "--ground"], terminal_width=200
    )
    assert res.exit_code == 0 and "no plausible floor" in res.stdout


def test_cli_errors_exit_2(tmp_path: Path) -> None:
    src = _depth_png(tmp_path / "scene.png")
    res = runner.invoke(app, ["convert", str(src), "-o", str(tmp_path / "m.yaml")])
    assert res.exit_code == 2 and "needs camera intrinsics" in res.stderr
    res = runner.invoke(app, ["convert", str(src), "--intrinsics", "primesense", "--sensor-pose", "1,2"])
    assert res.exit_code == 2 and "has 2 numbers" in res.stderr
    res = runner.invoke(app, ["convert", str(src), "--intrinsics", "primesense", "--frame", "camera"])
    assert res.exit_code == 2 and "is not one of" in res.stderr
    npy = tmp_path / "c.npy"
    np.save(npy, np.zeros((10, 3), np.float32))
    res = runner.invoke(app, ["convert", str(npy), "--intrinsics", "primesense"])
    assert res.exit_code == 2 and "has no option intrinsics" in res.stderr


def test_formats_lists_depth_reader_options() -> None:
    res = runner.invoke(app, ["formats"], terminal_width=250)
    assert res.exit_code == 0 and "depth" in res.stdout and "intrinsics" in res.stdout


@pytest.mark.shared
def test_pairwise_frame_optical_align_ground_cli(tmp_path: Path) -> None:
    src = SHARED / "rgbd" / "pcldata_pairwise_capture0001.pcd"
    out = tmp_path / "pw.yaml"
    res = runner.invoke(app, ["convert", str(src), "--frame", "optical", "--align-ground", "-o", str(out)])
    assert res.exit_code == 0, res.output
    assert "aligned to the floor" in res.stdout
    grid = read_map(out).data
    assert (grid == FREE).sum() > 0 and (grid == OCCUPIED).sum() > 0
    # the table-top scene: no floor, so no map with the floor at the sensor — an input error
    # that says what to pass; with --ground-z given, the map is made and the warning says so
    src = SHARED / "rgbd" / "pcl_table_scene_mug_stereo_textured.pcd"
    res = runner.invoke(app, ["convert", str(src), "--preset", "kinect", "-o", str(out)])
    assert res.exit_code == 3 and "no plausible floor" in res.stderr and "--ground-z" in res.stderr
    res = runner.invoke(
        app, ["convert", str(src), "--preset", "kinect", "--ground-z", "-0.9", "-o", str(out)]
    )
    assert res.exit_code == 0 and "ground_z = -0.9" in res.stderr and "aligned" not in res.stdout


def test_a_dumped_preset_config_maps_a_cloud_and_a_depth_image_as_the_preset(tmp_path: Path) -> None:
    """`config dump --preset kinect` then `convert -c` gives the `--preset kinect` map, for the
    camera's organized PCD (whose reader takes no intrinsics: the dumped intrinsics were refused,
    exit 2) and for its depth image (which takes the preset's intrinsics and depth scale)."""
    dumped = runner.invoke(app, ["config", "dump", "--preset", "kinect", "-m", "fogg"])
    assert dumped.exit_code == 0, dumped.output
    cfg = tmp_path / "kinect.yaml"
    cfg.write_text(dumped.stdout)
    pcd = SHARED / "rgbd" / "pcldata_pairwise_capture0001.pcd"
    for src in (pcd, _depth_png(tmp_path / "depth.png")):
        a, b = tmp_path / f"{src.stem}_cfg.yaml", tmp_path / f"{src.stem}_preset.yaml"
        res = runner.invoke(app, ["convert", str(src), "-c", str(cfg), "-o", str(a)])
        assert res.exit_code == 0, res.output
        res = runner.invoke(app, ["convert", str(src), "--preset", "kinect", "-m", "fogg", "-o", str(b)])
        assert res.exit_code == 0, res.output
        ga, gb = read_map(a), read_map(b)
        assert (ga.data == OCCUPIED).sum() > 0 and (ga.data == FREE).sum() > 0
        assert ga.spec == gb.spec and np.array_equal(ga.data, gb.data)


def test_map_yaml_says_where_the_map_lies(tmp_path: Path) -> None:
    """After floor alignment the yaml records input frame, input→map transform and the floor;
    Nav2's map_io semantics still load it, and the npz carries the same."""
    import yaml

    from cloud2grid.io.npz import read_npz
    from cloud2grid.synthetic import camera_frame

    cam = camera_frame("camera_depth_optical_frame", height=0.9, tilt_deg=20.0)
    np.save(tmp_path / "cam.npy", cam.xyz)  # unorganized, no frame name: --frame optical says it
    out = tmp_path / "m.yaml"
    res = runner.invoke(
        app,
        [
            "convert",
            str(tmp_path / "cam.npy"),
            "--frame",
            "optical",
            "--align-ground",
            "--npz",
            "-o",
            str(out),
        ],
    )
    assert res.exit_code == 0, res.output
    doc = yaml.safe_load(out.read_text())
    meta = doc["cloud2grid"]
    m = np.array(meta["input_to_map"], dtype=float).reshape(4, 4)
    assert meta["frame_convention"] == "optical" and meta["method"] == "height"
    assert meta["floor"]["sensor_height_m"] == pytest.approx(0.9, abs=0.02)
    assert meta["floor"]["tilt_deg"] == pytest.approx(20.0, abs=0.5)
    # the transform takes the camera's own points onto the aligned cloud the map was made from
    pts = cam.xyz[cam.finite_mask()][::997].astype(float)
    mapped = pts @ m[:3, :3].T + m[:3, 3]
    assert mapped[:, 2].min() > -0.1  # floor at z = 0, nothing below it
    np.testing.assert_allclose(np.linalg.det(m[:3, :3]), 1.0, atol=1e-9)
    assert m[2, 3] == pytest.approx(0.9, abs=0.02)  # the camera is 0.9 m above the map's floor
    grid = read_map(out)  # Nav2 semantics ignore the extra key
    assert grid.spec.resolution == doc["resolution"]
    npz = read_npz(out.with_suffix(".npz"))
    np.testing.assert_allclose(np.array(npz.extras["frame"]["input_to_map"]).reshape(4, 4), m)
