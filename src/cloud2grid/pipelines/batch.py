"""Many inputs, one map: ``cloud2grid batch`` — one task per file or bag, on dask.distributed.

Every input is one task (``convert_item``): a cloud file is converted like ``convert`` does
it (streamed when one pass would not fit the worker's memory budget), a bag like ``bag
--accumulate``; the task writes the input's own map under the output directory and returns
its grid. A failing input is reported and the others go on. The grids are then merged —
occupied wins over free, unknown only where no input saw the cell (``core.grid.merge_grids``,
which does not depend on the order) — after moving each into the first input's map frame
(each input's ``input_to_map``: LAS tiles of one survey come out in one frame however their
local origins differ), so the merged map of a cluster run is the serial run's, cell for cell.

Scheduling: ``run_batch(..., scheduler=None)`` starts a ``distributed.LocalCluster`` of
``workers`` processes; ``scheduler="tcp://host:8786"`` uses an existing cluster (its workers
need the inputs and the output directory at the same paths: a shared file system);
``serial=True`` runs the tasks in this process, one after the other (no dask needed).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from cloud2grid.core.errors import Cloud2GridError, ConfigError, InputError
from cloud2grid.core.extras import require
from cloud2grid.core.grid import GridSpec, OccupancyGrid, merge_grids

__all__ = ["BatchJob", "BatchReport", "ItemResult", "convert_item", "merge_results", "run_batch"]


@dataclass(frozen=True)
class BatchJob:
    """What every task does (picklable: it travels to the workers).

    Attributes:
        method, config, params, option_args, source: the conversion (as for ``Converter.from_options``).
        out_dir: where each input's map goes (``<out>/<name>.yaml``; a bag's in ``<out>/<name>/``).
        topic, target_frame: for bags: the PointCloud2 topic and the frame to accumulate in.
        memory: a worker's memory budget, bytes (None: half of what it has available).
        png: write a preview per input.
    """

    method: str | None = None
    config: str | None = None
    params: dict[str, Any] = field(default_factory=dict)
    option_args: tuple[str, ...] = ()
    source: dict[str, Any] = field(default_factory=dict)
    out_dir: str = "out"
    topic: str | None = None
    target_frame: str | None = None
    memory: int | None = None
    png: bool = True


@dataclass
class ItemResult:
    """One input's outcome: its grid (data and geometry only) and where its map frame lies."""

    index: int
    input: str
    ok: bool
    spec: GridSpec | None = None
    data: npt.NDArray[np.int8] | None = None
    input_to_map: npt.NDArray[np.float64] | None = None
    frame: dict[str, Any] = field(default_factory=dict)
    written: list[str] = field(default_factory=list)
    error: str = ""
    exit_code: int = 0
    seconds: float = 0.0
    points: int = 0
    streamed: bool = False

    def grid(self) -> OccupancyGrid:
        assert self.spec is not None and self.data is not None
        return OccupancyGrid(self.spec, self.data)


@dataclass
class BatchReport:
    """The whole batch: per-input results (input order), the merged grid, files written."""

    results: list[ItemResult]
    merged: OccupancyGrid | None
    written: list[Path]
    seconds: float
    where: str

    @property
    def failed(self) -> list[ItemResult]:
        return [r for r in self.results if not r.ok]

    @property
    def exit_code(self) -> int:
        """0 when every input converted; else the most severe failure's exit code (3 input,
        4 output, 2 configuration, 1 anything else)."""
        codes = {r.exit_code for r in self.failed}
        for c in (1, 4, 2, 3):
            if c in codes:
                return c
        return 0


def _is_bag(path: Path) -> bool:
    return path.suffix in (".bag", ".mcap", ".db3") or (path.is_dir() and (path / "metadata.yaml").is_file())


def _names(inputs: Sequence[Path]) -> list[str]:
    """Output names per input: the stem, made unique with the input's position when needed."""
    stems = [p.stem if p.is_file() or p.suffix else p.name for p in inputs]
    return [s if stems.count(s) == 1 else f"{s}_{i}" for i, s in enumerate(stems)]


