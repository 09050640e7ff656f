"""``cloud2grid convert``, ``info`` and ``demo``: files in, map files (or a summary) out."""

from __future__ import annotations

import json
from importlib import resources
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.table import Table

from cloud2grid.cli.app import app, err, handle_errors, out, say, warn
from cloud2grid.cli.options import (
    INPUT,
    METHOD_EPILOG,
    METHOD_OPTIONS,
    OUTPUT,
    AlignGroundOpt,
    CameraOpt,
    ChunkOpt,
    ConfigOpt,
    DepthEncodingOpt,
    DepthScaleOpt,
    FieldsOpt,
    FormatOpt,
    FrameName,
    FrameOpt,
    IntrinsicsOpt,
    LayoutOpt,
    MapLayoutName,
    MemoryOpt,
    MethodOpt,
    PresetOpt,
    ResolutionOpt,
    SensorPoseOpt,
    StreamOpt,
    TileCellsOpt,
    UnitsOpt,
    value,
)
from cloud2grid.core.grid import OccupancyGrid

__all__ = ["preparation_lines", "source_keys", "summary"]


def source_keys(
    preset: str | None,
    frame: FrameName | None,
    sensor_pose: str | None,
    align_ground: bool | None,
    intrinsics: str | None = None,
    camera: Path | None = None,
    depth_scale: float | None = None,
    depth_encoding: str | None = None,
    units: str | None = None,
    fields: str | None = None,
) -> dict[str, Any]:
    """The input keys of the config model from the options (None = not given)."""
    return {
        "preset": preset,
        "frame": value(frame),
        "sensor_pose": sensor_pose,
        "align_ground": align_ground,
        "intrinsics": intrinsics,
        "camera_info": camera,
        "depth_scale": depth_scale,
        "depth_encoding": depth_encoding,
        "units": units,
        "fields": fields,
    }


def preparation_lines(prep: Any) -> list[str]:
    """Human-readable lines about the frame handling (a ``frames.prepare.Preparation``)."""
    from cloud2grid.pipelines.config import describe_pose

    lines = list(prep.notes)
    if prep.convention != "body" or prep.convention_from != "default":
        lines.append(f"frame: {prep.convention} (from {prep.convention_from.replace('_', ' ')})")
    if prep.sensor_pose is not None:
        lines.append(f"sensor pose: {describe_pose(prep.sensor_pose)}")
    est = prep.ground
    if est is not None and est.found:
        roll, pitch, _ = est.sensor_rpy_deg
        lines.append(
            f"aligned to the floor: sensor {est.sensor_height:.3f} m above it, tilt {est.tilt_deg:.1f}° "
            f"(pitch {pitch:.1f}°, roll {roll:.1f}°); floor is z = 0"
        )
    return lines


def summary(grid: OccupancyGrid, written: list[Path], seconds: float | None = None) -> None:
    """One line about the grid, then the files written."""
    c = grid.counts()
    n = grid.data.size
    s = grid.spec
    pct = {k: 100.0 * v / n for k, v in c.items()}
    say(
        f"{grid.method}: {s.width} x {s.height} cells at {s.resolution:g} m "
        f"({s.size_m[0]:.1f} x {s.size_m[1]:.1f} m, origin {s.origin_x:.3f}, {s.origin_y:.3f}): "
        f"{pct['occupied']:.1f}% occupied, {pct['free']:.1f}% free, {pct['unknown']:.1f}% unknown"
        + (f" in {seconds:.2f} s" if seconds is not None else "")
    )
    for p in written:
        say(f"  wrote {p}")


