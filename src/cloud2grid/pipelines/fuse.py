"""Fusion pipelines: a bag topic, or a folder of scans with a trajectory, in — one fused map out.

Sources yield ``PosedFrame`` s (the returns in the sensor frame, the sensor's pose in the
map frame, the beams that returned nothing); ``fuse_frames`` feeds them to a ``Fuser``,
optionally holding every Nth frame out to score the map against it
(``HoldoutQuality``); ``write_fused`` writes the Nav2 map (trinary, and ``mode: scale``
when asked), the preview PNG with the trajectory, and the npz with the log-odds and
hit / miss counts.

Poses:

* bags: ``/tf`` + ``/tf_static`` looked up into ``fixed_frame`` at each message stamp
  (interpolated), or a nav_msgs/Odometry topic (its header frame is the map frame, its
  ``child_frame_id`` is chained to the sensor with ``/tf_static`` / ``/tf``);
* folders: a trajectory file (TUM, KITTI, slambook ``pose.txt``), one pose per scan in
  file-name order, or by time when the trajectory has stamps and the file names are
  times in seconds with a fraction (TUM's ``1305031102.175304.png``); whole-number names
  (KITTI's ``000042.bin``) are frame numbers, never seconds.

No pose source → ConfigError; a frame without a pose → TransformLookupError /
PoseLookupError naming the frames and the time (or skipped, with ``skip_missing``).
"""

from __future__ import annotations

import math
import re
import time
from collections.abc import Callable, Generator, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from cloud2grid.core.cloud import PointCloud
from cloud2grid.core.errors import (
    Cloud2GridError,
    ConfigError,
    CorruptFileError,
    InputError,
    InputNotFoundError,
)
from cloud2grid.core.grid import OccupancyGrid
from cloud2grid.frames.poses import PoseLookupError, Trajectory, read_trajectory
from cloud2grid.frames.transforms import get_frame, invert, matrix_to_quaternion
from cloud2grid.fusion import Fuser, FusionParams
from cloud2grid.kernels.fusion import ray_consistency
from cloud2grid.kernels.rigid import transform_points

__all__ = [
    "FuseResult",
    "HoldoutQuality",
    "PosedFrame",
    "bag_frames",
    "evaluate_holdout",
    "folder_frames",
    "fuse_bag",
    "fuse_folder",
    "fuse_frames",
    "fusion_topics",
    "write_fused",
]

F64 = npt.NDArray[np.float64]

LASERSCAN_TYPE = "sensor_msgs/msg/LaserScan"
PC2_TYPE = "sensor_msgs/msg/PointCloud2"
ODOM_TYPE = "nav_msgs/msg/Odometry"
#: message types a fusion can read from a bag
FUSE_TYPES = (PC2_TYPE, LASERSCAN_TYPE)


@dataclass(frozen=True)
class PosedFrame:
    """One frame for the fusion.

    Attributes:
        index: position in the source (message or file number).
        stamp_ns: acquisition time, ns (0 when unknown).
        cloud: the returns in the sensor frame.
        pose: 4 × 4 pose of the sensor in the map frame.
        no_return: (M, 3) points in the sensor frame along beams that returned nothing.
        range_max: the sensor's range limit, m, if known.
    """

    index: int
    stamp_ns: int
    cloud: PointCloud
    pose: F64
    no_return: npt.NDArray[np.float32] | None = None
    range_max: float | None = None


@dataclass(frozen=True)
class HoldoutQuality:
    """How well held-out frames agree with the fused map (no hand labels needed).

    Attributes:
        frames: held-out frames scored.
        endpoints: their returns inside the map.
        near_occupied: returns within one cell (3 × 3) of an occupied cell.
        crossed: cells their rays cross before the return's cell.
        crossed_known: of those, cells that are free or occupied.
        crossed_occupied: of those, cells that are occupied (the map contradicts the ray).
    """

    frames: int
    endpoints: int
    near_occupied: int
    crossed: int
    crossed_known: int
    crossed_occupied: int

    @property
    def endpoint_agreement(self) -> float:
        """Fraction of returns within one cell of an occupied cell."""
        return self.near_occupied / self.endpoints if self.endpoints else math.nan

    @property
    def ray_conflict(self) -> float:
        """Fraction of crossed cells that are occupied."""
        return self.crossed_occupied / self.crossed if self.crossed else math.nan

    def as_dict(self) -> dict[str, float]:
        """Counts and the two fractions (JSON-ready)."""
        return {
            "frames": self.frames,
            "endpoints": self.endpoints,
            "near_occupied": self.near_occupied,
            "crossed": self.crossed,
            "crossed_known": self.crossed_known,
            "crossed_occupied": self.crossed_occupied,
            "endpoint_agreement": self.endpoint_agreement,
            "ray_conflict": self.ray_conflict,
        }

    def describe(self) -> str:
        """One line for the CLI."""
        return (
            f"held-out {self.frames} frames: {100 * self.endpoint_agreement:.2f} % of {self.endpoints} returns "
            f"within one cell of an occupied cell; {100 * self.ray_conflict:.2f} % of the {self.crossed} cells "
            "their rays cross are occupied"
        )


