"""The ``cloud2grid`` command line (typer): a thin adapter over the pipeline.

Exit codes: 0 success, 2 usage or configuration error, 3 input error,
4 output error, 1 anything unexpected. Errors go to stderr in one or two
lines; ``--debug`` shows the traceback.
"""

from __future__ import annotations

import functools
import json
import sys
from collections.abc import Callable
from importlib import resources
from pathlib import Path
from typing import Annotated, Any, TypeVar

import numpy as np
import typer
from rich.console import Console
from rich.table import Table

from cloud2grid import __version__
from cloud2grid.cli import ros as cli_ros
from cloud2grid.cli.options import METHOD_OPTIONS, ConfigOpt, FormatOpt, MethodOpt, ResolutionOpt
from cloud2grid.core.errors import Cloud2GridError
from cloud2grid.core.grid import OccupancyGrid

app = typer.Typer(
    name="cloud2grid",
    help="Turn 3D point clouds into 2D occupancy grids and Nav2 map files.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
config_app = typer.Typer(help="Method configuration files.", no_args_is_help=True)
app.add_typer(config_app, name="config")

out = Console()
err = Console(stderr=True)
_state = {"debug": False}

F = TypeVar("F", bound=Callable[..., Any])


def _handle_errors(fn: F) -> F:
    """Turn cloud2grid errors into a short message on stderr and the error's exit code."""

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return fn(*args, **kwargs)
        except Cloud2GridError as exc:
            if _state["debug"]:
                raise
            err.print(f"[bold red]error:[/] {exc}", markup=True, highlight=False, soft_wrap=True)
            raise typer.Exit(exc.exit_code) from None
        except KeyboardInterrupt:
            err.print("interrupted")
            raise typer.Exit(130) from None

    return wrapper  # type: ignore[return-value]


def _version(value: bool) -> None:
    if value:
        out.print(f"cloud2grid {__version__}")
        raise typer.Exit()


@app.callback()
def _main(
    version: Annotated[
        bool, typer.Option("--version", callback=_version, is_eager=True, help="Print the version and exit.")
    ] = False,
    debug: Annotated[bool, typer.Option("--debug", help="Show tracebacks on errors.")] = False,
) -> None:
    _state["debug"] = debug


PresetOpt = Annotated[
    str | None,
    typer.Option("--preset", help="Sensor preset (see `cloud2grid presets`); explicit options win."),
]
FrameOpt = Annotated[
    str | None,
    typer.Option(
        "--frame",
        help="Frame convention of the input: optical (x right, y down, z forward) | body | enu | ned. "
        "Default: optical for *_optical_frame clouds and depth images, else the preset's, else body.",
    ),
]
SensorPoseOpt = Annotated[
    str | None,
    typer.Option(
        "--sensor-pose",
        help="Sensor (body axes) in the base frame: x,y,z,roll,pitch,yaw (m, rad; append ',deg' for "
        "degrees) | x,y,z,qx,qy,qz,qw | 12 or 16 matrix numbers, row-major.",
    ),
]
IntrinsicsOpt = Annotated[
    str | None,
    typer.Option("--intrinsics", help="Depth images: fx,fy,cx,cy in pixels, or an intrinsics preset name."),
]
CameraOpt = Annotated[
    Path | None, typer.Option("--camera", help="Depth images: ROS camera_info YAML with the intrinsics.")
]
DepthScaleOpt = Annotated[
    float | None,
    typer.Option("--depth-scale", help="Depth images: metres per unit (default 0.001; TUM 0.0002)."),
]


def _source(
    preset: str | None,
    frame: str | None,
    sensor_pose: str | None,
    align_ground: bool | None,
    intrinsics: str | None,
    camera: Path | None,
    depth_scale: float | None,
) -> dict[str, Any]:
    return {
        "preset": preset,
        "frame": frame,
        "sensor_pose": sensor_pose,
        "align_ground": align_ground,
        "intrinsics": intrinsics,
        "camera_info": camera,
        "depth_scale": depth_scale,
    }


def _preparation_lines(prep: Any) -> list[str]:
    """Human-readable lines about the frame handling (a ``pipeline.Preparation``)."""
    from cloud2grid.pipelines.config import describe_pose

    lines = []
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


def _summary(grid: OccupancyGrid, written: list[Path], seconds: float | None = None) -> None:
    c = grid.counts()
    n = grid.data.size
    s = grid.spec
    pct = {k: 100.0 * v / n for k, v in c.items()}
    out.print(
        f"{grid.method}: {s.width} x {s.height} cells at {s.resolution:g} m "
        f"({s.size_m[0]:.1f} x {s.size_m[1]:.1f} m, origin {s.origin_x:.3f}, {s.origin_y:.3f}): "
        f"{pct['occupied']:.1f}% occupied, {pct['free']:.1f}% free, {pct['unknown']:.1f}% unknown"
        + (f" in {seconds:.2f} s" if seconds is not None else ""),
        highlight=False,
    )
    for p in written:
        out.print(f"  wrote {p}", highlight=False)


@app.command(
    context_settings=METHOD_OPTIONS,
    epilog="Method options: any parameter of the method as --name value (e.g. --ground-z -1.9); "
    "`cloud2grid methods NAME` lists them with units and defaults.",
)
@_handle_errors
def convert(
    ctx: typer.Context,
    input: Annotated[
        Path,
        typer.Argument(
            help="Point cloud file (pcd, ply, las/laz, npy/npz, xyz/csv/txt, bin) or depth image (png/tif)."
        ),
    ],
    output: Annotated[
        Path | None, typer.Option("-o", "--output", help="Map YAML to write (image and preview beside it).")
    ] = None,
    method: MethodOpt = None,
    resolution: ResolutionOpt = None,
    config: ConfigOpt = None,
    format: FormatOpt = None,
    png: Annotated[bool, typer.Option("--png/--no-png", help="Write a PNG preview beside the map.")] = True,
    npz: Annotated[bool, typer.Option("--npz", help="Also write grid, spec and layers as .npz.")] = False,
    labelled_cloud: Annotated[
        bool, typer.Option("--labelled-cloud", help="Also write the per-point labels as <map>_labelled.ply.")
    ] = False,
    clusters_out: Annotated[
        Path | None, typer.Option("--clusters-out", help="Write per-cluster footprints as JSON (fogg).")
    ] = None,
    preset: PresetOpt = None,
    frame: FrameOpt = None,
    sensor_pose: SensorPoseOpt = None,
    align_ground: Annotated[
        bool | None,
        typer.Option(
            "--align-ground/--no-align-ground",
            help="Find the floor and make it z = 0 with +z up (presets turn this on).",
        ),
    ] = None,
    intrinsics: IntrinsicsOpt = None,
    camera: CameraOpt = None,
    depth_scale: DepthScaleOpt = None,
    color: Annotated[
        Path | None, typer.Option("--color", help="Depth images: registered colour image (becomes rgb).")
    ] = None,
) -> None:
    """Convert a point cloud file (or a depth image) into map.yaml + map.pgm (+ map.png)."""
    from cloud2grid.pipelines.convert import convert_file

    target = output if output is not None else Path(input.stem + ".yaml")
    res = convert_file(
        input,
        target,
        method=method,
        config=config,
        params={"resolution": resolution},
        option_args=tuple(ctx.args),
        format=format,
        png=png,
        npz=npz,
        ply=labelled_cloud,
        clusters=clusters_out,
        source=_source(preset, frame, sensor_pose, align_ground, intrinsics, camera, depth_scale),
        color=color,
    )
    if res.preparation is not None:
        for line in _preparation_lines(res.preparation):
            out.print(line, highlight=False)
        for w in res.preparation.warnings:
            err.print(f"[bold yellow]warning:[/] {w}", markup=True, highlight=False, soft_wrap=True)
    _summary(res.grid, res.written, sum(res.timings_ms.values()) / 1e3)


@app.command()
@_handle_errors
def info(
    input: Annotated[Path, typer.Argument(help="Point cloud file.")],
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
    config: Annotated[
        Path | None,
        typer.Option("-c", "--config", help="Config file whose input keys (preset, frame …) apply."),
    ] = None,
) -> None:
    """Print point count, fields, organized shape, bounds and non-finite count of a cloud file
    (or a depth image); with --ground, the floor's height below the sensor and its tilt."""
    from cloud2grid.pipelines.convert import Converter, load_cloud

    converter = Converter.from_options(
        None, config, None, (), _source(preset, frame, sensor_pose, ground, intrinsics, camera, depth_scale)
    )
    cloud, _, prep = load_cloud(input, converter, format=format, strict=False)
    lo, hi = cloud.bounds()
    n_valid = cloud.n_valid
    fields = {
        "x,y,z": "float32",
        **{k: str(v.dtype) + (f"x{v.shape[1]}" if v.ndim > 1 else "") for k, v in cloud.fields.items()},
    }
    origin = cloud.sensor_origin
    data = {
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
    out.print(t, highlight=False)


@app.command()
@_handle_errors
def demo(
    output: Annotated[
        Path, typer.Option("-o", "--output", help="Directory for map.yaml, map.pgm, map.png.")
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
    out.print(
        f"sample: {res.cloud.n_valid:,} points from the PCL room scan (BSD-3-Clause, see data/LICENSE.room_scan1)",
        highlight=False,
    )
    _summary(res.grid, res.written, sum(res.timings_ms.values()) / 1e3)


@app.command()
@_handle_errors
def methods(
    name: Annotated[str | None, typer.Argument(help="Show this method's parameters.")] = None,
) -> None:
    """List the methods, or one method's parameters with units and defaults."""
    from cloud2grid.methods import available, get_method

    if name is None:
        t = Table("method", "what it does")
        for n in available():
            t.add_row(n, get_method(n).summary)
        out.print(t)
        return
    m = get_method(name)
    t = Table("parameter", "default", "meaning", title=f"{m.name}: {m.summary}")
    defaults = m.params().model_dump(mode="json")
    for key, info in m.params.model_fields.items():
        t.add_row("--" + key.replace("_", "-"), json.dumps(defaults[key]), info.description or "")
    out.print(t)


@app.command()
def formats() -> None:
    """List the point-cloud formats that can be read."""
    from cloud2grid.io.readers import READERS, format_for

    format_for(Path("x.pcd"))  # loads the built-in readers
    t = Table("format", "suffixes", "what", "reader options")
    for r in READERS.values():
        t.add_row(r.name, " ".join(r.suffixes), r.description, ", ".join(r.options))
    out.print(t)


@app.command()
@_handle_errors
def presets(
    name: Annotated[str | None, typer.Argument(help="Show everything this preset sets.")] = None,
) -> None:
    """List the sensor presets and what each sets (frame, range, intrinsics, ground search, defaults)."""
    from cloud2grid.frames.presets import PRESETS, get_preset

    if name is None:
        t = Table("preset", "sensor", "frame", "range", "sets")
        for p in PRESETS.values():
            st = p.settings()
            extra = [st[k] for k in ("intrinsics", "depth_scale") if k in st]
            extra += [st["params"]] if "params" in st else []
            t.add_row(p.name, p.description, p.frame, st["range"], "; ".join(extra))
        out.print(t)
        out.print("Every preset also turns on --align-ground; `cloud2grid presets NAME` shows all it sets.")
        return
    p = get_preset(name)
    t = Table("setting", "value", title=f"{p.name}: {p.description} ({p.kind})")
    for key, value in p.settings().items():
        t.add_row(key, value)
    out.print(t)


@config_app.command("dump")
@_handle_errors
def config_dump(
    method: Annotated[str, typer.Option("-m", "--method", help="Method whose defaults to print.")] = "height",
    preset: Annotated[
        str | None, typer.Option("--preset", help="Write this preset's values instead of the defaults.")
    ] = None,
) -> None:
    """Print a method's default parameters (and the input keys) as YAML that --config accepts back."""
    from cloud2grid.frames.presets import get_preset
    from cloud2grid.methods import get_method
    from cloud2grid.pipelines.config import dump_config

    sys.stdout.write(dump_config(get_method(method), preset=get_preset(preset) if preset else None))


@app.command(
    context_settings=METHOD_OPTIONS,
    epilog="Method options as for convert (e.g. --ground-z -1.73). Label maps: semantickitti (raw .label), "
    "semantickitti-learning (19 classes), asprs (LAS classes; default source: the file's classification), mask (0/1).",
)
@_handle_errors
def evaluate(
    ctx: typer.Context,
    input: Annotated[Path, typer.Argument(help="Labelled point cloud file.")],
    labels: Annotated[
        Path | None,
        typer.Option(
            "-l", "--labels", help="Per-point labels (.label or .npy); LAS: omit to use its classes."
        ),
    ] = None,
    label_map: Annotated[
        str, typer.Option("--label-map", help="How label values map to ground.")
    ] = "semantickitti",
    method: MethodOpt = None,
    resolution: ResolutionOpt = None,
    config: ConfigOpt = None,
    map_path: Annotated[
        Path | None, typer.Option("--map", help="Score this existing map.yaml instead of running a method.")
    ] = None,
    preset: Annotated[
        str | None, typer.Option("--preset", help="Sensor preset (frame, range, floor alignment).")
    ] = None,
    format: FormatOpt = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print the scores as JSON.")] = False,
) -> None:
    """Score a method (or a map) against per-point ground-truth labels, cell by cell."""
    from cloud2grid.pipelines.evaluate import evaluate_file

    res = evaluate_file(
        input, labels, label_map, method=method, config=config, params={"resolution": resolution},
        option_args=tuple(ctx.args), map_path=map_path, format=format,
        source={"preset": preset} if preset else None,
    )  # fmt: skip
    if as_json:
        print(json.dumps(res, indent=2))
        return
    t = Table(title=f"{res['method']} on {input.name} ({res['label_map']})")
    for col in ("state", "precision", "recall", "F1", "IoU", "TP", "FP", "FN"):
        t.add_column(col, justify="right" if col != "state" else "left")
    cells = res["cells"]
    for state in ("occupied", "free"):
        s = cells[state]
        t.add_row(
            state,
            *(f"{s[k]:.3f}" for k in ("precision", "recall", "f1", "iou")),
            *(str(s[k]) for k in ("tp", "fp", "fn")),
        )
    gs = res["ground_segmentation"]
    if gs is not None:
        t.add_row(
            "ground points",
            *(f"{gs[k]:.3f}" for k in ("precision", "recall", "f1")),
            "",
            *(str(gs[k]) for k in ("tp", "fp", "fn")),
        )
    out.print(t)
    out.print(
        f"false-free rate {cells['false_free_rate']:.4f} (truly occupied cells called free)   "
        f"coverage {cells['coverage']:.3f} (known cells decided)   "
        f"cells: {cells['cells']['gt_occupied']} occupied, {cells['cells']['gt_free']} free in the ground truth",
        highlight=False,
    )


app.command(
    "bag",
    context_settings=METHOD_OPTIONS,
    epilog="Method options: any parameter of the method as --name value (e.g. --ground-z -1.9).",
)(_handle_errors(cli_ros.bag_command))
app.command("ros1", context_settings=METHOD_OPTIONS)(_handle_errors(cli_ros.ros1_command))


def main() -> None:
    """Console-script entry point."""
    app()


if __name__ == "__main__":
    main()
