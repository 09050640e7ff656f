"""Bag reading, frames, accumulation and output bags, on bags the tests write with rosbags."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from rosbags.highlevel import AnyReader

from cloud2grid import GridSpec, OccupancyGrid, PointCloud
from cloud2grid.core.errors import CorruptFileError, InputError
from cloud2grid.core.grid import merge_grids
from cloud2grid.pipelines.convert import convert
from cloud2grid.ros.bag import BagSelection, GridBagWriter, pointcloud_topics, read_frames
from cloud2grid.ros.pointcloud2 import decode
from tests.bagutil import write_bag
from tests.scenes import plane_xy

SEC = 1_000_000_000


def _frame(x0: float) -> PointCloud:
    floor = plane_xy(x0, x0 + 1.0, 0.0, 1.0, 0.0)
    post = plane_xy(x0 + 0.4, x0 + 0.5, 0.4, 0.5, 0.5)
    return PointCloud(np.concatenate([floor, post]), frame_id="lidar")


@pytest.fixture(params=[True, False], ids=["ros1", "ros2"])
def bag(request: pytest.FixtureRequest, tmp_path: Path) -> tuple[Path, bool]:
    ros1 = bool(request.param)
    path = tmp_path / ("in.bag" if ros1 else "in_ros2")
    clouds = [(10 * SEC + k * SEC // 10, _frame(0.0)) for k in range(6)]
    write_bag(
        path, clouds, ros1=ros1,
        static=[("base_link", "lidar", (1.0, 0.0, 0.0), 0.0)],
        dynamic=[(10 * SEC, "odom", "base_link", (0.0, 0.0, 0.0), 0.0), (11 * SEC, "odom", "base_link", (1.0, 0.0, 0.0), 0.0)],
    )  # fmt: skip
    return path, ros1


def test_topics_every_window_and_tf(bag: tuple[Path, bool]) -> None:
    path, _ = bag
    assert pointcloud_topics(path) == {"/points": 6}
    frames = list(read_frames(path, BagSelection("/points", every=2)))
    assert [f.index for f in frames] == [0, 2, 4]
    frames = list(read_frames(path, BagSelection("/points", start=0.15, end=0.35)))
    assert [f.index for f in frames] == [0, 1]  # indices count from the window's first message
    assert [f.stamp_ns for f in frames] == [10 * SEC + 2 * SEC // 10, 10 * SEC + 3 * SEC // 10]
    frames = list(read_frames(path, BagSelection("/points", target_frame="odom")))
    # lidar is 1 m ahead of base_link (static); base_link moves 0 → 1 m over 1 s (dynamic, interpolated)
    for f in frames:
        shift = 1.0 + (f.stamp_ns - 10 * SEC) / SEC
        lo, _ = f.cloud.bounds()
        assert lo[0] == pytest.approx(0.005 + shift, abs=1e-5)
        assert f.cloud.frame_id == "odom"
        assert f.cloud.sensor_origin is not None and f.cloud.sensor_origin[0] == pytest.approx(shift)


def test_wrong_topic_lists_pointcloud_topics(bag: tuple[Path, bool]) -> None:
    path, _ = bag
    with pytest.raises(
        InputError, match=r"no PointCloud2 topic '/nope'; PointCloud2 topics: /points \(6 messages\)"
    ):
        list(read_frames(path, BagSelection("/nope")))


def test_missing_transform_names_both_frames(bag: tuple[Path, bool]) -> None:
    path, _ = bag
    frames = list(read_frames(path, BagSelection("/points", target_frame="map")))
    assert frames and all(f.cloud is None for f in frames)  # each message skipped, with the reason
    assert all(re.search(r"from 'lidar' to 'map'", f.skipped or "") for f in frames)


def test_truncated_ros1_bag_yields_readable_part(tmp_path: Path) -> None:
    path = write_bag(tmp_path / "t.bag", [(SEC + k, _frame(0.0)) for k in range(20)], ros1=True)
    data = path.read_bytes()
    cut = tmp_path / "cut.bag"
    cut.write_bytes(data[: len(data) * 2 // 3])
    got: list[int] = []
    with pytest.raises(
        CorruptFileError, match=r"cut\.bag: bag index is damaged .* recovered (\d+) messages"
    ) as info:
        for f in read_frames(cut, BagSelection("/points")):
            got.append(f.index)
    assert 5 <= len(got) < 20
    assert got == list(range(len(got)))
    assert f"recovered {len(got)} messages" in str(info.value)


def test_merge_grids_occupied_wins_unknown_only_unseen() -> None:
    a = OccupancyGrid(GridSpec(0.5, 2, 1, 0.0, 0.0), np.array([[0, 100]], np.int8))
    b = OccupancyGrid(GridSpec(0.5, 2, 2, 0.5, 0.0), np.array([[0, -1], [-1, 0]], np.int8))
    m = merge_grids(merge_grids(None, a), b)
    assert (m.spec.origin_x, m.spec.width, m.spec.height) == (0.0, 3, 2)
    np.testing.assert_array_equal(m.data, [[0, 100, -1], [-1, -1, 0]])


@pytest.mark.parametrize("ros1", [True, False], ids=["ros1", "ros2"])
def test_grid_bag_writer_round_trip(tmp_path: Path, ros1: bool) -> None:
    cloud = _frame(0.0)
    grid = convert(cloud, "height", resolution=0.1)
    out = tmp_path / ("out.bag" if ros1 else "out_ros2")
    with GridBagWriter(out, ros1=ros1, compression="bz2" if ros1 else "none") as w:
        w.write(5 * SEC, grid, cloud)
        w.write(6 * SEC, grid, cloud)
        final = w.commit()
    assert final == out and out.exists() and not (tmp_path / f".{out.name}.tmp").exists()
    if not ros1:
        assert (out / "out_ros2.mcap").exists()
    with AnyReader([out]) as reader:
        topics = {c.topic: c.msgtype for c in reader.connections}
        assert topics == {
            "/grid": "nav_msgs/msg/OccupancyGrid",
            "/labelled_points": "sensor_msgs/msg/PointCloud2",
        }
        stamps = []
        for conn, t, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)
            stamps.append(t)
            if conn.topic == "/grid":
                assert (msg.info.width, msg.info.height) == (grid.spec.width, grid.spec.height)
                assert msg.info.resolution == pytest.approx(0.1)
                np.testing.assert_array_equal(np.asarray(msg.data, np.int8), grid.flat_data())
            else:
                back = decode(msg)
                np.testing.assert_array_equal(back.fields["label"], grid.point_labels)
        assert sorted(set(stamps)) == [5 * SEC, 6 * SEC]
