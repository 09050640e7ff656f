"""Terrain kernels: a per-cell ground elevation model on a square lattice (arrays in, arrays out).

The lattice is axis-aligned in the cloud's frame: cell (i, j) covers ``[ox + i s, ox + (i + 1) s)
× [oy + j s, oy + (j + 1) s)``, stored flat at ``j * width + i``; ``lattice`` = (ox, oy, s).
Heights are metres along +z. ``cloud2grid.frames.terrain`` ties the steps together:

1. ``bin_points`` + ``cell_statistics`` — points sorted by cell; per occupied cell the *robust
   low* (the lowest height with ``min_consistent - 1`` more points within ``gap`` above it, so
   an isolated return below the rest does not count), the moments of the *ground band* (the
   points up to ``band`` above the robust low) and the count of points standing above the
   band (up to ``clear``). ``stream_statistics`` gives the same without sorting (lattices of few
   cells for their points).
2. ``patch_planes`` — a plane fitted to the band points of each cell's 3 × 3 patch (or of the
   cell alone when it holds enough points): a cell is a *ground candidate* when the plane
   fits (rms residual), is not too steep and little stands on the patch; its candidate height
   is the plane's height at the cell centre.
3. ``remove_dips`` + ``slope_envelope`` — the highest surface at or below every cell's robust
   low that rises no faster than ``rise`` per cell (two chamfer passes): a candidate standing
   more than a tolerance above it sits on something (a box, a desk, a car roof, a hedge top
   reached over its face) and is rejected. Isolated single-cell dips do not shape it.
4. ``grow_from_sensor`` — square rings outward from the sensor (GroundGrid's order): each cell
   predicts its height from the cells already grown around it (confidence-weighted) and
   accepts its candidate if it does not rise more than the slope allows over the distance
   since the last ground evidence; otherwise it keeps the prediction (the ground in front of
   a shadow continues into it). A candidate far *below* the prediction is tested along the
   line of sight: a return whose ray passed below known ground is impossible (reflection,
   multipath) and its cell is flagged. Only cells near points are visited; predictions cross
   the empty stretches between them along the ray back to the sensor.
   ``fill_outward`` fills the rest (and, without a sensor, everything) breadth-first.
5. ``bilinear`` / ``classify_points`` — terrain height under any point from the four nearest
   cell centres, and the point labels that follow from it.

The kernels live in themed modules and are re-exported here:
``terrain_cells``, ``terrain_pooled``, ``terrain_surface``,
``terrain_growth``, ``terrain_drops``, ``terrain_points`` (shared types: ``_arrays``)."""

from __future__ import annotations

from cloud2grid.kernels._arrays import K_LOW
from cloud2grid.kernels.terrain_cells import (
    bin_points,
    bin_runs,
    cell_statistics,
    lattice_bands,
    lattice_cells,
    off_plane_cells,
    patch_planes,
    plane_outliers,
    stream_statistics,
)
from cloud2grid.kernels.terrain_drops import terrain_drops
from cloud2grid.kernels.terrain_growth import (
    fill_outward,
    grow_from_sensor,
    plane_grade,
    step_cells,
    step_edges,
)
from cloud2grid.kernels.terrain_points import (
    accumulate_ground_cells,
    bilinear,
    binned_outliers,
    classify_points,
    lattice_to_grid,
    point_outliers,
    reduce_on_terrain,
    run_outliers,
)
from cloud2grid.kernels.terrain_pooled import pooled_ground
from cloud2grid.kernels.terrain_surface import (
    continue_planes,
    envelope_reject,
    evidence_gradient,
    lowest_surface,
    near_cells,
    pit_rims,
    remove_dips,
    slope_envelope,
    supported_cells,
)

__all__ = [
    "K_LOW",
    "accumulate_ground_cells",
    "bilinear",
    "bin_points",
    "bin_runs",
    "binned_outliers",
    "cell_statistics",
    "classify_points",
    "continue_planes",
    "envelope_reject",
    "evidence_gradient",
    "fill_outward",
    "grow_from_sensor",
    "lattice_bands",
    "lattice_cells",
    "lattice_to_grid",
    "lowest_surface",
    "near_cells",
    "off_plane_cells",
    "patch_planes",
    "pit_rims",
    "plane_grade",
    "plane_outliers",
    "point_outliers",
    "pooled_ground",
    "reduce_on_terrain",
    "remove_dips",
    "run_outliers",
    "slope_envelope",
    "step_cells",
    "step_edges",
    "stream_statistics",
    "supported_cells",
    "terrain_drops",
]
