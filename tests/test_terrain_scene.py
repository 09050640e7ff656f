"""The known-answer rough-terrain scene (issue 11 §5), region by region, with the presets.

``cloud2grid.synthetic.terrain`` ray-casts a 15° hillside with 0.3 m rocks, a 0.5 m deep crater
2 m across, a 0.15 m curb, a 0.4 m box, a 30° ramp and an overhang at 2.5 m; every region must
have at least 95 % of its cells in the right state (judged on the returns the preset keeps). The LiDAR scene runs with
``--preset ouster_os1`` alone (floor alignment included); the camera frame with
``--preset tum_fr3`` and the camera's extrinsic (``sensor_pose``: the floor search takes the
crater's floor, the lowest large plane in view, for the floor).

The camera frame is also judged on held-out noise draws 1-5 (``HELD_OUT``): depth noise grows with
the range squared, and at 6-7 m one draw of it can decide a region the test draw passes.

Regions the model does not yet get right are marked ``xfail(strict=True)`` with the share
measured: the test fails as soon as one of them starts passing, so the marks cannot go stale.
"""

from __future__ import annotations

from typing import Any

import pytest

from cloud2grid.methods.base import range_mask
from cloud2grid.pipelines.convert import Converter
from cloud2grid.synthetic.terrain import REGIONS, scene_source, score_regions, terrain_scene

#: the camera's held-out noise draws (the test draw is 0)
HELD_OUT = (1, 2, 3, 4, 5)

#: (sensor, method, region, draw) → measured share of right cells, where it is below 95 %
SHORTFALLS: dict[tuple[str, str, str, int], str] = {
    ("camera", m, "rocks", 4): "draw 4: 0.917 (rock returns 7 m away pushed into it by depth noise)"
    for m in ("height", "slope", "fogg")
}

_RESULTS: dict[tuple[str, str, int], dict[str, tuple[float, int, int]]] = {}
_SCENES: dict[tuple[str, int], Any] = {}


def _scores(sensor: str, method: str, draw: int = 0) -> dict[str, tuple[float, int, int]]:
    key = (sensor, method, draw)
    if key not in _RESULTS:
        if (sensor, draw) not in _SCENES:
            _SCENES[(sensor, draw)] = terrain_scene(sensor, seed=draw)
        cloud, _ = _SCENES[(sensor, draw)]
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
        sensor, method, r.name, draw,
        marks=[pytest.mark.xfail(strict=True, reason=SHORTFALLS[(sensor, method, r.name, draw)])]
        if (sensor, method, r.name, draw) in SHORTFALLS else [],
        id=f"{sensor}-{method}-{r.name}" + (f"-draw{draw}" if draw else ""),
    )
    for sensor in ("lidar", "camera")
    for draw in ((0, *HELD_OUT) if sensor == "camera" else (0,))
    for method in ("height", "slope", "fogg")
    for r in REGIONS
]  # fmt: skip


@pytest.mark.parametrize(("sensor", "method", "region", "draw"), CASES)
def test_region_in_the_right_state(sensor: str, method: str, region: str, draw: int) -> None:
    right, judged, total = _scores(sensor, method, draw)[region]
    assert judged >= 5 and judged >= 0.1 * total, (
        f"too few observed cells to judge {region}: {judged} of {total}"
    )
    assert right >= 0.95, f"{region}: {right:.3f} of {judged} cells right"
