"""Evaluation: metrics on hand-made grids, label maps, ground truth grids, and the CLI."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from cloud2grid import GridSpec, PointCloud, PointLabel
from cloud2grid.cli import app
from cloud2grid.core.errors import ConfigError
from cloud2grid.pipelines.scoring import (
    classes_of,
    ground_truth_grid,
    point_classes,
    score_grid,
    score_points,
)
from tests.scenes import floor_box_wall_overhang

runner = CliRunner()


def test_score_grid_known_confusion_counts() -> None:
    gt = np.array([[100, 100, 100, 0, 0, 0, -1, -1]], np.int8)
    pred = np.array([[100, 0, -1, 100, 0, 0, 100, 0]], np.int8)
    s = score_grid(pred, gt)
    occ, free = s["occupied"], s["free"]  # type: ignore[index]
    assert (occ["tp"], occ["fp"], occ["fn"]) == (1, 1, 2)
    assert occ["precision"] == 0.5 and occ["recall"] == pytest.approx(1 / 3) and occ["iou"] == 0.25
    assert occ["f1"] == pytest.approx(2 * 0.5 * (1 / 3) / (0.5 + 1 / 3))
    assert (free["tp"], free["fp"], free["fn"]) == (2, 1, 1)
    assert s["false_free_rate"] == pytest.approx(1 / 3)  # one of three occupied cells called free
    assert s["coverage"] == pytest.approx(5 / 6)  # the -1 prediction on a known cell is undecided
    assert s["cells"] == {"gt_occupied": 3, "gt_free": 3, "gt_unknown": 2, "total": 8}


def test_score_grid_empty_state_gives_nan_not_crash() -> None:
    s = score_grid(np.zeros((2, 2), np.int8), np.zeros((2, 2), np.int8))
    assert math.isnan(s["occupied"]["precision"]) and s["free"]["f1"] == 1.0  # type: ignore[index]
    assert math.isnan(s["false_free_rate"])  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="shapes differ"):
        score_grid(np.zeros((2, 2)), np.zeros((2, 3)))


def test_label_maps() -> None:
    raw = np.array([40 | (7 << 16), 44, 48, 49, 60, 72, 0, 1, 10, 50, 252], np.uint32)
    np.testing.assert_array_equal(point_classes(raw, "semantickitti"), [1, 1, 1, 1, 1, 1, -1, -1, 0, 0, 0])
    learn = np.array([[9], [10], [11], [12], [17], [0], [1], [14]], np.int32)
    np.testing.assert_array_equal(point_classes(learn, "semantickitti-learning"), [1, 1, 1, 1, 1, -1, 0, 0])
    np.testing.assert_array_equal(
        point_classes(np.array([2, 7, 18, 1, 6, 0]), "asprs"), [1, -1, -1, -1, 0, -1]
    )
    unc = point_classes(np.array([2, 1, 0, 6]), "asprs", keep_unclassified=True)
    np.testing.assert_array_equal(unc, [1, -2, -2, 0])
    np.testing.assert_array_equal(point_classes(np.array([0, 1, 1], np.uint8), "mask"), [0, 1, 1])
    with pytest.raises(ConfigError, match="unknown label map 'nope'"):
        point_classes(raw, "nope")


def test_unclassified_las_points_are_settled_by_their_height_above_the_labelled_ground() -> None:
    """ASPRS 0/1 say nothing of ground (a partly classified tile leaves most bare ground in
    class 1): a class-1 point is non-ground only where it stands more than 0.3 m above the surface
    of the class-2 points, else ignored; classified points keep their class."""
    g = np.array([[x, y, 0.1 * x] for x in range(4) for y in range(4)], np.float32)  # a 0.1 slope
    probe = np.array(
        [[1.5, 1.5, 0.15 + 0.05], [1.5, 1.5, 0.15 + 0.29], [1.5, 1.5, 0.15 + 0.31], [2.5, 0.5, 0.25 + 2.0],
         [2.5, 0.5, 0.25 + 0.1]],
        np.float32,
    )  # fmt: skip
    cloud = PointCloud(np.vstack([g, probe]))
    labels = np.array([2] * len(g) + [1, 0, 1, 1, 6])
    classes = classes_of(cloud, labels, "asprs")
    np.testing.assert_array_equal(classes[: len(g)], 1)
    np.testing.assert_array_equal(classes[len(g) :], [-1, -1, 0, 0, 0])
    # no ground labelled at all: nothing to stand above, every unclassified point is ignored
    only = classes_of(PointCloud(probe), np.ones(len(probe), int), "asprs")
    np.testing.assert_array_equal(only, -1)


def test_ground_truth_grid_with_band_and_ignored_points() -> None:
    pts = np.array(
        [[0.05, 0.05, 0.0], [0.15, 0.05, 0.0], [0.15, 0.05, 0.5], [0.25, 0.05, 3.0], [0.35, 0.05, 0.4]],
        np.float32,
    )
    classes = np.array([1, 1, 0, 0, -1], np.int8)
    gt = ground_truth_grid(PointCloud(pts), classes, GridSpec(0.1, 4, 1), max_obstacle_height=2.0)
    np.testing.assert_array_equal(gt, [[0, 100, -1, -1]])  # the 3 m point is above the band, the last ignored


def test_score_points() -> None:
    labels = np.array(
        [PointLabel.GROUND, PointLabel.GROUND, PointLabel.OBSTACLE, PointLabel.IGNORED, PointLabel.GROUND]
    )
    classes = np.array([1, 0, 1, 0, -1], np.int8)
    s = score_points(labels, classes)
    assert (s["tp"], s["fp"], s["fn"], s["points"]) == (1, 1, 1, 4)
    assert s["precision"] == 0.5 and s["recall"] == 0.5


def _labelled_scene(tmp_path: Path) -> tuple[Path, Path]:
    pts, _ = floor_box_wall_overhang()
    np.save(tmp_path / "scene.npy", pts)
    labels = np.where(pts[:, 2] == 0.0, 9, 14).astype(np.int32)  # floor = road, the rest = fence
    np.save(tmp_path / "labels.npy", labels)
    return tmp_path / "scene.npy", tmp_path / "labels.npy"


def test_evaluate_cli_json_schema_and_perfect_scene(tmp_path: Path) -> None:
    pts, labels = _labelled_scene(tmp_path)
    res = runner.invoke(
        app, ["evaluate", str(pts), "-l", str(labels), "--label-map", "semantickitti-learning", "-r", "0.1",
              "--extent", "0,0,2,1", "--json"],
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    assert set(doc) == {"input", "labels", "label_map", "method", "grid", "clearance_band", "points", "cells",
                        "ground_segmentation", "terrain"}  # fmt: skip
    assert set(doc["cells"]) == {"occupied", "free", "false_free_rate", "coverage", "cells"}
    assert set(doc["cells"]["occupied"]) == {"tp", "fp", "fn", "precision", "recall", "f1", "iou"}
    # the height method is exact on this scene except where the floor under the box is ground truth free
    assert doc["cells"]["false_free_rate"] == 0.0
    assert doc["cells"]["occupied"]["recall"] == 1.0
    scene, _ = floor_box_wall_overhang()
    low_wall = int(np.count_nonzero((scene[:, 2] > 0) & (scene[:, 2] < 0.1)))  # box/wall samples below 0.1 m
    gs = doc["ground_segmentation"]
    assert (gs["fp"], gs["fn"]) == (low_wall, 0)  # they count as ground for the height band
    assert gs["tp"] == int(np.count_nonzero(scene[:, 2] == 0.0))
    table = runner.invoke(
        app, ["evaluate", str(pts), "-l", str(labels), "--label-map", "semantickitti-learning"]
    )
    assert table.exit_code == 0 and "false-free rate" in table.stdout


def test_evaluate_cli_errors(tmp_path: Path) -> None:
    pts, labels = _labelled_scene(tmp_path)
    np.save(tmp_path / "short.npy", np.zeros(10, np.int32))
    cases = [
        (["-l", str(labels), "--label-map", "nope"], 2, "is not one of"),
        (["-l", str(tmp_path / "short.npy")], 3, "10 labels for"),
        (["-l", str(tmp_path / "missing.label")], 3, "no such labels file"),
        ([], 3, "no classification field"),
    ]
    for args, code, msg in cases:
        res = runner.invoke(app, ["evaluate", str(pts), *args])
        assert res.exit_code == code, (args, res.output)
        assert msg in res.stderr


def test_evaluate_an_existing_map(tmp_path: Path) -> None:
    pts, labels = _labelled_scene(tmp_path)
    out = tmp_path / "m.yaml"
    conv = runner.invoke(app, ["convert", str(pts), "-o", str(out), "-r", "0.1", "--extent", "0,0,2,1"])
    assert conv.exit_code == 0, conv.output
    res = runner.invoke(
        app,
        [
            "evaluate",
            str(pts),
            "-l",
            str(labels),
            "--label-map",
            "semantickitti-learning",
            "--map",
            str(out),
            "--json",
        ],
    )
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    assert doc["method"].startswith("map ") and doc["ground_segmentation"] is None
    assert doc["grid"] == {"width": 20, "height": 10, "resolution": 0.1}
    assert doc["cells"]["false_free_rate"] == 0.0 and doc["cells"]["occupied"]["recall"] == 1.0


def _hill_labelled(tmp_path: Path) -> tuple[Path, Path, Path]:
    """A 20° hillside rising along +x (ground, learning label 9) with a bush 1.5 m high standing on
    it at x = 6 m (label 15) — 3.7 m above the plane z = 0 — and the true ground as its own file."""
    c = np.arange(-2.0, 8.0, 0.05) + 0.025
    x, y = np.meshgrid(c, np.arange(-2.0, 2.0, 0.05) + 0.025)
    ground = np.stack([x.ravel(), y.ravel(), np.tan(np.radians(20)) * np.maximum(x.ravel(), 0.0)], axis=1)
    bush = np.array([[6.0 + dx, dy, np.tan(np.radians(20)) * 6.0 + z] for dx in np.arange(0.0, 0.3, 0.05)
                     for dy in np.arange(0.0, 0.3, 0.05)
                     for z in np.arange(0.3, 1.5, 0.05)])  # fmt: skip
    pts = np.vstack([ground, bush]).astype(np.float32)
    labels = np.array([9] * len(ground) + [15] * len(bush), np.int32)
    np.save(tmp_path / "hill.npy", pts)
    np.save(tmp_path / "hill_labels.npy", labels)
    np.save(tmp_path / "hill_ground.npy", ground.astype(np.float32))
    return tmp_path / "hill.npy", tmp_path / "hill_labels.npy", tmp_path / "hill_ground.npy"


def test_evaluate_terrain_band_and_rmse(tmp_path: Path) -> None:
    from cloud2grid.pipelines.evaluate import evaluate_file

    pts, labels, truth = _hill_labelled(tmp_path)
    params = {"resolution": 0.1, "ground_model": "terrain", "max_obstacle_height": 2.0}
    res = evaluate_file(pts, labels, "semantickitti-learning", method="height", params=params,
                        ground_truth_ground=truth)  # fmt: skip
    assert res["clearance_band"]["reference"] == "terrain"
    # the bush stands 1.5 m above the hill: an obstacle in the ground truth and in the map
    assert res["cells"]["cells"]["gt_occupied"] == 9 and res["cells"]["occupied"]["recall"] == 1.0
    assert res["cells"]["false_free_rate"] == 0.0 and res["cells"]["free"]["f1"] > 0.99
    ter = res["terrain"]
    assert ter["reference"] == str(truth) and ter["covered"] == 1.0 and ter["rmse"] < 0.02
    # measured from the floor plane instead, the bush is 3.7 m up: above the band, not an obstacle
    plane = evaluate_file(pts, labels, "semantickitti-learning", method="height", params=params,
                          band_reference="plane")  # fmt: skip
    assert plane["cells"]["cells"]["gt_occupied"] == 0
    assert plane["terrain"]["reference"] == "ground-labelled points"
    # the CLI prints the RMSE
    out = runner.invoke(
        app, ["evaluate", str(pts), "-l", str(labels), "--label-map", "semantickitti-learning", "-r", "0.1",
              "--ground-truth-ground", str(truth), "--", "--ground-model", "terrain"],
    )  # fmt: skip
    assert out.exit_code == 0, out.output
    assert "terrain RMSE" in out.stdout


def test_evaluate_a_las_files_own_classes_with_the_asprs_map() -> None:
    """Without --labels a LAS file is scored against its own ASPRS classes: the label map must
    default to asprs (class 2 ground), not SemanticKITTI ids, which call every point non-ground."""
    las = Path(__file__).parent / "data" / "nebraska_sub.las"
    res = runner.invoke(app, ["evaluate", str(las), "--preset", "als", "--json"])
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    assert doc["label_map"] == "asprs"
    gs = doc["ground_segmentation"]
    assert gs["tp"] + gs["fn"] > 0  # the file's class-2 points are ground in the truth
    explicit = runner.invoke(app, ["evaluate", str(las), "--preset", "als", "--json", "--label-map", "asprs"])
    assert json.loads(explicit.stdout) == doc