@dataclass
class FuseResult:
    """What a fusion pipeline did."""

    grid: OccupancyGrid
    frames: int
    held_out: int = 0
    skipped: int = 0
    written: list[Path] = field(default_factory=list)
    seconds: float = 0.0
    fuse_seconds: float = 0.0
    quality: HoldoutQuality | None = None
    error: Cloud2GridError | None = None
    warnings: list[str] = field(default_factory=list)


# ------------------------------------------------------------------------------------------ core loop


def evaluate_holdout(grid: OccupancyGrid, frames: Sequence[PosedFrame]) -> HoldoutQuality:
    """Score ``grid`` against frames that were not fused (see ``HoldoutQuality``)."""
    s = grid.spec
    if abs(s.origin_yaw) > 1e-12:
        raise ConfigError("hold-out scoring needs an axis-aligned grid")
    inv = 1.0 / s.resolution
    data = grid.data.reshape(-1)
    tot = np.zeros(5, dtype=np.int64)
    for f in frames:
        pts = transform_points(f.cloud.xyz, f.pose).astype(np.float64)
        pts = pts[np.isfinite(pts).all(axis=1)]
        o = f.pose[:3, 3]
        ends = np.stack([(pts[:, 0] - s.origin_x) * inv, (pts[:, 1] - s.origin_y) * inv], axis=1)
        tot += np.array(
            ray_consistency(data, s.width, ((o[0] - s.origin_x) * inv, (o[1] - s.origin_y) * inv), ends)
        )
    return HoldoutQuality(len(frames), int(tot[0]), int(tot[1]), int(tot[2]), int(tot[3]), int(tot[4]))


def fuse_frames(
    frames: Iterable[PosedFrame],
    fuser: Fuser,
    *,
    holdout: int = 0,
    on_frame: Callable[[int], None] | None = None,
) -> tuple[int, list[PosedFrame]]:
    """Insert every frame (every ``holdout``-th one kept aside instead, when > 0).

    Returns (frames fused, held-out frames)."""
    held: list[PosedFrame] = []
    n = 0
    for k, f in enumerate(frames):
        if holdout > 0 and k % holdout == holdout - 1:
            held.append(f)
        else:
            fuser.insert(f.cloud, f.pose, no_return=f.no_return, range_max=f.range_max)
            n += 1
        if on_frame is not None:
            on_frame(k + 1)
    return n, held


# ------------------------------------------------------------------------------------------ bag source


def fusion_topics(bag: str | Path) -> dict[str, tuple[str, int]]:
    """LaserScan and PointCloud2 topics of a bag: topic → (type, message count)."""
    from cloud2grid.ros.bag import _Source

    src = _Source(Path(bag))
    try:
        return {t: (mt, n) for t, (mt, n) in src.topics().items() if mt in FUSE_TYPES}
    finally:
        src.close()


def _stamp(header: Any) -> int:
    st = header.stamp
    return int(st.sec) * 1_000_000_000 + int(getattr(st, "nanosec", getattr(st, "nsec", 0)))


def _odometry_buffer(src: Any, topic: str, tf: Any, path: Path) -> tuple[Any, str]:
    """Add the Odometry poses of ``topic`` to the TF buffer; returns (buffer, its header frame)."""
    frame = ""
    n = 0
    for _t, _time, msg in src.messages({topic}):
        p, q = msg.pose.pose.position, msg.pose.pose.orientation
        parent, child = str(msg.header.frame_id).lstrip("/"), str(msg.child_frame_id).lstrip("/")
        if not parent or not child:
            raise CorruptFileError(f"Odometry on {topic} has an empty frame_id or child_frame_id", path)
        frame = frame or parent
        tf.add(parent, child, (p.x, p.y, p.z), (q.x, q.y, q.z, q.w), _stamp(msg.header))
        n += 1
    if not n:
        raise InputError(f"odometry topic {topic!r} holds no messages", path)
    return tf, frame