@app.command(context_settings=METHOD_OPTIONS, epilog=METHOD_EPILOG)
@handle_errors
def convert(
    ctx: typer.Context,
    input: Annotated[
        Path,
        typer.Argument(
            help="Point cloud file (pcd, ply, las/laz, npy/npz, xyz/csv/txt, bin) or depth image (png/tif/pgm).",
            readable=False,
        ),
    ],
    output: Annotated[
        Path | None,
        typer.Option(
            "-o",
            "--output",
            help="Map YAML to write (image and preview beside it).",
            rich_help_panel=OUTPUT,
            readable=False,
        ),
    ] = None,
    method: MethodOpt = None,
    resolution: ResolutionOpt = None,
    config: ConfigOpt = None,
    format: FormatOpt = None,
    png: Annotated[
        bool,
        typer.Option("--png/--no-png", help="Write a PNG preview beside the map.", rich_help_panel=OUTPUT),
    ] = True,
    npz: Annotated[
        bool, typer.Option("--npz", help="Also write grid, spec and layers as .npz.", rich_help_panel=OUTPUT)
    ] = False,
    labelled_cloud: Annotated[
        bool,
        typer.Option(
            "--labelled-cloud",
            help="Also write the per-point labels as <map>_labelled.ply.",
            rich_help_panel=OUTPUT,
        ),
    ] = False,
    clusters_out: Annotated[
        Path | None,
        typer.Option(
            "--clusters-out",
            help="Write per-cluster footprints as JSON (fogg); - prints them on stdout.",
            rich_help_panel=OUTPUT,
            readable=False,
        ),
    ] = None,
    preset: PresetOpt = None,
    frame: FrameOpt = None,
    sensor_pose: SensorPoseOpt = None,
    align_ground: AlignGroundOpt = None,
    intrinsics: IntrinsicsOpt = None,
    camera: CameraOpt = None,
    depth_scale: DepthScaleOpt = None,
    depth_encoding: DepthEncodingOpt = None,
    units: UnitsOpt = None,
    fields: FieldsOpt = None,
    color: Annotated[
        Path | None,
        typer.Option(
            "--color",
            help="Depth images: registered colour image (becomes rgb).",
            rich_help_panel=INPUT,
            readable=False,
        ),
    ] = None,
    stream: StreamOpt = None,
    memory: MemoryOpt = None,
    chunk_points: ChunkOpt = 1 << 20,
    map_layout: LayoutOpt = MapLayoutName.single,
    tile_cells: TileCellsOpt = 4096,
) -> None:
    """Convert a point cloud file (or a depth image) into map.yaml + map.pgm (+ map.png).

    Big inputs stream (--stream): read in chunks, memory bounded by the grid; big maps are
    written as tiles or strips (--map-layout)."""
    from cloud2grid.core.errors import ConfigError
    from cloud2grid.pipelines.convert import convert_file

    if output is not None and str(output) == "-":
        raise ConfigError(
            "-o - (stdout) cannot hold a map: it is a YAML file plus an image beside it; give a path such as "
            "-o map.yaml (--clusters-out - prints the cluster JSON on stdout)"
        )
    from cloud2grid.cli.app import _state

    _state["stdout_is_data"] = clusters_out is not None and str(clusters_out) == "-"
    target = output if output is not None else Path(input.stem + ".yaml")
    source = source_keys(
        preset,
        frame,
        sensor_pose,
        align_ground,
        intrinsics,
        camera,
        depth_scale,
        depth_encoding,
        units,
        fields,
    )
    if stream is not False and _streamed(
        ctx, input, target, method, resolution, config, format, png, npz, labelled_cloud, clusters_out, source,
        stream, memory, chunk_points, map_layout, tile_cells, color,
    ):  # fmt: skip
        return
    res = convert_file(
        input, target, method=value(method), config=config, params={"resolution": resolution},
        option_args=tuple(ctx.args), format=format, png=png, npz=npz, ply=labelled_cloud, clusters=clusters_out,
        source=source, color=color,
    )  # fmt: skip
    if res.preparation is not None:
        for line in preparation_lines(res.preparation):
            say(line)
        for w in res.preparation.warnings:
            warn(w)
    summary(res.grid, res.written, sum(res.timings_ms.values()) / 1e3)


