"""Compiled hot loops (numba, ``cache=True``): numpy arrays in, numpy arrays out.

Kernels know nothing of clouds, grids or the library's error types: grids arrive as
``geom, width, height`` (``kernels.binning``), and a value a kernel cannot work with
raises ``KernelLimitError``, which the method layer reports as a configuration error.
"""

from __future__ import annotations

__all__ = ["KernelLimitError"]


class KernelLimitError(ValueError):
    """A parameter or input a kernel cannot handle (a non-positive size, or a cell/leaf so
    small for the cloud's extent that integer indices would overflow)."""
