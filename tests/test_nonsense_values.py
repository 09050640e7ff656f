"""Nonsense values (issue 13 item 7): NaN/inf parameters, --debug and exit codes, far outliers,
very wide grids, library warnings on stderr."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
from typer.testing import CliRunner

from cloud2grid import PointCloud
from cloud2grid.cli import app
from cloud2grid.core.errors import ConfigError, FarOutliersError
from cloud2grid.core.grid import GridSpec, OccupancyGrid
from cloud2grid.io.preview import MAX_PREVIEW_SIDE, render_preview, write_png
from cloud2grid.methods.registry import get_method
from tests.conftest import DATA

ROOT = Path(__file__).resolve().parents[1]
runner = CliRunner()


@pytest.mark.parametrize("args", [["--ground-z", "nan"], ["--ground-z", "inf"], ["--resolution", "inf"],
                                  ["--max-obstacle-height=-inf"]])  # fmt: skip
def test_nan_and_inf_parameters_are_refused(tmp_path: Path, args: list[str]) -> None:
    res = runner.invoke(
        app, ["convert", str(DATA / "fastgicp_sub.pcd"), "-o", str(tmp_path / "m.yaml"), *args]
    )
    assert res.exit_code == 2, res.output
    assert "finite" in res.stderr or "positive" in res.stderr
    assert not (tmp_path / "m.yaml").exists()


def test_nan_in_a_config_file_is_refused(tmp_path: Path) -> None:
    (tmp_path / "c.yaml").write_text("method: height\nground_z: .nan\n")
    res = runner.invoke(app, ["convert", str(DATA / "fastgicp_sub.pcd"), "-c", str(tmp_path / "c.yaml"),
                              "-o", str(tmp_path / "m.yaml")])  # fmt: skip
    assert res.exit_code == 2 and "ground_z: Input should be a finite number" in res.stderr
    for method in ("height", "slope", "fogg"):
        with pytest.raises(ConfigError, match="finite"):
            get_method(method).make_params({"resolution": float("nan")})


@pytest.mark.parametrize(
    ("args", "code"),
    [
        (["convert", "missing.pcd"], 3),  # input
        (["convert", str(DATA / "fastgicp_sub.pcd"), "-m", "nope"], 2),  # usage / config
        (["convert", str(DATA / "fastgicp_sub.pcd"), "--ground-z", "nan"], 2),  # config
    ],
)
def test_debug_shows_the_traceback_but_keeps_the_exit_code(
    tmp_path: Path, args: list[str], code: int
) -> None:
    plain = runner.invoke(app, [*args, "-o", str(tmp_path / "m.yaml")])
    debug = runner.invoke(app, ["--debug", *args, "-o", str(tmp_path / "m.yaml")])
    assert plain.exit_code == debug.exit_code == code, (plain.output, debug.output)


def test_output_error_exit_code_with_and_without_debug(tmp_path: Path) -> None:
    (tmp_path / "d.yaml").mkdir()
    for extra in ([], ["--debug"]):
        res = runner.invoke(
            app, [*extra, "convert", str(DATA / "fastgicp_sub.pcd"), "-o", str(tmp_path / "d.yaml")]
        )
        assert res.exit_code == 4, res.output


def _cloud_with_strays(n: int = 20000, strays: int = 3) -> PointCloud:
    rng = np.random.default_rng(5)
    xyz = np.c_[rng.uniform(-10, 10, n), rng.uniform(-8, 8, n), rng.uniform(0, 2, n)].astype(np.float32)
    xyz[:strays] = [[1_000_000.0, 0.0, 0.5], [0.0, -400_000.0, 1.0], [300_000.0, 300_000.0, 0.0]][:strays]
    return PointCloud(xyz)


def test_far_outliers_are_refused_with_count_distance_and_the_fix(tmp_path: Path) -> None:
    cloud = _cloud_with_strays()
    for method in ("height", "slope", "fogg"):
        m = get_method(method)
        with pytest.raises(FarOutliersError) as info:
            m.run(cloud, m.make_params({"resolution": 0.1}))
        msg = str(info.value)
        assert msg.startswith("3 of 20000 points lie far from the rest")
        assert "up to 999980 m beyond (farthest at 1000000.0, 0.0)" in msg  # 20 m beyond the grown box
        assert "--max-range 14" in msg and "--extent -20,-16,20,16" in msg
    # the suggested options work
    m = get_method("height")
    grid = m.run(cloud, m.make_params({"resolution": 0.1, "max_range": 14.0}))
    assert grid.spec.width <= 290 and grid.spec.height <= 290
    grid = m.run(cloud, m.make_params({"resolution": 0.1, "extent": (-20.0, -16.0, 20.0, 16.0)}))
    assert grid.spec.width == 400


def test_far_outliers_via_the_cli_exit_3_and_nothing_written(tmp_path: Path) -> None:
    np.save(tmp_path / "strays.npy", _cloud_with_strays().xyz)
    res = runner.invoke(app, ["convert", str(tmp_path / "strays.npy"), "-o", str(tmp_path / "m.yaml")])
    assert res.exit_code == 3, res.output
    assert "3 of 20000 points lie far from the rest" in res.stderr and "--max-range" in res.stderr
    assert not (tmp_path / "m.yaml").exists()


def test_a_wide_scan_is_not_mistaken_for_outliers() -> None:
    """A real LiDAR scan with returns out to 200 m: many points far out, so no refusal."""
    from cloud2grid.io.readers import read_cloud

    cloud = read_cloud(DATA / "patchwork_crop.pcd")
    m = get_method("height")
    grid = m.run(cloud, m.make_params({"resolution": 0.02}))  # a large grid, checked, accepted
    assert grid.spec.n_cells > 1_000_000


def test_wide_grid_preview_is_scaled_down(tmp_path: Path) -> None:
    width = 3 * MAX_PREVIEW_SIDE + 5
    data = np.full((2, width), -1, np.int8)
    data[0, 100] = 100  # one occupied cell
    data[1, 5000:6000] = 0
    grid = OccupancyGrid(GridSpec(0.05, width, 2), data)
    img = render_preview(grid)
    assert img.shape[1] <= MAX_PREVIEW_SIDE and img.shape[0] == 1
    assert (img[0, 100 // 4] == 0).all()  # the occupied cell survives the 4:1 reduction (black)
    path = write_png(grid, tmp_path / "wide.png")
    back = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    assert back.shape[1] <= MAX_PREVIEW_SIDE


def test_no_library_warnings_on_stderr(tmp_path: Path) -> None:
    """Every kind of input converts with Python warnings shown, and stderr holds nothing but our own
    lines (no numpy RuntimeWarning, libpng or OpenCV messages)."""
    inputs = [
        ("fastgicp_sub.pcd", []), ("office1_crop.pcd", []), ("fastgicp_sub_le.ply", []),
        ("autzen_sub.laz", ["-r", "1"]), ("fastgicp_sub.npy", []), ("vlp16_sub.csv", []),
        ("fastgicp_sub.bin", []), ("grabber_depth_crop.png", ["--intrinsics", "primesense"]),
    ]  # fmt: skip
    for name, extra in inputs:
        for method in ("height", "slope", "fogg") if name == "fastgicp_sub.pcd" else ("height",):
            code = (
                "import sys; from cloud2grid.cli import app; "
                f"sys.argv = ['cloud2grid', 'convert', {str(DATA / name)!r}, '-m', {method!r}, "
                f"'-o', {str(tmp_path / 'm.yaml')!r}, *{extra!r}]; app()"
            )
            res = subprocess.run(
                [sys.executable, "-W", "always", "-c", code],
                capture_output=True,
                text=True,
                timeout=600,
                cwd=ROOT,
            )
            assert res.returncode == 0, (name, method, res.stderr[-2000:])
            foreign = [
                ln for ln in res.stderr.splitlines() if ln.strip() and not ln.startswith(("warning: ", "  "))
            ]
            assert foreign == [], (name, method, foreign)
