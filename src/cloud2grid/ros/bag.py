"""ROS 1 / ROS 2 bags in, grids out — through ``rosbags`` (no ROS install needed).

Reads sensor_msgs/PointCloud2 from ROS 1 ``.bag``, ROS 2 sqlite3 directories
and ``.mcap`` files, optionally every Nth message in a time window, moves each
cloud into a target frame with the bag's own ``/tf`` and ``/tf_static``, runs a
method per message, and returns the per-frame grids (the caller accumulates
and writes). ``GridBagWriter`` writes nav_msgs/OccupancyGrid on ``/grid`` and
the labelled cloud on ``/labelled_points`` at the input stamps.
"""

from __future__ import annotations

import contextlib
import math
import os
import shutil
import stat
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any

from cloud2grid.core.cloud import PointCloud
from cloud2grid.core.errors import ConfigError, CorruptFileError, InputError, InputNotFoundError, OutputError
from cloud2grid.core.extras import require
from cloud2grid.core.grid import OccupancyGrid
from cloud2grid.frames.transforms import transform_cloud
from cloud2grid.ros.bag1_scan import (
    ScannedConnection,
    ScanStoppedError,
    first_overrun,
    mcap_overrun,
    scan_ros1,
)
from cloud2grid.ros.messages import (
    GRID_TYPE,
    PC2_TYPE,
    grid_message,
    labelled_cloud_message,
    typestore_factory,
)
from cloud2grid.ros.pointcloud2 import decode
from cloud2grid.ros.tf import TransformBuffer

__all__ = [
    "BagFrame",
    "BagSelection",
    "GridBagWriter",
    "pointcloud_topics",
    "read_frames",
]

#: per-message problems that skip the message instead of ending the conversion
SKIPPABLE = (InputError, ConfigError)

TF_TYPE = "tf2_msgs/msg/TFMessage"


@dataclass(frozen=True)
class BagSelection:
    """Which messages to convert.

    Attributes:
        topic: the PointCloud2 topic.
        every: keep every Nth message (1 = all).
        start: skip messages earlier than this many seconds after the bag's start.
        end: stop after this many seconds after the bag's start.
        target_frame: express every cloud in this frame using /tf and /tf_static.
    """

    topic: str
    every: int = 1
    start: float | None = None
    end: float | None = None
    target_frame: str | None = None

    def __post_init__(self) -> None:
        if isinstance(self.every, bool) or not isinstance(self.every, int) or self.every < 1:
            raise ConfigError(f"every must be a whole number >= 1, got {self.every!r}")
        for name in ("start", "end"):
            v = getattr(self, name)
            if v is not None and not (math.isfinite(v) and v >= 0):
                raise ConfigError(f"--{name} must be a finite number of seconds >= 0, got {v}")
        if self.start is not None and self.end is not None and self.end <= self.start:
            raise ConfigError(
                f"--end {self.end:g} s is not after --start {self.start:g} s: the window holds no messages"
            )

    def window(self) -> str:
        """The time window in words."""
        if self.start is None and self.end is None:
            return "the whole bag"
        lo = f"{self.start:g} s" if self.start is not None else "the start"
        hi = f"{self.end:g} s" if self.end is not None else "the end"
        return f"{lo} to {hi} after the bag's start"


@dataclass
class BagFrame:
    """One selected message: its cloud, or why it was skipped (``cloud`` is None then).

    ``index`` counts the topic's messages in the window from 0; ``stamp_ns`` is the cloud's
    header stamp (the bag's record time when the header has none or cannot be read).
    """

    index: int
    stamp_ns: int
    cloud: PointCloud | None
    skipped: str | None = None

    def describe(self) -> str:
        """``message 3 (stamp 1.300000000 s)``."""
        return f"message {self.index} (stamp {self.stamp_ns // 1_000_000_000}.{self.stamp_ns % 1_000_000_000:09d} s)"