def convert_item(index: int, path: str, name: str, job: BatchJob) -> ItemResult:
    """The task: convert one input and write its map; failures come back as a result."""
    t0 = time.perf_counter()
    res = ItemResult(index, path, False)
    try:
        p = Path(path)
        out = Path(job.out_dir)
        if _is_bag(p):
            grid, prep_m, written, n = _bag(p, out / name, job)
        else:
            grid, prep_m, written, n, res.streamed = _file(p, out / f"{name}.yaml", job)
        res.ok = True
        res.spec, res.data = grid.spec, grid.data
        res.input_to_map = prep_m
        res.frame = dict(grid.extras.get("frame", {}))
        res.written = [str(w) for w in written]
        res.points = n
    except Cloud2GridError as exc:
        res.error, res.exit_code = str(exc), exc.exit_code
    except MemoryError:
        res.error, res.exit_code = f"{path}: out of memory", 1
    except Exception as exc:  # a bug or a library's crash: reported for this input only
        res.error, res.exit_code = f"{path}: unexpected {type(exc).__name__}: {exc}", 1
    res.seconds = time.perf_counter() - t0
    return res


def _file(path: Path, yaml_path: Path, job: BatchJob) -> tuple[OccupancyGrid, Any, list[Path], int, bool]:
    from cloud2grid.io.outputs import write_outputs
    from cloud2grid.io.readers import can_chunk
    from cloud2grid.pipelines.convert import Converter, load_cloud, output_paths
    from cloud2grid.pipelines.stream import StreamOptions, should_stream, stream_convert

    conv = Converter.from_options(job.method, job.config, job.params, job.option_args, job.source)
    opts = StreamOptions(memory=job.memory)
    if can_chunk(path) and should_stream(path, conv, options=opts)[0]:
        res = stream_convert(path, yaml_path, conv, options=opts, png=job.png)
        assert res.grid is not None
        return res.grid, res.preparation.input_to_map, res.written, res.points, True
    _raw, cloud, prep = load_cloud(path, conv)
    grid = conv.method.run(cloud, conv.params, None)
    grid.extras["frame"] = prep.metadata()
    written = write_outputs(grid, output_paths(yaml_path, png=job.png))
    return grid, prep.input_to_map, written, len(cloud), False


def _bag(path: Path, out_dir: Path, job: BatchJob) -> tuple[OccupancyGrid, Any, list[Path], int]:
    from cloud2grid.pipelines.bag import check_topic, convert_bag
    from cloud2grid.ros.bag import BagSelection

    topic = check_topic(path, job.topic)
    res = convert_bag(
        path, out_dir, BagSelection(topic, target_frame=job.target_frame), method=job.method, config=job.config,
        params=job.params, option_args=job.option_args, accumulate=True, source=job.source,
    )  # fmt: skip
    if res.error is not None:
        raise res.error
    if res.grid is None:
        raise InputError(f"no frames converted from topic {topic}", path)
    return res.grid, None, res.written, res.frames


def _shift(result: ItemResult, ref: npt.NDArray[np.float64] | None) -> OccupancyGrid:
    """The result's grid in the reference input's map frame (a translation by whole cells)."""
    grid = result.grid()
    mine = result.input_to_map
    if ref is None or mine is None:
        return grid
    d = ref @ np.linalg.inv(mine)  # this input's map frame → the reference map frame
    scale = np.linalg.norm(d[:3, :3], axis=0)
    if not np.allclose(scale, 1.0, atol=1e-9):  # e.g. a LAS tile in feet beside one in metres
        by = f"{scale[0]:.6g}" if np.allclose(scale, scale[0]) else ", ".join(f"{v:.6g}" for v in scale)
        raise ConfigError(
            f"{result.input}: its map frame is scaled by {by} against the "
            "first input's (the files' coordinates were converted from other units, so they come from "
            "different surveys or CRSs); merge maps of inputs in one coordinate system"
        )
    if not np.allclose(d[:3, :3], np.eye(3), atol=1e-9):
        raise ConfigError(
            f"{result.input}: its map frame is rotated against the first input's; merge maps of inputs "
            "in one frame (same frame options, no floor alignment per input)"
        )
    s = grid.spec
    tx, ty = float(d[0, 3]), float(d[1, 3])
    cx, cy = tx / s.resolution, ty / s.resolution
    if abs(cx - round(cx)) > 1e-6 or abs(cy - round(cy)) > 1e-6:
        raise ConfigError(
            f"{result.input}: its map frame is {tx:g}, {ty:g} m from the first input's, not a whole number of "
            f"{s.resolution:g} m cells; use a resolution that divides the offset"
        )
    moved = GridSpec(
        s.resolution, s.width, s.height, round(s.origin_x + round(cx) * s.resolution, 9),
        round(s.origin_y + round(cy) * s.resolution, 9), s.origin_yaw, s.frame_id,
    )  # fmt: skip
    return OccupancyGrid(moved, grid.data)


