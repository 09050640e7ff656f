"""Registry of grid-making methods (``height``, and the ones that plug in later)."""

from __future__ import annotations

import importlib
import pkgutil
from typing import Any

from cloud2grid.core.errors import ConfigError
from cloud2grid.methods.base import Method, MethodParams, fit_grid

__all__ = ["METHODS", "Method", "MethodParams", "fit_grid", "get_method", "register_method"]

METHODS: dict[str, Method[Any]] = {}


def register_method(method: Method[Any]) -> Method[Any]:
    """Add a method to the registry under its name."""
    if method.name in METHODS:
        raise ValueError(f"method {method.name!r} already registered")
    METHODS[method.name] = method
    return method


def get_method(name: str) -> Method[Any]:
    """The registered method called ``name`` (ConfigError listing the known ones otherwise)."""
    _load_builtin()
    try:
        return METHODS[name]
    except KeyError:
        raise ConfigError(f"unknown method {name!r}; available: {', '.join(sorted(METHODS))}") from None


def available() -> list[str]:
    """Names of the registered methods."""
    _load_builtin()
    return sorted(METHODS)


def _load_builtin() -> None:
    """Import every method module of this package once; each registers itself."""
    global _loaded
    if _loaded:
        return
    for info in pkgutil.iter_modules(__path__):
        if info.name != "base" and not info.name.startswith("_"):
            importlib.import_module(f"{__name__}.{info.name}")
    _loaded = True


_loaded = False
