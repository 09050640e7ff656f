"""Live ROS 2 node (rclpy from the ros-jazzy-* wheels): PointCloud2 in, OccupancyGrid out.

A thin adapter over the library; the core never imports it. Topics (relative, so
namespaces and remapping apply as usual): subscribes ``points``
(sensor_msgs/PointCloud2, QoS ``sensor_data`` — best effort, volatile — with depth 1),
publishes ``grid`` (nav_msgs/OccupancyGrid, reliable + transient local, depth 1,
so late joiners such as Nav2's costmap and RViz get the last map) and
``labelled_points`` (PointCloud2 with ``label`` and the method's per-point fields).

Parameters (``ros2 param list /cloud2grid``; every one typed, with the model's
description and bounds, validated at set time by the same pydantic models as
``cloud2grid convert``; an invalid value is refused with the model's message and
a valid change applies from the next cloud on):

* read-only: ``method`` (default height), ``config`` (a YAML file as ``cloud2grid
  config dump`` writes), ``preset``;
* every field of the method (``resolution``, ``ground_z``, ``deviation`` …);
* frames: ``target_frame`` — look the cloud's frame up in /tf and /tf_static at the
  cloud's stamp (waiting up to ``tf_timeout`` s for the transform; at most
  ``MAX_PENDING`` clouds wait, the newest one that can be placed is mapped) and map in that
  frame; needs tf2_msgs (``cloud2grid ros2 --build-tf2-msgs``). Otherwise the
  static input options of ``convert``: ``frame`` (convention), ``sensor_pose``
  (sensor in ``base_link``: 6/7/12/16 numbers), ``align_ground`` and
  ``ground.*`` (floor search). ``target_frame`` and the static options exclude
  each other. A cloud whose transform cannot be had, or whose floor is not found
  when ``align_ground`` is on, is logged (naming the frames) and not mapped: no map
  is ever published in a guessed frame.

LaserScans on ``scan`` are taken like clouds (their returns in the scanner's frame).
Multi-frame mode (``fuse``, read-only; needs ``target_frame``): every cloud / scan is fused
into one rolling log-odds map (``cloud2grid.fusion.Fuser``; ``fusion.*`` parameters, the
window around the sensor) published on ``grid`` at ``publish_rate``.

Malformed messages are logged and skipped; processing time per cloud is logged at
debug level (``--ros-args --log-level cloud2grid:=debug``).

    cloud2grid ros2 --ros-args -r points:=/camera/depth/points -p method:=slope -p deviation:=30.0
"""

from __future__ import annotations

import array
import importlib
import os
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

from cloud2grid.core.cloud import PointCloud
from cloud2grid.core.errors import Cloud2GridError, ConfigError
from cloud2grid.frames.floor import GroundParams
from cloud2grid.frames.transforms import FRAMES, transform_cloud
from cloud2grid.fusion import Fuser, FusionParams, fusion_params
from cloud2grid.nodes.common import HeapTrimmer, converter_from_params
from cloud2grid.nodes.params import ParamSpec, model_specs, nested_values, to_model_value
from cloud2grid.pipelines.config import ResolvedConfig
from cloud2grid.pipelines.convert import Converter
from cloud2grid.ros.laserscan import decode_scan
from cloud2grid.ros.messages import GRID_TYPE, grid_message, labelled_cloud_message
from cloud2grid.ros.pointcloud2 import decode, stamp_ns
from cloud2grid.ros.tf import TransformBuffer, TransformLookupError

__all__ = ["FASTDDS_PROFILE", "NODE_NAME", "Cloud2GridNode", "main"]

_T = TypeVar("_T")

NODE_NAME = "cloud2grid"
#: Fast DDS transports for large clouds (64 MB shared-memory segment), used unless the
#: environment names a profile (FASTRTPS_DEFAULT_PROFILES_FILE / FASTDDS_DEFAULT_PROFILES_FILE)
FASTDDS_PROFILE = Path(__file__).with_name("fastdds_large_data.xml")
#: how long /tf samples are kept, ns (tf2's default cache is 10 s)
TF_CACHE_NS = 10_000_000_000
#: clouds that may wait for their transform at once (tf2 message filters queue likewise)
MAX_PENDING = 5

