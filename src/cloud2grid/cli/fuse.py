"""``cloud2grid fuse``: a folder of scans + a trajectory file → one fused map; and the fusion
options ``cloud2grid bag --fuse`` shares."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from enum import Enum
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from cloud2grid.cli.app import app, err, handle_errors, say
from cloud2grid.cli.options import (
    FRAMES,
    INPUT,
    METHOD_EPILOG,
    METHOD_OPTIONS,
    OUTPUT,
    ConfigOpt,
    DepthScaleOpt,
    FormatOpt,
    IntrinsicsOpt,
    MethodOpt,
    ResolutionOpt,
    value,
)
from cloud2grid.core.errors import ConfigError

FUSION = "Fusion"


class Dynamic(str, Enum):
    """Moving-object handling (``FusionParams.dynamic``)."""

    logodds = "logodds"
    strict = "strict"


class WorldName(str, Enum):
    """Convention of a trajectory's world frame."""

    body = "body"
    enu = "enu"
    optical = "optical"
    ned = "ned"
    floor = "floor"


HoldoutOpt = Annotated[
    int,
    typer.Option(
        "--holdout",
        min=0,
        help="Keep every Nth frame out of the map and score the map against them (0 = off).",
        rich_help_panel=FUSION,
    ),
]
MaxRangeOpt = Annotated[
    float | None,
    typer.Option(
        "--max-range", help="Returns beyond this clear up to it and mark nothing, m.", rich_help_panel=FUSION
    ),
]
ClearBandOpt = Annotated[
    str | None,
    typer.Option(
        "--clear-band",
        help="3D sensors: zmin,zmax (m, map frame): rays clear only inside this height band and never "
        "a cell they pass above the highest return hit there (e.g. 0.1,2.0).",
        rich_help_panel=FUSION,
    ),
]
DynamicOpt = Annotated[
    Dynamic,
    typer.Option(
        "--dynamic", help="Moving objects: logodds, or strict (DUFOMap-style veto).", rich_help_panel=FUSION
    ),
]
FuseSetOpt = Annotated[
    list[str] | None,
    typer.Option(
        "--fusion-param",
        help="Any fusion parameter as NAME=VALUE (repeatable), e.g. p_hit=0.7, clear_range=8.",
        rich_help_panel=FUSION,
    ),
]
ScaleMapOpt = Annotated[
    bool,
    typer.Option(
        "--scale-map", help="Also write map_scale.yaml + .png (Nav2 mode: scale).", rich_help_panel=OUTPUT
    ),
]
NpzOpt = Annotated[
    bool,
    typer.Option(
        "--npz",
        help="Also write map.npz (log-odds, hit and miss counts, probability).",
        rich_help_panel=OUTPUT,
    ),
]
TrajectoryOpt = Annotated[
    bool,
    typer.Option(
        "--trajectory/--no-trajectory", help="Draw the sensor's path on map.png.", rich_help_panel=OUTPUT
    ),
]


def fusion_values(
    resolution: float | None,
    max_range: float | None,
    clear_band: str | None,
    dynamic: Dynamic,
    sets: Sequence[str] | None,
) -> dict[str, Any]:
    """FusionParams values from the CLI options (validated by the Fuser)."""
    import yaml

    out: dict[str, Any] = {"dynamic": dynamic.value}
    if resolution is not None:
        out["resolution"] = resolution
    if max_range is not None:
        out["max_range"] = max_range
    if clear_band is not None:
        try:
            lo, hi = (float(v) for v in clear_band.split(","))
        except ValueError:
            raise ConfigError(f"--clear-band must be zmin,zmax in metres, got {clear_band!r}") from None
        out["clear_band"] = (lo, hi)
    for item in sets or ():
        name, eq, text = item.partition("=")
        if not eq or not name.strip():
            raise ConfigError(f"--fusion-param must be NAME=VALUE, got {item!r}")
        out[name.strip().replace("-", "_")] = yaml.safe_load(text)
    return out


@contextmanager
def frame_progress(label: str) -> Iterator[tuple[Callable[[int], None], Callable[[int], None]]]:
    """A rich progress bar with frames/s on stderr; yields (on_total, on_frame)."""
    t0 = time.perf_counter()
    with Progress(
        TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
        TextColumn("{task.fields[fps]:.1f} frames/s"), TimeElapsedColumn(), console=err, transient=False,
    ) as progress:  # fmt: skip
        task = progress.add_task(label, total=None, fps=0.0)

        def on_total(n: int) -> None:
            progress.update(task, total=n)

        def on_frame(n: int) -> None:
            progress.update(task, completed=n, fps=n / max(time.perf_counter() - t0, 1e-9))

        yield on_total, on_frame


