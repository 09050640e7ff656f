"""Compiled hot loops (numba, ``cache=True``): numpy arrays in, numpy arrays out.

Kernels know nothing of clouds, grids or the library's error types: grids arrive as
``geom, width, height`` (``kernels.binning``), and a value a kernel cannot work with
raises ``KernelLimitError``, which the method layer reports as a configuration error.
"""

from __future__ import annotations

from cloud2grid.kernels._cache import ensure_numba_cache

__all__ = ["KernelLimitError"]

ensure_numba_cache()  # before any kernel module decorates with cache=True (read-only installs)


class KernelLimitError(ValueError):
    """A parameter or input a kernel cannot handle (a non-positive size, or a cell/leaf so
    small for the cloud's extent that integer indices would overflow)."""
