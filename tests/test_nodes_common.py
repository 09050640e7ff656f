"""Live nodes build their Converter from parameters the way `convert` does (no ROS needed here)."""

from __future__ import annotations

import pytest

from cloud2grid.core.errors import ConfigError
from cloud2grid.nodes.common import converter_from_params


def test_parameters_of_other_methods_are_ignored_with_one_warning() -> None:
    """A parameter server still holding an earlier run's slope parameters must not kill a fogg node."""
    params = {
        "method": "fogg",
        "search_radius": 0.3,
        "deviation": 30.0,
        "leaf_x": 0.05,
        "target_frame": "odom",
    }
    conv, warnings = converter_from_params(params, reserved={"target_frame"})
    assert conv.method.name == "fogg" and conv.params.leaf_x == 0.05  # type: ignore[attr-defined]
    assert len(warnings) == 1 and "deviation" in warnings[0] and "search_radius" in warnings[0]


def test_input_keys_and_typos() -> None:
    conv, _ = converter_from_params({"method": "height", "preset": "kinect", "sensor_pose": "0,0,0.5,0,0,0"})
    assert conv.source.preset is not None and conv.source.preset.name == "kinect"
    assert conv.source.sensor_pose is not None and conv.source.sensor_pose[2, 3] == 0.5
    with pytest.raises(ConfigError, match="did you mean ground_z"):
        converter_from_params({"method": "height", "ground_zz": 1.0})
    with pytest.raises(ConfigError, match="depth images"):
        converter_from_params({"method": "height", "depth_scale": 0.001})