def merge_results(results: Sequence[ItemResult]) -> OccupancyGrid | None:
    """The merged grid of the successful results (input order; the result does not depend on it)."""
    ok = [r for r in sorted(results, key=lambda r: r.index) if r.ok]
    if not ok:
        return None
    ref = ok[0].input_to_map
    merged: OccupancyGrid | None = None
    for r in ok:
        merged = merge_grids(merged, _shift(r, ref))
    return merged


def run_batch(
    inputs: Sequence[str | Path],
    job: BatchJob,
    *,
    workers: int = 2,
    scheduler: str | None = None,
    serial: bool = False,
    merge: bool = True,
    on_start: Callable[[int, str], None] | None = None,
    on_done: Callable[[ItemResult], None] | None = None,
) -> BatchReport:
    """Convert every input (one task each) and write the merged map ``<out>/merged.yaml``."""
    t0 = time.perf_counter()
    paths = [Path(p) for p in inputs]
    if not paths:
        raise ConfigError("batch needs at least one input")
    names = _names(paths)
    out = Path(job.out_dir)
    results: list[ItemResult] = []
    where = "serial"
    if serial:
        for i, (p, n) in enumerate(zip(paths, names, strict=True)):
            if on_start is not None:
                on_start(len(paths), str(p))
            r = convert_item(i, str(p), n, job)
            results.append(r)
            if on_done is not None:
                on_done(r)
    else:
        where, results = _distributed(paths, names, job, workers, scheduler, on_start, on_done)
    results.sort(key=lambda r: r.index)
    merged = merge_results(results) if merge else None
    written: list[Path] = []
    if merged is not None:
        from cloud2grid.io.outputs import write_outputs
        from cloud2grid.pipelines.convert import output_paths

        merged.method = job.method or "height"
        first = next(r for r in results if r.ok)
        merged.extras["frame"] = {**first.frame, "merged_inputs": sum(r.ok for r in results)}
        written = write_outputs(merged, output_paths(out / "merged.yaml", png=job.png))
    return BatchReport(results, merged, written, time.perf_counter() - t0, where)


def _distributed(
    paths: list[Path],
    names: list[str],
    job: BatchJob,
    workers: int,
    scheduler: str | None,
    on_start: Callable[[int, str], None] | None,
    on_done: Callable[[ItemResult], None] | None,
) -> tuple[str, list[ItemResult]]:
    distributed = require("distributed", "dask", "cloud2grid batch")
    if workers < 1:
        raise ConfigError(f"--workers must be at least 1, got {workers}")
    cluster = None
    try:
        if scheduler is None:
            cluster = distributed.LocalCluster(
                n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None,
                silence_logs=40, memory_limit=0,
            )  # fmt: skip
            client = distributed.Client(cluster)
            where = f"LocalCluster of {workers} worker processes"
        else:
            try:
                client = distributed.Client(scheduler, timeout=30)
            except (OSError, TimeoutError) as exc:
                raise ConfigError(f"cannot reach the dask scheduler at {scheduler}: {exc}") from None
            n = len(client.scheduler_info().get("workers", {}))
            where = f"dask cluster at {scheduler} ({n} workers)"
        with client:
            futures = []
            for i, (p, n_) in enumerate(zip(paths, names, strict=True)):
                if on_start is not None:
                    on_start(len(paths), str(p))
                futures.append(
                    client.submit(convert_item, i, str(p), n_, job, key=f"cloud2grid-{i}-{n_}", pure=False)
                )
            index = {f.key: i for i, f in enumerate(futures)}
            results: list[ItemResult] = []
            for fut in distributed.as_completed(futures):
                i = index[fut.key]
                try:
                    r = fut.result()
                except Exception as exc:  # the worker died (a crash in a library), or the task was lost
                    r = ItemResult(
                        i,
                        str(paths[i]),
                        False,
                        error=f"{paths[i]}: task failed on the cluster: {type(exc).__name__}: {exc}",
                        exit_code=1,
                    )
                results.append(r)
                if on_done is not None:
                    on_done(r)
        return where, results
    finally:
        if cluster is not None:
            cluster.close()