def bag_frames(
    bag: str | Path,
    topic: str,
    *,
    fixed_frame: str | None = None,
    odom_topic: str | None = None,
    every: int = 1,
    start: float | None = None,
    end: float | None = None,
    skip_missing: bool = False,
    stats: dict[str, Any] | None = None,
    on_total: Callable[[int], None] | None = None,
) -> Generator[PosedFrame, None, None]:
    """The posed frames of a LaserScan or PointCloud2 topic of a bag (see the module docstring).

    ``stats`` (if given) receives ``skipped``, ``fixed_frame``, ``positions`` (sensor positions
    are not known before the frames are read; the sources' own poses are) as they are found.

    Raises:
        ConfigError: no pose source, unknown topic or wrong message type.
        TransformLookupError: a frame whose pose cannot be looked up (unless ``skip_missing``).
        CorruptFileError: the bag breaks part-way (after the frames read so far).
    """
    from cloud2grid.ros.bag import _load_tf, _Source
    from cloud2grid.ros.laserscan import decode_scan
    from cloud2grid.ros.pointcloud2 import decode
    from cloud2grid.ros.tf import TransformLookupError

    p = Path(bag)
    if every < 1:
        raise ConfigError(f"every must be >= 1, got {every}")
    src = _Source(p)
    info = stats if stats is not None else {}
    info.setdefault("skipped", 0)
    try:
        topics = src.topics()
        usable = {t: (mt, n) for t, (mt, n) in topics.items() if mt in FUSE_TYPES}
        listing = ", ".join(f"{t} ({mt.split('/')[-1]}, {n})" for t, (mt, n) in usable.items()) or "none"
        if topic not in usable:
            raise ConfigError(f"no LaserScan or PointCloud2 topic {topic!r} in {p}; usable topics: {listing}")
        msgtype = usable[topic][0]
        if odom_topic is None and fixed_frame is None:
            raise ConfigError(
                "fusion needs the sensor's pose in a fixed frame: pass --frame FIXED (odom, map) to use the "
                "bag's /tf and /tf_static, or --odom-topic TOPIC (nav_msgs/Odometry)"
            )
        tf = _load_tf(src)
        if odom_topic is not None:
            if odom_topic not in topics or topics[odom_topic][0] != ODOM_TYPE:
                odoms = ", ".join(t for t, (mt, _n) in topics.items() if mt == ODOM_TYPE) or "none"
                raise ConfigError(f"no Odometry topic {odom_topic!r} in {p}; Odometry topics: {odoms}")
            tf, odom_frame = _odometry_buffer(src, odom_topic, _static_only(tf), p)
            if fixed_frame is not None and fixed_frame.lstrip("/") != odom_frame:
                raise ConfigError(
                    f"--frame {fixed_frame!r} disagrees with the odometry's frame {odom_frame!r} on {odom_topic}"
                )
            fixed_frame = odom_frame
        assert fixed_frame is not None
        fixed = fixed_frame.lstrip("/")
        info["fixed_frame"] = fixed
        info["tf"] = tf
        if fixed not in tf.frames:
            raise ConfigError(
                f"frame {fixed!r} is not in the bag's transforms (frames: {', '.join(sorted(tf.frames)) or 'none'}); "
                "pass the fixed frame of /tf with --frame, or an --odom-topic"
            )
        if on_total is not None:
            on_total((usable[topic][1] + every - 1) // every)
        done = 0
        try:
            for k, t, raw, raw_type in src.selected(topic, every, start, end):
                msg = src.deserialize(raw, raw_type)
                no_return = None
                range_max = None
                try:
                    if msgtype == LASERSCAN_TYPE:
                        scan = decode_scan(msg)
                        cloud, no_return, range_max = scan.cloud, scan.no_return, scan.range_max
                    else:
                        cloud = decode(msg)
                except InputError as exc:
                    raise type(exc)(f"message {k} at t = {t / 1e9:.3f} s: {exc.problem}", p) from None
                stamp = cloud.stamp_ns if cloud.stamp_ns else int(t)
                try:
                    pose = tf.lookup(fixed, cloud.frame_id, stamp)
                except TransformLookupError as exc:
                    if skip_missing:
                        info["skipped"] += 1
                        continue
                    raise TransformLookupError(
                        f"message {k} on {topic}: {exc.problem}; skip such frames with --skip-missing-poses",
                        p,
                    ) from None
                done += 1
                yield PosedFrame(k, stamp, cloud, pose, no_return, range_max)
        except InputError:
            raise
        except Exception as exc:  # rosbags' read errors on truncated/corrupt data
            raise CorruptFileError(
                f"bag is unreadable after {done} frames: {type(exc).__name__}: {exc}", p
            ) from None
        src.check_complete(f"{done} frames")
    finally:
        src.close()


def _reach(fuser: Fuser, frame: PosedFrame) -> float:
    """How far from the sensor the fusion may touch cells, m (for allocating the map up front)."""
    p = fuser.params
    limits = [v for v in (p.max_range, p.clear_range) if v is not None]
    if frame.range_max is not None:
        limits.append(max(frame.range_max, p.no_return_range or 0.0))
    if limits:
        return min(limits)
    xyz = frame.cloud.xyz[np.isfinite(frame.cloud.xyz).all(axis=1)]
    return float(np.sqrt((xyz[:, :2] ** 2).sum(axis=1)).max()) if len(xyz) else 0.0


def _reserve_from_tf(fuser: Fuser, tf: Any, fixed: str, first: PosedFrame) -> None:
    """Allocate the map for the sensor's whole path (the TF samples) plus its reach, so that
    it need not be regrown (and copied) as the robot drives; the map still grows if needed."""
    stamps = sorted({s for e in tf._edges.values() for s in e.stamps})
    if not stamps or fuser.map.rolling:
        return
    step = max(1, len(stamps) // 2000)
    xy = []
    for s in [*stamps[::step], stamps[-1]]:
        try:
            xy.append(tf.lookup(fixed, first.cloud.frame_id, s)[:2, 3])
        except InputError:
            continue
    if not xy:
        return
    a = np.array(xy)
    r = _reach(fuser, first)
    lo, hi = a.min(axis=0) - r, a.max(axis=0) + r
    cells = (hi - lo) / fuser.params.resolution
    if cells[0] * cells[1] <= fuser.params.max_cells:
        fuser.reserve(float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1]))