class _Source:
    """Messages of a bag: through rosbags' AnyReader, or — for a ROS 1 bag whose index is
    damaged — through a linear record scan (``salvaged`` is then True)."""

    def __init__(self, path: Path) -> None:
        require("rosbags", "ros", "reading ROS bags")
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores, get_typestore

        if not path.exists():
            raise InputNotFoundError("no such bag", path)
        self.path = path
        self.salvaged = False
        self.stopped: str | None = None
        self.reader: Any = None
        if is_ros1(path) and (bad := first_overrun(path)) is not None:
            # a lying record length: rosbags would allocate it; the linear scan never does
            self.salvaged = True
            self.open_error = f"record at byte {bad[0]}: {bad[1]}"
            self._scan_index()
            return
        for mcap in (
            [path] if path.suffix == ".mcap" else (sorted(path.glob("*.mcap")) if path.is_dir() else [])
        ):
            if (bad := mcap_overrun(mcap)) is not None:
                raise CorruptFileError(f"cannot open bag: MCAP record at byte {bad[0]}: {bad[1]}", mcap)
        try:
            self.reader = AnyReader([path], default_typestore=get_typestore(Stores.ROS2_HUMBLE))
            self.reader.open()
        except Exception as exc:  # rosbags raises its own error types for unreadable bags
            if not is_ros1(path):
                raise CorruptFileError(f"cannot open bag: {type(exc).__name__}: {exc}", path) from None
            self.reader = None
            self.salvaged = True
            self.open_error = f"{type(exc).__name__}: {exc}"
            self._scan_index()

    def _scan_index(self) -> None:
        """Salvage mode: learn connections, counts and the start time from one scan."""
        from rosbags.typesys import Stores, get_typestore

        self.ts = get_typestore(Stores.ROS1_NOETIC)
        self.connections: dict[int, ScannedConnection] = {}
        self.counts: dict[str, int] = {}
        self.start_time = 0
        try:
            for conn, t, _raw in scan_ros1(self.path, self.connections):
                self.counts[conn.topic] = self.counts.get(conn.topic, 0) + 1
                self.start_time = t if not self.start_time else min(self.start_time, t)
        except ScanStoppedError as exc:
            self.stopped = str(exc)
        except ValueError as exc:
            raise CorruptFileError(f"cannot open bag: {self.open_error}; {exc}", self.path) from None
        for c in self.connections.values():
            if c.msgtype not in self.ts.types and c.msgdef:
                from rosbags.typesys import get_types_from_msg

                with contextlib.suppress(Exception):  # a damaged definition: its messages will not decode
                    self.ts.register(get_types_from_msg(c.msgdef, c.msgtype))

    def topics(self) -> dict[str, tuple[str, int]]:
        """topic → (message type, count)."""
        if self.reader is not None:
            out: dict[str, tuple[str, int]] = {}
            for c in self.reader.connections:
                _, n = out.get(c.topic, (c.msgtype, 0))
                out[c.topic] = (c.msgtype, n + int(c.msgcount))
            return out
        types = {c.topic: c.msgtype for c in self.connections.values()}
        return {t: (types[t], self.counts.get(t, 0)) for t in types}

    @property
    def start(self) -> int:
        return int(self.reader.start_time) if self.reader is not None else self.start_time

    def raw_messages(
        self, topics: set[str], start: int | None = None, stop: int | None = None
    ) -> Iterator[tuple[str, int, bytes, str]]:
        """(topic, time ns, serialized message, message type) in time order, within [start, stop)."""
        if self.reader is not None:
            conns = [c for c in self.reader.connections if c.topic in topics]
            if not conns:  # rosbags reads every connection when given none
                return
            for conn, t, raw in self.reader.messages(connections=conns, start=start, stop=stop):
                yield conn.topic, int(t), raw, conn.msgtype
            return
        try:
            for conn, t, raw in scan_ros1(self.path, {}):
                if conn.topic in topics and (start is None or t >= start) and (stop is None or t < stop):
                    yield conn.topic, t, raw, conn.msgtype
        except ScanStoppedError:
            return  # already recorded by _scan_index

    def deserialize(self, raw: bytes, msgtype: str) -> Any:
        if self.reader is not None:
            return self.reader.deserialize(raw, msgtype)
        return self.ts.deserialize_ros1(raw, msgtype)

    def messages(
        self, topics: set[str], start: int | None = None, stop: int | None = None
    ) -> Iterator[tuple[str, int, Any]]:
        """(topic, time ns, deserialized message) in time order, within [start, stop)."""
        for topic, t, raw, msgtype in self.raw_messages(topics, start, stop):
            yield topic, t, self.deserialize(raw, msgtype)

    def selected(
        self, topic: str, every: int, start: float | None, end: float | None
    ) -> Iterator[tuple[int, int, bytes, str]]:
        """(index, time ns, serialized message, message type) of every ``every``-th message of
        ``topic`` from ``start`` to ``end`` s after the bag's start (None: no bound); the index
        counts the topic's messages in that window from 0."""
        t0 = self.start
        lo = None if start is None else t0 + int(start * 1e9)
        hi = None if end is None else t0 + int(end * 1e9)
        for k, (_topic, t, raw, msgtype) in enumerate(self.raw_messages({topic}, lo, hi)):
            if k % every == 0:
                yield k, t, raw, msgtype

    def check_complete(self, recovered: str) -> None:
        """After reading: CorruptFileError when the index was damaged and the record scan
        stopped before the end (``recovered``: what was read, in words)."""
        if self.salvaged and self.stopped:
            raise CorruptFileError(
                f"bag index is damaged ({self.open_error}); recovered {recovered}, then a {self.stopped}",
                self.path,
            )

    def check_readable(self) -> None:
        """CorruptFileError when the bag's index is damaged and scanning its records found no
        PointCloud2 at all (a bag cut in its first kilobytes, a corrupt first chunk header)."""
        if not self.salvaged:
            return
        if any(mt == PC2_TYPE and n for mt, n in self.topics().values()):
            return
        after = f", the scan stopped at {self.stopped}" if self.stopped else ""
        raise CorruptFileError(
            f"damaged bag: its index cannot be read ({self.open_error}) and scanning its records found no "
            f"PointCloud2 messages{after}",
            self.path,
        )

    def close(self) -> None:
        if self.reader is not None:
            self.reader.close()