_FIXED = ("method", "config", "preset")
#: fused mode's default rolling window, m (FusionParams' own default grows the map without bound)
FUSED_WINDOW = 20.0


@dataclass(frozen=True)
class Settings:
    """Everything a cloud is processed with: the converter (method, parameters, input options)
    and, in fused mode, the fusion parameters (``resolution`` is the method's)."""

    converter: Converter
    fusion: FusionParams | None = None


def _fusion_specs() -> list[ParamSpec]:
    specs = [
        ParamSpec("publish_rate", "publish_rate", "double", 2.0,
                  "fused mode: how often the fused map is published (when a frame was fused since), Hz",
                  lower=0.01, upper=100.0, constraints=">= 0.01; <= 100"),
    ]  # fmt: skip
    fused = model_specs(FusionParams, {"window": FUSED_WINDOW}, prefix="fusion")
    return specs + [s for s in fused if s.field != "resolution"]  # one resolution: the method's


def _frame_specs(resolved: ResolvedConfig) -> list[ParamSpec]:
    src = resolved.source
    pose = None if src.sensor_pose is None else [float(v) for v in np.asarray(src.sensor_pose).reshape(-1)]
    specs = [
        ParamSpec("target_frame", "target_frame", "string", "",
                  "map in this frame: transform each cloud with /tf and /tf_static at its stamp ('' = the "
                  "cloud's own frame, or the static options below)"),
        ParamSpec("tf_timeout", "tf_timeout", "double", 0.2,
                  "how long a cloud waits for its transform before it is dropped with an error, s",
                  lower=0.0, upper=10.0, constraints=">= 0; <= 10"),
        ParamSpec("frame", "frame", "string", src.frame or "",
                  "frame convention of the input cloud ('' = optical for *_optical_frame names, else the "
                  "preset's, else body)", constraints="one of: '', " + ", ".join(FRAMES)),
        ParamSpec("sensor_pose", "sensor_pose", "double_array", pose,
                  "pose of the sensor (body axes) in base_link: x y z roll pitch yaw (m, rad), "
                  "x y z qx qy qz qw, or 12/16 matrix numbers; not set = none",
                  constraints="6, 7, 12 or 16 numbers"),
        ParamSpec("align_ground", "align_ground", "bool", bool(src.align_ground),
                  "find the floor and make it z = 0 with +z up (frame base_footprint); a cloud without a "
                  "plausible floor is not mapped"),
    ]  # fmt: skip
    ground = model_specs(
        GroundParams,
        dict(src.ground_overrides),
        prefix="ground",
        unset=[k for k in GroundParams.model_fields if k not in src.ground_overrides],
        note="not set = the preset's floor search, else the camera or LiDAR profile",
    )
    return specs + ground


