"""The ``cloud2grid`` command line: a typer app split by command (adapters over the pipelines)."""

from __future__ import annotations

from cloud2grid.cli.app import app, main

__all__ = ["app", "main"]
