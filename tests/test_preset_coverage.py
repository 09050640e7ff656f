"""Presets alone map every method (issue 10 §2): ``convert FILE --preset P -m M`` on real scans.

Coverage = the cells holding a point in the clearance band (at most 2 m above the height
method's terrain) that the map marks known. Cells holding only points higher than that (tree
crowns, the upper walls of far buildings) stay unknown on purpose: the space a robot needs
under them was not seen; ``bench/preset_coverage.py`` reports both figures for every file.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cloud2grid.core.errors import NoFloorError
from cloud2grid.core.grid import UNKNOWN
from cloud2grid.kernels.binning import cell_indices
from cloud2grid.pipelines.convert import Converter, load_cloud
from tests.conftest import SHARED

pytestmark = pytest.mark.shared

FILES = [
    ("velodyne_hdl32", "lidar/fastgicp_251370668.pcd"),
    ("tum_fr3", "rgbd/open3d_TUM_depth.png"),
]

#: Scans whose floor the sensor does not see (a VLP-16's ±15° fan in a cluttered lab, an XT32
#: standing on a desk, a Kinect looking down at a tabletop): the preset alone refuses with
#: NoFloorError (exit 3), and the documented way on is to give the floor: ``--ground-z Z``.
FLOORLESS = [
    ("velodyne_vlp16", "lidar/nebula_velodyne_vlp16_1673400472138016708.pcd", -0.72),
    ("hesai_xt32", "lidar/nebula_hesai_xt32_1673400678101968885.pcd", -0.6),
    ("kinect", "rgbd/pcl_grabber_frame_20121214T142255.814212_depth.tiff", None),
]


def _in_band_coverage(preset: str, path: Path, method: str, params: dict[str, float] | None = None) -> float:
    conv = Converter.from_options(method, params=params, source={"preset": preset})
    _raw, cloud, _prep = load_cloud(path, conv)
    grid = conv.method.run(cloud, conv.params, None)
    ref_conv = Converter.from_options("height", params=params, source={"preset": preset})
    ref = ref_conv.method.run(cloud, ref_conv.params, grid.spec)
    idx = cell_indices(cloud.xyz, *grid.spec.raster())
    origin = cloud.sensor_origin if cloud.sensor_origin is not None else np.zeros(3)
    r = np.linalg.norm(cloud.xyz - origin.astype(np.float32), axis=1)
    use = (idx >= 0) & (r >= conv.params.min_range)
    ground = ref.layers.get("terrain_height")
    base = np.zeros(len(idx), np.float32) if ground is None else ground.ravel()[np.maximum(idx, 0)]
    with np.errstate(invalid="ignore"):
        low = use & ~(cloud.xyz[:, 2] - base > 2.0)
    in_band = np.bincount(idx[low], minlength=grid.spec.n_cells) > 0
    known = grid.data.ravel() != UNKNOWN
    return float(np.count_nonzero(known & in_band)) / max(1, int(np.count_nonzero(in_band)))


@pytest.mark.parametrize("method", ["height", "slope", "fogg"])
@pytest.mark.parametrize(("preset", "rel"), FILES, ids=[p for p, _ in FILES])
def test_preset_alone_covers_the_observed_cells(preset: str, rel: str, method: str) -> None:
    path = SHARED / rel
    assert _in_band_coverage(preset, path, method) >= 0.9


@pytest.mark.parametrize(("preset", "rel", "ground_z"), FLOORLESS, ids=[p for p, _, _ in FLOORLESS])
def test_preset_alone_refuses_a_scan_without_a_visible_floor(
    preset: str, rel: str, ground_z: float | None
) -> None:
    conv = Converter.from_options("height", source={"preset": preset})
    with pytest.raises(NoFloorError, match="--ground-z"):
        load_cloud(SHARED / rel, conv)


@pytest.mark.parametrize("method", ["height", "slope", "fogg"])
@pytest.mark.parametrize(
    ("preset", "rel", "ground_z"),
    [f for f in FLOORLESS if f[2] is not None],
    ids=[p for p, _, z in FLOORLESS if z is not None],
)
def test_preset_with_the_floor_given_covers_the_observed_cells(
    preset: str, rel: str, ground_z: float, method: str
) -> None:
    assert _in_band_coverage(preset, SHARED / rel, method, {"ground_z": ground_z}) >= 0.9


def test_a_cloud_already_in_a_ground_frame_is_named_as_such() -> None:
    """Patchwork's OS1-128 scan has its origin on the road (MANIFEST): the floor search says so
    instead of guessing a sensor height; ``--no-align-ground`` then maps it."""
    path = SHARED / "lidar/patchwork_128beam_000002.pcd"
    conv = Converter.from_options("height", source={"preset": "ouster_os1"})
    with pytest.raises(NoFloorError, match=r"already in a ground frame \(its origin on the ground"):
        load_cloud(path, conv)
    level = Converter.from_options("height", source={"preset": "ouster_os1", "align_ground": False})
    _raw, cloud, prep = load_cloud(path, level)
    assert not prep.aligned
    grid = level.method.run(cloud, level.params, None)
    assert np.count_nonzero(grid.data == 0) > 0.2 * np.count_nonzero(grid.data != UNKNOWN)


@pytest.mark.parametrize("rel", [rel for _, rel, _ in FLOORLESS[:2]])
def test_a_sensor_on_a_desk_is_not_called_a_ground_frame(rel: str) -> None:
    conv = Converter.from_options("height", source={"preset": "velodyne_vlp16"})
    with pytest.raises(NoFloorError, match="stands on that surface"):
        load_cloud(SHARED / rel, conv)
