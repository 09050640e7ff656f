"""What is there: ``methods``, ``formats``, ``presets`` and ``config dump``."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table

from cloud2grid.cli.app import app, config_app, handle_errors, out, say
from cloud2grid.cli.options import MethodName


@app.command()
@handle_errors
def methods(
    name: Annotated[MethodName | None, typer.Argument(help="Show this method's parameters.")] = None,
) -> None:
    """List the methods, or one method's parameters with units and defaults."""
    from cloud2grid.methods import available, get_method

    if name is None:
        t = Table("method", "what it does")
        for n in available():
            t.add_row(n, get_method(n).summary)
        out.print(t, markup=False)
        return
    m = get_method(name.value)
    t = Table("parameter", "default", "meaning", title=f"{m.name}: {m.summary}")
    defaults = m.params().model_dump(mode="json")
    for key, info in m.params.model_fields.items():
        t.add_row("--" + key.replace("_", "-"), json.dumps(defaults[key]), info.description or "")
    out.print(t, markup=False)


@app.command()
def formats() -> None:
    """List the point-cloud formats that can be read."""
    from cloud2grid.io.readers import READERS, format_for

    format_for(Path("x.pcd"))  # loads the built-in readers
    t = Table("format", "suffixes", "what", "reader options")
    for r in READERS.values():
        t.add_row(r.name, " ".join(r.suffixes), r.description, ", ".join(r.options))
    out.print(t, markup=False)


@app.command()
@handle_errors
def presets(
    name: Annotated[str | None, typer.Argument(help="Show everything this preset sets.")] = None,
) -> None:
    """List the sensor presets and what each sets (frame, range, intrinsics, ground search, defaults)."""
    from cloud2grid.frames.presets import PRESETS, get_preset

    if name is None:
        t = Table("preset", "sensor", "frame", "range", "sets")
        for p in PRESETS.values():
            st = p.settings()
            extra = [st[k] for k in ("intrinsics", "depth_scale") if k in st]
            extra += [st["params"]] if "params" in st else []
            t.add_row(p.name, p.description, p.frame, st["range"], "; ".join(extra))
        out.print(t, markup=False)
        level = [p.name for p in PRESETS.values() if not p.align_ground]
        but = f" except {', '.join(level)} (already level)" if level else ""
        say(f"Every preset{but} also turns on --align-ground; `cloud2grid presets NAME` shows all it sets.")
        return
    p = get_preset(name)
    t = Table("setting", "value", title=f"{p.name}: {p.description} ({p.kind})")
    for key, setting in p.settings().items():
        t.add_row(key, setting)
    out.print(t, markup=False)


@config_app.command("dump")
@handle_errors
def config_dump(
    method: Annotated[
        MethodName, typer.Option("-m", "--method", help="Method whose defaults to print.")
    ] = MethodName.height,
    preset: Annotated[
        str | None, typer.Option("--preset", help="Write this preset's values instead of the defaults.")
    ] = None,
) -> None:
    """Print a method's default parameters (and the input keys) as YAML that --config accepts back."""
    from cloud2grid.frames.presets import get_preset
    from cloud2grid.methods import get_method
    from cloud2grid.pipelines.config import dump_config

    sys.stdout.write(dump_config(get_method(method.value), preset=get_preset(preset) if preset else None))
