"""``cloud2grid batch``: many files or bags on dask.distributed, one merged map."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from cloud2grid.cli.app import app, err, handle_errors, say, warn
from cloud2grid.cli.convert import source_keys
from cloud2grid.cli.options import (
    FRAMES,
    METHOD_EPILOG,
    METHOD_OPTIONS,
    OUTPUT,
    SCALE,
    AlignGroundOpt,
    ConfigOpt,
    FrameOpt,
    MemoryOpt,
    MethodOpt,
    PresetOpt,
    ResolutionOpt,
    SensorPoseOpt,
    value,
)


@app.command("batch", context_settings=METHOD_OPTIONS, epilog=METHOD_EPILOG)
@handle_errors
def batch(
    ctx: typer.Context,
    inputs: Annotated[
        list[Path],
        typer.Argument(help="Cloud files (any `cloud2grid formats` type) and/or bags, one task each."),
    ],
    output: Annotated[
        Path,
        typer.Option(
            "-o",
            "--output",
            help="Output directory: one map per input + merged.yaml.",
            rich_help_panel=OUTPUT,
        ),
    ] = Path("out/batch"),
    workers: Annotated[
        int,
        typer.Option("--workers", min=1, help="Worker processes of the LocalCluster.", rich_help_panel=SCALE),
    ] = 2,
    scheduler: Annotated[
        str | None,
        typer.Option(
            "--scheduler",
            help="Address of an existing dask scheduler (tcp://host:8786) instead of a LocalCluster; its "
            "workers must see the inputs and the output directory at the same paths.",
            rich_help_panel=SCALE,
        ),
    ] = None,
    serial: Annotated[
        bool,
        typer.Option(
            "--serial", help="Run the tasks here, one after the other (no dask).", rich_help_panel=SCALE
        ),
    ] = False,
    merge: Annotated[
        bool,
        typer.Option("--merge/--no-merge", help="Write merged.yaml from all inputs.", rich_help_panel=OUTPUT),
    ] = True,
    png: Annotated[bool, typer.Option("--png/--no-png", help="PNG previews.", rich_help_panel=OUTPUT)] = True,
    memory: MemoryOpt = None,
    method: MethodOpt = None,
    resolution: ResolutionOpt = None,
    config: ConfigOpt = None,
    preset: PresetOpt = None,
    frame: FrameOpt = None,
    sensor_pose: SensorPoseOpt = None,
    align_ground: AlignGroundOpt = None,
    topic: Annotated[
        str | None, typer.Option("-t", "--topic", help="Bags: the PointCloud2 topic.", rich_help_panel=FRAMES)
    ] = None,
    target_frame: Annotated[
        str | None,
        typer.Option(
            "--target-frame", help="Bags: accumulate in this /tf frame (e.g. map).", rich_help_panel=FRAMES
        ),
    ] = None,
) -> None:
    """Convert many inputs in parallel on dask.distributed (the dask extra) and merge their maps.

    One task per input; a failing input is reported and the others go on (the exit code then
    says that some failed). The merged map is the serial run's, cell for cell."""
    from cloud2grid.pipelines.batch import BatchJob, ItemResult, run_batch
    from cloud2grid.pipelines.stream import parse_size

    job = BatchJob(
        method=value(method), config=None if config is None else str(config),
        params={} if resolution is None else {"resolution": resolution}, option_args=tuple(ctx.args),
        source={k: v for k, v in source_keys(preset, frame, sensor_pose, align_ground).items() if v is not None},
        out_dir=str(output), topic=topic, target_frame=target_frame,
        memory=None if memory is None else parse_size(memory), png=png,
    )  # fmt: skip
    with Progress(
        TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
        console=err, transient=False,
    ) as bar:  # fmt: skip
        task = bar.add_task("batch", total=len(inputs))

        def on_done(r: ItemResult) -> None:
            bar.update(task, advance=1, description=f"{Path(r.input).name}: {'ok' if r.ok else 'FAILED'}")

        report = run_batch(
            inputs, job, workers=workers, scheduler=scheduler, serial=serial, merge=merge, on_done=on_done
        )
    ok = [r for r in report.results if r.ok]
    say(f"{len(ok)} of {len(report.results)} inputs converted in {report.seconds:.2f} s ({report.where})")
    for r in report.results:
        if r.ok:
            s = r.spec
            assert s is not None
            how = "streamed, " if r.streamed else ""
            say(f"  {r.input}: {s.width} x {s.height} cells, {r.points:,} points ({how}{r.seconds:.2f} s)")
    for r in report.failed:
        warn(f"failed: {r.error}")
    if report.merged is not None:
        s = report.merged.spec
        say(f"merged: {s.width} x {s.height} cells at {s.resolution:g} m")
        for p in report.written:
            say(f"  wrote {p}")
    if report.exit_code:
        raise typer.Exit(report.exit_code)