class Cloud2GridNode:
    """The node: parameters, subscriptions, publishers and the per-cloud work.

    ``node`` is the rclpy node (a subclass whose descriptor check runs the model first,
    so a refused value carries the model's message rather than rclpy's range text).
    """

    def __init__(self, node_name: str = NODE_NAME) -> None:
        from nav_msgs.msg import OccupancyGrid as GridMsg
        from rclpy.qos import (
            DurabilityPolicy,
            HistoryPolicy,
            QoSProfile,
            ReliabilityPolicy,
            qos_profile_sensor_data,
        )
        from sensor_msgs.msg import PointCloud2

        self.node: Any = _node_class()(node_name)
        self.log = self.node.get_logger()
        self.specs: dict[str, ParamSpec] = {}
        self.tf: TransformBuffer | None = None
        self._started = False
        self._trim_heap = HeapTrimmer()
        self._refused: str | None = None  # the last reason the models gave for refusing a value
        self.node.validator = self._validate  # start-up values too get the models' message
        fixed = {name: self._declare_fixed(name) for name in _FIXED}
        self.fused = self._declare_fuse()
        base = Converter.from_options(
            fixed["method"] or None, fixed["config"] or None, source={"preset": fixed["preset"] or None}
        )
        self.method = base.method
        specs = model_specs(base.method.params, base.params.model_dump()) + _frame_specs(base.config)
        if self.fused:
            specs += _fusion_specs()
        self.specs = {s.name: s for s in specs}
        self._set_at_runtime: set[str] = set()
        for s in specs:
            self._declare(s)
        self.settings = self._resolve({})  # the start-up values: ConfigError (fatal) if invalid
        self.node.add_on_set_parameters_callback(self._on_set)
        self.node.add_post_set_parameters_callback(self._after_set)

        #: clouds waiting for their transform, oldest first: (cloud, header, t0, deadline, scan extras)
        self._pending: list[tuple[PointCloud, Any, float, float, dict[str, Any]]] = []
        self._tf_subs: list[Any] = []
        if self._str("target_frame"):
            self._start_tf()
        self._started = True

        map_qos = QoSProfile(
            history=HistoryPolicy.KEEP_LAST,
            depth=1,
            reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL,
        )
        self.grid_pub = self.node.create_publisher(GridMsg, "grid", map_qos)
        self.cloud_pub = self.node.create_publisher(PointCloud2, "labelled_points", 1)
        in_qos = QoSProfile(
            history=HistoryPolicy.KEEP_LAST,
            depth=1,
            reliability=qos_profile_sensor_data.reliability,
            durability=qos_profile_sensor_data.durability,
        )
        from sensor_msgs.msg import LaserScan

        self.sub = self.node.create_subscription(PointCloud2, "points", self._on_cloud, in_qos)
        self.scan_sub = self.node.create_subscription(LaserScan, "scan", self._on_scan, in_qos)
        self.fuser: Fuser | None = None
        self._fused_stamp: Any = None  # stamp of the latest frame fused and not yet published
        self._last_fused: dict[str, int] = {}  # frame_id -> stamp of the latest frame fused from it
        self.publish_timer: Any = None
        if self.fused:
            self._new_fuser("start")
        self.timer = self.node.create_timer(0.05, self._expire_pending) if self.tf is not None else None
        self.log.info(
            f"method {self.method.name} on {self.sub.topic_name}, {self.scan_sub.topic_name} -> "
            f"{self.grid_pub.topic_name}"
            + ("" if self.fused else f", {self.cloud_pub.topic_name}")
            + (f"; frames from /tf into {self._str('target_frame')!r}" if self.tf is not None else "")
            + (f"; fused map published at {self._float('publish_rate'):g} Hz" if self.fused else "")
        )

    # --- parameters -------------------------------------------------------------------------

    def _declare_fixed(self, name: str) -> str:
        from rcl_interfaces.msg import ParameterDescriptor
        from rclpy.parameter import Parameter

        text = {
            "method": "grid-making method (`cloud2grid methods`); fixed at start-up",
            "config": "YAML config file as `cloud2grid config dump` writes (method keys and input keys); "
            "fixed at start-up",
            "preset": "sensor preset (`cloud2grid presets`): frame, range, ground search, method defaults; "
            "fixed at start-up",
        }[name]
        d = ParameterDescriptor(name=name, type=Parameter.Type.STRING.value, description=text, read_only=True)
        default = "height" if name == "method" else ""
        return str(self.node.declare_parameter(name, default, d).value)

    def _declare_fuse(self) -> bool:
        from rcl_interfaces.msg import ParameterDescriptor
        from rclpy.parameter import Parameter

        d = ParameterDescriptor(
            name="fuse",
            type=Parameter.Type.BOOL.value,
            description="multi-frame mode: fuse every cloud / scan into one rolling map in target_frame "
            "(log-odds, cloud2grid.fusion) and publish it at publish_rate; fixed at start-up",
            read_only=True,
        )
        return bool(self.node.declare_parameter("fuse", False, d).value)

    def _declare(self, s: ParamSpec) -> None:
        from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
        from rclpy.parameter import Parameter

        kind = {
            "bool": Parameter.Type.BOOL,
            "integer": Parameter.Type.INTEGER,
            "double": Parameter.Type.DOUBLE,
            "string": Parameter.Type.STRING,
            "double_array": Parameter.Type.DOUBLE_ARRAY,
        }[s.kind]
        d = ParameterDescriptor(
            name=s.name,
            type=kind.value,
            description=s.description,
            additional_constraints=s.constraints,
            read_only=s.read_only,
        )
        if s.kind == "double" and (s.lower is not None or s.upper is not None):
            d.floating_point_range = [
                FloatingPointRange(
                    from_value=-sys.float_info.max if s.lower is None else s.lower,
                    to_value=sys.float_info.max if s.upper is None else s.upper,
                    step=0.0,
                )
            ]
        elif s.kind == "integer" and (s.lower is not None or s.upper is not None):
            d.integer_range = [
                IntegerRange(
                    from_value=-(2**63) if s.lower is None else int(s.lower),
                    to_value=2**63 - 1 if s.upper is None else int(s.upper),
                    step=1,
                )
            ]
        from rclpy.exceptions import InvalidParameterValueException

        try:  # declared with a value, or typed without one (the model's None)
            self.node.declare_parameter(s.name, kind if s.default is None else s.default, d)
        except InvalidParameterValueException as exc:  # a bad -p value at start-up: the model's words
            raise ConfigError(self._refused or str(exc)) from None

    def _values(self, changes: Mapping[str, Any]) -> dict[str, Any]:
        """Current parameter values (ROS form, None = not set) with ``changes`` on top."""
        out = {}
        for name, s in self.specs.items():
            if self.node.has_parameter(name):  # not yet declared (start-up): the declared default
                p = self.node.get_parameter_or(name)  # typed but not set: NOT_SET
                out[name] = None if p.type_.value == 0 else p.value
            else:
                out[name] = s.default
        out.update(changes)
        return out

    def _resolve(self, changes: Mapping[str, Any]) -> Settings:
        """The converter of all values (with ``changes``), validated by the models as ``convert``
        validates its options (nodes.common); ConfigError with their message.

        Method parameters count as given explicitly (as a ``convert`` option would) when they
        were set at runtime or differ from the declared default (preset / config file / model).
        """
        values = self._values(changes)
        explicit = self._set_at_runtime | set(changes)
        method_values = nested_values(
            {
                s.field: to_model_value(s.kind, values[n])
                for n, s in self.specs.items()
                if not n.startswith("ground.")
                and s.field.split(".")[0] in self.method.params.model_fields
                and values[n] is not None
                and (n in explicit or values[n] != s.default)
            }
        )
        ground = {
            s.field: values[n]
            for n, s in self.specs.items()
            if n.startswith("ground.") and values[n] is not None
        }
        pose = values["sensor_pose"]
        source = {
            "preset": self._str("preset") or None,
            "frame": values["frame"] or None,
            "sensor_pose": list(pose) if pose else None,
            "align_ground": values["align_ground"],
            "ground": ground,
        }
        if values["target_frame"] and (source["frame"] or source["sensor_pose"] or source["align_ground"]):
            raise ConfigError(
                "target_frame takes the frames from /tf: frame, sensor_pose and align_ground do not apply with it"
            )
        params = {
            "method": self.method.name,
            "config": self._str("config") or None,
            **source,
            **method_values,
        }
        converter, _warnings = converter_from_params(params)
        if not self.fused:
            return Settings(converter)
        if not values["target_frame"] and self.node.has_parameter("target_frame"):
            raise ConfigError("fuse needs target_frame: the fixed frame the map is built in (odom, map)")
        fusion = {
            s.field: to_model_value(s.kind, values[n])
            for n, s in self.specs.items()
            if n.startswith("fusion.") and values[n] is not None
        }
        fusion["resolution"] = converter.params.resolution
        return Settings(converter, fusion_params(fusion))

    def _validate(self, params: Sequence[Any]) -> str | None:
        """The models' reason for refusing ``params`` (None: fine). Also refuses switching TF on
        or off at runtime and unsetting a value."""
        changes: dict[str, Any] = {}
        for p in params:
            if p.name not in self.specs:
                continue
            if p.type_.value == 0:
                if not self._started:
                    continue  # declared without a value
                return f"{p.name} cannot be unset at runtime"
            changes[p.name] = p.value
        if not changes:
            return None
        if (
            self._started
            and "target_frame" in changes
            and bool(changes["target_frame"]) != (self.tf is not None)
        ):
            return "target_frame can change between frames but not be switched on or off at runtime (restart)"
        try:
            self._resolve(changes)
        except Cloud2GridError as exc:
            self._refused = str(exc)
            return self._refused
        return None

    def _on_set(self, params: Sequence[Any]) -> Any:
        from rcl_interfaces.msg import SetParametersResult

        reason = self._validate(params)
        return SetParametersResult(successful=reason is None, reason=reason or "")

    def _after_set(self, params: Sequence[Any]) -> None:
        names = {p.name for p in params if p.name in self.specs}
        if names:
            self._set_at_runtime |= names
            self.settings = self._resolve({})
            if self.fused and names - {"publish_rate", "tf_timeout"}:
                self._new_fuser("parameters changed: " + ", ".join(sorted(names)))
            elif self.fused and "publish_rate" in names:
                self._start_publish_timer()
            self.log.info("parameters now: " + ", ".join(f"{p.name}={p.value!r}" for p in params))

    def _str(self, name: str) -> str:
        return str(self.node.get_parameter(name).value or "")

    # --- TF ---------------------------------------------------------------------------------

    def _start_tf(self) -> None:
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

        try:
            from tf2_msgs.msg import TFMessage
        except ImportError:
            raise ConfigError(
                "target_frame needs tf2_msgs/TFMessage, which has no wheel: build it into this environment "
                "with `cloud2grid ros2 --build-tf2-msgs` (needs cmake and a C/C++ compiler)"
            ) from None
        self.tf = TransformBuffer(tolerance_ns=0)
        dynamic = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
        static = QoSProfile(
            depth=100, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
        )
        self._tf_subs = [
            self.node.create_subscription(TFMessage, "/tf", lambda m: self._on_tf(m, False), dynamic),
            self.node.create_subscription(TFMessage, "/tf_static", lambda m: self._on_tf(m, True), static),
        ]

    def _on_tf(self, msg: Any, static: bool) -> None:
        assert self.tf is not None
        newest = 0
        for ts in msg.transforms:
            tr, q = ts.transform.translation, ts.transform.rotation
            stamp = stamp_ns(ts.header) or 0
            try:
                self.tf.add(
                    ts.header.frame_id, ts.child_frame_id, (tr.x, tr.y, tr.z), (q.x, q.y, q.z, q.w), stamp,
                    static=static,
                )  # fmt: skip
            except (ValueError, ZeroDivisionError, FloatingPointError) as exc:
                self.log.warning(
                    f"skipped a transform {ts.header.frame_id!r} -> {ts.child_frame_id!r}: {exc}"
                )
            newest = max(newest, stamp)
        if not static and newest:
            self.tf.prune(newest - TF_CACHE_NS)
        if self._pending:
            self._try_pending()

    def _try_pending(self) -> None:
        """Map the newest waiting cloud whose transform TF now has; the older ones are then stale
        and dropped (as the depth-1 input drops stale clouds)."""
        assert self.tf is not None
        target = self._str("target_frame")
        for k in range(len(self._pending) - 1, -1, -1):
            cloud, header, t0, _deadline, extra = self._pending[k]
            try:
                pose = self.tf.lookup(target, cloud.frame_id, cloud.stamp_ns or 0)
            except TransformLookupError as exc:
                self.log.debug(f"waiting for a transform: {exc}")
                continue
            del self._pending[: k + 1]
            if self.fused:
                self._fuse(cloud, pose, header, t0, extra)
            else:
                self._process(transform_cloud(cloud, pose, target), header, t0, tf_frame=target)
            return

    def _float(self, name: str) -> float:
        """A double parameter's value."""
        return float(self.node.get_parameter(name).value)

    def _expire_pending(self, why: str = "") -> None:
        """Drop, with an error naming both frames, the waiting clouds past their deadline (and,
        when ``why`` says the queue is full, the oldest ones beyond ``MAX_PENDING - 1``)."""
        assert self.tf is not None
        if self._pending:
            self._try_pending()
        now = time.monotonic()
        target = self._str("target_frame")
        while self._pending and (now >= self._pending[0][3] or (why and len(self._pending) >= MAX_PENDING)):
            cloud = self._pending.pop(0)[0]
            try:
                self.tf.lookup(target, cloud.frame_id, cloud.stamp_ns or 0)
            except TransformLookupError as exc:
                wait = why or f"waited {self._float('tf_timeout'):g} s"
                self.log.error(f"skipped a cloud: {exc} ({wait})", throttle_duration_sec=1.0)

    # --- clouds -----------------------------------------------------------------------------

    def _decoded(self, decoder: Callable[[Any], _T], msg: Any, what: str) -> _T | None:
        """``decoder(msg)``, or None after logging why the ``what`` is skipped."""
        try:
            return decoder(msg)
        except Cloud2GridError as exc:
            self.log.warning(f"skipped a {what}: {exc}")
        except Exception as exc:  # a live node must survive whatever arrives
            self.log.error(f"skipped a {what} ({type(exc).__name__}: {exc})")
        return None

    def _on_cloud(self, msg: Any) -> None:
        t0 = time.perf_counter()
        cloud = self._decoded(decode, msg, "cloud")
        self._trim_heap()  # the frame before this one is freed by now
        if cloud is None:
            return
        self._accept(cloud, msg.header, t0, {})

    def _on_scan(self, msg: Any) -> None:
        """A LaserScan: its returns as a cloud in the scanner's frame (REP-117; when fused, beams
        without a return clear up to range_max)."""
        t0 = time.perf_counter()
        scan = self._decoded(decode_scan, msg, "scan")
        if scan is None:
            return
        self._accept(scan.cloud, msg.header, t0, {"no_return": scan.no_return, "range_max": scan.range_max})

    def _accept(self, cloud: PointCloud, header: Any, t0: float, extra: dict[str, Any]) -> None:
        if not cloud.frame_id:
            self.log.error("skipped a cloud with an empty header.frame_id: its frame is unknown")
            return
        if self.tf is not None:
            self._expire_pending(why=f"{MAX_PENDING} newer clouds were waiting too")
            self._pending.append((cloud, header, t0, time.monotonic() + self._float("tf_timeout"), extra))
            self._try_pending()
        else:
            self._process(cloud, header, t0)

    # --- fused mode -------------------------------------------------------------------------

    def _new_fuser(self, why: str) -> None:
        """A new, empty fused map (at start-up, or when its parameters changed)."""
        fusion = self.settings.fusion
        assert fusion is not None
        conv = self.settings.converter
        self.fuser = Fuser(fusion, conv.method, conv.params, frame_id=self._str("target_frame"))
        self._last_fused.clear()
        self._fused_stamp = None
        if why != "start":
            self.log.info(f"fused map restarted ({why})")
        self._start_publish_timer()

    def _start_publish_timer(self) -> None:
        if self.publish_timer is not None:
            self.node.destroy_timer(self.publish_timer)
        self.publish_timer = self.node.create_timer(1.0 / self._float("publish_rate"), self._publish_fused)

    def _fuse(self, cloud: PointCloud, pose: Any, header: Any, t0: float, extra: dict[str, Any]) -> None:
        """Fuse one frame (in its sensor frame; ``pose``: the sensor in target_frame). A frame not
        newer than the last one fused from the same sensor frame (a repeat) is skipped."""
        assert self.fuser is not None
        stamp = cloud.stamp_ns or 0
        if stamp <= self._last_fused.get(cloud.frame_id, -1):
            self.log.debug(f"skipped a frame from {cloud.frame_id!r} not newer than the last one fused")
            return
        try:
            self.fuser.insert(cloud, pose, **extra)
        except Cloud2GridError as exc:
            self.log.warning(f"skipped a frame from {cloud.frame_id!r}: {exc}")
            return
        except Exception as exc:  # a live node must survive whatever arrives
            self.log.error(f"skipped a frame ({type(exc).__name__}: {exc})")
            return
        self._last_fused[cloud.frame_id] = stamp
        self._fused_stamp = header.stamp
        self.log.debug(f"fused {len(cloud)} points in {(time.perf_counter() - t0) * 1e3:.1f} ms")

    def _publish_fused(self) -> None:
        """Publish the fused map if a frame was fused since the last time."""
        from std_msgs.msg import Header

        if self.fuser is None or self._fused_stamp is None:
            return
        t0 = time.perf_counter()
        try:
            grid = self.fuser.grid(layers=False)
        except Cloud2GridError as exc:
            self.log.warning(f"no fused map: {exc}", throttle_duration_sec=10.0)
            return
        header = Header(stamp=self._fused_stamp, frame_id=grid.spec.frame_id)
        self.grid_pub.publish(grid_message(grid, header, _make))
        self._fused_stamp = None
        self.log.debug(
            f"published the fused map ({self.fuser.frames} frames, {grid.spec.width} x {grid.spec.height} "
            f"cells) in {(time.perf_counter() - t0) * 1e3:.1f} ms"
        )

    def _process(self, cloud: PointCloud, header: Any, t0: float, tf_frame: str | None = None) -> None:
        """Convert one cloud as ``convert`` does (the TF-transformed cloud has body axes) and publish."""
        from std_msgs.msg import Header

        try:
            result = self.settings.converter.run(cloud, frame="body" if tf_frame else None)
        except Cloud2GridError as exc:
            self.log.warning(f"skipped a cloud in {cloud.frame_id!r}: {exc}")
            return
        except Exception as exc:  # a live node must survive whatever arrives
            self.log.error(f"skipped a cloud ({type(exc).__name__}: {exc})")
            return
        for w in result.preparation.warnings:
            self.log.warning(w, throttle_duration_sec=10.0)
        grid, cloud = result.grid, result.cloud
        self.grid_pub.publish(
            grid_message(
                grid, Header(stamp=header.stamp, frame_id=grid.spec.frame_id or cloud.frame_id), _make
            )
        )
        self.cloud_pub.publish(
            labelled_cloud_message(grid, cloud, Header(stamp=header.stamp, frame_id=cloud.frame_id), _make)
        )
        self.log.debug(
            f"{len(cloud)} points -> {grid.spec.width} x {grid.spec.height} cells in "
            f"{(time.perf_counter() - t0) * 1e3:.1f} ms"
        )

    def destroy(self) -> None:
        self.node.destroy_node()


