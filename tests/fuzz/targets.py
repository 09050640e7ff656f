"""What the fuzzer feeds and calls: seed inputs per format and the library entry point for each.

A ``Target`` holds seeds (small real files from tests/data, or files written by the library's
own writers for formats tests/data has no example of: map files, grid archives, configs,
camera_info) and a ``call`` that reads the (mutated) input the way the CLI does. A call may
return anything or raise a ``Cloud2GridError``; every other exception, a hang, a crash or an
allocation beyond the worker's memory limit is a failure.

Self-test targets (``selftest-*``) misbehave on purpose so that the harness itself is tested.
"""

from __future__ import annotations

import os
import signal
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np

DATA = Path(__file__).resolve().parents[1] / "data"


@dataclass(frozen=True)
class Seed:
    """One seed input: ``files`` written into the case directory, ``main`` the one mutated."""

    name: str
    files: dict[str, bytes]
    main: str
    kind: str
    mutate: str | None = None  # file to mutate when not ``main`` (e.g. a map's image)


@dataclass(frozen=True)
class Target:
    name: str
    seeds: Callable[[], list[Seed]]
    call: Callable[[Path], Any]
    selftest: bool = False
    options: dict[str, Any] = field(default_factory=dict)


def _file(name: str, kind: str) -> Seed:
    return Seed(name, {name: (DATA / name).read_bytes()}, name, kind)


def _check_cloud(cloud: Any) -> None:
    """A successful read must give a consistent cloud (the reader's contract)."""
    from cloud2grid.core.cloud import PointCloud

    assert isinstance(cloud, PointCloud)
    assert cloud.xyz.dtype == np.float32 and cloud.xyz.ndim == 2 and cloud.xyz.shape[1] == 3
    assert len(cloud) > 0 and cloud.n_valid > 0
    for v in cloud.fields.values():
        assert len(v) == len(cloud)


def _read(**options: Any) -> Callable[[Path], Any]:
    def call(path: Path) -> Any:
        from cloud2grid.io.readers import read_cloud

        cloud = read_cloud(path, **options)
        _check_cloud(cloud)
        return cloud

    return call


# --------------------------------------------------------------------------- generated seeds


def _grid() -> Any:
    from cloud2grid.core.grid import GridSpec, OccupancyGrid

    rng = np.random.default_rng(7)
    data = rng.choice(np.array([-1, 0, 100, 40], dtype=np.int8), size=(30, 40), p=[0.3, 0.4, 0.25, 0.05])
    spec = GridSpec(0.05, 40, 30, -1.0, -0.75, 0.0, "map")
    layers = {"points": rng.random((30, 40)).astype(np.float32)}
    labels = rng.integers(0, 4, 50).astype(np.uint8)
    return OccupancyGrid(spec, data, layers, labels, "height", {"points": 50.0}, {}, {"note": [1, 2]})


@cache
def _map_seeds() -> list[Seed]:
    import tempfile

    from cloud2grid.io.mapfile import write_map

    seeds = []
    grid = _grid()
    with tempfile.TemporaryDirectory() as d:
        for mode, fmt in (("trinary", "pgm"), ("trinary", "png"), ("scale", "png"), ("raw", "pgm")):
            written = write_map(grid, Path(d) / f"{mode}_{fmt}.yaml", mode=mode, image_format=fmt)  # type: ignore[arg-type]
            files = {p.name: p.read_bytes() for p in written}
            image, yaml_name = written[0].name, written[1].name
            kind = "png" if fmt == "png" else "text-header"
            seeds.append(Seed(f"{mode}_{fmt}.yaml", files, yaml_name, "yaml"))
            seeds.append(Seed(f"{mode}_{fmt}.{fmt}", files, yaml_name, kind, mutate=image))
        # a plain (P2) PGM, as some editors save maps
        px = (np.arange(12 * 10) % 256).reshape(10, 12)
        plain = (
            b"P2\n# plain\n12 10\n255\n" + b"\n".join(b" ".join(b"%d" % v for v in row) for row in px) + b"\n"
        )
        yaml_text = b"image: plain.pgm\nresolution: 0.1\norigin: [0.0, 0.0, 0.0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n"
        files = {"plain.pgm": plain, "plain.yaml": yaml_text}
        seeds.append(Seed("plain_p2.pgm", files, "plain.yaml", "text", mutate="plain.pgm"))
    return seeds


@cache
def _npz_seeds() -> list[Seed]:
    from cloud2grid.io.npz import grid_to_npz_bytes

    return [Seed("grid.npz", {"grid.npz": grid_to_npz_bytes(_grid())}, "grid.npz", "zip")]


