"""`cloud2grid bag` end to end on bags the tests write, and on the real Luminar bag."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from typer.testing import CliRunner

from cloud2grid import PointCloud
from cloud2grid.cli import app
from cloud2grid.io.mapfile import read_map
from tests.bagutil import write_bag
from tests.conftest import SHARED
from tests.scenes import plane_xy

SEC = 1_000_000_000
runner = CliRunner()


def _scan(x0: float, post: bool) -> PointCloud:
    parts = [plane_xy(x0, x0 + 1.0, 0.0, 1.0, 0.0)]
    if post:
        parts.append(plane_xy(x0 + 0.4, x0 + 0.5, 0.4, 0.5, 0.5))
    return PointCloud(np.concatenate(parts), frame_id="lidar")


def _bag(tmp_path: Path, ros1: bool) -> Path:
    # the robot drives 1 m along x over 1 s; the lidar sees 1 x 1 m of floor ahead of it
    clouds = [(10 * SEC + k * SEC // 4, _scan(0.0, post=k == 0)) for k in range(5)]
    return write_bag(
        tmp_path / ("drive.bag" if ros1 else "drive"), clouds, ros1=ros1,
        static=[("base_link", "lidar", (0.0, 0.0, 0.0), 0.0)],
        dynamic=[(10 * SEC, "odom", "base_link", (0.0, 0.0, 0.0), 0.0), (11 * SEC, "odom", "base_link", (1.0, 0.0, 0.0), 0.0)],
    )  # fmt: skip


@pytest.mark.parametrize("ros1", [True, False], ids=["ros1", "ros2"])
def test_bag_accumulate_in_odom_with_output_bag(tmp_path: Path, ros1: bool) -> None:
    bag = _bag(tmp_path, ros1)
    out = tmp_path / "out"
    res = runner.invoke(
        app,
        ["bag", str(bag), "--topic", "/points", "-o", str(out), "--frame", "odom", "--accumulate", "-r", "0.1",
         "--frame-pngs", "--compression", "bz2" if ros1 else "none"],
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    grid = read_map(out / "map.yaml")
    # 1 m of floor swept over 1 m of travel: 2 m of free floor; the post seen once stays occupied
    assert (grid.spec.origin_x, grid.spec.width, grid.spec.height) == (0.0, 20, 10)
    assert grid.data[4, 4] == 100
    assert np.count_nonzero(grid.data == 100) == 1 and np.count_nonzero(grid.data == -1) == 0
    assert len(list((out / "frames").glob("frame_*.png"))) == 5
    out_bag = out / ("drive_grid.bag" if ros1 else "drive_grid")
    with AnyReader([out_bag]) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
    assert counts == {"/grid": 5, "/labelled_points": 5}
    assert "5 frames from /points" in res.stdout


def test_bag_without_or_with_wrong_topic_lists_topics(tmp_path: Path) -> None:
    bag = _bag(tmp_path, ros1=True)
    for args in ([], ["--topic", "/nope"]):
        res = runner.invoke(app, ["bag", str(bag), "-o", str(tmp_path / "o"), *args])
        assert res.exit_code == 2, res.output
        assert "/points  (5 messages)" in res.stderr
    assert not (tmp_path / "o").exists()


def test_truncated_bag_converts_readable_part_then_fails(tmp_path: Path) -> None:
    bag = write_bag(
        tmp_path / "t.bag", [(SEC + k * SEC // 10, _scan(0.0, post=True)) for k in range(20)], ros1=True
    )
    data = bag.read_bytes()
    cut = tmp_path / "cut.bag"
    cut.write_bytes(data[: len(data) * 2 // 3])
    out = tmp_path / "out"
    res = runner.invoke(app, ["bag", str(cut), "--topic", "/points", "-o", str(out), "-r", "0.1"])
    assert res.exit_code == 3, res.output
    assert "cut.bag: bag index is damaged" in res.stderr and "Traceback" not in res.output
    assert read_map(out / "map.yaml").data[4, 4] == 100
    assert (out / "cut_grid.bag").exists()
    assert not list(out.glob(".*tmp*"))


@pytest.mark.shared
def test_real_luminar_bag(tmp_path: Path) -> None:
    bag = SHARED / "bags" / "embag_test_luminar.bag"
    if not bag.exists():
        pytest.skip("../shared/data not present")
    out = tmp_path / "lum"
    res = runner.invoke(
        app, ["bag", str(bag), "--topic", "/luminar_pointcloud", "-o", str(out), "-r", "0.5", "--ground-z", "-3.2",
              "--max-range", "80", "--accumulate"],
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    grid = read_map(out / "map.yaml")
    c = grid.counts()
    assert c["free"] > 1000 and c["occupied"] > 100
    with AnyReader([out / "embag_test_luminar_grid.bag"]) as reader:
        assert {c.topic: c.msgcount for c in reader.connections} == {"/grid": 5, "/labelled_points": 5}


def test_bare_mcap_input_gives_mcap_output(tmp_path: Path) -> None:
    from rosbags.rosbag2 import StoragePlugin
    from rosbags.rosbag2 import Writer as Writer2

    from tests.bagutil import pc2, typestore

    ts = typestore(ros1=False)
    d = tmp_path / "rec"
    with Writer2(d, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        c = w.add_connection("/points", "sensor_msgs/msg/PointCloud2", typestore=ts)
        for k in range(3):
            w.write(
                c,
                SEC + k,
                ts.serialize_cdr(pc2(ts, False, _scan(0.0, True), SEC + k), "sensor_msgs/msg/PointCloud2"),
            )
    mcap = next(d.glob("*.mcap"))
    out = tmp_path / "o"
    res = runner.invoke(app, ["bag", str(mcap), "-t", "/points", "-o", str(out), "-r", "0.1"])
    assert res.exit_code == 0, res.output
    out_bag = out / "rec_grid"
    assert (out_bag / "rec_grid.mcap").exists()
    with AnyReader([out_bag / "rec_grid.mcap"]) as reader:
        assert {c.topic: c.msgcount for c in reader.connections} == {"/grid": 3, "/labelled_points": 3}


def test_ros1_output_bag_is_readable_by_ros_tools(tmp_path: Path) -> None:
    """The output .bag opens with ROS's own rosbag (Debian python3-rosbag), BZ2 included."""
    import shutil
    import subprocess

    if shutil.which("rosbag") is None:
        pytest.skip("ROS 1 rosbag tool not installed")
    bag = _bag(tmp_path, ros1=True)
    for compression in ("none", "bz2"):
        out = tmp_path / compression
        res = runner.invoke(
            app, ["bag", str(bag), "-t", "/points", "-o", str(out), "--compression", compression]
        )
        assert res.exit_code == 0, res.output
        info = subprocess.run(
            ["rosbag", "info", "--yaml", str(out / "drive_grid.bag")], capture_output=True, text=True
        )
        assert info.returncode == 0, info.stderr
        assert "topic: /grid" in info.stdout and "topic: /labelled_points" in info.stdout
        assert "nav_msgs/OccupancyGrid" in info.stdout and "messages: 5" in info.stdout
        assert ("bz2" in info.stdout) == (compression == "bz2")


