"""Camera input in its optical frame gives the right map whatever the path: organized PCD, depth
image and PointCloud2 (the bag / node codec) — issue: fogg's range filter must look *forward*.

The scene (``synthetic.kinect_frame``): a camera 0.8 m above the floor pitched 25° down, one box
in each half of the image within fogg's 1.8 m depth filter, a wall at 3.6 m beyond it. Every box
must be occupied in both halves, with both methods; fogg must not map the wall.
"""

from __future__ import annotations

import types
from pathlib import Path

import cv2
import numpy as np
import pytest
from typer.testing import CliRunner

from cloud2grid.cli import app
from cloud2grid.core.cloud import PointCloud
from cloud2grid.core.grid import OCCUPIED, OccupancyGrid
from cloud2grid.io.mapfile import read_map
from cloud2grid.nodes.common import converter_from_params
from cloud2grid.ros.pointcloud2 import decode, encode
from cloud2grid.synthetic import camera_frame, depth_image

LEFT = (1.2, 0.1, 0.0, 1.6, 0.5, 0.5)  # +y = left of the camera = left half of the image
RIGHT = (1.2, -0.5, 0.0, 1.6, -0.1, 0.5)
SCENE = {"height": 0.8, "tilt_deg": 25.0, "wall_x": 3.6, "boxes": (LEFT, RIGHT), "noise": 0.0005}

runner = CliRunner()


#: the kinect preset's fogg looks over the camera's whole range; these tests set the reference's 1.8 m
DEPTH = {"fogg": ["--", "--depth-max", "1.8"], "height": []}


def _write_pcd(cloud: PointCloud, path: Path) -> Path:
    assert cloud.shape is not None
    h, w = cloud.shape
    header = (
        "# .PCD v0.7\nVERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\n"
        f"WIDTH {w}\nHEIGHT {h}\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {w * h}\nDATA binary\n"
    )
    path.write_bytes(header.encode() + cloud.xyz.astype("<f4").tobytes())
    return path


def _box_cells(grid: OccupancyGrid, box: tuple[float, ...], inset: float = 0.06) -> np.ndarray:
    """Values of the cells whose centres lie inside the box footprint shrunk by ``inset`` m."""
    s = grid.spec
    jj, ii = np.mgrid[0 : s.height, 0 : s.width]
    c = s.cell_to_world(np.stack([ii.ravel(), jj.ravel()], axis=1))
    x0, y0, _, x1, y1, _ = box
    inside = (c[:, 0] > x0 + inset) & (c[:, 0] < x1 - inset) & (c[:, 1] > y0 + inset) & (c[:, 1] < y1 - inset)
    return grid.data.reshape(-1)[inside]


def _check(grid: OccupancyGrid, method: str) -> None:
    for name, box in (("left", LEFT), ("right", RIGHT)):
        cells = _box_cells(grid, box)
        assert len(cells) >= 20, name
        assert (cells == OCCUPIED).mean() >= 0.95, (
            f"{method}: {name} box {(cells == OCCUPIED).mean():.2f} occupied"
        )
    if method == "fogg":  # the wall at 3.6 m is beyond the reference's 1.8 m depth filter (set below)
        s = grid.spec
        jj, ii = np.nonzero(grid.data == OCCUPIED)
        x = s.cell_to_world(np.stack([ii, jj], axis=1))[:, 0]
        assert x.max() < 2.0, f"fogg mapped something {x.max():.2f} m ahead (the wall is at 3.6 m)"


@pytest.mark.parametrize("method", ["fogg", "height"])
def test_organized_pcd_in_the_optical_frame(tmp_path: Path, method: str) -> None:
    pcd = _write_pcd(camera_frame("camera_depth_optical_frame", **SCENE), tmp_path / "frame.pcd")
    out = tmp_path / "m.yaml"
    res = runner.invoke(
        app, ["convert", str(pcd), "--preset", "kinect", "-m", method, "-o", str(out), *DEPTH[method]]
    )
    assert res.exit_code == 0, res.output
    assert "frame: optical" in res.stdout and "aligned to the floor" in res.stdout
    _check(read_map(out), method)


@pytest.mark.parametrize("method", ["fogg", "height"])
def test_depth_image(tmp_path: Path, method: str) -> None:
    png = tmp_path / "depth.png"
    assert cv2.imwrite(str(png), depth_image(**SCENE))
    out = tmp_path / "m.yaml"
    res = runner.invoke(
        app, ["convert", str(png), "--preset", "kinect", "-m", method, "-o", str(out), *DEPTH[method]]
    )
    assert res.exit_code == 0, res.output
    _check(read_map(out), method)


@pytest.mark.parametrize("method", ["fogg", "height"])
def test_pointcloud2_as_bags_and_nodes_receive_it(method: str) -> None:
    cam = camera_frame("camera_depth_optical_frame", **SCENE)
    p = encode(cam)
    msg = types.SimpleNamespace(
        header=types.SimpleNamespace(frame_id=cam.frame_id, stamp=types.SimpleNamespace(sec=1, nanosec=0)),
        height=p.height, width=p.width, fields=p.fields, is_bigendian=p.is_bigendian,
        point_step=p.point_step, row_step=p.row_step, data=p.data, is_dense=p.is_dense,
    )  # fmt: skip
    extra = {"depth_max": 1.8} if method == "fogg" else {}
    converter, warnings = converter_from_params({"method": method, "preset": "kinect", **extra})
    assert warnings == []
    result = converter.run(decode(msg))
    assert result.preparation.convention == "optical" and result.preparation.aligned
    _check(result.grid, method)


def test_prepared_sensor_pose_looks_forward() -> None:
    """After preparation the sensor pose has body axes: its x column is the viewing direction."""
    converter, _ = converter_from_params({"method": "fogg", "frame": "optical"})
    cloud, _prep = converter.prepare(camera_frame("cam", **SCENE))
    assert cloud.sensor_pose is not None
    np.testing.assert_allclose(cloud.sensor_pose[:3, 0], [1.0, 0.0, 0.0], atol=1e-9)
