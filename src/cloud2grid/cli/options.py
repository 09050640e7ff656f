"""Option types shared by the CLI commands (one definition each)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

MethodOpt = Annotated[str | None, typer.Option("-m", "--method", help="Method name (default height).")]
ResolutionOpt = Annotated[float | None, typer.Option("-r", "--resolution", help="Cell size, m/cell.")]
ConfigOpt = Annotated[
    Path | None, typer.Option("-c", "--config", help="YAML config file of method parameters.")
]
FormatOpt = Annotated[str | None, typer.Option("-f", "--format", help="Input format, overriding the suffix.")]

#: typer settings for commands that take method parameters as extra ``--name value`` options
METHOD_OPTIONS = {"allow_extra_args": True, "ignore_unknown_options": True}