@cache
def _config_seeds() -> list[Seed]:
    from cloud2grid.frames.presets import get_preset
    from cloud2grid.methods import get_method
    from cloud2grid.pipelines.config import dump_config

    seeds = []
    for method, preset in (
        ("height", None),
        ("slope", None),
        ("fogg", "kinect"),
        ("height", "velodyne_hdl64"),
    ):
        text = dump_config(get_method(method), preset=get_preset(preset) if preset else None)
        name = f"{method}_{preset or 'default'}.yaml"
        seeds.append(Seed(name, {name: text.encode()}, name, "yaml"))
    return seeds


CAMERA_INFO = b"""image_width: 640
image_height: 480
camera_name: depth
camera_matrix:
  rows: 3
  cols: 3
  data: [525.0, 0.0, 319.5, 0.0, 525.0, 239.5, 0.0, 0.0, 1.0]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [0.0, 0.0, 0.0, 0.0, 0.0]
depth_scale: 0.001
"""


def _camera_seeds() -> list[Seed]:
    return [Seed("camera.yaml", {"camera.yaml": CAMERA_INFO}, "camera.yaml", "yaml")]


@cache
def _pgm16_seed() -> Seed:
    """A 16-bit binary PGM depth image (big-endian, as the format says) from the PNG crop."""
    import cv2

    img = cv2.imdecode(np.frombuffer((DATA / "grabber_depth_crop.png").read_bytes(), np.uint8), -1)
    h, w = img.shape
    body = b"P5\n%d %d\n65535\n" % (w, h) + img.astype(">u2").tobytes()
    return Seed("grabber_depth_crop.pgm", {"depth.pgm": body}, "depth.pgm", "text-header")


@cache
def _bag_seeds() -> list[Seed]:
    """Small bags written with rosbags: ROS 1 plain and BZ2, and a bare ROS 2 .mcap."""
    import tempfile

    from cloud2grid.core.cloud import PointCloud
    from tests.bagutil import pc2, typestore

    seeds = []
    rng = np.random.default_rng(3)
    clouds = [
        PointCloud(np.c_[rng.uniform(-2, 2, 60), rng.uniform(-2, 2, 60), rng.uniform(0, 1, 60)].astype(np.float32),
                   frame_id="lidar")
        for _ in range(4)
    ]  # fmt: skip
    with tempfile.TemporaryDirectory() as d:
        for name, ros1, bz2 in (
            ("plain.bag", True, False),
            ("bz2.bag", True, True),
            ("scan.mcap", False, False),
        ):
            ts = typestore(ros1)
            ser = ts.serialize_ros1 if ros1 else ts.serialize_cdr
            path = Path(d) / name
            if ros1:
                from rosbags.rosbag1 import Writer as Writer1

                writer = Writer1(path)
                if bz2:
                    writer.set_compression(Writer1.CompressionFormat.BZ2)
            else:
                from rosbags.rosbag2 import StoragePlugin
                from rosbags.rosbag2 import Writer as Writer2

                writer = Writer2(Path(d) / "mcapdir", version=9, storage_plugin=StoragePlugin.MCAP)
            with writer:
                conn = writer.add_connection("/points", "sensor_msgs/msg/PointCloud2", typestore=ts)
                for k, cloud in enumerate(clouds):
                    stamp = 10**9 + k * 10**8
                    writer.write(
                        conn, stamp, bytes(ser(pc2(ts, ros1, cloud, stamp), "sensor_msgs/msg/PointCloud2"))
                    )
            if not ros1:
                path = next((Path(d) / "mcapdir").glob("*.mcap"))
            seeds.append(Seed(name, {name: path.read_bytes()}, name, "raw"))
    return seeds


# --------------------------------------------------------------------------- calls


def _call_bag(path: Path) -> Any:
    from cloud2grid.ros.bag import BagSelection, pointcloud_topics, read_frames

    topics = pointcloud_topics(path)
    if "/points" not in topics:
        return topics
    return [f.index for f in read_frames(path, BagSelection("/points"))]


def _call_map(path: Path) -> Any:
    from cloud2grid.io.mapfile import read_map

    return read_map(path)


def _call_npz(path: Path) -> Any:
    from cloud2grid.io.npz import read_npz

    return read_npz(path)


def _call_config(path: Path) -> Any:
    from cloud2grid.pipelines.config import resolve_config

    return resolve_config(None, path)


def _call_camera(path: Path) -> Any:
    from cloud2grid.frames.camera import load_camera_info

    return load_camera_info(path)