def report(res: Any) -> None:
    """The summary lines of a fusion run."""
    g = res.grid
    c = g.counts()
    s = g.spec
    say(
        f"fused {res.frames} frames in {res.seconds:.2f} s ({res.frames / max(res.fuse_seconds, 1e-9):.1f} frames/s): "
        f"{s.width} x {s.height} cells at {s.resolution:g} m in {s.frame_id or 'map'}, "
        f"{c['occupied']} occupied, {c['free']} free"
    )
    if res.skipped:
        say(f"  skipped {res.skipped} frames without a pose")
    if res.quality is not None:
        say("  " + res.quality.describe())
    for p in res.written:
        say(f"  wrote {p}")


@app.command("fuse", context_settings=METHOD_OPTIONS, epilog=METHOD_EPILOG)
@handle_errors
def fuse(
    ctx: typer.Context,
    scans: Annotated[Path, typer.Argument(help="Folder of scans (pcd, ply, bin, npy, depth images, ...).")],
    poses: Annotated[
        Path,
        typer.Option(
            "--poses",
            help="Trajectory: TUM (t x y z qx qy qz qw), KITTI (3 x 4 rows) or slambook pose.txt.",
            rich_help_panel=INPUT,
        ),
    ],
    output: Annotated[
        Path | None,
        typer.Option(
            "-o", "--output", help="Output directory (default out/<folder>).", rich_help_panel=OUTPUT
        ),
    ] = None,
    poses_format: Annotated[
        str | None,
        typer.Option(
            "--poses-format", help="tum, kitti or slambook (default: by column count).", rich_help_panel=INPUT
        ),
    ] = None,
    times: Annotated[
        Path | None,
        typer.Option(
            "--times", help="Times (s, one per line) for an index-only trajectory.", rich_help_panel=INPUT
        ),
    ] = None,
    format: FormatOpt = None,
    intrinsics: IntrinsicsOpt = None,
    depth_scale: DepthScaleOpt = None,
    sensor_pose: Annotated[
        str | None,
        typer.Option(
            "--sensor-pose",
            help="The sensor in the trajectory's frame (e.g. KITTI's Tr velo->cam): x,y,z,roll,pitch,yaw | "
            "x,y,z,qx,qy,qz,qw | 12/16 matrix numbers.",
            rich_help_panel=FRAMES,
        ),
    ] = None,
    world: Annotated[
        WorldName,
        typer.Option(
            "--world",
            help="Axes of the trajectory's world: body/enu (z up) or optical (camera: y down).",
            rich_help_panel=FRAMES,
        ),
    ] = WorldName.body,
    every: Annotated[int, typer.Option("--every", min=1, help="Fuse every Nth scan.")] = 1,
    method: MethodOpt = None,
    resolution: ResolutionOpt = None,
    config: ConfigOpt = None,
    holdout: HoldoutOpt = 0,
    max_range: MaxRangeOpt = None,
    clear_band: ClearBandOpt = None,
    dynamic: DynamicOpt = Dynamic.logodds,
    fusion_param: FuseSetOpt = None,
    scale_map: ScaleMapOpt = False,
    npz: NpzOpt = False,
    trajectory: TrajectoryOpt = True,
) -> None:
    """Fuse a folder of scans with a trajectory file into one log-odds map (map.yaml + map.pgm + map.png)."""
    from cloud2grid.frames.transforms import parse_transform
    from cloud2grid.pipelines.fuse import fuse_folder

    out_dir = output if output is not None else Path("out") / scans.resolve().name
    reader = {
        k: v for k, v in {"intrinsics": intrinsics, "depth_scale": depth_scale}.items() if v is not None
    }
    with frame_progress(scans.name) as (on_total, on_frame):
        res = fuse_folder(
            scans, out_dir, poses, poses_format=poses_format, times=times, format=format, reader_options=reader,
            sensor_pose=None if sensor_pose is None else parse_transform(sensor_pose), world=world.value,
            method=value(method), config=config, option_args=tuple(ctx.args),
            fusion=fusion_values(resolution, max_range, clear_band, dynamic, fusion_param), every=every,
            holdout=holdout, outputs={"png": True, "trajectory": trajectory, "npz": npz, "scale": scale_map},
            on_total=on_total, on_frame=on_frame,
        )  # fmt: skip
    report(res)
