"""ROS parameter specs from the pydantic models (what the ROS 2 node declares), without ROS."""

from __future__ import annotations

from typing import Literal

import pytest
from pydantic import BaseModel, Field

from cloud2grid.frames.floor import GroundParams
from cloud2grid.methods import available, get_method
from cloud2grid.nodes.params import model_specs, nested_values, to_model_value, to_ros_value


class _Model(BaseModel):
    a: float = Field(0.5, gt=0, le=2, description="a, m")
    b: int = Field(3, ge=1, description="b")
    c: float | None = Field(None, gt=0)
    d: Literal["x", "y"] = "x"
    e: tuple[float, float, float] = (0.0, 0.0, 1.0)
    f: tuple[float, float, float, float] | None = None
    g: bool = True


def test_types_bounds_choices_and_unset_optionals() -> None:
    s = {p.name: p for p in model_specs(_Model, {"b": 7})}
    assert (s["a"].kind, s["a"].default, s["a"].lower, s["a"].upper) == ("double", 0.5, 0.0, 2.0)
    assert s["a"].constraints == "> 0; <= 2" and s["a"].description == "a, m"
    assert (s["b"].kind, s["b"].default, s["b"].lower, s["b"].upper) == ("integer", 7, 1, None)
    assert (s["c"].kind, s["c"].default) == ("double", None)  # typed, declared without a value
    assert (s["d"].kind, s["d"].constraints) == ("string", "one of: x, y")
    assert (s["e"].kind, s["e"].default, s["e"].constraints) == ("double_array", [0.0, 0.0, 1.0], "3 numbers")
    assert (s["f"].kind, s["f"].default) == ("double_array", None)
    assert (s["g"].kind, s["g"].default) == ("bool", True)
    assert to_model_value("double_array", [1, 2, 3]) == (1.0, 2.0, 3.0)
    assert to_model_value("double", None) is None
    assert to_ros_value("integer", 4.0) == 4 and to_ros_value("double", 1) == 1.0


def test_every_method_and_the_floor_search_map_to_ros_types() -> None:
    for name in available():
        model = get_method(name).params
        specs = model_specs(model)
        tops = [p.field.split(".")[0] for p in specs]
        assert list(dict.fromkeys(tops)) == list(model.model_fields)  # groups: one spec per inner field
        for p in specs:  # a declared default validates back through the model
            if p.default is not None:
                model.model_validate(nested_values({p.field: to_model_value(p.kind, p.default)}))
        if "terrain" in model.model_fields:
            names = {p.name for p in specs}
            assert {"terrain.cell_size", "terrain.max_slope"} <= names
    ground = model_specs(GroundParams, prefix="ground", unset=list(GroundParams.model_fields), note="profile")
    assert all(p.name.startswith("ground.") and p.default is None for p in ground)
    assert all(p.description.endswith("(profile)") for p in ground)


def test_a_field_type_without_a_ros_parameter_type_is_refused() -> None:
    class Odd(BaseModel):
        m: dict[str, float] = Field(default_factory=dict)

    with pytest.raises(TypeError, match=r"Odd\.m: no ROS parameter type"):
        model_specs(Odd)
