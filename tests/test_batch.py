"""``cloud2grid batch``: one task per input on a dask LocalCluster (2 workers, as CI runs it)
or an existing scheduler; failures reported per input; the merged map is the serial run's
and, for tiles of one cloud, the one-pass map of the whole cloud."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import distributed  # the [dask] extra is part of the dev install: CI runs these on a real LocalCluster
import laspy
import numpy as np
from typer.testing import CliRunner

from cloud2grid.cli import app
from cloud2grid.io.mapfile import read_map
from cloud2grid.pipelines.batch import BatchJob, merge_results, run_batch
from cloud2grid.pipelines.convert import convert_file

from .test_stream import write_pcd, yard


def _tiles(tmp_path: Path) -> tuple[list[Path], Path]:
    """The yard cut into three overlapping PCD tiles, a corrupt file, and the whole cloud."""
    pts = yard(40_000)
    whole = write_pcd(tmp_path / "whole.pcd", pts)
    cuts = [(-1e9, 4.1), (3.9, 8.3), (8.0, 1e9)]
    files = [
        write_pcd(tmp_path / f"tile{i}.pcd", pts[(pts[:, 0] >= a) & (pts[:, 0] < b)])
        for i, (a, b) in enumerate(cuts)
    ]
    bad = tmp_path / "broken.pcd"
    bad.write_bytes(files[0].read_bytes()[:300])
    return [files[0], bad, files[1], files[2]], whole


def test_local_cluster_matches_serial_and_the_whole_cloud(tmp_path: Path) -> None:
    inputs, whole = _tiles(tmp_path)
    job = BatchJob(params={"resolution": 0.05}, out_dir=str(tmp_path / "serial"), png=False)
    serial = run_batch(inputs, job, serial=True)
    job_d = BatchJob(params={"resolution": 0.05}, out_dir=str(tmp_path / "dask"), png=False)
    done: list[str] = []
    dask = run_batch(inputs, job_d, workers=2, on_done=lambda r: done.append(r.input))
    assert dask.where == "LocalCluster of 2 worker processes"
    assert sorted(done) == sorted(str(p) for p in inputs)
    for rep in (serial, dask):
        assert [r.ok for r in rep.results] == [True, False, True, True]
        assert "broken.pcd" in rep.failed[0].error and rep.exit_code == 3
        assert rep.merged is not None
    assert serial.merged.spec == dask.merged.spec
    assert np.array_equal(serial.merged.data, dask.merged.data)
    assert np.array_equal(read_map(tmp_path / "dask/merged.yaml").data, dask.merged.data)
    assert (tmp_path / "dask/tile2.yaml").is_file() and not (tmp_path / "dask/broken.yaml").exists()
    one = convert_file(whole, tmp_path / "one.yaml", params={"resolution": 0.05}, png=False).grid
    assert dask.merged.spec == one.spec  # occupied wins, free where any ground: the union's map
    assert np.array_equal(dask.merged.data, one.data)


def test_existing_scheduler(tmp_path: Path) -> None:
    inputs, _ = _tiles(tmp_path)
    inputs = [p for p in inputs if p.name != "broken.pcd"]
    job = BatchJob(params={"resolution": 0.1}, out_dir=str(tmp_path / "a"), png=False)
    serial = run_batch(inputs, job, serial=True)
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, dashboard_address=None, processes=True
    ) as cl:
        job_b = BatchJob(params={"resolution": 0.1}, out_dir=str(tmp_path / "b"), png=False)
        rep = run_batch(inputs, job_b, scheduler=cl.scheduler_address)
    assert rep.where.startswith(f"dask cluster at {cl.scheduler_address}") and rep.exit_code == 0
    assert np.array_equal(rep.merged.data, serial.merged.data) and rep.merged.spec == serial.merged.spec


def test_las_tiles_with_their_own_local_origins_merge_in_one_frame(tmp_path: Path) -> None:
    pts = yard(30_000).astype(np.float64)
    pts[:, 0] *= 20.0  # 240 m wide: the tiles' local origins (100 m steps) differ
    pts[:, :2] = np.round(pts[:, :2] + (636_050.0, 848_960.0), 3)
    # a point exactly on a cell border falls on the side float32 rounding puts it, which depends on the
    # local origin it is stored against: keep the test points off the 0.1 m borders
    mm = np.round(pts[:, :2] * 1000).astype(np.int64) % 100
    pts = pts[(mm != 0).all(axis=1)]

    def las(path: Path, sel: np.ndarray) -> Path:
        header = laspy.LasHeader(point_format=3, version="1.2")
        header.offsets = [636_000.0, 848_900.0, 0.0]
        header.scales = [0.001, 0.001, 0.001]
        d = laspy.LasData(header)
        d.x, d.y, d.z = pts[sel, 0], pts[sel, 1], pts[sel, 2]
        d.write(path)
        return path

    a = las(tmp_path / "a.las", pts[:, 0] < 636_180.0)
    b = las(tmp_path / "b.las", pts[:, 0] >= 636_170.0)
    whole = las(tmp_path / "whole.las", np.ones(len(pts), dtype=bool))
    rep = run_batch(
        [a, b], BatchJob(params={"resolution": 0.1}, out_dir=str(tmp_path / "o"), png=False), serial=True
    )
    assert rep.results[0].frame["input_to_map"] != rep.results[1].frame["input_to_map"]  # own local origins
    one = convert_file(whole, tmp_path / "one.yaml", params={"resolution": 0.1}, png=False).grid
    assert rep.merged.spec == one.spec and np.array_equal(rep.merged.data, one.data)
    assert merge_results(list(reversed(rep.results))).data.tobytes() == rep.merged.data.tobytes()


def test_cli_batch_reports_failures_and_exits_3(tmp_path: Path) -> None:
    inputs, _ = _tiles(tmp_path)
    r = CliRunner().invoke(
        app,
        ["batch", *map(str, inputs), "-o", str(tmp_path / "out"), "--workers", "2", "-r", "0.1", "--no-png"],
    )
    assert r.exit_code == 3, r.output
    assert "3 of 4 inputs converted" in r.output and "LocalCluster of 2 worker processes" in r.output
    assert "failed:" in r.output and "broken.pcd" in r.output
    assert (tmp_path / "out/merged.yaml").is_file()
    r = CliRunner().invoke(app, ["batch", str(inputs[0]), "-o", str(tmp_path / "s"), "--serial", "--no-png"])
    assert r.exit_code == 0 and "1 of 1 inputs converted" in r.output and "(serial)" in r.output


def test_bags_one_task_each(tmp_path: Path) -> None:
    from cloud2grid import PointCloud

    from .bagutil import write_bag

    pts = yard(20_000)
    sec = 10**9
    bags = []
    for b, (a, z) in enumerate(((-1e9, 6.0), (6.0, 1e9))):
        part = pts[(pts[:, 0] >= a) & (pts[:, 0] < z)]
        clouds = [(sec * (k + 1), PointCloud(part[k::3], frame_id="lidar")) for k in range(3)]
        bags.append(
            write_bag(
                tmp_path / f"run{b}.bag", clouds, ros1=True, static=[("map", "lidar", (0.0, 0.0, 0.0), 0.0)]
            )
        )
    wrong = write_bag(
        tmp_path / "other.bag",
        [(sec, PointCloud(pts[:100], frame_id="lidar"))],
        ros1=True,
        topic="/scan_points",
    )
    inputs = [bags[0], wrong, bags[1]]
    job = {"params": {"resolution": 0.1}, "topic": "/points", "target_frame": "map", "png": False}
    serial = run_batch(inputs, BatchJob(out_dir=str(tmp_path / "s"), **job), serial=True)
    dask = run_batch(inputs, BatchJob(out_dir=str(tmp_path / "d"), **job), workers=2)
    for rep in (serial, dask):
        assert [r.ok for r in rep.results] == [True, False, True]
        assert "/scan_points" in rep.failed[0].error or "/points" in rep.failed[0].error
        assert rep.results[0].points == 3  # frames of the bag
        assert (Path(rep.results[0].written[0]).parent / "map.yaml").is_file()
    assert dask.merged.spec == serial.merged.spec and np.array_equal(dask.merged.data, serial.merged.data)
    one = convert_file(
        write_pcd(tmp_path / "all.pcd", pts), tmp_path / "one.yaml", params={"resolution": 0.1}, png=False
    ).grid
    assert dask.merged.spec.frame_id == "map"  # the bags' target frame
    assert replace(dask.merged.spec, frame_id="") == one.spec and np.array_equal(dask.merged.data, one.data)


def test_inputs_in_other_units_are_refused_as_scaled_not_rotated(tmp_path: Path) -> None:
    """A LAS tile in international feet beside one in metres: the map frames differ by a scale
    (0.3048), not a rotation; the refusal says so instead of blaming the floor alignment."""
    data = Path(__file__).parent / "data"
    feet, metres = data / "autzen_sub.laz", data / "yard.copc.laz"
    r = CliRunner().invoke(
        app, ["batch", str(feet), str(metres), "-o", str(tmp_path / "o"), "--serial", "--no-png", "-r", "0.5"]
    )
    assert r.exit_code == 2, r.output
    msg = " ".join(r.stderr.split())
    assert "yard.copc.laz: its map frame is scaled by 0.3048 against" in msg and "rotated" not in msg
    assert not (tmp_path / "o" / "merged.yaml").exists()
