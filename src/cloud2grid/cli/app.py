"""The typer app, its error handling and the shared console (commands live in sibling modules).

Exit codes: 0 success, 2 usage or configuration error, 3 input error, 4 output error,
1 anything unexpected. Errors go to stderr in one or two lines, printed as plain text (no
rich markup, so bracketed text survives); ``--debug`` adds the traceback, not a different
exit code.
"""

from __future__ import annotations

import functools
import traceback
from collections.abc import Callable
from typing import Annotated, Any, TypeVar

import typer
from rich.console import Console
from rich.text import Text
from typer.core import TyperGroup

from cloud2grid import __version__
from cloud2grid.core.errors import Cloud2GridError

__all__ = ["COMPILING", "app", "config_app", "err", "handle_errors", "main", "out", "say", "warn"]


class _Commands(TyperGroup):
    """Lists the commands in the order a user needs them, not alphabetically."""

    order = (
        "convert",
        "bag",
        "fuse",
        "evaluate",
        "info",
        "demo",
        "methods",
        "presets",
        "formats",
        "config",
        "warmup",
    )

    def list_commands(self, ctx: Any) -> list[str]:
        names = super().list_commands(ctx)
        return sorted(names, key=lambda n: (self.order.index(n) if n in self.order else len(self.order), n))


app = typer.Typer(
    name="cloud2grid",
    cls=_Commands,
    help="Turn 3D point clouds into 2D occupancy grids and Nav2 map files.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode="rich",
)
config_app = typer.Typer(help="Method configuration files.", no_args_is_help=True, rich_markup_mode="rich")
app.add_typer(config_app, name="config")

out = Console(highlight=False)
err = Console(stderr=True, highlight=False)
_state = {"debug": False, "stdout_is_data": False}

F = TypeVar("F", bound=Callable[..., Any])


def say(text: str) -> None:
    """Print user text on stdout as it is (no markup); on stderr while stdout carries data
    (``--clusters-out -``)."""
    (err if _state["stdout_is_data"] else out).print(Text(text), soft_wrap=True)


def warn(text: str) -> None:
    """A warning on stderr: ``warning: <text>`` (text printed as it is)."""
    err.print(Text.assemble(("warning: ", "bold yellow"), text), soft_wrap=True)


def handle_errors(fn: F) -> F:
    """Turn cloud2grid errors into a short message on stderr and the error's exit code."""

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return fn(*args, **kwargs)
        except Cloud2GridError as exc:
            if _state["debug"]:
                err.print(Text(traceback.format_exc().rstrip()))
            err.print(Text.assemble(("error: ", "bold red"), str(exc)), soft_wrap=True)
            raise typer.Exit(exc.exit_code) from None
        except KeyboardInterrupt:
            err.print("interrupted")
            raise typer.Exit(130) from None

    return wrapper  # type: ignore[return-value]


def _version(value: bool) -> None:
    if value:
        say(f"cloud2grid {__version__}")
        raise typer.Exit()


@app.callback()
def _main(
    version: Annotated[
        bool, typer.Option("--version", callback=_version, is_eager=True, help="Print the version and exit.")
    ] = False,
    debug: Annotated[bool, typer.Option("--debug", help="Show tracebacks on errors.")] = False,
) -> None:
    _state["debug"] = debug
    _state["stdout_is_data"] = False  # a command that prints data on stdout sets it


#: shown on stderr when a run starts compiling kernels (a cold numba cache: a fresh install)
COMPILING = "compiling kernels (first run only) …"


def _compiling() -> None:
    from cloud2grid.kernels._cache import cache_mode

    if cache_mode() == "off":  # nowhere to cache: every run compiles (read-only install, no HOME, no /tmp)
        err.print(Text("compiling kernels (every run: no writable cache directory; set NUMBA_CACHE_DIR) …"))
    else:
        err.print(Text(COMPILING))


def _compiled() -> None:
    from cloud2grid.kernels._compile import compiled

    rep = compiled()
    if rep.kernels:
        err.print(
            Text(
                f"compiled {rep.kernels} kernels in {rep.seconds:.1f} s; later runs load them from the cache"
            )
        )


def main() -> None:
    """Console-script entry point."""
    import cloud2grid.cli  # noqa: F401  (registers the commands)
    from cloud2grid.kernels._compile import watch

    watch(_compiling)  # numba is not imported here: commands that need no kernel never load it
    try:
        app()
    finally:
        _compiled()