def _selftest_hang(path: Path) -> Any:
    time.sleep(3600)


def _selftest_crash(path: Path) -> Any:
    os.kill(os.getpid(), signal.SIGABRT)


def _selftest_untyped(path: Path) -> Any:
    raise IndexError("deliberate untyped error")


def _selftest_memory(path: Path) -> Any:
    from cloud2grid.core.errors import CorruptFileError

    try:
        np.ones(1 << 40, dtype=np.uint8)  # 1 TiB: beyond any worker limit
    except MemoryError as exc:
        raise CorruptFileError("too large") from exc


def _selftest_ok(path: Path) -> Any:
    return len(path.read_bytes())


def _seeds(*seeds: tuple[str, str]) -> Callable[[], list[Seed]]:
    return lambda: [_file(n, k) for n, k in seeds]


TARGETS: dict[str, Target] = {
    t.name: t
    for t in (
        Target(
            "pcd",
            _seeds(
                ("fastgicp_sub.pcd", "text-header"),
                ("fastgicp_sub_ascii.pcd", "text-header"),
                ("office1_crop.pcd", "pcd-compressed"),
                ("office1_crop_ascii.pcd", "text-header"),
                ("patchwork_crop.pcd", "pcd-compressed"),
                ("vlp16_sub.pcd", "text-header"),
            ),
            _read(),
        ),
        Target(
            "ply",
            _seeds(
                ("fastgicp_sub_ascii.ply", "text-header"),
                ("fastgicp_sub_le.ply", "text-header"),
                ("office1_crop_rgb_be.ply", "text-header"),
            ),
            _read(),
        ),
        Target("las", _seeds(("autzen_sub.las", "las"), ("nebraska_sub.las", "las")), _read()),
        Target("laz", _seeds(("autzen_sub.laz", "las")), _read()),
        Target(
            "npy",
            _seeds(
                ("fastgicp_sub.npy", "npy"),
                ("vlp16_sub_structured.npy", "npy"),
                ("grabber_crop_xyz.npy", "npy"),
            ),
            _read(),
        ),
        Target("npz", _seeds(("autzen_sub.npz", "zip")), _read()),
        Target(
            "text",
            _seeds(("fastgicp_sub.xyz", "text"), ("vlp16_sub.csv", "text"), ("nebraska_sub.txt", "text")),
            _read(),
        ),
        Target("kitti", _seeds(("fastgicp_sub.bin", "raw")), _read()),
        Target(
            "depth",
            lambda: [
                _file("grabber_depth_crop.png", "png"),
                _file("grabber_depth_crop.tiff", "tiff"),
                _pgm16_seed(),
            ],
            _read(intrinsics="primesense"),
        ),
        Target("map", _map_seeds, _call_map),
        Target("gridnpz", _npz_seeds, _call_npz),
        Target("config", _config_seeds, _call_config),
        Target("camera", _camera_seeds, _call_camera),
        Target("bag", _bag_seeds, _call_bag),
        # the harness's own checks: each of these must be reported as the failure it provokes
        Target("selftest-ok", _seeds(("fastgicp_sub.bin", "raw")), _selftest_ok, selftest=True),
        Target("selftest-hang", _seeds(("fastgicp_sub.bin", "raw")), _selftest_hang, selftest=True),
        Target("selftest-crash", _seeds(("fastgicp_sub.bin", "raw")), _selftest_crash, selftest=True),
        Target("selftest-untyped", _seeds(("fastgicp_sub.bin", "raw")), _selftest_untyped, selftest=True),
        Target("selftest-memory", _seeds(("fastgicp_sub.bin", "raw")), _selftest_memory, selftest=True),
    )
}

DEFAULT_TARGETS = tuple(n for n, t in TARGETS.items() if not t.selftest)


@cache
def seeds_of(name: str) -> tuple[Seed, ...]:
    return tuple(TARGETS[name].seeds())


def case_input(target: str, case: int, master_seed: int) -> tuple[Seed, dict[str, bytes]]:
    """The seed and the (mutated) files of case number ``case`` — the same in every process."""
    import random

    from tests.fuzz.mutators import mutate

    seeds = seeds_of(target)
    seed = seeds[case % len(seeds)]
    rng = random.Random(f"{master_seed}:{target}:{case}")
    files = dict(seed.files)
    victim = seed.mutate or seed.main
    files[victim] = mutate(files[victim], seed.kind, rng)
    return seed, files


def write_case(directory: Path, files: dict[str, bytes]) -> None:
    for name, data in files.items():
        with open(directory / name, "wb") as fh:
            fh.write(data)
