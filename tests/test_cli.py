"""The command line through typer's CliRunner: outputs, exit codes, error messages."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from cloud2grid import __version__
from cloud2grid.cli import app
from cloud2grid.io.mapfile import read_map
from tests.scenes import floor_box_wall_overhang

runner = CliRunner()


def _scene_npy(tmp_path: Path) -> Path:
    pts, _ = floor_box_wall_overhang()
    path = tmp_path / "scene.npy"
    np.save(path, pts)
    return path


def test_version() -> None:
    res = runner.invoke(app, ["--version"])
    assert res.exit_code == 0 and __version__ in res.stdout


def test_convert_writes_map_pgm_png_and_reads_back(tmp_path: Path) -> None:
    src = _scene_npy(tmp_path)
    out = tmp_path / "maps" / "scene.yaml"
    res = runner.invoke(app, ["convert", str(src), "-o", str(out), "-r", "0.1", "--extent", "0,0,2,1"])
    assert res.exit_code == 0, res.output
    assert {p.name for p in out.parent.iterdir()} == {"scene.yaml", "scene.pgm", "scene.png"}
    meta = yaml.safe_load(out.read_text())
    assert meta["image"] == "scene.pgm" and meta["mode"] == "trinary" and meta["resolution"] == 0.1
    _, expected = floor_box_wall_overhang()
    np.testing.assert_array_equal(read_map(out).data, expected)
    assert "20 x 10 cells at 0.1 m" in res.stdout


def test_method_options_config_file_and_precedence(tmp_path: Path) -> None:
    src = _scene_npy(tmp_path)
    cfg = tmp_path / "cfg.yaml"
    dumped = runner.invoke(app, ["config", "dump", "--method", "height"])
    assert dumped.exit_code == 0
    values = yaml.safe_load(dumped.stdout)
    assert values["method"] == "height" and values["max_obstacle_height"] == 2.0
    values.update(resolution=0.1, extent=[0, 0, 2, 1], max_obstacle_height=3.0)
    cfg.write_text(yaml.safe_dump(values))
    out = tmp_path / "m.yaml"
    # the config raises the band top to 3 m: the 2.5 m shelf now marks its cells
    res = runner.invoke(app, ["convert", str(src), "-o", str(out), "-c", str(cfg)])
    assert res.exit_code == 0, res.output
    assert read_map(out).data[7, 11] == 100
    # an explicit option wins over the config file
    res = runner.invoke(
        app, ["convert", str(src), "-o", str(out), "-c", str(cfg), "--max-obstacle-height", "2"]
    )
    assert res.exit_code == 0, res.output
    assert read_map(out).data[7, 11] == 0


def test_npz_and_labelled_cloud_outputs(tmp_path: Path) -> None:
    src = _scene_npy(tmp_path)
    out = tmp_path / "m.yaml"
    res = runner.invoke(app, ["convert", str(src), "-o", str(out), "--npz", "--labelled-cloud", "--no-png"])
    assert res.exit_code == 0, res.output
    assert sorted(p.name for p in tmp_path.iterdir() if p.stem.startswith("m")) == [
        "m.npz",
        "m.pgm",
        "m.yaml",
        "m_labelled.ply",
    ]


@pytest.mark.parametrize(
    ("args", "code", "message"),
    [
        (["convert", "{dir}/missing.pcd"], 3, "missing.pcd: no such file"),
        (["convert", "{dir}/cloud.xyzq"], 3, "cloud.xyzq: cannot tell the format"),
        (["convert", "{dir}/empty.pcd"], 3, "empty.pcd"),
        (["convert", "{scene}", "--method", "nope"], 2, "'nope' is not one of"),
        (["convert", "{scene}", "--ground-zz", "1"], 2, "no parameter 'ground_zz' (did you mean ground_z"),
        (["convert", "{scene}", "--resolution", "-1"], 2, "resolution"),
        (["convert", "{scene}", "--config", "{dir}/nope.yaml"], 2, "nope.yaml: config file not found"),
        (["convert", "{scene}", "-r", "0.0001"], 3, "exceeds the cap"),
        (["convert", "{scene}", "stray"], 2, "unexpected argument 'stray'"),
        (["convert", "{scene}", "--format", "foo"], 3, "unknown format 'foo'"),
        (["info", "{dir}/missing.ply"], 3, "no such file"),
        (["methods", "nope"], 2, "'nope' is not one of"),
        (["config", "dump", "--method", "nope"], 2, "'nope' is not one of"),
    ],
)
def test_errors_exit_codes_and_no_output(tmp_path: Path, args: list[str], code: int, message: str) -> None:
    scene = _scene_npy(tmp_path)
    (tmp_path / "cloud.xyzq").write_text("1 2 3\n")
    (tmp_path / "empty.pcd").write_bytes(b"")
    out = tmp_path / "out" / "m.yaml"
    argv = [a.format(dir=tmp_path, scene=scene) for a in args]
    if argv[0] == "convert":
        argv += ["-o", str(out)]
    res = runner.invoke(app, argv)
    assert res.exit_code == code, res.output
    assert message in res.stderr
    assert "Traceback" not in res.output
    lines = res.stderr.strip().splitlines()
    assert len(lines) <= 2 or (lines[0].startswith("Usage:") and len(lines) <= 8)  # click's usage error box
    assert not out.parent.exists() or not any(out.parent.iterdir())


def test_usage_error_is_exit_2() -> None:
    res = runner.invoke(app, ["convert"])
    assert res.exit_code == 2


def test_info_table_and_json(tmp_path: Path) -> None:
    pts = np.array([[0, 0, 0], [1, 2, 3], [np.nan, 0, 0]], dtype=np.float32)
    src = tmp_path / "c.npy"
    np.save(src, pts)
    res = runner.invoke(app, ["info", str(src), "--json"])
    assert res.exit_code == 0, res.output
    data = json.loads(res.stdout)
    assert data["points"] == 2 and data["non_finite"] == 1
    assert data["bounds_min"] == [0, 0, 0] and data["bounds_max"] == [1, 2, 3]
    res = runner.invoke(app, ["info", str(src)])
    assert res.exit_code == 0 and "non-finite" in res.stdout


def test_methods_and_formats_listings() -> None:
    res = runner.invoke(app, ["methods"])
    assert res.exit_code == 0 and "height" in res.stdout
    res = runner.invoke(app, ["methods", "height"])
    assert res.exit_code == 0 and "--ground-z" in res.stdout
    res = runner.invoke(app, ["formats"])
    assert res.exit_code == 0
    for name in ("pcd", "ply", "las", "npy", "text", "kitti"):
        assert name in res.stdout


def test_demo_writes_a_sensible_room_map(tmp_path: Path) -> None:
    res = runner.invoke(app, ["demo", "-o", str(tmp_path)])
    assert res.exit_code == 0, res.output
    grid = read_map(tmp_path / "map.yaml")
    c = grid.counts()
    assert {p.name for p in tmp_path.iterdir()} == {"map.yaml", "map.pgm", "map.png"}
    # the room's floor is free, its walls and furniture occupied, the rest unknown
    assert c["free"] > 3000
    assert c["occupied"] > 2000
    assert c["unknown"] > c["free"] + c["occupied"]
    assert grid.spec.resolution == 0.05
    # around the scanner (1-2 m away) the floor is seen: mostly free, some furniture
    ij = np.argwhere(grid.data >= 0)
    xy = grid.spec.cell_to_world(ij[:, ::-1])
    r = np.hypot(xy[:, 0], xy[:, 1])
    ring = grid.data[ij[:, 0], ij[:, 1]][(r > 1.0) & (r < 2.0)]
    assert np.count_nonzero(ring == 0) > 1.5 * np.count_nonzero(ring == 100)


def test_demo_map_loads_back_to_the_computed_grid(tmp_path: Path) -> None:
    """map.yaml + map.pgm, loaded with Nav2's map_io semantics, give exactly the grid the method made."""
    from importlib import resources

    from cloud2grid.pipelines.convert import convert_file

    sample = resources.files("cloud2grid") / "data"
    with (
        resources.as_file(sample / "room_scan1.pcd") as cloud,
        resources.as_file(sample / "room_scan1.yaml") as cfg,
    ):
        res = convert_file(cloud, tmp_path / "map.yaml", config=cfg)
    loaded = read_map(tmp_path / "map.yaml")
    np.testing.assert_array_equal(loaded.data, res.grid.data)
    assert loaded.spec.resolution == res.grid.spec.resolution
    assert (loaded.spec.origin_x, loaded.spec.origin_y) == (res.grid.spec.origin_x, res.grid.spec.origin_y)
    assert (loaded.spec.width, loaded.spec.height) == (res.grid.spec.width, res.grid.spec.height)