def test_bag_applies_the_config_files_input_keys_as_convert_does(tmp_path: Path) -> None:
    """One config model for every entry point: a config's sensor_pose moves bag clouds exactly as
    it moves a file given to convert (the floor 0.5 m below a sensor raised 0.5 m lands at z = 0)."""
    clouds = [
        (
            10 * SEC,
            PointCloud(
                np.concatenate([plane_xy(0, 1, 0, 1, -0.5), plane_xy(0.4, 0.5, 0.4, 0.5, 0.0)]),
                frame_id="lidar",
            ),
        )
    ]
    bag = write_bag(tmp_path / "one.bag", clouds, ros1=True)
    cfg = tmp_path / "c.yaml"
    cfg.write_text("method: height\nsensor_pose: [0, 0, 0.5, 0, 0, 0]\nresolution: 0.1\n")
    res = runner.invoke(
        app, ["bag", str(bag), "-t", "/points", "-c", str(cfg), "-o", str(tmp_path / "b"), "--no-out-bag"]
    )
    assert res.exit_code == 0, res.output
    np.save(tmp_path / "one.npy", clouds[0][1].xyz)
    res = runner.invoke(
        app, ["convert", str(tmp_path / "one.npy"), "-c", str(cfg), "-o", str(tmp_path / "c" / "m.yaml")]
    )
    assert res.exit_code == 0, res.output
    from_bag, from_file = read_map(tmp_path / "b" / "map.yaml"), read_map(tmp_path / "c" / "m.yaml")
    np.testing.assert_array_equal(from_bag.data, from_file.data)
    assert (from_bag.data == 100).sum() == 1 and (from_bag.data == 0).sum() > 50  # the post on a free floor


def test_frame_on_a_bag_without_tf_is_a_typed_error_naming_the_frames(tmp_path: Path) -> None:
    bag = write_bag(tmp_path / "notf.bag", [(10 * SEC, _scan(0.0, post=True))], ros1=True)
    res = runner.invoke(app, ["bag", str(bag), "-t", "/points", "--frame", "odom", "-o", str(tmp_path / "o")])
    assert res.exit_code == 3, res.output
    assert "'lidar'" in res.stderr and "'odom'" in res.stderr and "Traceback" not in res.output
