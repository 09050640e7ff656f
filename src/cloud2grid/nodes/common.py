"""What every live node shares: one Converter from the node's parameters, as ``convert`` builds it.

Node parameters are the config keys of ``cloud2grid config dump`` under their own names:
``method``, ``config`` (a YAML config file), the input keys (``preset``, ``frame``,
``sensor_pose``, ``align_ground``, ``ground``) and the method's parameters; the node's own
keys (``target_frame``, ``tf_timeout`` …) are passed in ``reserved``.
"""

from __future__ import annotations

from collections.abc import Collection, Mapping
from typing import Any

from cloud2grid.core.errors import ConfigError
from cloud2grid.methods import available, get_method
from cloud2grid.pipelines.config import SOURCE_KEYS, did_you_mean
from cloud2grid.pipelines.convert import Converter

__all__ = ["NODE_INPUT_KEYS", "converter_from_params"]

#: input keys a node takes (depth-image keys do not apply to PointCloud2 input)
NODE_INPUT_KEYS = ("preset", "frame", "sensor_pose", "align_ground", "ground")


def converter_from_params(
    params: Mapping[str, Any], reserved: Collection[str] = ()
) -> tuple[Converter, list[str]]:
    """(converter, warnings) from a node's parameters.

    Parameters of *other* methods (left on a parameter server by an earlier run with another
    method) are ignored with one warning; a name no method has is a ConfigError with the
    close matches, as in ``convert``.
    """
    method = get_method(str(params.get("method") or "height"))
    own = set(method.params.model_fields)
    others = {k for name in available() if name != method.name for k in get_method(name).params.model_fields}
    values: dict[str, Any] = {}
    source: dict[str, Any] = {}
    ignored: list[str] = []
    for key, value in params.items():
        if key in ("method", "config") or key in reserved:
            continue
        if key in NODE_INPUT_KEYS:
            source[key] = value
        elif key in own:
            values[key] = value
        elif key in others:
            ignored.append(key)
        elif key in SOURCE_KEYS:
            raise ConfigError(f"parameter {key!r} applies to depth images, not to PointCloud2 input")
        else:
            known = sorted(own | set(NODE_INPUT_KEYS) | set(reserved) | {"method", "config"})
            raise ConfigError(f"unknown parameter {key!r}{did_you_mean(key, known)}")
    warnings = []
    if ignored:
        warnings.append(
            f"ignoring parameters of other methods (not {method.name!r}): {', '.join(sorted(ignored))}"
        )
    config = params.get("config") or None
    return Converter.from_options(method.name, config, values, (), source), warnings
