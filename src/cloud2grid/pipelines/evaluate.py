"""``cloud2grid evaluate``: run a method on a labelled cloud (or load a map) and score it."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from cloud2grid.core.cloud import PointCloud
from cloud2grid.core.errors import (
    Cloud2GridError,
    ConfigError,
    CorruptFileError,
    InputError,
    InputNotFoundError,
)
from cloud2grid.pipelines.config import resolve_config
from cloud2grid.pipelines.scoring import (
    classes_of,
    ground_truth_grid,
    labelled_ground,
    score_grid,
    score_points,
    terrain_rmse,
)

__all__ = ["evaluate_file", "load_labels"]


def load_labels(path: Path | None, cloud: PointCloud, label_map: str) -> npt.NDArray[Any]:
    """Per-point labels: a SemanticKITTI ``.label`` (uint32), an ``.npy`` (labels or 0/1 mask),
    or — without a path — the cloud's own ``classification`` field (LAS)."""
    if path is None:
        if "classification" in cloud.fields:
            return cloud.fields["classification"]
        raise InputError(
            f"no --labels given and the cloud has no classification field (label map {label_map})"
        )
    if not path.is_file():
        raise InputNotFoundError("no such labels file", path)
    try:
        if path.suffix == ".label":
            if path.stat().st_size % 4:
                raise CorruptFileError(
                    f"size {path.stat().st_size} B is not a multiple of 4 (uint32 labels)", path
                )
            return np.fromfile(path, dtype="<u4")
        if path.suffix == ".npy":
            from cloud2grid.io.readers.npy import load_array

            return load_array(path, "labels").reshape(-1)
    except Cloud2GridError as exc:
        raise type(exc)(f"labels: {exc.problem}", path) from None
    except PermissionError:
        raise InputNotFoundError(
            "permission denied: the labels file cannot be read by this user", path
        ) from None
    except (ValueError, OSError) as exc:
        raise CorruptFileError(f"cannot read labels: {exc}", path) from None
    raise InputError("labels must be a .label (SemanticKITTI uint32) or .npy file", path)


def evaluate_file(
    input_path: str | Path,
    labels: str | Path | None,
    label_map: str,
    *,
    method: str | None = None,
    config: str | Path | None = None,
    params: dict[str, Any] | None = None,
    option_args: tuple[str, ...] = (),
    map_path: str | Path | None = None,
    format: str | None = None,
    source: dict[str, Any] | None = None,
    band_reference: str | None = None,
    ground_truth_ground: str | Path | None = None,
) -> dict[str, Any]:
    """Scores as a JSON-ready dict: cell-level per state, false-free rate, coverage,
    point-level ground segmentation when the method labels points (not with ``map_path``), and
    terrain RMSE when the grid has a ``terrain_height`` layer.

    ``band_reference``: what the ground-truth clearance band is measured from — ``plane``
    (``ground_z``) or ``terrain`` (the labelled ground surface); default ``terrain`` for a
    method with ``ground_model: terrain``, else ``plane``. ``ground_truth_ground``: a cloud file of
    reference ground points (e.g. ISPRS ``*-ground.pcd``) in the input's coordinates: the
    terrain RMSE is measured at those points (else at the ground-labelled points).
    """
    from cloud2grid.io.mapfile import read_map
    from cloud2grid.pipelines.convert import Converter, load_cloud

    cfg = resolve_config(method, config, params, option_args, source)
    raw, cloud, _prep = load_cloud(input_path, Converter(cfg), format=format)
    lab = load_labels(None if labels is None else Path(labels), raw, label_map)
    if len(lab) != len(cloud):
        dropped = (
            f" ({raw.dropped_nonfinite} non-finite points were dropped on reading)"
            if raw.dropped_nonfinite
            else ""
        )
        raise InputError(f"{len(lab)} labels for {len(cloud)} points{dropped}", labels or input_path)
    classes = classes_of(cloud, lab, label_map)
    if map_path is not None:
        grid = read_map(map_path)
        point_scores = None
    else:
        grid = cfg.method.run(cloud, cfg.params, None)
        point_scores = score_points(grid.point_labels, classes) if grid.point_labels is not None else None
    ground_z = float(getattr(cfg.params, "ground_z", 0.0) or 0.0)
    band = getattr(cfg.params, "max_obstacle_height", None)
    reference = band_reference or (
        "terrain" if getattr(cfg.params, "ground_model", "plane") == "terrain" else "plane"
    )
    if reference not in ("plane", "terrain"):
        raise ConfigError(f"band_reference must be plane or terrain, got {reference!r}")
    surface = labelled_ground(cloud, classes) if reference == "terrain" else None
    gt = ground_truth_grid(
        cloud, classes, grid.spec, ground_z=ground_z, max_obstacle_height=band, ground_height=surface
    )
    terrain = None
    if "terrain_height" in grid.layers:
        if ground_truth_ground is not None:
            ref = _reference_ground(Path(ground_truth_ground), raw, _prep.input_to_map, format)
        else:
            ref = cloud.xyz[(classes == 1) & cloud.finite_mask()]
        terrain = {
            "reference": str(ground_truth_ground)
            if ground_truth_ground is not None
            else "ground-labelled points",
            **terrain_rmse(grid.layers["terrain_height"], grid.spec, ref),
        }
    return {
        "input": str(input_path),
        "labels": str(labels) if labels is not None else "classification field",
        "label_map": label_map,
        "method": grid.method if map_path is None else f"map {map_path}",
        "grid": {"width": grid.spec.width, "height": grid.spec.height, "resolution": grid.spec.resolution},
        "clearance_band": {"reference": reference, "ground_z": ground_z, "max_obstacle_height": band},
        "points": {"total": len(cloud), "ground": int(np.count_nonzero(classes == 1)),
                   "non_ground": int(np.count_nonzero(classes == 0)), "ignored": int(np.count_nonzero(classes == -1))},
        "cells": score_grid(grid.data, gt),
        "ground_segmentation": point_scores,
        "terrain": terrain,
    }  # fmt: skip


def _reference_ground(
    path: Path, raw: PointCloud, input_to_map: npt.NDArray[np.float64], format: str | None
) -> npt.NDArray[np.float64]:
    """Reference ground points from ``path`` moved into the map's frame: back to the file's own
    coordinates (its reader's local origin / units), then the input's ``input_to_map``."""
    from cloud2grid.io.readers import read_cloud

    if not path.is_file():
        raise InputNotFoundError("no such ground-truth ground file", path)
    ref = read_cloud(path, format)
    xyz = ref.xyz[ref.finite_mask()].astype(np.float64)
    h = np.hstack([xyz, np.ones((len(xyz), 1))])
    if ref.file_to_cloud is not None:
        h = h @ np.linalg.inv(ref.file_to_cloud).T
    out: npt.NDArray[np.float64] = (h @ np.asarray(input_to_map, dtype=np.float64).T)[:, :3]
    return out
