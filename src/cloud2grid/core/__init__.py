"""The data model: point clouds, grids, labels and errors (numpy only, no I/O)."""