def test_cli_choices_match_the_registries() -> None:
    """The Enums --help shows are the library's own names, so the CLI cannot drift from it."""
    from cloud2grid.cli.options import FrameName, LabelMapName, MethodName
    from cloud2grid.frames.transforms import FRAMES
    from cloud2grid.methods import available
    from cloud2grid.pipelines.scoring import LABEL_MAPS

    assert [m.value for m in MethodName] == available()
    assert {f.value for f in FrameName} == set(FRAMES)
    assert {m.value for m in LabelMapName} == set(LABEL_MAPS)


def test_user_text_is_printed_without_markup(tmp_path: Path) -> None:
    """Bracketed text in help tables and error messages survives (rich markup is off for user text)."""
    res = runner.invoke(app, ["methods", "height"])
    assert res.exit_code == 0 and "[xmin," in res.stdout  # rich markup would have eaten "[xmin, …]"
    scene = _scene_npy(tmp_path)
    res = runner.invoke(app, ["convert", str(scene), "--extent", "1,1,0,0", "-o", str(tmp_path / "m.yaml")])
    assert res.exit_code == 2 and "[xmin, ymin, xmax, ymax]" in res.stderr


def _help_texts(cmd: object, path: str) -> list[tuple[str, str]]:
    texts = [(path, getattr(cmd, "help", None) or "")]
    texts += [(f"{path} {p.name}", getattr(p, "help", None) or "") for p in getattr(cmd, "params", [])]
    for name, sub in getattr(cmd, "commands", {}).items():
        texts += _help_texts(sub, f"{path} {name}")
    return texts


def test_help_texts_survive_rich_markup() -> None:
    """--help is rendered with rich markup: no command or option help may hold text that markup
    eats (``(extra [dask])`` printed as ``(extra )``)."""
    import typer
    from rich.markup import render

    texts = _help_texts(typer.main.get_command(app), "cloud2grid")
    assert len(texts) > 100  # every command and option was walked
    eaten = [(where, t) for where, t in texts if render(t).plain != t]
    assert eaten == []
    res = runner.invoke(app, ["batch", "--help"])
    assert res.exit_code == 0 and "(the dask extra)" in " ".join(res.stdout.split())


def test_presets_footer_names_the_presets_that_do_not_align() -> None:
    """`cloud2grid presets` says which presets turn --align-ground on, as the presets do."""
    from cloud2grid.frames.presets import PRESETS

    level = sorted(p.name for p in PRESETS.values() if not p.align_ground)
    assert level == ["als"]
    res = runner.invoke(app, ["presets"])
    assert res.exit_code == 0
    assert "Every preset except als (already level) also turns on --align-ground" in " ".join(
        res.stdout.split()
    )