def is_ros1(path: Path) -> bool:
    """True for a ROS 1 ``.bag`` file."""
    return path.is_file() and path.suffix == ".bag"


def pointcloud_topics(path: str | Path) -> dict[str, int]:
    """PointCloud2 topics of a bag with their message counts."""
    src = _Source(Path(path))
    try:
        src.check_readable()
        return {t: n for t, (mt, n) in src.topics().items() if mt == PC2_TYPE}
    finally:
        src.close()


def _load_tf(src: _Source) -> TransformBuffer:
    buf = TransformBuffer()
    tf_topics = {t for t, (mt, _n) in src.topics().items() if t in ("/tf", "/tf_static") and mt == TF_TYPE}
    for topic, _t, msg in src.messages(tf_topics):
        for ts in msg.transforms:
            stamp = int(ts.header.stamp.sec) * 1_000_000_000 + int(ts.header.stamp.nanosec)
            tr, q = ts.transform.translation, ts.transform.rotation
            buf.add(
                ts.header.frame_id, ts.child_frame_id, (tr.x, tr.y, tr.z), (q.x, q.y, q.z, q.w), stamp,
                static=topic == "/tf_static",
            )  # fmt: skip
    return buf


def _stamp(msg: Any, fallback: int) -> int:
    try:
        st = msg.header.stamp
        ns = int(st.sec) * 1_000_000_000 + int(st.nanosec)
    except Exception:  # a message without a usable header
        return fallback
    return ns if ns > 0 else fallback


