"""Fuser on synthetic sequences with a known world: walls, free interior, unknown unseen space,
moving objects removed, clearing with discarded returns, no-return beams, rolling window, Nav2 round trip."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from cloud2grid.core.cloud import PointCloud
from cloud2grid.core.errors import ConfigError, InputError
from cloud2grid.core.grid import OccupancyGrid
from cloud2grid.fusion import Fuser, FusionParams
from cloud2grid.io.mapfile import read_map
from cloud2grid.pipelines.fuse import write_fused
from cloud2grid.synthetic import (
    Block,
    World,
    footprint,
    laser_frame,
    lidar_frame,
    room_world,
    street_world,
    yaw_pose,
)

RES = 0.1
N = 40


def _room_path(k: int) -> np.ndarray:
    """A wavy path through the room, heading turning slowly."""
    return yaw_pose(1.0 + 6.0 * k / (N - 1), 2.0 + 0.8 * math.sin(k / 5), 0.3, 0.1 * k)


def _fuse_room(world: World, **params: object) -> Fuser:
    f = Fuser({"resolution": RES, **params})
    for k in range(N):
        fr = laser_frame(world, k, _room_path(k), beams=720, range_max=20.0)
        f.insert(fr.cloud, fr.pose, no_return=fr.no_return, range_max=fr.range_max)
    return f


def _centres(g: OccupancyGrid) -> tuple[np.ndarray, np.ndarray]:
    s = g.spec
    return s.origin_x + (np.arange(s.width) + 0.5) * s.resolution, s.origin_y + (
        np.arange(s.height) + 0.5
    ) * s.resolution


def test_room_walls_occupied_interior_free_unseen_unknown() -> None:
    world = room_world()  # inside [0, 8] x [0, 5] + offset, cabinet [4.8, 5.6] x [3.0, 3.8]
    g = _fuse_room(world).grid()
    s = g.spec
    ox, oy = 0.013, 0.017  # the synthetic world's offset
    x0 = s.origin_x + np.arange(s.width) * RES - ox  # cell bounds in room coordinates
    y0 = s.origin_y + np.arange(s.height) * RES - oy
    x1, y1 = x0 + RES, y0 + RES
    cx0, cx1 = np.meshgrid(x0, y0)[0], np.meshgrid(x1, y1)[0]
    cy0, cy1 = np.meshgrid(x0, y0)[1], np.meshgrid(x1, y1)[1]
    along_x = (cx1 > 0.0) & (cx0 < 8.0)
    along_y = (cy1 > 0.0) & (cy0 < 5.0)
    faces = (
        ((cx0 <= 0.0) & (cx1 > 0.0) & along_y)
        | ((cx0 < 8.0) & (cx1 >= 8.0) & along_y)
        | ((cy0 <= 0.0) & (cy1 > 0.0) & along_x)
        | ((cy0 < 5.0) & (cy1 >= 5.0) & along_x)
    )
    assert faces.sum() >= 250
    assert (g.data[faces] == 100).all()  # every cell holding the inner wall surface is occupied
    near_cab = (cx1 > 4.7) & (cx0 < 5.7) & (cy1 > 2.9) & (cy0 < 3.9)
    interior = (cx0 > 0.0) & (cx1 < 8.0) & (cy0 > 0.0) & (cy1 < 5.0) & ~near_cab
    assert (g.data[interior] == 0).mean() > 0.99  # free
    cab_inside = (cx0 >= 4.9) & (cx1 <= 5.5) & (cy0 >= 3.1) & (cy1 <= 3.7)
    assert cab_inside.sum() >= 16
    assert (g.data[cab_inside] == -1).all()  # never seen: unknown, not free
    # nothing behind the walls was observed: the grid ends at the wall faces
    assert x0.min() > -0.2 and x1.max() < 8.2 and y0.min() > -0.2 and y1.max() < 5.2


def _mover_scores(
    static_map: OccupancyGrid, g: OccupancyGrid, mover: Block, frames: int
) -> tuple[int, int, float]:
    """(ghost cells, cells the mover crossed (not its final place), static occupied cells kept)."""
    assert static_map.spec == g.spec
    s = g.spec
    crossed = np.zeros(s.shape, bool)
    for k in range(frames - 1):
        crossed |= footprint([mover], s.resolution, s.shape, (s.origin_x, s.origin_y), k)
    crossed &= ~footprint([mover], s.resolution, s.shape, (s.origin_x, s.origin_y), frames - 1)
    ref_occ = static_map.data == 100
    ghost = (g.data == 100) & ~ref_occ & crossed
    kept = (g.data[ref_occ] != 0).mean()  # static occupied cells not wrongly cleared
    return int(ghost.sum()), int(crossed.sum()), float(kept)


@pytest.mark.parametrize("mode", ["logodds", "strict"])
def test_walking_person_leaves_no_ghost(mode: str) -> None:
    track = tuple((0.0, 3.0 * min(k, 20) / 20) for k in range(N))  # walks 3 m, then stands still
    person = Block(2.013, 1.017, 2.413, 1.417, 0.0, 1.8, track)
    still = room_world()
    moving = room_world()
    moving.movers.append(person)
    reserve = (-1.0, -1.0, 9.0, 6.0)
    a = _fuse_room(still, dynamic=mode)
    b = _fuse_room(moving, dynamic=mode)
    for f in (a, b):
        f.reserve(*reserve)
    ref, g = a.grid(), b.grid()
    ga, gb = ref.spec, g.spec
    # both crop to the walls: the same geometry
    assert (ga.origin_x, ga.origin_y, ga.shape) == (gb.origin_x, gb.origin_y, gb.shape)
    ghost, crossed, kept = _mover_scores(ref, g, person, N)
    assert crossed > 50
    assert ghost <= 0.01 * crossed
    assert kept >= 0.99


@pytest.mark.parametrize("mode", ["logodds", "strict"])
def test_driving_car_leaves_no_ghost_3d(mode: str) -> None:
    frames = 30
    car = Block(10.013, -3.583, 14.413, -1.783, 0.0, 1.6, tuple((1.2 * k, 0.0) for k in range(frames)))
    grids = []
    for movers in ([], [car]):
        world = street_world(length=60.0)
        world.movers.extend(movers)
        f = Fuser({"resolution": 0.2, "dynamic": mode, "clear_band": (0.1, 2.0)}, "height", {"ground_z": 0.0})
        f.reserve(-30.0, -30.0, 110.0, 30.0)
        for k in range(frames):
            fr = lidar_frame(
                world, k, yaw_pose(5 + 0.8 * k, 0.0, 1.73, 0.0), rings=24, azimuths=600, range_max=50
            )
            f.insert(fr.cloud, fr.pose, no_return=fr.no_return, range_max=fr.range_max)
        grids.append(f.grid())
    ref, g = grids
    if ref.spec != g.spec:  # crop to the common window
        pytest.fail(f"different map geometry {ref.spec} vs {g.spec}")
    ghost, crossed, kept = _mover_scores(ref, g, car, frames)
    assert crossed > 500
    assert ghost <= 0.01 * crossed
    assert kept >= 0.99
    assert (ref.data == 100).sum() > 300  # facades, parked cars and poles are mapped


def test_clearing_uses_returns_the_method_discards() -> None:
    """Upward-looking 3D sensor in a room with a ceiling: every return is ceiling or upper wall.
    The height method ignores the ceiling (above 2 m); its rays still clear the room."""
    world = room_world(height=2.5, ceiling=True)
    results = {}
    for clear in (True, False):
        f = Fuser({"resolution": 0.2, "clear_discarded": clear}, "height", {"ground_z": 0.0})
        for k in range(12):
            pose = yaw_pose(1.5 + 0.45 * k, 2.5, 1.0, 0.0)
            fr = lidar_frame(world, k, pose, rings=8, azimuths=360, elevation=(40.0, 80.0), range_max=20.0)
            f.insert(fr.cloud, fr.pose)
        try:
            results[clear] = f.grid().counts()["free"]
        except InputError:  # nothing observed at all
            results[clear] = 0
    assert results[True] > 300  # the room interior (8 x 5 m at 0.2 m: 1000 cells) mostly free
    assert results[False] < 0.3 * results[True]


def test_no_return_beams_clear_up_to_the_range_limit() -> None:
    f = Fuser({"resolution": 0.5, "no_return_range": 4.0})
    empty = PointCloud(np.zeros((0, 3), np.float32))
    beams = np.array([[10.0, 0.0, 0.0]], dtype=np.float32)  # at the sensor's range_max of 10 m
    for _ in range(4):
        f.insert(empty, np.eye(4), no_return=beams, range_max=10.0)
    g = f.grid()
    free = np.flatnonzero(g.data[0] == 0)
    assert g.spec.origin_x + (free.max() + 1) * 0.5 == pytest.approx(4.0)  # free exactly up to 4 m
    assert (g.data == 100).sum() == 0


def test_returns_beyond_max_range_clear_and_mark_nothing() -> None:
    f = Fuser({"resolution": 0.5, "max_range": 3.0})
    far = PointCloud.from_arrays([[6.25, 0.25, 0.3]])
    for _ in range(4):
        f.insert(far, np.eye(4))
    g = f.grid()
    assert (g.data == 100).sum() == 0
    assert g.spec.origin_x + g.spec.width * 0.5 == pytest.approx(3.0)


def test_pose_none_uses_the_clouds_sensor_pose_and_errors() -> None:
    f = Fuser({"resolution": 0.1})
    c = PointCloud.from_arrays([[2.05, 0.05, 0.3]], sensor_pose=np.eye(4))
    f.insert(c)
    with pytest.raises(ConfigError, match="needs the sensor pose"):
        f.insert(PointCloud.from_arrays([[1.0, 0.0, 0.0]]))
    with pytest.raises(InputError, match="finite 4 x 4"):
        f.insert(c, np.full((4, 4), np.nan))
    with pytest.raises(InputError, match="nothing fused"):
        Fuser().grid()
    with pytest.raises(ConfigError, match="free_thresh must be above clamp_min"):
        Fuser({"free_thresh": 0.1})
    with pytest.raises(ConfigError, match="unknown_key"):
        Fuser({"unknown_key": 1})


def test_any_method_feeds_the_fusion() -> None:
    world = room_world()
    for method in ("height", "slope", "fogg"):
        f = Fuser({"resolution": RES}, method)
        for k in range(0, N, 4):
            fr = lidar_frame(
                world, k, _room_path(k), rings=16, azimuths=360, elevation=(-30.0, 10.0), range_max=15
            )
            f.insert(fr.cloud, fr.pose, no_return=fr.no_return, range_max=fr.range_max)
        c = f.grid().counts()
        assert c["occupied"] > 50 and c["free"] > 1000, (method, c)


def test_rolling_window_follows_the_sensor() -> None:
    f = Fuser({"resolution": 0.1, "window": 4.0})
    world = room_world()
    for k in range(N):
        fr = laser_frame(world, k, _room_path(k), beams=360, range_max=20.0)
        f.insert(fr.cloud, fr.pose, no_return=fr.no_return, range_max=fr.range_max)
    g = f.grid()
    assert g.spec.shape == (40, 40)
    x, y = _room_path(N - 1)[:2, 3]
    cx = g.spec.origin_x + 2.0
    cy = g.spec.origin_y + 2.0
    assert abs(cx - x) <= 1.0 + 0.1 and abs(cy - y) <= 1.0 + 0.1  # within the hysteresis of the centre
    assert g.counts()["free"] > 500


def test_fused_map_nav2_round_trip(tmp_path: Path) -> None:
    f = _fuse_room(room_world())
    g, files = write_fused(f, tmp_path, npz=True, scale=True)
    back = read_map(tmp_path / "map.yaml")
    np.testing.assert_array_equal(back.data, g.data)
    assert back.spec.resolution == g.spec.resolution
    assert (back.spec.origin_x, back.spec.origin_y) == pytest.approx((g.spec.origin_x, g.spec.origin_y))
    scale = read_map(tmp_path / "map_scale.yaml")
    prob = g.layers["probability"]
    seen = np.isfinite(prob)
    np.testing.assert_array_equal(scale.data[~seen], -1)
    np.testing.assert_array_equal(scale.data[seen], np.rint(prob[seen] * 100).astype(np.int8))
    npz = np.load(tmp_path / "map.npz")
    assert {p.name for p in files} == {
        "map.yaml",
        "map.pgm",
        "map.png",
        "map_scale.yaml",
        "map_scale.png",
        "map.npz",
    }
    assert npz["data"].shape == g.data.shape


def test_params_model_documents_units() -> None:
    fields = FusionParams.model_fields
    assert fields["p_hit"].default == 0.7 and fields["p_miss"].default == 0.4
    assert (fields["clamp_min"].default, fields["clamp_max"].default) == (0.12, 0.97)
    assert (fields["occupied_thresh"].default, fields["free_thresh"].default) == (0.65, 0.196)
    assert all(f.description for f in fields.values())


def test_point_evidence_equals_the_methods_grid() -> None:
    """The height method's per-point evidence (no per-frame grid) gives the map its grids give."""
    world = street_world(length=40.0)
    grids = []
    for fast in (True, False):
        f = Fuser(
            {"resolution": 0.2, "clear_band": (0.1, 2.0)}, "height", {"ground_z": 0.0, "max_range": 30.0}
        )
        f.point_evidence = fast
        f.reserve(-40.0, -40.0, 90.0, 40.0)
        for k in range(6):
            fr = lidar_frame(
                world, k, yaw_pose(5 + 2.0 * k, 0.0, 1.73, 0.0), rings=16, azimuths=400, range_max=50
            )
            f.insert(fr.cloud, fr.pose, no_return=fr.no_return, range_max=fr.range_max)
        grids.append(f.grid())
    assert grids[0].spec == grids[1].spec
    np.testing.assert_array_equal(grids[0].data, grids[1].data)
    assert grids[0].counts()["occupied"] > 100