def _static_only(tf: Any) -> Any:
    """A TF buffer holding only the static transforms of ``tf`` (odometry replaces /tf)."""
    from cloud2grid.ros.tf import TransformBuffer

    out = TransformBuffer(tf.tolerance_ns)
    for (parent, child), edge in tf._edges.items():
        if edge.static is not None:
            m = edge.static
            out.add(parent, child, m[:3, 3], _quat(m), static=True)
    return out


def _quat(m: F64) -> tuple[float, float, float, float]:
    return matrix_to_quaternion(m[:3, :3])


# ------------------------------------------------------------------------------------------ folder source

_SECONDS = re.compile(r"^\d+\.\d+$")  # a time in seconds; a whole number names a frame


def _natural_key(p: Path) -> tuple[Any, ...]:
    return (*tuple(int(t) if t.isdigit() else t for t in re.split(r"(\d+)", p.stem)), p.suffix)


def scan_files(folder: Path, format: str | None = None) -> list[Path]:
    """The scan files of a folder in natural order (``2.pcd`` before ``10.pcd``)."""
    from cloud2grid.io.readers import READERS

    if not folder.is_dir():
        raise InputNotFoundError("no such folder of scans", folder)
    if format is not None:
        from cloud2grid.io.readers import format_for

        suffixes = set(format_for(folder, format).suffixes)
    else:
        suffixes = {s for r in READERS.values() for s in r.suffixes}
    files = sorted(
        (f for f in folder.iterdir() if f.is_file() and f.suffix.lower() in suffixes), key=_natural_key
    )
    if not files:
        raise InputError(f"no scan files ({', '.join(sorted(suffixes))}) in the folder", folder)
    return files


def world_to_map(world: str) -> F64:
    """The rotation taking the trajectory's world frame into the z-up map frame, for a named
    convention (``body``/``enu``: identity; ``optical``: a camera world, y down; ``ned``)."""
    return get_frame(world).transform


