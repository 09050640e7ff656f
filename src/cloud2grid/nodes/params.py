"""Typed ROS parameters from the pydantic parameter models (no ROS import here).

A live node declares one parameter per field of the method's model (and of the
input options), with the field's type, description and bounds, so that
``ros2 param describe`` shows what ``cloud2grid methods NAME`` shows. Values
stay validated by the same models as ``convert``: these specs only say how a
field is spelled as a ROS parameter.

Types: ``float`` → double, ``int`` → integer, ``bool`` → bool, ``str`` and
``Literal[...]`` → string (choices listed), tuples of floats → double array. A field that is
itself a model (a method's ``terrain``) becomes one parameter per field of it, named
``terrain.cell_size`` …; ``nested_values`` gathers such values back into a mapping.
``X | None`` fields are declared *typed but without a value* when their default
is None: not set means None, as in the model.
"""

from __future__ import annotations

import math
import types
import typing
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal

from annotated_types import Ge, Gt, Le, Lt
from pydantic import BaseModel

__all__ = [
    "INT_MAX",
    "INT_MIN",
    "ParamKind",
    "ParamSpec",
    "model_specs",
    "nested_values",
    "to_model_value",
    "to_ros_value",
]

ParamKind = Literal["bool", "integer", "double", "string", "double_array"]

INT_MIN, INT_MAX = -(2**63), 2**63 - 1


@dataclass(frozen=True)
class ParamSpec:
    """How one model field is declared as a ROS parameter.

    Attributes:
        name: parameter name (``prefix.field`` for nested groups such as ``ground.max_tilt``).
        field: the model field it stands for.
        kind: ROS parameter type.
        default: value to declare (ROS form: list for arrays); None = declared without a value.
        description: the field's description (units included).
        lower, upper: inclusive bounds for the ROS range (None = unbounded on that side).
        constraints: the model's constraints in words (``> 0``, ``one of: a, b``).
        read_only: may only be set at start-up.
    """

    name: str
    field: str
    kind: ParamKind
    default: Any
    description: str
    lower: float | None = None
    upper: float | None = None
    constraints: str = ""
    read_only: bool = False


def _strip_optional(annotation: Any) -> tuple[Any, bool]:
    origin = typing.get_origin(annotation)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(annotation) if a is not type(None)]
        if len(args) == 1:
            return args[0], True
    return annotation, False


def _kind(annotation: Any, where: str) -> tuple[ParamKind, tuple[str, ...]]:
    if annotation is bool:
        return "bool", ()
    if annotation is int:
        return "integer", ()
    if annotation is float:
        return "double", ()
    if annotation is str:
        return "string", ()
    origin = typing.get_origin(annotation)
    if origin is Literal:
        choices = typing.get_args(annotation)
        if all(isinstance(c, str) for c in choices):
            return "string", tuple(str(c) for c in choices)
    if origin is tuple and all(a is float or a is Ellipsis for a in typing.get_args(annotation)):
        return "double_array", ()
    raise TypeError(f"{where}: no ROS parameter type for {annotation!r}")


def _bounds(metadata: Sequence[Any]) -> tuple[float | None, float | None, list[str]]:
    """Inclusive ROS bounds and the model's constraints in words (``gt`` keeps its edge in
    the ROS range: the model itself refuses the edge value)."""
    lower = upper = None
    words: list[str] = []
    for m in metadata:
        bound: Any
        if isinstance(m, Gt | Ge):
            bound = m.gt if isinstance(m, Gt) else m.ge
            lower = float(bound)
            words.append(f"{'>' if isinstance(m, Gt) else '>='} {bound}")
        elif isinstance(m, Lt | Le):
            bound = m.lt if isinstance(m, Lt) else m.le
            upper = float(bound)
            words.append(f"{'<' if isinstance(m, Lt) else '<='} {bound}")
    return lower, upper, words


def to_ros_value(kind: ParamKind, value: Any) -> Any:
    """A model value in the form rclpy declares it (None stays None: no value)."""
    if value is None:
        return None
    if kind == "double_array":
        return [float(v) for v in value]
    if kind == "double":
        return float(value)
    if kind == "integer":
        return int(value)
    if kind == "bool":
        return bool(value)
    return str(value)


def to_model_value(kind: ParamKind, value: Any) -> Any:
    """A ROS parameter value as the model takes it (arrays become tuples; None = not set)."""
    if value is None:
        return None
    if kind == "double_array":
        return tuple(float(v) for v in value)
    return value


def model_specs(
    model: type[BaseModel],
    defaults: Mapping[str, Any] | None = None,
    *,
    prefix: str = "",
    unset: Sequence[str] = (),
    note: str = "",
) -> list[ParamSpec]:
    """One spec per field of ``model``.

    Args:
        model: the pydantic model (a method's parameters, ``GroundParams`` …).
        defaults: values to declare instead of the model's defaults (from a preset or a
            config file), by field name.
        prefix: name prefix (``ground`` gives ``ground.max_tilt``).
        unset: fields declared without a value whatever their default (their value then
            comes from elsewhere, e.g. a profile), described with ``note``.
        note: text appended to the description of the ``unset`` fields.
    """
    out = []
    defaults = defaults or {}
    for name, info in model.model_fields.items():
        annotation, _optional = _strip_optional(info.annotation)
        if isinstance(annotation, type) and issubclass(annotation, BaseModel):  # a group: one spec per field
            inner = defaults.get(name)
            if isinstance(inner, BaseModel):
                inner = inner.model_dump()
            for spec in model_specs(annotation, inner if isinstance(inner, Mapping) else None):
                out.append(
                    ParamSpec(
                        name=f"{prefix}.{name}.{spec.name}" if prefix else f"{name}.{spec.name}",
                        field=f"{name}.{spec.field}",
                        kind=spec.kind,
                        default=spec.default,
                        description=spec.description,
                        lower=spec.lower,
                        upper=spec.upper,
                        constraints=spec.constraints,
                    )
                )
            continue
        kind, choices = _kind(annotation, f"{model.__name__}.{name}")
        lower, upper, words = _bounds(info.metadata)
        if choices:
            words.append("one of: " + ", ".join(choices))
        if kind == "double_array":
            args = typing.get_args(annotation)
            if Ellipsis not in args:
                words.append(f"{len(args)} numbers")
        description = info.description or ""
        if name in unset:
            value = None
            description = f"{description} ({note})" if note else description
        else:
            value = to_ros_value(kind, defaults.get(name, info.default))
        if kind == "integer":
            lower = None if lower is None else math.ceil(lower)
            upper = None if upper is None else math.floor(upper)
        out.append(
            ParamSpec(
                name=f"{prefix}.{name}" if prefix else name,
                field=name,
                kind=kind,
                default=value,
                description=description,
                lower=lower,
                upper=upper,
                constraints="; ".join(words),
            )
        )
    return out


def nested_values(values: Mapping[str, Any]) -> dict[str, Any]:
    """``{"a": 1, "terrain.cell_size": 0.3}`` → ``{"a": 1, "terrain": {"cell_size": 0.3}}`` (the
    fields of ``model_specs`` groups back into mappings)."""
    out: dict[str, Any] = {}
    for key, value in values.items():
        head, dot, rest = key.partition(".")
        if dot:
            group = out.setdefault(head, {})
            if isinstance(group, dict):
                group.update(nested_values({rest: value}))
        else:
            out[key] = value
    return out
