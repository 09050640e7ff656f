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

from cloud2grid.core.grid import UNKNOWN
from cloud2grid.kernels.binning import cell_indices
from cloud2grid.pipelines.convert import Converter, load_cloud
from tests.conftest import SHARED

pytestmark = pytest.mark.shared

FILES = [
    ("velodyne_vlp16", "lidar/nebula_velodyne_vlp16_1673400472138016708.pcd"),
    ("hesai_xt32", "lidar/nebula_hesai_xt32_1673400678101968885.pcd"),
    ("velodyne_hdl32", "lidar/fastgicp_251370668.pcd"),
    ("tum_fr3", "rgbd/open3d_TUM_depth.png"),
    ("kinect", "rgbd/pcl_grabber_frame_20121214T142255.814212_depth.tiff"),
]


def _in_band_coverage(preset: str, path: Path, method: str) -> float:
    conv = Converter.from_options(method, source={"preset": preset})
    _raw, cloud, _prep = load_cloud(path, conv, strict=False)
    grid = conv.method.run(cloud, conv.params, None)
    ref_conv = Converter.from_options("height", source={"preset": preset})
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