def read_frames(
    path: str | Path,
    selection: BagSelection,
    *,
    on_total: Callable[[int], None] | None = None,
) -> Iterator[BagFrame]:
    """Yield the selected messages of a bag: clouds in the target frame when one is given.

    A message that cannot be used — it does not deserialize, its PointCloud2 is malformed
    (zero width, a missing x/y/z field, a data size that does not match) or its frame cannot
    be brought into the target frame at its stamp — is yielded with ``cloud=None`` and the
    reason in ``skipped``; the messages after it still come. A bag that breaks part-way
    (truncated, corrupt chunk, damaged index) yields what was readable, then raises
    CorruptFileError naming the bag and how far it got.

    Raises:
        InputError: no such topic (the message lists the PointCloud2 topics).
        CorruptFileError: the bag is damaged before its first PointCloud2.
    """
    p = Path(path)
    src = _Source(p)
    try:
        src.check_readable()
        topics = src.topics()
        if selection.topic not in topics or topics[selection.topic][0] != PC2_TYPE:
            listing = (
                ", ".join(f"{t} ({n} messages)" for t, (mt, n) in topics.items() if mt == PC2_TYPE) or "none"
            )
            raise InputError(f"no PointCloud2 topic {selection.topic!r}; PointCloud2 topics: {listing}", p)
        tf = _load_tf(src) if selection.target_frame else None
        total = topics[selection.topic][1]
        if on_total is not None:
            on_total((total + selection.every - 1) // selection.every)
        done = 0
        try:
            for k, t, raw, msgtype in src.selected(
                selection.topic, selection.every, selection.start, selection.end
            ):
                stamp = int(t)
                try:
                    msg = src.deserialize(raw, msgtype)
                except Exception as exc:  # rosbags' deserializers raise many kinds on damaged bytes
                    yield BagFrame(k, stamp, None, f"cannot deserialize: {type(exc).__name__}: {exc}")
                    continue
                stamp = _stamp(msg, stamp)
                try:
                    cloud = decode(msg)
                    stamp = cloud.stamp_ns if cloud.stamp_ns else stamp
                    if len(cloud) == 0:
                        raise InputError(f"the PointCloud2 holds no points ({msg.width} x {msg.height})")
                    if cloud.n_valid == 0:
                        raise InputError(f"all {len(cloud)} points of the PointCloud2 are NaN or infinite")
                    if tf is not None and selection.target_frame:
                        m = tf.lookup(selection.target_frame, cloud.frame_id, stamp)
                        cloud = transform_cloud(cloud, m, frame_id=selection.target_frame)
                except SKIPPABLE as exc:
                    yield BagFrame(k, stamp, None, exc.problem)
                    continue
                done += 1
                yield BagFrame(k, stamp, cloud)
        except Exception as exc:  # rosbags' read errors on truncated/corrupt data
            raise CorruptFileError(
                f"bag is unreadable after {done} converted messages: {type(exc).__name__}: {exc}", p
            ) from None
        src.check_complete(f"{done} messages by scanning its records")
    finally:
        src.close()


def _check_bag_target(path: Path, ros1: bool) -> None:
    """OutputError unless ``path`` is absent, a regular file (ROS 1 bag) or a rosbag2 directory
    (``metadata.yaml``, ``.mcap``/``.db3`` files, or empty): a device, FIFO or socket — or a
    directory of other files — is never deleted to make room for the output bag."""
    if not (path.exists() or path.is_symlink()):
        return
    mode = path.stat().st_mode if path.exists() else path.lstat().st_mode
    if ros1 or not stat.S_ISDIR(mode):
        if stat.S_ISREG(mode) and (ros1 or path.suffix == ".mcap"):
            return
        kinds = ((stat.S_ISDIR, "a directory"), (stat.S_ISCHR, "a character device"),
                 (stat.S_ISBLK, "a block device"), (stat.S_ISFIFO, "a FIFO (named pipe)"),
                 (stat.S_ISSOCK, "a socket"))  # fmt: skip
        kind = next((name for test, name in kinds if test(mode)), "not a bag file")
        raise OutputError(f"cannot write the output bag: the target is {kind}; only bags are replaced", path)
    names = {p.name for p in path.iterdir()}
    if not names or "metadata.yaml" in names or all(n.endswith((".mcap", ".db3", ".yaml")) for n in names):
        return
    raise OutputError(
        f"cannot write the output bag: the target directory holds other files ({', '.join(sorted(names)[:5])})",
        path,
    )


class GridBagWriter:
    """Writes /grid (nav_msgs/OccupancyGrid) and /labelled_points (PointCloud2) into a new bag.

    ROS 1 input → ROS 1 ``.bag`` (uncompressed or BZ2 — not LZ4, which ROS's own
    tools cannot read); ROS 2 input → rosbag2 directory with one ``.mcap``. The bag
    is written under a temporary name and only renamed into place by ``commit``.
    """

    def __init__(self, path: str | Path, *, ros1: bool, compression: str = "none") -> None:
        require("rosbags", "ros", "writing ROS bags")
        from rosbags.typesys import Stores, get_typestore

        self.path = Path(path)
        self.ros1 = ros1
        self.tmp = self.path.with_name(f".{self.path.name}.tmp")
        self.ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
        self.make = typestore_factory(self.ts)
        _check_bag_target(self.path, ros1)
        _check_bag_target(self.tmp, ros1)
        if self.tmp.exists():
            shutil.rmtree(self.tmp) if self.tmp.is_dir() else self.tmp.unlink()
        try:
            self.tmp.parent.mkdir(parents=True, exist_ok=True)
            if ros1:
                from rosbags.rosbag1 import Writer as Writer1

                self.writer: Any = Writer1(self.tmp)
                if compression == "bz2":
                    self.writer.set_compression(Writer1.CompressionFormat.BZ2)
                elif compression != "none":
                    raise OutputError(f"ROS 1 output compression must be none or bz2, got {compression!r}")
            else:
                from rosbags.rosbag2 import StoragePlugin
                from rosbags.rosbag2 import Writer as Writer2

                self.writer = Writer2(self.tmp, version=9, storage_plugin=StoragePlugin.MCAP)
            self.writer.open()
        except OSError as exc:
            raise OutputError(f"cannot write bag: {exc}", self.path) from None
        self.grid_conn = self.writer.add_connection("/grid", GRID_TYPE, typestore=self.ts)
        self.cloud_conn = self.writer.add_connection(
            "/labelled_points", "sensor_msgs/msg/PointCloud2", typestore=self.ts
        )

    def _header(self, stamp_ns: int, frame_id: str) -> Any:
        t = self.ts.types["builtin_interfaces/msg/Time"](
            sec=stamp_ns // 1_000_000_000, nanosec=stamp_ns % 1_000_000_000
        )
        hdr = self.ts.types["std_msgs/msg/Header"]
        return hdr(seq=0, stamp=t, frame_id=frame_id) if self.ros1 else hdr(stamp=t, frame_id=frame_id)

    def _serialize(self, msg: Any, msgtype: str) -> bytes:
        return bytes(
            self.ts.serialize_ros1(msg, msgtype) if self.ros1 else self.ts.serialize_cdr(msg, msgtype)
        )

    def write(self, stamp_ns: int, grid: OccupancyGrid, cloud: PointCloud) -> None:
        """Add one grid and its labelled cloud at ``stamp_ns``."""
        grid_msg = grid_message(grid, self._header(stamp_ns, grid.spec.frame_id or cloud.frame_id), self.make)
        self.writer.write(self.grid_conn, stamp_ns, self._serialize(grid_msg, GRID_TYPE))
        pc = labelled_cloud_message(grid, cloud, self._header(stamp_ns, cloud.frame_id), self.make)
        self.writer.write(self.cloud_conn, stamp_ns, self._serialize(pc, PC2_TYPE))

    def commit(self) -> Path:
        """Close the bag and move it into place; returns the final path."""
        self.writer.close()
        if self.path.exists():
            shutil.rmtree(self.path) if self.path.is_dir() else self.path.unlink()
        os.replace(self.tmp, self.path)
        if not self.ros1:  # the mcap inside is named after the temporary directory
            for f in self.path.glob(f"{self.tmp.name}*.mcap"):
                f.rename(self.path / f"{self.path.name}.mcap")
            meta = self.path / "metadata.yaml"
            if meta.exists():
                meta.write_text(meta.read_text().replace(self.tmp.name, self.path.name))
        return self.path

    def abort(self) -> None:
        """Drop the partial bag."""
        with contextlib.suppress(Exception):  # closing a half-written bag may fail; it is deleted anyway
            self.writer.close()
        if self.tmp.exists():
            shutil.rmtree(self.tmp) if self.tmp.is_dir() else self.tmp.unlink()

    def __enter__(self) -> GridBagWriter:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        if exc_type is not None:
            self.abort()
