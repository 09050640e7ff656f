"""Bag in, maps out: the pipeline behind ``cloud2grid bag`` (I/O around the pure methods)."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from cloud2grid.core.errors import Cloud2GridError, ConfigError, CorruptFileError, InputError
from cloud2grid.core.grid import OccupancyGrid, merge_grids
from cloud2grid.io.outputs import write_outputs
from cloud2grid.io.preview import write_png
from cloud2grid.pipelines.convert import Converter, output_paths
from cloud2grid.ros.bag import (
    SKIPPABLE,
    BagFrame,
    BagSelection,
    GridBagWriter,
    is_ros1,
    pointcloud_topics,
    read_frames,
)

__all__ = ["BagResult", "SkippedMessage", "convert_bag", "default_output_bag"]


@dataclass(frozen=True)
class SkippedMessage:
    """A selected message that was not converted, and why."""

    index: int
    stamp_ns: int
    reason: str
    error: type[Cloud2GridError] = InputError

    def describe(self) -> str:
        """``message 3 (stamp 1.300000000 s): <reason>``."""
        return f"{BagFrame(self.index, self.stamp_ns, None).describe()}: {self.reason}"


@dataclass
class BagResult:
    """What ``convert_bag`` did: the map, how many messages were converted and which were skipped."""

    grid: OccupancyGrid | None
    frames: int
    written: list[Path] = field(default_factory=list)
    seconds: float = 0.0
    error: Cloud2GridError | None = None
    skipped: list[SkippedMessage] = field(default_factory=list)


def default_output_bag(input_bag: Path, out_dir: Path) -> Path:
    """``<out>/<name>_grid.bag`` for ROS 1 input, ``<out>/<name>_grid`` (rosbag2 + .mcap) otherwise."""
    stem = input_bag.stem if input_bag.is_file() else input_bag.name
    return out_dir / (f"{stem}_grid.bag" if is_ros1(input_bag) else f"{stem}_grid")


def check_topic(bag: Path, topic: str | None) -> str:
    """The topic to convert; ConfigError listing the bag's PointCloud2 topics when missing or wrong."""
    topics = pointcloud_topics(bag)
    listing = "\n".join(f"  {t}  ({n} messages)" for t, n in topics.items()) or "  (none)"
    if topic is None:
        raise ConfigError(f"pass --topic; PointCloud2 topics in {bag}:\n{listing}")
    if topic not in topics:
        raise ConfigError(f"no PointCloud2 topic {topic!r} in {bag}; PointCloud2 topics:\n{listing}")
    return topic


def convert_bag(
    bag: str | Path,
    out_dir: str | Path,
    selection: BagSelection,
    *,
    method: str | None = None,
    config: str | Path | None = None,
    params: dict[str, Any] | None = None,
    option_args: tuple[str, ...] = (),
    accumulate: bool = False,
    frame_pngs: bool = False,
    output_bag: Path | None = None,
    compression: str = "none",
    on_total: Callable[[int], None] | None = None,
    on_frame: Callable[[int], None] | None = None,
    source: dict[str, Any] | None = None,
) -> BagResult:
    """Convert the selected PointCloud2 messages of a bag.

    Writes ``map.yaml`` + ``map.pgm`` + ``map.png`` of the last (or accumulated) grid in
    ``out_dir``, optional per-frame PNGs (``frames/frame_NNNNN.png``) and an output bag.
    If the bag breaks part-way, everything converted until then is written and the error
    is returned in ``BagResult.error`` (the CLI reports it and exits non-zero).

    A message that cannot be converted (malformed PointCloud2, all points NaN, no transform
    at its stamp, a grid its points cannot make) is skipped and listed in
    ``BagResult.skipped``; the others still make the map.

    Raises:
        InputError: no message in the selection (the window is empty), or every selected
            message was skipped (the first reason is given; a ConfigError when it was one).
    """
    t_start = time.perf_counter()
    bag = Path(bag)
    out = Path(out_dir)
    converter = Converter.from_options(method, config, params, option_args, source)
    # a cloud moved into a TF frame is in that frame's (body) axes, whatever the sensor's were
    frame = "body" if selection.target_frame else None
    writer = GridBagWriter(output_bag, ros1=is_ros1(bag), compression=compression) if output_bag else None
    result: OccupancyGrid | None = None
    frames = 0
    written: list[Path] = []
    error: Cloud2GridError | None = None
    skipped: list[SkippedMessage] = []
    selected = 0
    try:
        try:
            for f in read_frames(bag, selection, on_total=on_total):
                selected += 1
                if f.cloud is None:
                    skipped.append(SkippedMessage(f.index, f.stamp_ns, f.skipped or "unreadable"))
                    continue
                try:
                    conv = converter.run(f.cloud, frame=frame)
                except SKIPPABLE as exc:
                    skipped.append(SkippedMessage(f.index, f.stamp_ns, exc.problem, type(exc)))
                    continue
                grid = conv.grid
                result = merge_grids(result, grid) if accumulate else grid
                if frame_pngs:
                    written.append(write_png(grid, out / "frames" / f"frame_{f.index:05d}.png"))
                if writer is not None:
                    writer.write(f.stamp_ns, grid, conv.cloud)
                frames += 1
                if on_frame is not None:
                    on_frame(frames)
        except CorruptFileError as exc:
            error = exc
        if result is not None:
            if accumulate:  # one map of many frames: say which frame it lies in
                result.extras["frame"] = {"map_frame": result.spec.frame_id, "frames": frames}
            written += write_outputs(result, output_paths(out / "map.yaml"))
        if writer is not None:
            if frames:
                written.append(writer.commit())
            else:
                writer.abort()
    except BaseException:
        if writer is not None:
            writer.abort()
        raise
    if result is None and error is not None:
        raise error
    if result is None:
        if not skipped:
            raise InputError(
                f"no message of {selection.topic} in {selection.window()}: nothing to convert", bag
            )
        first = skipped[0]
        kind = ConfigError if issubclass(first.error, ConfigError) else InputError
        raise kind(
            f"none of the {selected} selected messages could be converted; the first, {first.describe()}", bag
        )
    return BagResult(result, frames, written, time.perf_counter() - t_start, error, skipped)
