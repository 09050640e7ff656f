"""Compiled hot loops (numba, ``cache=True``): numpy arrays in, numpy arrays out."""
