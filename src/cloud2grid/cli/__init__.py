"""The ``cloud2grid`` command line: one typer app (``app.py``), commands in sibling modules
(``convert``, ``batch``, ``catalog``, ``evaluate``, ``fuse``, ``ros``), shared option types in ``options``."""

from __future__ import annotations

from cloud2grid.cli import batch, catalog, convert, evaluate, fuse, ros  # noqa: F401  (each registers its commands)
from cloud2grid.cli.app import app, main

__all__ = ["app", "main"]
