"""Grid-making methods: one parameter model and one pure ``run`` each, behind an explicit registry.

``get_method("slope").run(cloud, params)``; ``available()`` lists the names.
"""

from __future__ import annotations

from cloud2grid.methods.base import Method, MethodParams, fit_grid
from cloud2grid.methods.registry import available, get_method, register_method

__all__ = ["Method", "MethodParams", "available", "fit_grid", "get_method", "register_method"]
