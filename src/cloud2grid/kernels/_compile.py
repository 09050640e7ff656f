"""Knowing when numba compiles: a first run on a cold cache compiles the kernels it uses.

numba reports a compilation (``numba:compile`` events) only when a kernel is not found in its
cache, so these events tell exactly when a run pays for compiling — no guessing from index
files or timings. ``watch(on_start)`` calls ``on_start`` once, when the first kernel of the
process starts compiling; ``compiled()`` says how many kernels compiled and how long it took.

Watching costs nothing until numba is imported: before that, a hook on the import system
registers the listener right after numba loads, so commands that never touch a kernel never
import numba. Kernels print nothing; the caller (the CLI, a node) decides what to show.
"""

from __future__ import annotations

import importlib.abc
import importlib.machinery
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from types import ModuleType
from typing import Any

__all__ = ["CompileReport", "compiled", "watch"]


@dataclass
class CompileReport:
    """Kernels compiled in this process since ``watch``: how many and the seconds it took
    (outermost compilations only: a kernel compiling the helpers it calls counts once)."""

    kernels: int = 0
    seconds: float = 0.0


_report = CompileReport()
_callbacks: list[Callable[[], None]] = []
_state = {"depth": 0, "started": 0.0, "announced": False, "listening": False}


def _on_start() -> None:
    if _state["depth"] == 0:
        _state["started"] = time.perf_counter()
        if not _state["announced"]:
            _state["announced"] = True
            for cb in _callbacks:
                cb()
    _state["depth"] += 1


def _on_end() -> None:
    _state["depth"] -= 1
    if _state["depth"] == 0:
        _report.kernels += 1
        _report.seconds += time.perf_counter() - _state["started"]


def _listen() -> None:
    if _state["listening"]:
        return
    _state["listening"] = True
    from numba.core import event

    class _Listener(event.Listener):
        def on_start(self, ev: Any) -> None:
            _on_start()

        def on_end(self, ev: Any) -> None:
            _on_end()

    event.register("numba:compile", _Listener())  # type: ignore[no-untyped-call]


class _AfterNumba(importlib.abc.MetaPathFinder):
    """Finds nothing itself; when ``numba`` is about to be imported it wraps numba's loader so
    that the listener is registered as soon as the module has run."""

    def find_spec(
        self, fullname: str, path: Sequence[str] | None, target: ModuleType | None = None
    ) -> importlib.machinery.ModuleSpec | None:
        if fullname != "numba":
            return None
        sys.meta_path.remove(self)
        spec = importlib.machinery.PathFinder.find_spec(fullname, path)
        if spec is None or spec.loader is None:
            return spec
        loader = spec.loader
        run = loader.exec_module

        def exec_module(module: ModuleType) -> None:
            run(module)
            _listen()

        loader.exec_module = exec_module  # type: ignore[method-assign]
        return spec


def watch(on_start: Callable[[], None] | None = None) -> None:
    """Count compilations from now on and call ``on_start`` when the first one begins (once per
    process). Does not import numba: when it is not loaded yet, the listener is registered the
    moment it is."""
    if on_start is not None:
        _callbacks.append(on_start)
    if "numba" in sys.modules:
        _listen()
    elif not any(isinstance(f, _AfterNumba) for f in sys.meta_path):
        sys.meta_path.insert(0, _AfterNumba())


def compiled() -> CompileReport:
    """What compiled since ``watch`` (zero kernels on a warm cache)."""
    return _report