def _node_class() -> Any:
    """rclpy's Node with the models' check ahead of the descriptor check (ranges, types)."""
    from rcl_interfaces.msg import SetParametersResult
    from rclpy.node import Node

    class _Node(Node):  # type: ignore[misc]
        validator: Callable[[Sequence[Any]], str | None] | None = None

        def _apply_descriptors(
            self, parameter_list: Any, descriptors: Any, check_read_only: bool = True
        ) -> Any:
            if self.validator is not None:
                reason = self.validator(parameter_list)
                if reason is not None:
                    return SetParametersResult(successful=False, reason=reason)
            return super()._apply_descriptors(parameter_list, descriptors, check_read_only)

    return _Node


def _make(msgtype: str, **fields: Any) -> Any:
    """A ``ros.messages`` factory over rclpy's generated classes: numpy int8 data as array('b')
    and uint8 payloads as bytes, the fast paths of rclpy's sequence setters."""
    package, _, name = msgtype.split("/")
    data = fields.get("data")
    if isinstance(data, np.ndarray):
        fields["data"] = array.array("b", data.tobytes()) if msgtype == GRID_TYPE else data.tobytes()
    return getattr(importlib.import_module(f"{package}.msg"), name)(**fields)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the node until SIGINT / shutdown; returns the exit code (2: bad configuration)."""
    try:
        import rclpy
        from rclpy.executors import ExternalShutdownException
    except ImportError:
        sys.stderr.write(
            "error: the ROS 2 node needs rclpy: install the extra into a venv of its own (Python 3.11), "
            "pip install 'cloud2grid[ros2]'; it cannot share a venv with Debian's ROS 1 packages\n"
        )
        return 2
    args = list(argv) if argv is not None else sys.argv
    profile = None
    if not (
        os.environ.get("FASTRTPS_DEFAULT_PROFILES_FILE") or os.environ.get("FASTDDS_DEFAULT_PROFILES_FILE")
    ):
        profile = os.environ["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(FASTDDS_PROFILE)
    rclpy.init(args=args)
    node: Cloud2GridNode | None = None
    try:
        node = Cloud2GridNode()
        if profile is not None:
            node.log.info(f"Fast DDS profile for large clouds: {profile}")
        rclpy.spin(node.node)
    except Cloud2GridError as exc:
        rclpy.logging.get_logger(NODE_NAME).fatal(str(exc))
        return exc.exit_code
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
