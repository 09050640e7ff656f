"""``cloud2grid bag``, ``cloud2grid ros1`` and ``cloud2grid ros2``: the ROS-facing commands."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from cloud2grid.cli.app import app, handle_errors, say, warn
from cloud2grid.cli.fuse import (
    FUSION,
    ClearBandOpt,
    Dynamic,
    DynamicOpt,
    FuseSetOpt,
    HoldoutOpt,
    MaxRangeOpt,
    NpzOpt,
    ScaleMapOpt,
    TrajectoryOpt,
    frame_progress,
    fusion_values,
    report,
)
from cloud2grid.cli.options import (
    FRAMES,
    METHOD_EPILOG,
    METHOD_OPTIONS,
    OUTPUT,
    AlignGroundOpt,
    Compression,
    ConfigOpt,
    MethodOpt,
    PresetOpt,
    ResolutionOpt,
    SensorPoseOpt,
    value,
)
from cloud2grid.core.errors import ConfigError

#: skipped messages listed one by one before the rest are counted
MAX_SKIP_WARNINGS = 10


@app.command("bag", context_settings=METHOD_OPTIONS, epilog=METHOD_EPILOG)
@handle_errors
def bag(
    ctx: typer.Context,
    input: Annotated[
        Path,
        typer.Argument(help="ROS 1 .bag, ROS 2 bag directory (sqlite3/mcap) or .mcap file.", readable=False),
    ],
    topic: Annotated[
        str | None, typer.Option("-t", "--topic", help="PointCloud2 topic (omit to list them).")
    ] = None,
    output: Annotated[
        Path | None,
        typer.Option(
            "-o",
            "--output",
            help="Output directory (default out/<bag name>).",
            rich_help_panel=OUTPUT,
            readable=False,
        ),
    ] = None,
    method: MethodOpt = None,
    resolution: ResolutionOpt = None,
    config: ConfigOpt = None,
    every: Annotated[int, typer.Option("--every", min=1, help="Convert every Nth message.")] = 1,
    start: Annotated[
        float | None, typer.Option("--start", help="Skip messages before this, s after the bag's start.")
    ] = None,
    end: Annotated[
        float | None, typer.Option("--end", help="Stop at this time, s after the bag's start.")
    ] = None,
    frame: Annotated[
        str | None,
        typer.Option(
            "--frame",
            help="Target frame: transform each cloud with the bag's /tf and /tf_static.",
            rich_help_panel=FRAMES,
        ),
    ] = None,
    preset: PresetOpt = None,
    sensor_pose: SensorPoseOpt = None,
    align_ground: AlignGroundOpt = None,
    accumulate: Annotated[
        bool,
        typer.Option(
            "--accumulate",
            help="Merge all frames: occupied wins over free, unknown only where never seen.",
            rich_help_panel=OUTPUT,
        ),
    ] = False,
    frame_pngs: Annotated[
        bool,
        typer.Option(
            "--frame-pngs", help="Also write frames/frame_NNNNN.png per message.", rich_help_panel=OUTPUT
        ),
    ] = False,
    out_bag: Annotated[
        bool,
        typer.Option(
            "--out-bag/--no-out-bag",
            help="Write /grid and /labelled_points into an output bag.",
            rich_help_panel=OUTPUT,
        ),
    ] = True,
    compression: Annotated[
        Compression,
        typer.Option("--compression", help="ROS 1 output bag compression.", rich_help_panel=OUTPUT),
    ] = Compression.none,
    fuse: Annotated[
        bool,
        typer.Option(
            "--fuse",
            help="Fuse all frames into one log-odds map with ray casting (LaserScan or PointCloud2; poses "
            "from /tf into --frame, or --odom-topic).",
            rich_help_panel=FUSION,
        ),
    ] = False,
    odom_topic: Annotated[
        str | None,
        typer.Option(
            "--odom-topic", help="--fuse: poses from this nav_msgs/Odometry topic.", rich_help_panel=FUSION
        ),
    ] = None,
    skip_missing_poses: Annotated[
        bool,
        typer.Option(
            "--skip-missing-poses",
            help="--fuse: skip frames whose pose cannot be looked up.",
            rich_help_panel=FUSION,
        ),
    ] = False,
    holdout: HoldoutOpt = 0,
    max_range: MaxRangeOpt = None,
    clear_band: ClearBandOpt = None,
    dynamic: DynamicOpt = Dynamic.logodds,
    fusion_param: FuseSetOpt = None,
    scale_map: ScaleMapOpt = False,
    npz: NpzOpt = False,
    trajectory: TrajectoryOpt = True,
) -> None:
    """Convert the PointCloud2 messages of a bag into map files (and an output bag), or with --fuse
    build one map from all its LaserScan / PointCloud2 frames."""
    from cloud2grid.core.errors import InputError
    from cloud2grid.pipelines.bag import check_topic, convert_bag, default_output_bag
    from cloud2grid.ros.bag import BagSelection

    out_dir = output if output is not None else Path("out") / (input.stem if input.is_file() else input.name)
    if fuse:
        from cloud2grid.pipelines.fuse import fuse_bag, fusion_topics

        if topic is None:
            listing = "\n".join(f"  {t}  ({mt}, {n} messages)" for t, (mt, n) in fusion_topics(input).items())
            raise ConfigError(
                f"pass --topic; LaserScan and PointCloud2 topics in {input}:\n{listing or '  (none)'}"
            )
        with frame_progress(topic) as (on_total, on_frame):
            fres = fuse_bag(
                input, out_dir, topic, fixed_frame=frame, odom_topic=odom_topic, method=value(method),
                config=config, option_args=tuple(ctx.args),
                fusion=fusion_values(resolution, max_range, clear_band, dynamic, fusion_param), every=every,
                start=start, end=end, holdout=holdout, skip_missing=skip_missing_poses,
                outputs={"png": True, "trajectory": trajectory, "npz": npz, "scale": scale_map},
                on_total=on_total, on_frame=on_frame,
            )  # fmt: skip
        report(fres)
        if fres.error is not None:
            raise fres.error
        return
    chosen = check_topic(input, topic)
    selection = BagSelection(chosen, every=every, start=start, end=end, target_frame=frame)
    source = {"preset": preset, "sensor_pose": sensor_pose, "align_ground": align_ground}
    with frame_progress(chosen) as (on_total, on_frame):
        res = convert_bag(
            input, out_dir, selection, method=value(method), config=config, params={"resolution": resolution},
            option_args=tuple(ctx.args), accumulate=accumulate, frame_pngs=frame_pngs,
            output_bag=default_output_bag(input, out_dir) if out_bag else None, compression=compression.value,
            on_total=on_total, on_frame=on_frame, source=source,
        )  # fmt: skip
    for skip in res.skipped[:MAX_SKIP_WARNINGS]:
        warn(f"skipped {skip.describe()}")
    if len(res.skipped) > MAX_SKIP_WARNINGS:
        warn(f"... and {len(res.skipped) - MAX_SKIP_WARNINGS} more messages skipped")
    mode = "accumulated" if accumulate else "last"
    skipped = f", {len(res.skipped)} skipped" if res.skipped else ""
    say(f"{res.frames} frames from {chosen}{skipped} in {res.seconds:.2f} s; map = {mode} grid")
    shown = [p for p in res.written if p.parent.name != "frames"]
    for p in shown:
        say(f"  wrote {p}")
    if len(shown) < len(res.written):
        say(f"  wrote {len(res.written) - len(shown)} frame PNGs in {out_dir / 'frames'}")
    if res.error is not None:
        raise res.error
    if res.skipped:  # the maps are written; the exit code (3) says that not every message made it
        raise InputError(
            f"{len(res.skipped)} of {res.frames + len(res.skipped)} selected messages were skipped "
            "(see the warnings above); the map holds the other "
            f"{res.frames}",
            input,
        )


@app.command("ros1", context_settings=METHOD_OPTIONS)
@handle_errors
def ros1(ctx: typer.Context) -> None:
    """Run the live ROS 1 node (rospy): remaps and _params as with rosrun, e.g. points:=/cam/points _method:=slope."""
    from cloud2grid.nodes.ros1 import main

    code = main(["cloud2grid", *ctx.args])
    if code:
        raise typer.Exit(code)


@app.command("ros2", context_settings=METHOD_OPTIONS)
@handle_errors
def ros2(
    ctx: typer.Context,
    build_tf2_msgs: Annotated[
        bool,
        typer.Option(
            "--build-tf2-msgs",
            help="Generate and compile tf2_msgs/TFMessage into this environment (needs cmake and a C/C++ "
            "compiler; about 10 s), so that target_frame can use /tf and /tf_static, then exit.",
        ),
    ] = False,
    fastdds_profile: Annotated[
        bool,
        typer.Option(
            "--fastdds-profile", help="Print the path of the Fast DDS profile for large clouds and exit."
        ),
    ] = False,
) -> None:
    """Run the live ROS 2 node (rclpy from the ros-jazzy-* wheels, the ros2 extra): ROS arguments as usual,
    e.g. --ros-args -r points:=/cam/points -p method:=slope -p deviation:=30.0."""
    if fastdds_profile:
        from cloud2grid.nodes.ros2 import FASTDDS_PROFILE

        say(str(FASTDDS_PROFILE))
        return
    if build_tf2_msgs:
        from cloud2grid.nodes.tf2_build import build_tf2_msgs as build

        desc = build()
        say(f"tf2_msgs built and installed into {desc.parents[3]}")
        return
    from cloud2grid.nodes.ros2 import main

    code = main(["cloud2grid", *ctx.args])
    if code:
        raise typer.Exit(code)
