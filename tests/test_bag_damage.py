"""Damaged bags and bad messages (issue 13 item 5): a bad message is skipped with a warning that
names its index and stamp, the rest converts, the summary counts the skipped ones and the exit
code says so; a bag damaged before its first cloud is a damaged bag, not a missing topic."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from typer.testing import CliRunner

from cloud2grid import PointCloud
from cloud2grid.cli import app
from cloud2grid.core.errors import ConfigError, CorruptFileError, InputError
from cloud2grid.io.mapfile import read_map
from cloud2grid.pipelines.bag import convert_bag
from cloud2grid.ros.bag import BagSelection
from tests.bagutil import pc2, typestore, write_bag

pytest.importorskip("rosbags")

runner = CliRunner()
SEC = 10**9


def _scan(seed: int) -> PointCloud:
    rng = np.random.default_rng(seed)
    xyz = np.c_[rng.uniform(-3, 3, 400), rng.uniform(-3, 3, 400), rng.uniform(0, 1, 400)]
    return PointCloud(xyz.astype(np.float32), frame_id="lidar")


def _bad_bag(path: Path, ros1: bool) -> Path:
    """Eight messages: good ones at 0, 1, 4, 7 and, between them, each kind of bad message."""
    ts = typestore(ros1)
    ser = ts.serialize_ros1 if ros1 else ts.serialize_cdr
    good = [pc2(ts, ros1, _scan(k), SEC + k * SEC // 10) for k in range(8)]
    msgs: list[Any] = list(good)
    msgs[2] = pc2(
        ts, ros1, PointCloud(np.full((40, 3), np.nan, np.float32), frame_id="lidar"), SEC + 2 * SEC // 10
    )
    msgs[3] = replace(good[3], width=0, row_step=0, data=np.zeros(0, np.uint8))  # zero width
    msgs[5] = replace(good[5], fields=[f for f in good[5].fields if f.name != "x"])  # no x field
    raw: list[bytes] = [bytes(ser(m, "sensor_msgs/msg/PointCloud2")) for m in msgs]
    raw[6] = raw[6][:40]  # a message cut short: it does not deserialize
    if ros1:
        from rosbags.rosbag1 import Writer as Writer1

        writer: Any = Writer1(path)
    else:
        from rosbags.rosbag2 import Writer as Writer2

        writer = Writer2(path, version=9)
    with writer:
        conn = writer.add_connection("/points", "sensor_msgs/msg/PointCloud2", typestore=ts)
        for k, data in enumerate(raw):
            writer.write(conn, SEC + k * SEC // 10, data)
    return path


@pytest.mark.parametrize("ros1", [True, False])
def test_bad_messages_are_skipped_and_named(tmp_path: Path, ros1: bool) -> None:
    bag = _bad_bag(tmp_path / ("bad.bag" if ros1 else "bad"), ros1)
    res = convert_bag(bag, tmp_path / "out", BagSelection("/points"), params={"resolution": 0.1})
    assert res.frames == 4
    assert [s.index for s in res.skipped] == [2, 3, 5, 6]
    reasons = {s.index: s.reason for s in res.skipped}
    assert reasons[2] == "all 40 points of the PointCloud2 are NaN or infinite"
    assert reasons[3] == "the PointCloud2 holds no points (0 x 1)"
    assert reasons[5] == "PointCloud2 has no x field (fields: y, z)"
    assert "cannot deserialize" in reasons[6]
    assert res.skipped[1].describe().startswith("message 3 (stamp 1.300000000 s): ")
    assert read_map(tmp_path / "out" / "map.yaml").data.size > 0


def test_cli_warns_per_skipped_message_counts_them_and_exits_3(tmp_path: Path) -> None:
    bag = _bad_bag(tmp_path / "bad.bag", True)
    out = tmp_path / "out"
    res = runner.invoke(app, ["bag", str(bag), "-t", "/points", "-o", str(out), "-r", "0.1"])
    assert res.exit_code == 3, res.output
    for k, stamp in ((2, "1.200000000"), (3, "1.300000000"), (5, "1.500000000"), (6, "1.600000000")):
        assert f"warning: skipped message {k} (stamp {stamp} s): " in res.stderr
    assert "4 frames from /points, 4 skipped" in res.stdout
    assert "bad.bag: 4 of 8 selected messages were skipped" in res.stderr
    assert (out / "map.yaml").is_file() and (out / "bad_grid.bag").is_file()  # the rest was converted
    assert "Traceback" not in res.output


def test_all_messages_bad_is_an_error_with_the_first_reason(tmp_path: Path) -> None:
    bag = write_bag(
        tmp_path / "nan.bag",
        [(SEC + k, PointCloud(np.full((5, 3), np.nan, np.float32), frame_id="lidar")) for k in range(3)],
        ros1=True,
    )
    with pytest.raises(
        InputError, match=r"none of the 3 selected messages could be converted; the first, message 0"
    ):
        convert_bag(bag, tmp_path / "o", BagSelection("/points"))
    assert not (tmp_path / "o" / "map.yaml").exists()


def _good(tmp_path: Path) -> Path:
    return write_bag(tmp_path / "good.bag", [(SEC + k * SEC // 10, _scan(k)) for k in range(6)], ros1=True)


def test_bag_damaged_in_its_first_kilobytes_is_a_damaged_bag(tmp_path: Path) -> None:
    raw = _good(tmp_path).read_bytes()
    (tmp_path / "cut.bag").write_bytes(raw[:1000])
    head = bytearray(raw)
    op = head.find(b"op=\x05")  # the first chunk record's header
    head[op + 4 : op + 40] = b"\xff" * 36
    (tmp_path / "chunk.bag").write_bytes(bytes(head))
    for name in ("cut.bag", "chunk.bag"):
        res = runner.invoke(app, ["bag", str(tmp_path / name), "-t", "/points", "-o", str(tmp_path / "o")])
        assert res.exit_code == 3, res.output
        assert f"{name}: damaged bag:" in res.stderr and "no PointCloud2 topic" not in res.stderr
        with pytest.raises(CorruptFileError, match="damaged bag"):
            convert_bag(tmp_path / name, tmp_path / "o", BagSelection("/points"))


def test_window_must_be_sensible(tmp_path: Path) -> None:
    bag = _good(tmp_path)
    with pytest.raises(ConfigError, match=r"--end 1 s is not after --start 10 s"):
        BagSelection("/points", start=10, end=1)
    with pytest.raises(ConfigError, match="finite"):
        BagSelection("/points", start=float("nan"))
    res = runner.invoke(
        app, ["bag", str(bag), "-t", "/points", "--start", "10", "--end", "1", "-o", str(tmp_path / "o")]
    )
    assert res.exit_code == 2 and "is not after --start" in res.stderr
    res = runner.invoke(app, ["bag", str(bag), "-t", "/points", "--start", "100", "-o", str(tmp_path / "o")])
    assert res.exit_code == 3 and "no message of /points in 100 s to the end" in res.stderr
    assert not (tmp_path / "o" / "map.yaml").exists()


def test_output_bag_never_replaces_a_special_file(tmp_path: Path) -> None:
    import os
    import stat

    bag = _good(tmp_path)
    out = tmp_path / "out"
    out.mkdir()
    os.mkfifo(out / "good_grid.bag")  # where the output bag goes
    res = runner.invoke(app, ["bag", str(bag), "-t", "/points", "-o", str(out), "-r", "0.1"])
    assert res.exit_code == 4, res.output
    assert "the target is a FIFO" in res.stderr
    assert stat.S_ISFIFO(os.lstat(out / "good_grid.bag").st_mode)
    assert not (out / "map.yaml").exists()  # nothing written
