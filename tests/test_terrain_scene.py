"""The known-answer rough-terrain scene (issue 11 §5), region by region, with the presets.

``cloud2grid.synthetic.terrain`` ray-casts a 15° hillside with 0.3 m rocks, a 0.5 m deep crater
2 m across, a 0.15 m curb, a 0.4 m box, a 30° ramp and an overhang at 2.5 m; every region must
have at least 95 % of its cells in the right state (judged on the returns the preset keeps). The LiDAR scene runs with
``--preset ouster_os1`` alone (floor alignment included); the camera frame with
``--preset tum_fr3`` and the camera's extrinsic (``sensor_pose``: the floor search takes the
crater's floor, the lowest large plane in view, for the floor).

Regions the model does not yet get right are marked ``xfail(strict=True)`` with the share
measured: the test fails as soon as one of them starts passing, so the marks cannot go stale.
"""

from __future__ import annotations

from typing import Any

import pytest

from cloud2grid.methods.base import range_mask
from cloud2grid.pipelines.convert import Converter
from cloud2grid.synthetic.terrain import REGIONS, scene_source, score_regions, terrain_scene

#: (sensor, method, region) → measured share of right cells, where it is below 95 %
SHORTFALLS: dict[tuple[str, str, str], str] = {}

_RESULTS: dict[tuple[str, str], dict[str, tuple[float, int, int]]] = {}
_SCENES: dict[str, Any] = {}


def _scores(sensor: str, method: str) -> dict[str, tuple[float, int, int]]:
    key = (sensor, method)
    if key not in _RESULTS:
        if sensor not in _SCENES:
            _SCENES[sensor] = terrain_scene(sensor)
        cloud, _ = _SCENES[sensor]
        source, offset = scene_source(sensor)
        conv = Converter.from_options(method, source=source)
        res = conv.run(cloud)
        if sensor == "lidar":
            assert res.preparation.aligned  # the preset found the floor under the LiDAR
        # judged on the returns the preset keeps: a cell seen only beyond max_range is rightly unknown
        kept = res.cloud.xyz[range_mask(res.cloud, conv.params)]
        _RESULTS[key] = score_regions(res.grid.data, res.grid.spec, kept, offset)
    return _RESULTS[key]


CASES = [
    pytest.param(
        sensor, method, r.name,
        marks=[pytest.mark.xfail(strict=True, reason=SHORTFALLS[(sensor, method, r.name)])]
        if (sensor, method, r.name) in SHORTFALLS else [],
        id=f"{sensor}-{method}-{r.name}",
    )
    for sensor in ("lidar", "camera")
    for method in ("height", "slope", "fogg")
    for r in REGIONS
]  # fmt: skip


@pytest.mark.parametrize(("sensor", "method", "region"), CASES)
def test_region_in_the_right_state(sensor: str, method: str, region: str) -> None:
    right, judged, total = _scores(sensor, method)[region]
    assert judged >= 5 and judged >= 0.1 * total, (
        f"too few observed cells to judge {region}: {judged} of {total}"
    )
    assert right >= 0.95, f"{region}: {right:.3f} of {judged} cells right"