def _streamed(
    ctx: typer.Context,
    input: Path,
    target: Path,
    method: Any,
    resolution: float | None,
    config: Path | None,
    format: str | None,
    png: bool,
    npz: bool,
    labelled_cloud: bool,
    clusters_out: Path | None,
    source: dict[str, Any],
    stream: bool | None,
    memory: str | None,
    chunk_points: int,
    map_layout: MapLayoutName,
    tile_cells: int,
    color: Path | None,
) -> bool:
    """Stream the conversion when asked or when one pass would not fit; False = do it in one pass."""
    from cloud2grid.core.errors import ConfigError
    from cloud2grid.pipelines.convert import Converter
    from cloud2grid.pipelines.stream import StreamOptions, parse_size, should_stream, stream_convert

    layout = str(map_layout.value)
    opts = StreamOptions(
        chunk_points=chunk_points, memory=None if memory is None else parse_size(memory), layout=layout,  # type: ignore[arg-type]
        tile_cells=tile_cells,
    )  # fmt: skip
    converter = Converter.from_options(
        value(method), config, {"resolution": resolution}, tuple(ctx.args), source
    )
    forced = stream is True or layout != "single"
    if not forced:
        from cloud2grid.io.readers import can_chunk

        if not can_chunk(input, format) or color is not None:
            return False
        go, why = should_stream(input, converter, format, opts)
        if not go:
            return False
        say(f"streaming: {why}")
    if labelled_cloud or clusters_out is not None or color is not None:
        what = (
            "--labelled-cloud"
            if labelled_cloud
            else "--clusters-out"
            if clusters_out is not None
            else "--color"
        )
        raise ConfigError(f"{what} needs the one-pass conversion (per-point output): add --no-stream")
    res = _run_stream(input, target, converter, format, opts, png, npz, stream_convert)
    for line in preparation_lines(res.preparation):
        say(line)
    for w in res.preparation.warnings:
        warn(w)
    for n in res.notes:
        warn(n)
    for line in res.info:
        say(f"  {line}")
    s = res.spec
    seconds = sum(res.timings_ms.values()) / 1e3
    if res.grid is not None:
        summary(res.grid, [], seconds)
    else:
        say(
            f"{converter.method.name}: {s.width} x {s.height} cells at {s.resolution:g} m "
            f"({s.size_m[0]:.1f} x {s.size_m[1]:.1f} m, origin {s.origin_x:.3f}, {s.origin_y:.3f}) as {res.tiles} "
            f"{layout} in {seconds:.2f} s"
        )
    say(f"  streamed {res.points:,} points in {res.passes} passes ({res.mode}, {res.tiles} tile(s))")
    shown = res.written if len(res.written) <= 12 else [*res.written[:4], *res.written[-2:]]
    for p in shown:
        say(f"  wrote {p}")
    if len(shown) < len(res.written):
        say(f"  ... {len(res.written)} files in all")
    return True


def _run_stream(
    input: Path, target: Path, converter: Any, format: str | None, opts: Any, png: bool, npz: bool, fn: Any
) -> Any:
    """``stream_convert`` with a progress bar on stderr."""
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    with Progress(
        TextColumn("{task.description}"), BarColumn(), TextColumn("{task.completed:,.0f}"), TimeElapsedColumn(),
        console=err, transient=True, disable=not err.is_terminal,
    ) as bar:  # fmt: skip
        task = bar.add_task("streaming", total=None)

        def progress(stage: str, done: int, total: int | None) -> None:
            bar.update(task, description=stage, completed=done, total=total)

        return fn(input, target, converter, format=format, options=opts, png=png, npz=npz, progress=progress)