def _floor_level(cloud: PointCloud, pose0: F64, path: Path) -> F64:
    """map ← world for ``world="floor"``: the floor found in the first scan (in its sensor frame,
    camera profile for optical clouds) becomes z = 0 with +z up, the first sensor above the map origin."""
    from cloud2grid.core.errors import NoFloorError
    from cloud2grid.frames.floor import CAMERA_GROUND, LIDAR_GROUND, estimate_ground
    from cloud2grid.frames.transforms import convention_of

    conv = "optical" if convention_of(cloud.frame_id) else "body"
    est = estimate_ground(cloud, CAMERA_GROUND if conv == "optical" else LIDAR_GROUND, conv)
    if est.transform is None:
        raise NoFloorError(f"--world floor: no floor in the first scan: {est.describe()}", path)
    return np.asarray(est.transform @ invert(pose0), dtype=np.float64)


def folder_frames(
    folder: str | Path,
    trajectory: Trajectory,
    *,
    format: str | None = None,
    reader_options: Mapping[str, Any] | None = None,
    sensor_pose: npt.ArrayLike | None = None,
    world: str = "body",
    every: int = 1,
    on_total: Callable[[int], None] | None = None,
) -> Iterator[PosedFrame]:
    """Posed frames of a folder of scans (PCD, PLY, KITTI .bin, depth images, …).

    Scan k gets trajectory pose k (the counts must match) — or, when the trajectory has
    stamps and every file name is a time in seconds with a fraction (``1305031102.175304``),
    the pose interpolated at that time. Whole-number names (KITTI's ``000000.bin`` …) are
    frame numbers: read as seconds they would give scan k the pose at k s (frame ≈ 10 k of a
    10 Hz KITTI sequence with ``--times``).
    ``sensor_pose`` is the sensor in the trajectory's child frame (e.g. KITTI's velodyne in
    the camera frame); ``world`` names the convention of the trajectory's frame (``optical``
    for camera trajectories such as KITTI's and slambook's, whose world is the first camera), or
    is ``floor``: level the map on the floor found in the first scan.

    Raises:
        PoseLookupError: counts do not match, or a time outside the trajectory.
    """
    from cloud2grid.io.readers import read_cloud

    root = Path(folder)
    files = scan_files(root, format)
    by_time = trajectory.timed and all(_SECONDS.match(f.stem) for f in files)
    if not by_time and len(files) != len(trajectory):
        src = trajectory.source or "the trajectory"
        raise PoseLookupError(
            f"{len(files)} scans in {root} but {len(trajectory)} poses in {src}: one pose per scan "
            "(in file-name order) is needed, or a time-stamped trajectory with scan files named by time "
            "in seconds with a fraction (1305031102.175304.png)",
            trajectory.source,
        )
    mats = (
        trajectory.at_many([round(float(f.stem) * 1e9) for f in files], 50_000_000)
        if by_time
        else trajectory.matrices()
    )
    ext = np.eye(4) if sensor_pose is None else np.asarray(sensor_pose, dtype=np.float64)
    opts = dict(reader_options or {})
    selected = list(range(0, len(files), every))
    first = read_cloud(files[selected[0]], format, **opts) if selected else None
    if world == "floor" and first is not None:
        level = _floor_level(first, mats[selected[0]] @ ext, files[selected[0]])
    else:
        level = world_to_map(world)
    if on_total is not None:
        on_total(len(selected))
    for k in selected:
        cloud = first if k == selected[0] and first is not None else read_cloud(files[k], format, **opts)
        stamp = round(float(files[k].stem) * 1e9) if by_time else k
        yield PosedFrame(k, stamp, cloud, level @ mats[k] @ ext)


# ------------------------------------------------------------------------------------------ outputs


