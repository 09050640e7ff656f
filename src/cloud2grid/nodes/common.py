"""What every live node shares: one Converter from the node's parameters, as ``convert`` builds it.

Node parameters are the config keys of ``cloud2grid config dump`` under their own names:
``method``, ``config`` (a YAML config file), the input keys (``preset``, ``frame``,
``sensor_pose``, ``align_ground``, ``ground``) and the method's parameters; the node's own
keys (``target_frame``, ``tf_timeout`` …) are passed in ``reserved``.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import time
from collections.abc import Collection, Mapping
from typing import Any

from cloud2grid.core.errors import ConfigError
from cloud2grid.methods import available, get_method
from cloud2grid.pipelines.config import SOURCE_KEYS, did_you_mean
from cloud2grid.pipelines.convert import Converter

__all__ = ["NODE_INPUT_KEYS", "HeapTrimmer", "converter_from_params"]

#: input keys a node takes (depth-image keys do not apply to PointCloud2 input)
NODE_INPUT_KEYS = ("preset", "frame", "sensor_pose", "align_ground", "ground")


def converter_from_params(
    params: Mapping[str, Any], reserved: Collection[str] = ()
) -> tuple[Converter, list[str]]:
    """(converter, warnings) from a node's parameters.

    Parameters of *other* methods (left on a parameter server by an earlier run with another
    method) are ignored with one warning; a name no method has is a ConfigError with the
    close matches, as in ``convert``.
    """
    method = get_method(str(params.get("method") or "height"))
    own = set(method.params.model_fields)
    others = {k for name in available() if name != method.name for k in get_method(name).params.model_fields}
    values: dict[str, Any] = {}
    source: dict[str, Any] = {}
    ignored: list[str] = []
    for key, value in params.items():
        if key in ("method", "config") or key in reserved:
            continue
        if key in NODE_INPUT_KEYS:
            source[key] = value
        elif key in own:
            values[key] = value
        elif key in others:
            ignored.append(key)
        elif key in SOURCE_KEYS:
            raise ConfigError(f"parameter {key!r} applies to depth images, not to PointCloud2 input")
        else:
            known = sorted(own | set(NODE_INPUT_KEYS) | set(reserved) | {"method", "config"})
            raise ConfigError(f"unknown parameter {key!r}{did_you_mean(key, known)}")
    warnings = []
    if ignored:
        warnings.append(
            f"ignoring parameters of other methods (not {method.name!r}): {', '.join(sorted(ignored))}"
        )
    config = params.get("config") or None
    return Converter.from_options(method.name, config, values, (), source), warnings


class HeapTrimmer:
    """Hands the heap's free pages back to the OS at most every *every_s* seconds (glibc only).

    A node frees every frame's arrays, but glibc keeps what it freed: each time frames overlap
    (a slow frame while the next arrives) the heap's high-water mark rises, and resident memory
    creeps up over hours with nothing leaking. ``malloc_trim(0)`` releases the free pages in the
    middle of every arena as well as at the top (a few ms for a few hundred MiB). Elsewhere
    (musl, macOS, Windows) this is a no-op.
    """

    def __init__(self, every_s: float = 1.0) -> None:
        self.every_s = every_s
        self._last = time.monotonic()
        self._trim: Any = None
        name = ctypes.util.find_library("c")
        try:
            libc = ctypes.CDLL(name) if name else None
        except OSError:  # pragma: no cover - no loadable C library
            libc = None
        trim = getattr(libc, "malloc_trim", None)
        if trim is not None:
            trim.argtypes = [ctypes.c_size_t]
            trim.restype = ctypes.c_int
            self._trim = trim

    @property
    def available(self) -> bool:
        return self._trim is not None

    def __call__(self) -> bool:
        """Trim if *every_s* passed since the last trim; True when it trimmed."""
        now = time.monotonic()
        if self._trim is None or now - self._last < self.every_s:
            return False
        self._last = now
        self._trim(0)
        return True
