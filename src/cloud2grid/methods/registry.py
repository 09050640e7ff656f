"""The methods by name: an explicit map to the module that defines each, imported on first use.

Third-party methods join with ``register_method``; nothing is discovered implicitly.
"""

from __future__ import annotations

import importlib
from typing import Any

from cloud2grid.core.errors import ConfigError
from cloud2grid.methods.base import Method

__all__ = ["BUILTIN", "available", "get_method", "register_method"]

#: method name → (module, attribute) of its ``Method``
BUILTIN: dict[str, tuple[str, str]] = {
    "height": ("cloud2grid.methods.height", "HEIGHT"),
    "slope": ("cloud2grid.methods.slope", "SLOPE"),
    "fogg": ("cloud2grid.methods.fogg", "FOGG"),
}

_registered: dict[str, Method[Any]] = {}


def register_method(method: Method[Any]) -> Method[Any]:
    """Make a method available by name (``ValueError`` if the name is taken)."""
    if method.name in BUILTIN or method.name in _registered:
        raise ValueError(f"method {method.name!r} already registered")
    _registered[method.name] = method
    return method


def get_method(name: str) -> Method[Any]:
    """The method called ``name`` (ConfigError listing the known ones otherwise)."""
    if name in _registered:
        return _registered[name]
    if name not in BUILTIN:
        raise ConfigError(f"unknown method {name!r}; available: {', '.join(available())}")
    module, attr = BUILTIN[name]
    method: Method[Any] = getattr(importlib.import_module(module), attr)
    return method


def available() -> list[str]:
    """Names of the methods, built-in ones first."""
    return [*BUILTIN, *sorted(_registered)]
