"""Option types and choices shared by the CLI commands (one definition each).

Choices are Enums so ``--help`` lists them; tests check they match the registries they mirror
(methods, frame conventions, label maps), so the CLI cannot drift from the library.
"""

from __future__ import annotations

from enum import Enum
from pathlib import Path
from typing import Annotated

import typer

#: help panels that group the options of the converting commands
INPUT, FRAMES, METHOD, OUTPUT = "Input", "Frames and ground", "Method", "Output"
SCALE = "Big inputs and big maps"


class MapLayoutName(str, Enum):
    """How a streamed map is written (``cloud2grid.pipelines.stream.LAYOUTS``)."""

    single = "single"
    tiles = "tiles"
    strips = "strips"


class MethodName(str, Enum):
    """The built-in methods (``cloud2grid.methods.registry.BUILTIN``)."""

    height = "height"
    slope = "slope"
    fogg = "fogg"


class FrameName(str, Enum):
    """Frame conventions (``cloud2grid.frames.transforms.FRAMES``)."""

    optical = "optical"
    body = "body"
    enu = "enu"
    ned = "ned"


class LabelMapName(str, Enum):
    """Ground-truth label maps (``cloud2grid.pipelines.scoring.LABEL_MAPS``)."""

    semantickitti = "semantickitti"
    semantickitti_learning = "semantickitti-learning"
    asprs = "asprs"
    mask = "mask"


class Compression(str, Enum):
    """ROS 1 output bag compression (never LZ4: ROS's own tools cannot read it)."""

    none = "none"
    bz2 = "bz2"


def value(choice: Enum | None) -> str | None:
    """The string of an Enum choice (None stays None)."""
    return None if choice is None else str(choice.value)


MethodOpt = Annotated[
    MethodName | None,
    typer.Option(
        "-m", "--method", help="Method (default height).", rich_help_panel=METHOD, show_default=False
    ),
]
ResolutionOpt = Annotated[
    float | None, typer.Option("-r", "--resolution", help="Cell size, m/cell.", rich_help_panel=METHOD)
]
# Every Path option and argument has readable=False: typer's own check would turn an unreadable
# input into a usage error (exit 2); the readers report it as an input error (exit 3) naming the file.
ConfigOpt = Annotated[
    Path | None,
    typer.Option(
        "-c",
        "--config",
        help="YAML config file (`cloud2grid config dump`).",
        rich_help_panel=METHOD,
        readable=False,
    ),
]
FormatOpt = Annotated[
    str | None,
    typer.Option(
        "-f",
        "--format",
        help="Input format, overriding the suffix (`cloud2grid formats`).",
        rich_help_panel=INPUT,
    ),
]
PresetOpt = Annotated[
    str | None,
    typer.Option(
        "--preset", help="Sensor preset (`cloud2grid presets`); explicit options win.", rich_help_panel=FRAMES
    ),
]
FrameOpt = Annotated[
    FrameName | None,
    typer.Option(
        "--frame",
        help="Frame convention of the input: optical = x right, y down, z forward. Default: optical for "
        "*_optical_frame clouds and depth images, else the preset's, else body.",
        rich_help_panel=FRAMES,
        show_default=False,
    ),
]
SensorPoseOpt = Annotated[
    str | None,
    typer.Option(
        "--sensor-pose",
        help="Sensor (body axes) in the base frame: x,y,z,roll,pitch,yaw (m, rad; append ',deg' for "
        "degrees) | x,y,z,qx,qy,qz,qw | 12 or 16 matrix numbers, row-major.",
        rich_help_panel=FRAMES,
    ),
]
AlignGroundOpt = Annotated[
    bool | None,
    typer.Option(
        "--align-ground/--no-align-ground",
        help="Find the floor and make it z = 0 with +z up (presets turn this on).",
        rich_help_panel=FRAMES,
        show_default=False,
    ),
]
IntrinsicsOpt = Annotated[
    str | None,
    typer.Option(
        "--intrinsics",
        help="Depth images: fx,fy,cx,cy in pixels, or an intrinsics preset name.",
        rich_help_panel=INPUT,
    ),
]
CameraOpt = Annotated[
    Path | None,
    typer.Option(
        "--camera",
        help="Depth images: ROS camera_info YAML with the intrinsics.",
        rich_help_panel=INPUT,
        readable=False,
    ),
]
DepthScaleOpt = Annotated[
    float | None,
    typer.Option(
        "--depth-scale",
        help="Depth images: metres per unit (default 0.001; TUM 0.0002).",
        rich_help_panel=INPUT,
    ),
]
DepthEncodingOpt = Annotated[
    str | None,
    typer.Option(
        "--depth-encoding",
        help="Depth images: linear (value x depth scale) | mm | tum (5000 per m) | sunrgbd (bit-rotated mm) | "
        "nyu (raw Kinect disparity PGM).",
        rich_help_panel=INPUT,
    ),
]
UnitsOpt = Annotated[
    str | None,
    typer.Option(
        "--units",
        help="LAS/LAZ: coordinate units when the file's CRS does not state them: m | ft | us-ft | metres per "
        "unit ('h,v' for separate horizontal and vertical).",
        rich_help_panel=INPUT,
    ),
]
FieldsOpt = Annotated[
    str | None,
    typer.Option(
        "--fields",
        help="Headerless .bin: the float32 columns, e.g. x,y,z,intensity (KITTI) or x,y,z,intensity,ring "
        "(nuScenes); _ skips a column. Default: detected from the size and the values.",
        rich_help_panel=INPUT,
    ),
]

StreamOpt = Annotated[
    bool | None,
    typer.Option(
        "--stream/--no-stream",
        help="Read the input in chunks with memory bounded by the grid (default: when one pass would "
        "need more than the memory budget).",
        rich_help_panel=SCALE,
        show_default=False,
    ),
]
MemoryOpt = Annotated[
    str | None,
    typer.Option(
        "--memory",
        help="Memory budget, e.g. 2G or 512M (default: half the memory available).",
        rich_help_panel=SCALE,
    ),
]
ChunkOpt = Annotated[
    int,
    typer.Option("--chunk-points", min=1000, help="Points per chunk when streaming.", rich_help_panel=SCALE),
]
LayoutOpt = Annotated[
    MapLayoutName,
    typer.Option(
        "--map-layout",
        help="single = one map (the --max-cells cap holds); tiles = a map_server map per tile plus "
        "<map>_index.yaml; strips = one PGM written band by band. tiles/strips stream.",
        rich_help_panel=SCALE,
    ),
]
TileCellsOpt = Annotated[
    int,
    typer.Option(
        "--tile-cells", min=16, help="Tile edge in cells (map tiles, streaming tiles).", rich_help_panel=SCALE
    ),
]

#: typer settings for commands that take method parameters as extra ``--name value`` options
METHOD_OPTIONS = {"allow_extra_args": True, "ignore_unknown_options": True}
METHOD_EPILOG = (
    "Method parameters: any parameter of the method as --name value (e.g. --ground-z -1.9, "
    "--search-radius 0.3); `cloud2grid methods NAME` lists them with units and defaults."
)
