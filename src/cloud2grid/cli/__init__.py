"""The ``cloud2grid`` command line: one typer app (``app.py``), commands in sibling modules
(``convert``, ``batch``, ``catalog``, ``evaluate``, ``fuse``, ``ros``, ``warmup``), shared option types in ``options``."""

from __future__ import annotations

from cloud2grid.cli import batch, catalog, convert, evaluate, fuse, ros, warmup  # noqa: F401  (each registers its commands)
from cloud2grid.cli.app import app, main

__all__ = ["app", "main"]
