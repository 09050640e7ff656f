"""Scoring grids against per-point ground-truth labels (numpy only, no I/O).

Ground truth on the method's own GridSpec: a cell is **occupied** if it holds any
non-ground point within the clearance band, **free** if it holds only ground
points, **unknown** if it holds none (ignored / unlabelled points do not count).
The clearance band drops non-ground points higher than ``max_obstacle_height``
above the ground, as the methods do: above ``ground_z`` (the plane, in the cloud's
z-up frame, m), or — for methods on the terrain model — above the *labelled ground
surface* (``labelled_ground``: linear interpolation between the ground-labelled points),
so that a tree 5 m above a hillside is not an obstacle because the hill rises 4 m.

Some classes say nothing of ground: ASPRS 0 (never classified) and 1 (unclassified) hold, in
partly classified LAS files, most of the bare ground (Autzen's sample: 57 % of its class-1 points
lie within 0.1 m of the surface of its class-2 points). ``classes_of`` settles such a point by its
height: non-ground where it stands more than ``UNCLASSIFIED_CLEARANCE`` above the labelled ground
surface, else ignored (neither ground nor obstacle evidence).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from cloud2grid.core.cloud import PointCloud
from cloud2grid.core.errors import ConfigError
from cloud2grid.core.grid import FREE, OCCUPIED, UNKNOWN, GridSpec
from cloud2grid.core.labels import PointLabel
from cloud2grid.kernels.binning import cell_indices

__all__ = [
    "LABEL_MAPS",
    "LabelMap",
    "classes_of",
    "ground_truth_grid",
    "labelled_ground",
    "point_classes",
    "score_grid",
    "score_points",
    "terrain_rmse",
]

GROUND, NON_GROUND, IGNORE = 1, 0, -1
#: ``point_classes(..., keep_unclassified=True)``: a class that says nothing of ground
UNCLASSIFIED = -2
#: an unclassified point standing more than this above the labelled ground surface is non-ground, m
UNCLASSIFIED_CLEARANCE = 0.3


@dataclass(frozen=True)
class LabelMap:
    """How raw label values map to ground / non-ground / ignored."""

    name: str
    ground: frozenset[int]
    ignore: frozenset[int]
    mask: int | None = None  # raw value & mask first (SemanticKITTI: lower 16 bits)
    description: str = ""
    #: values that say nothing of ground, settled by height (``classes_of``)
    unclassified: frozenset[int] = frozenset()


LABEL_MAPS: dict[str, LabelMap] = {
    m.name: m
    for m in (
        LabelMap(
            "semantickitti",
            frozenset({40, 44, 48, 49, 60, 72}),
            frozenset({0, 1}),
            0xFFFF,
            "raw SemanticKITTI .label (uint32; class = value & 0xFFFF): road, parking, sidewalk, "
            "other-ground, lane-marking, terrain = ground; unlabeled, outlier ignored",
        ),
        LabelMap(
            "semantickitti-learning",
            frozenset({9, 10, 11, 12, 17}),
            frozenset({0}),
            None,
            "19-class SemanticKITTI learning map: road, parking, sidewalk, other-ground, terrain = ground; 0 ignored",
        ),
        LabelMap(
            "asprs",
            frozenset({2}),
            frozenset({7, 18}),
            None,
            "ASPRS LAS classes: 2 ground; 7, 18 noise ignored; 0, 1 (never classified, unclassified) "
            "non-ground only where they stand more than 0.3 m above the ground-labelled surface, else ignored",
            frozenset({0, 1}),
        ),
        LabelMap("mask", frozenset({1}), frozenset(), None, "0/1 ground mask: 1 = ground"),
    )
}


def point_classes(
    labels: npt.ArrayLike, label_map: str | LabelMap, *, keep_unclassified: bool = False
) -> npt.NDArray[np.int8]:
    """(N,) int8: 1 ground, 0 non-ground, −1 ignored — and the label map's unclassified values
    ignored too, or ``UNCLASSIFIED`` (−2) with ``keep_unclassified`` (``classes_of`` settles them)."""
    m = LABEL_MAPS.get(label_map) if isinstance(label_map, str) else label_map
    if m is None:
        raise ConfigError(f"unknown label map {label_map!r}; known: {', '.join(LABEL_MAPS)}")
    raw = np.asarray(labels).reshape(-1)
    if not np.issubdtype(raw.dtype, np.integer):
        if (
            np.issubdtype(raw.dtype, np.floating)
            and np.all(np.isfinite(raw))
            and np.all(raw == np.round(raw))
        ):
            raw = raw.astype(np.int64)
        else:
            raise ConfigError(f"labels must be integers, got {raw.dtype}")
    values = raw.astype(np.int64) & m.mask if m.mask is not None else raw.astype(np.int64)
    out = np.full(values.shape, NON_GROUND, dtype=np.int8)
    out[np.isin(values, list(m.ground))] = GROUND
    out[np.isin(values, list(m.ignore))] = IGNORE
    if m.unclassified:
        out[np.isin(values, list(m.unclassified))] = UNCLASSIFIED if keep_unclassified else IGNORE
    return out


def classes_of(
    cloud: PointCloud, labels: npt.ArrayLike, label_map: str | LabelMap,
    clearance: float = UNCLASSIFIED_CLEARANCE,
) -> npt.NDArray[np.int8]:  # fmt: skip
    """(N,) int8 classes of ``cloud``'s points (1 ground, 0 non-ground, −1 ignored), the label map's
    unclassified values settled by height: non-ground where the point stands more than
    ``clearance`` m above the labelled ground surface (``labelled_ground``), else ignored."""
    classes = point_classes(labels, label_map, keep_unclassified=True)
    unc = classes == UNCLASSIFIED
    if not unc.any():
        return classes
    if len(classes) != len(cloud):
        raise ConfigError(f"{len(classes)} labels for {len(cloud)} points")
    surface = labelled_ground(cloud, classes)
    with np.errstate(invalid="ignore"):
        standing = cloud.xyz[:, 2].astype(np.float64) - surface > clearance
    classes[unc] = np.where(standing[unc], NON_GROUND, IGNORE)
    return classes


def ground_truth_grid(
    cloud: PointCloud,
    classes: npt.NDArray[np.int8],
    spec: GridSpec,
    *,
    ground_z: float = 0.0,
    max_obstacle_height: float | None = None,
    ground_height: npt.NDArray[np.floating[Any]] | None = None,
) -> npt.NDArray[np.int8]:
    """(height, width) int8 ground-truth grid from per-point classes; see the module docstring.

    ``ground_height`` (N,): the band is measured above this per-point ground height (the labelled
    ground surface, ``labelled_ground``) instead of the plane at ``ground_z``."""
    if len(classes) != len(cloud):
        raise ConfigError(f"{len(classes)} labels for {len(cloud)} points")
    idx = cell_indices(cloud.xyz, *spec.raster())
    ok = idx >= 0
    non_ground = ok & (classes == NON_GROUND)
    if max_obstacle_height is not None:
        base = np.float32(ground_z) if ground_height is None else np.asarray(ground_height, dtype=np.float32)
        with np.errstate(invalid="ignore"):
            non_ground &= ~(cloud.xyz[:, 2] - base > np.float32(max_obstacle_height))
    ground = ok & (classes == GROUND)
    n = spec.n_cells
    gt = np.full(n, UNKNOWN, dtype=np.int8)
    gt[np.bincount(idx[ground], minlength=n) > 0] = FREE
    gt[np.bincount(idx[non_ground], minlength=n) > 0] = OCCUPIED
    return gt.reshape(spec.shape)


def labelled_ground(cloud: PointCloud, classes: npt.NDArray[np.int8]) -> npt.NDArray[np.float64]:
    """(N,) height of the labelled ground surface under every point, m: linear interpolation between
    the ground-labelled points (Delaunay), the nearest ground point outside their hull; NaN for
    all when no point is labelled ground."""
    from scipy.interpolate import griddata

    xyz = cloud.xyz.astype(np.float64)
    fin = np.isfinite(xyz).all(axis=1)
    g = fin & (classes == GROUND)
    out = np.full(len(xyz), np.nan)
    if np.count_nonzero(g) < 3:
        return out
    lin = griddata(xyz[g, :2], xyz[g, 2], xyz[fin, :2], method="linear")
    near = griddata(xyz[g, :2], xyz[g, 2], xyz[fin, :2], method="nearest")
    out[fin] = np.where(np.isnan(lin), near, lin)
    return out


def terrain_rmse(
    grid_terrain: npt.NDArray[np.float32], spec: GridSpec, ground_xyz: npt.NDArray[np.floating[Any]]
) -> dict[str, float]:
    """RMSE (m) of a terrain layer (the map's ``terrain_height``, sampled at the cell under each
    point) against reference ground points (N, 3) in the map's frame, with the mean error (bias),
    the 95th percentile of the absolute error and the share of points the terrain covers."""
    pts = np.asarray(ground_xyz, dtype=np.float32)
    idx = cell_indices(pts, *spec.raster())
    ok = idx >= 0
    z = np.full(len(pts), np.nan, dtype=np.float64)
    z[ok] = np.asarray(grid_terrain, dtype=np.float64).ravel()[idx[ok]]
    err = z - pts[:, 2]
    fin = np.isfinite(err)
    if not fin.any():
        return {"rmse": float("nan"), "bias": float("nan"), "p95_abs": float("nan"), "covered": 0.0,
                "points": len(pts)}  # fmt: skip
    e = err[fin]
    return {
        "rmse": float(np.sqrt(np.mean(e**2))),
        "bias": float(np.mean(e)),
        "p95_abs": float(np.percentile(np.abs(e), 95)),
        "covered": float(np.count_nonzero(fin)) / len(pts),
        "points": len(pts),
    }


@dataclass
class StateScore:
    """Precision, recall, F1 and IoU of one state over the ground-truth-known cells."""

    tp: int
    fp: int
    fn: int
    precision: float = field(init=False)
    recall: float = field(init=False)
    f1: float = field(init=False)
    iou: float = field(init=False)

    def __post_init__(self) -> None:
        self.precision = _div(self.tp, self.tp + self.fp)
        self.recall = _div(self.tp, self.tp + self.fn)
        self.f1 = _div(2 * self.tp, 2 * self.tp + self.fp + self.fn)
        self.iou = _div(self.tp, self.tp + self.fp + self.fn)


def _div(a: int, b: int) -> float:
    return float(a) / b if b else float("nan")


def score_grid(pred: npt.ArrayLike, gt: npt.ArrayLike) -> dict[str, object]:
    """Cell-level scores of a predicted grid against ground truth of the same shape.

    Per state (occupied ≥ 65, free 0..19 — values between count as undecided),
    over cells whose ground truth is known: precision = TP / (cells predicted in the state),
    recall = TP / (cells truly in it), F1, IoU. ``false_free_rate`` = truly occupied cells
    predicted free / truly occupied cells; ``coverage`` = known cells the method decided.
    """
    p = np.asarray(pred).astype(np.int16)
    g = np.asarray(gt).astype(np.int16)
    if p.shape != g.shape:
        raise ConfigError(f"grid shapes differ: predicted {p.shape}, ground truth {g.shape}")
    known = g != UNKNOWN
    p_occ = (p >= 65) & known
    p_free = (p >= 0) & (p <= 19) & known
    g_occ, g_free = g == OCCUPIED, g == FREE
    out: dict[str, object] = {}
    for name, ps, gs in (("occupied", p_occ, g_occ), ("free", p_free, g_free)):
        tp = int(np.count_nonzero(ps & gs))
        out[name] = StateScore(tp, int(np.count_nonzero(ps & ~gs)), int(np.count_nonzero(gs & ~ps))).__dict__
    n_occ = int(np.count_nonzero(g_occ))
    out["false_free_rate"] = _div(int(np.count_nonzero(g_occ & p_free)), n_occ)
    out["coverage"] = _div(int(np.count_nonzero(known & (p_occ | p_free))), int(np.count_nonzero(known)))
    out["cells"] = {
        "gt_occupied": n_occ,
        "gt_free": int(np.count_nonzero(g_free)),
        "gt_unknown": int(np.count_nonzero(~known)),
        "total": int(g.size),
    }
    return out


def score_points(point_labels: npt.ArrayLike, classes: npt.NDArray[np.int8]) -> dict[str, float | int]:
    """Point-level ground segmentation (Patchwork++'s metric) over non-ignored labelled points.

    Predicted ground = points the method labelled GROUND (traversable); everything else it
    labelled (obstacle, ignored, no-normal) counts as predicted non-ground.
    """
    lab = np.asarray(point_labels).reshape(-1)
    if len(lab) != len(classes):
        raise ConfigError(f"{len(lab)} point labels for {len(classes)} ground-truth classes")
    use = (classes != IGNORE) & (lab != PointLabel.INVALID)
    pg = (lab == PointLabel.GROUND) & use
    tg = (classes == GROUND) & use
    tp = int(np.count_nonzero(pg & tg))
    fp = int(np.count_nonzero(pg & ~tg))
    fn = int(np.count_nonzero(tg & ~pg))
    s = StateScore(tp, fp, fn)
    return {"precision": s.precision, "recall": s.recall, "f1": s.f1, "tp": tp, "fp": fp, "fn": fn,
            "points": int(np.count_nonzero(use))}  # fmt: skip
