"""PointCloud2 decoding/encoding against messages built with rosbags' type store."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from rosbags.typesys import Stores, get_typestore

from cloud2grid import PointCloud
from cloud2grid.core.errors import CorruptFileError, MissingFieldsError
from cloud2grid.ros.pointcloud2 import DATATYPES, decode, encode
from tests.conftest import SHARED

TS = get_typestore(Stores.ROS2_HUMBLE)
PC2 = TS.types["sensor_msgs/msg/PointCloud2"]
PF = TS.types["sensor_msgs/msg/PointField"]
HEADER = TS.types["std_msgs/msg/Header"]
TIME = TS.types["builtin_interfaces/msg/Time"]


def _msg(points: np.ndarray, fields: list[tuple[str, int, int, int]], *, height: int = 1, row_pad: int = 0,
         big: bool = False, dense: bool = True) -> Any:  # fmt: skip
    step = points.dtype.itemsize
    width = points.size // height
    rows = points.reshape(height, width).view(np.uint8).reshape(height, width * step)
    data = np.concatenate([rows, np.zeros((height, row_pad), np.uint8)], axis=1).reshape(-1)
    return PC2(
        header=HEADER(stamp=TIME(sec=12, nanosec=345), frame_id="lidar"),
        height=height, width=width,
        fields=[PF(name=n, offset=o, datatype=d, count=c) for n, o, d, c in fields],
        is_bigendian=big, point_step=step, row_step=width * step + row_pad,
        data=data, is_dense=dense,
    )  # fmt: skip


def test_every_datatype_with_padding_and_byte_order() -> None:
    for big in (False, True):
        o = ">" if big else "<"
        dt = np.dtype({
            "names": ["x", "y", "z", "i8", "u8", "i16", "u16", "i32", "u32", "f64"],
            "formats": [o + "f4", o + "f4", o + "f4", "i1", "u1", o + "i2", o + "u2", o + "i4", o + "u4", o + "f8"],
            "offsets": [0, 4, 8, 16, 17, 18, 20, 24, 28, 32],
            "itemsize": 48,
        })  # fmt: skip
        pts = np.zeros(5, dt)
        pts["x"], pts["y"], pts["z"] = np.arange(5), -np.arange(5), 0.5
        for name in dt.names[3:]:
            pts[name] = np.arange(5) - (2 if name.startswith("i") else 0)
        codes = [7, 7, 7, 1, 2, 3, 4, 5, 6, 8]
        msg = _msg(pts, [(n, dt.fields[n][1], c, 1) for n, c in zip(dt.names, codes, strict=True)], big=big)
        cloud = decode(msg)
        np.testing.assert_array_equal(cloud.xyz[:, 0], np.arange(5))
        np.testing.assert_array_equal(cloud.xyz[:, 1], -np.arange(5))
        for name, code in zip(dt.names[3:], codes[3:], strict=True):
            assert cloud.fields[name].dtype == DATATYPES[code].newbyteorder("=")
            np.testing.assert_array_equal(cloud.fields[name], pts[name])
        assert cloud.frame_id == "lidar" and cloud.stamp_ns == 12_000_000_345


def test_organized_with_row_padding_and_nans() -> None:
    dt = np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("rgb", "<f4")])
    pts = np.zeros(6, dt)
    pts["x"] = np.arange(6)
    pts["x"][4] = np.nan
    msg = _msg(pts, [("x", 0, 7, 1), ("y", 4, 7, 1), ("z", 8, 7, 1), ("rgb", 12, 7, 1)], height=2, row_pad=8,
               dense=False)  # fmt: skip
    cloud = decode(msg)
    assert cloud.shape == (2, 3)
    assert np.isnan(cloud.xyz[4, 0]) and cloud.xyz[5, 0] == 5
    assert cloud.fields["rgb"].dtype == np.float32


def test_count_greater_than_one_field() -> None:
    dt = np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("normal", "<f4", (3,))])
    pts = np.zeros(2, dt)
    pts["normal"] = [[0, 0, 1], [1, 0, 0]]
    cloud = decode(_msg(pts, [("x", 0, 7, 1), ("y", 4, 7, 1), ("z", 8, 7, 1), ("normal", 12, 7, 3)]))
    np.testing.assert_array_equal(cloud.fields["normal"], pts["normal"])


def test_malformed_messages_raise_typed_errors() -> None:
    dt = np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4")])
    msg = _msg(np.zeros(4, dt), [("x", 0, 7, 1), ("y", 4, 7, 1), ("z", 8, 7, 1)])
    short = PC2(header=msg.header, height=1, width=4, fields=msg.fields, is_bigendian=False, point_step=12,
                row_step=48, data=msg.data[:40], is_dense=True)  # fmt: skip
    with pytest.raises(CorruptFileError, match="holds 40 bytes but 1 x 4 points of 12 bytes"):
        decode(short)
    no_z = _msg(np.zeros(4, dt), [("x", 0, 7, 1), ("y", 4, 7, 1)])
    with pytest.raises(MissingFieldsError, match=r"no z field \(fields: x, y\)"):
        decode(no_z)


def test_encode_round_trip_through_cdr_and_ros1() -> None:
    rng = np.random.default_rng(0)
    xyz = rng.normal(size=(12, 3)).astype(np.float32)
    xyz[3] = np.nan
    cloud = PointCloud(xyz, {"intensity": rng.random(12).astype(np.float32), "ring": np.arange(12, dtype=np.uint16)},
                       shape=(3, 4), frame_id="base")  # fmt: skip
    labels = np.arange(12, dtype=np.uint8) % 3
    payload = encode(cloud, {"label": labels, "cluster": np.arange(12, dtype=np.int32) - 1})
    for store in (Stores.ROS2_HUMBLE, Stores.ROS1_NOETIC):
        ts = get_typestore(store)
        hdr = ts.types["std_msgs/msg/Header"]
        t = ts.types["builtin_interfaces/msg/Time"](sec=1, nanosec=2)
        header = (
            hdr(seq=0, stamp=t, frame_id="base")
            if store == Stores.ROS1_NOETIC
            else hdr(stamp=t, frame_id="base")
        )
        pf = ts.types["sensor_msgs/msg/PointField"]
        msg = ts.types["sensor_msgs/msg/PointCloud2"](
            header=header, height=payload.height, width=payload.width,
            fields=[pf(name=f.name, offset=f.offset, datatype=f.datatype, count=f.count) for f in payload.fields],
            is_bigendian=payload.is_bigendian, point_step=payload.point_step, row_step=payload.row_step,
            data=np.frombuffer(payload.data, np.uint8), is_dense=payload.is_dense,
        )  # fmt: skip
        if store == Stores.ROS1_NOETIC:
            raw = ts.serialize_ros1(msg, "sensor_msgs/msg/PointCloud2")
            back = ts.deserialize_ros1(raw, "sensor_msgs/msg/PointCloud2")
        else:
            raw = ts.serialize_cdr(msg, "sensor_msgs/msg/PointCloud2")
            back = ts.deserialize_cdr(raw, "sensor_msgs/msg/PointCloud2")
        out = decode(back)
        assert out.shape == (3, 4) and not payload.is_dense
        np.testing.assert_array_equal(out.xyz, cloud.xyz)
        np.testing.assert_array_equal(out.fields["label"], labels)
        np.testing.assert_array_equal(out.fields["ring"], cloud.fields["ring"])
        assert out.fields["cluster"].dtype == np.int32


@pytest.mark.shared
def test_real_luminar_bag_messages() -> None:
    bag = SHARED / "bags" / "embag_test_luminar.bag"
    if not bag.exists():
        pytest.skip("../shared/data not present")
    from rosbags.highlevel import AnyReader

    counts = []
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS1_NOETIC)) as reader:
        conns = [c for c in reader.connections if c.topic == "/luminar_pointcloud"]
        for conn, _t, raw in reader.messages(connections=conns):
            cloud = decode(reader.deserialize(raw, conn.msgtype))
            counts.append(len(cloud))
            assert cloud.frame_id == "luminar_lidar"
            assert set(cloud.fields) == {"intensity", "time_sec", "time_nsec", "laser_id"}
    assert counts == [35707, 36055, 36267, 36457, 36336]
    lo, hi = cloud.bounds()
    np.testing.assert_allclose(lo, [-210.477, 6.938, -17.583], atol=1e-3)
    np.testing.assert_allclose(hi, [198.332, 248.669, 6.936], atol=1e-3)
