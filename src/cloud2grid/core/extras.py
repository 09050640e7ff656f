"""Lazy imports of optional packages (peers and viewers), with an install hint when missing."""

from __future__ import annotations

import importlib
from types import ModuleType

from cloud2grid.core.errors import ConfigError

__all__ = ["MissingDependencyError", "require"]


class MissingDependencyError(ConfigError):
    """An optional package needed for the requested feature is not installed (exit 2)."""


def require(module: str, extra: str, purpose: str) -> ModuleType:
    """Import ``module`` or raise MissingDependencyError naming the extra that installs it."""
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise MissingDependencyError(
            f"{purpose} needs the optional package {module!r}, which could not be imported ({exc}); "
            f"install it with: pip install 'cloud2grid[{extra}]'"
        ) from None