@app.command()
@handle_errors
def info(
    input: Annotated[Path, typer.Argument(help="Point cloud file.", readable=False)],
    format: FormatOpt = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print JSON instead of a table.")] = False,
    ground: Annotated[
        bool,
        typer.Option("--ground", help="Also find the floor: sensor height and tilt, or why there is none."),
    ] = False,
    preset: PresetOpt = None,
    frame: FrameOpt = None,
    sensor_pose: SensorPoseOpt = None,
    intrinsics: IntrinsicsOpt = None,
    camera: CameraOpt = None,
    depth_scale: DepthScaleOpt = None,
    depth_encoding: DepthEncodingOpt = None,
    units: UnitsOpt = None,
    bin_fields: FieldsOpt = None,
    config: Annotated[
        Path | None,
        typer.Option(
            "-c", "--config", help="Config file whose input keys (preset, frame …) apply.", readable=False
        ),
    ] = None,
) -> None:
    """Print point count, fields, organized shape, bounds and non-finite count of a cloud file
    (or a depth image); with --ground, the floor's height below the sensor and its tilt."""
    import numpy as np

    from cloud2grid.pipelines.convert import Converter, load_cloud

    converter = Converter.from_options(
        None,
        config,
        None,
        (),
        source_keys(
            preset,
            frame,
            sensor_pose,
            ground,
            intrinsics,
            camera,
            depth_scale,
            depth_encoding,
            units,
            bin_fields,
        ),
    )
    cloud, _, prep = load_cloud(input, converter, format=format, strict=False)
    lo, hi = cloud.bounds()
    n_valid = cloud.n_valid
    fields = {
        "x,y,z": "float32",
        **{k: str(v.dtype) + (f"x{v.shape[1]}" if v.ndim > 1 else "") for k, v in cloud.fields.items()},
    }
    origin = cloud.sensor_origin
    data: dict[str, Any] = {
        "file": str(input),
        "points": len(cloud),
        "valid_points": n_valid,
        "non_finite": len(cloud) - n_valid + cloud.dropped_nonfinite,
        "organized": list(cloud.shape) if cloud.shape is not None else None,
        "fields": fields,
        "bounds_min": [round(float(v), 6) for v in lo],
        "bounds_max": [round(float(v), 6) for v in hi],
        "frame_id": cloud.frame_id,
        "sensor_origin": None if origin is None else [round(float(v), 6) for v in origin],
        "frame_convention": prep.convention,
        "file_to_cloud": None if cloud.file_to_cloud is None else cloud.file_to_cloud.tolist(),
        "notes": list(prep.notes),
        "warnings": list(prep.warnings),
    }
    est = prep.ground if ground else None
    if est is not None:
        data["ground"] = {
            "found": est.found,
            "sensor_height_m": None if np.isnan(est.sensor_height) else round(est.sensor_height, 4),
            "tilt_deg": None if np.isnan(est.tilt_deg) else round(est.tilt_deg, 3),
            "normal": None if np.isnan(est.normal).any() else [round(float(v), 6) for v in est.normal],
            "offset_m": None if np.isnan(est.offset) else round(est.offset, 4),
            "inlier_fraction": round(est.inlier_fraction, 4),
            "below_fraction": round(est.below_fraction, 4),
            "sampled_points": est.sampled,
            "reason": est.reason,
        }
    if as_json:
        print(json.dumps(data, indent=2))
        return
    t = Table(show_header=False, box=None, pad_edge=False)
    t.add_column(style="bold")
    t.add_column()
    t.add_row("file", str(input))
    t.add_row("points", f"{len(cloud):,} ({n_valid:,} finite)")
    t.add_row("non-finite", f"{data['non_finite']:,}" + (" (dropped)" if cloud.dropped_nonfinite else ""))
    t.add_row(
        "organized", "no" if cloud.shape is None else f"{cloud.shape[0]} x {cloud.shape[1]} (height x width)"
    )
    t.add_row("fields", ", ".join(f"{k} ({v})" for k, v in fields.items()))
    t.add_row("bounds min", "  ".join(f"{v:.3f}" for v in lo))
    t.add_row("bounds max", "  ".join(f"{v:.3f}" for v in hi))
    t.add_row("extent", "  ".join(f"{v:.3f}" for v in (hi - lo)))
    if cloud.frame_id:
        t.add_row("frame", cloud.frame_id)
    if origin is not None:
        t.add_row("sensor origin", "  ".join(f"{v:.3f}" for v in origin))
    t.add_row("frame convention", f"{prep.convention} (from {prep.convention_from.replace('_', ' ')})")
    if est is not None:
        if est.found:
            roll, pitch, _ = est.sensor_rpy_deg or (0.0, 0.0, 0.0)
            t.add_row(
                "floor",
                f"sensor {est.sensor_height:.3f} m above it, tilt {est.tilt_deg:.1f}° "
                f"(pitch {pitch:.1f}°, roll {roll:.1f}°), {100 * est.inlier_fraction:.0f}% of sampled points on it",
            )
        else:
            t.add_row("floor", f"no plausible floor: {est.reason}")
    for note in prep.notes:
        t.add_row("note", note)
    out.print(t, markup=False)
    for w in prep.warnings:
        warn(w)


@app.command()
@handle_errors
def demo(
    output: Annotated[
        Path, typer.Option("-o", "--output", help="Directory for map.yaml, map.pgm, map.png.", readable=False)
    ] = Path("out/demo"),
) -> None:
    """Convert the packaged sample cloud (a PCL room scan) into out/demo/map.{yaml,pgm,png}."""
    from cloud2grid.pipelines.convert import convert_file

    sample = resources.files("cloud2grid") / "data"
    with (
        resources.as_file(sample / "room_scan1.pcd") as cloud_path,
        resources.as_file(sample / "room_scan1.yaml") as config_path,
    ):
        res = convert_file(cloud_path, output / "map.yaml", config=config_path)
    say(
        f"sample: {res.cloud.n_valid:,} points from the PCL room scan (BSD-3-Clause, see data/LICENSE.room_scan1)"
    )
    summary(res.grid, res.written, sum(res.timings_ms.values()) / 1e3)