def _trajectory_preview(grid: OccupancyGrid, path_xy: Sequence[Sequence[float]]) -> npt.NDArray[np.uint8]:
    import cv2

    from cloud2grid.io.preview import auto_scale, render_preview

    scale = auto_scale(grid.spec)
    img = render_preview(grid, scale=scale)
    if len(path_xy) >= 2:
        xy = np.asarray(path_xy, dtype=np.float64)
        g = grid.spec.world_to_grid(xy) * scale
        px = np.stack([g[:, 0], img.shape[0] - g[:, 1]], axis=1).round().astype(np.int32)
        cv2.polylines(img, [px.reshape(-1, 1, 2)], False, (200, 120, 0), max(1, scale // 2), cv2.LINE_AA)
    return img


def write_fused(
    fuser: Fuser,
    out_dir: str | Path,
    *,
    png: bool = True,
    trajectory: bool = True,
    npz: bool = False,
    scale: bool = False,
    grid: OccupancyGrid | None = None,
) -> tuple[OccupancyGrid, list[Path]]:
    """Write ``map.yaml`` + ``map.pgm`` (trinary), ``map.png`` (preview, trajectory drawn),
    ``map.npz`` (log-odds, hits, misses, probability layers) and ``map_scale.yaml`` + ``.png``
    (``mode: scale``) into ``out_dir``, all in one atomic group. Returns (grid, files)."""
    import cv2

    from cloud2grid.core.errors import OutputError
    from cloud2grid.io.atomic import atomic_group
    from cloud2grid.io.mapfile import check_output_target, write_map
    from cloud2grid.io.npz import grid_to_npz_bytes

    out = Path(out_dir)
    g = grid if grid is not None else fuser.grid(layers=npz)
    files: list[Path] = []
    with atomic_group() as group:
        files += write_map(g, out / "map.yaml", group=group)
        if scale:
            files += write_map(
                fuser.grid(mode="scale", layers=False), out / "map_scale.yaml", mode="scale", group=group
            )
        if png:
            target = out / "map.png"
            check_output_target(target)
            img = _trajectory_preview(g, fuser.trajectory if trajectory else [])
            ok, buf = cv2.imencode(".png", img)
            if not ok:
                raise OutputError("cannot encode PNG", target)
            group.write_bytes(target, bytes(np.asarray(buf).tobytes()))
            files.append(target)
        if npz:
            target = out / "map.npz"
            check_output_target(target)
            group.write_bytes(target, grid_to_npz_bytes(g))
            files.append(target)
    return g, files


# ------------------------------------------------------------------------------------------ pipelines


def _check_camera_world_ground(world: str, fuser: Fuser) -> None:
    """``world="optical"``: the map frame is the first camera's, so the default ``ground_z = 0``
    is the camera's own height and everything lower would be taken for ground returns (a
    silently wrong map); refuse unless the ground was placed."""
    if world == "optical" and getattr(fuser.method_params, "ground_z", None) == 0:
        raise ConfigError(
            "--world optical: the map frame is the first camera's, so ground_z = 0 would put the ground "
            "at the camera's own height and drop every obstacle lower than the camera; pass --ground-z Z "
            "(the ground's height in that frame, e.g. -1.65 for KITTI's level camera), or --world floor "
            "to level the map on the floor found in the first scan (a tilted camera)"
        )


def _make_fuser(
    method: str | None,
    config: str | Path | None,
    params: Mapping[str, Any] | None,
    option_args: Sequence[str],
    fusion: Mapping[str, Any] | FusionParams | None,
    frame_id: str,
) -> Fuser:
    from cloud2grid.pipelines.config import resolve_params

    m, p = resolve_params(method, config, dict(params or {}), tuple(option_args))
    return Fuser(fusion, m, p, frame_id=frame_id)


def _finish(
    fuser: Fuser,
    out_dir: str | Path,
    held: list[PosedFrame],
    t_start: float,
    t_fuse: float,
    outputs: Mapping[str, bool],
    frames: int,
    skipped: int,
    error: Cloud2GridError | None,
    provenance: Mapping[str, Any],
) -> FuseResult:
    if not frames:
        if error is not None:
            raise error
        raise InputError("no frame was fused (all skipped or the selection is empty)")
    grid = fuser.grid(layers=bool(outputs.get("npz")))
    # where the map lies and what placed the scans (the yaml's cloud2grid: block)
    grid.extras["frame"] = {"map_frame": grid.spec.frame_id, **provenance, "frames_fused": frames}
    quality = evaluate_holdout(grid, held) if held else None
    if quality is not None:
        grid.stats.update({f"holdout_{k}": float(v) for k, v in quality.as_dict().items()})
    grid, written = write_fused(fuser, out_dir, grid=grid, **outputs)
    return FuseResult(
        grid, frames, len(held), skipped, written, time.perf_counter() - t_start, t_fuse, quality, error
    )


def fuse_bag(
    bag: str | Path,
    out_dir: str | Path,
    topic: str,
    *,
    fixed_frame: str | None = None,
    odom_topic: str | None = None,
    method: str | None = None,
    config: str | Path | None = None,
    params: Mapping[str, Any] | None = None,
    option_args: Sequence[str] = (),
    fusion: Mapping[str, Any] | FusionParams | None = None,
    every: int = 1,
    start: float | None = None,
    end: float | None = None,
    holdout: int = 0,
    skip_missing: bool = False,
    outputs: Mapping[str, bool] | None = None,
    on_total: Callable[[int], None] | None = None,
    on_frame: Callable[[int], None] | None = None,
) -> FuseResult:
    """Fuse a bag topic into one map in ``out_dir`` (see the module docstring and ``write_fused``).

    If the bag breaks part-way, the frames read until then are fused and written and the
    error is returned in ``FuseResult.error``.
    """
    t0 = time.perf_counter()
    info: dict[str, Any] = {}
    frames = bag_frames(
        bag, topic, fixed_frame=fixed_frame, odom_topic=odom_topic, every=every, start=start, end=end,
        skip_missing=skip_missing, stats=info, on_total=on_total,
    )  # fmt: skip
    fuser: Fuser | None = None
    held: list[PosedFrame] = []
    n = 0
    error: Cloud2GridError | None = None
    try:
        first = next(frames, None)
        if first is None:
            raise InputError(f"no frames on {topic} in the selection", Path(bag))
        fuser = _make_fuser(method, config, params, option_args, fusion, info.get("fixed_frame", "map"))
        _reserve_from_tf(fuser, info["tf"], info["fixed_frame"], first)

        def chain() -> Iterator[PosedFrame]:
            yield first
            yield from frames

        try:
            n, held = fuse_frames(chain(), fuser, holdout=holdout, on_frame=on_frame)
        except CorruptFileError as exc:
            error = exc
    finally:
        frames.close()
    t_fuse = time.perf_counter() - t0
    provenance: dict[str, Any] = {"input": str(bag), "topic": topic}
    if odom_topic is not None:
        provenance["pose_source"] = f"nav_msgs/Odometry on {odom_topic}"
    else:
        provenance["pose_source"] = f"/tf into {info.get('fixed_frame', fixed_frame)}"
    return _finish(
        fuser, out_dir, held, t0, t_fuse, outputs or {}, n, int(info.get("skipped", 0)), error, provenance
    )


def fuse_folder(
    folder: str | Path,
    out_dir: str | Path,
    poses: str | Path | Trajectory,
    *,
    poses_format: str | None = None,
    times: str | Path | None = None,
    format: str | None = None,
    reader_options: Mapping[str, Any] | None = None,
    sensor_pose: npt.ArrayLike | None = None,
    world: str = "body",
    method: str | None = None,
    config: str | Path | None = None,
    params: Mapping[str, Any] | None = None,
    option_args: Sequence[str] = (),
    fusion: Mapping[str, Any] | FusionParams | None = None,
    every: int = 1,
    holdout: int = 0,
    outputs: Mapping[str, bool] | None = None,
    on_total: Callable[[int], None] | None = None,
    on_frame: Callable[[int], None] | None = None,
) -> FuseResult:
    """Fuse a folder of scans with a trajectory file into one map in ``out_dir``."""
    t0 = time.perf_counter()
    traj = poses if isinstance(poses, Trajectory) else read_trajectory(poses, poses_format, times=times)
    fuser = _make_fuser(method, config, params, option_args, fusion, "map")
    _check_camera_world_ground(world, fuser)
    frames = folder_frames(
        folder, traj, format=format, reader_options=reader_options, sensor_pose=sensor_pose, world=world,
        every=every, on_total=on_total,
    )  # fmt: skip
    n, held = fuse_frames(frames, fuser, holdout=holdout, on_frame=on_frame)
    provenance: dict[str, Any] = {
        "input": str(folder),
        "pose_source": str(traj.source) if traj.source is not None else "trajectory (Python)",
        "poses_frame": traj.frame_id,
        "world": world,  # the trajectory frame's convention, levelled into the z-up map frame
    }
    if sensor_pose is not None:
        provenance["sensor_pose"] = np.asarray(sensor_pose, dtype=np.float64).round(9).tolist()
    return _finish(fuser, out_dir, held, t0, time.perf_counter() - t0, outputs or {}, n, 0, None, provenance)
