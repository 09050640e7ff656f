"""Configuration: YAML config files, option overrides and a commented dump.

A config file is a flat YAML mapping of one method's parameters, optionally with
a ``method:`` key naming the method it is for — exactly what ``cloud2grid config
dump --method M`` prints — and these input keys beside them (``SOURCE_KEYS``)::

    preset: kinect               # sensor preset (`cloud2grid presets`)
    frame: optical               # frame convention of the input: optical | body | enu | ned
    sensor_pose: [0, 0, 0.4, 0, 0.26, 0]   # sensor (body axes) in the robot base frame:
                                 # x y z roll pitch yaw (m, rad; append deg for degrees),
                                 # x y z qx qy qz qw, 12/16 matrix numbers, or a mapping
                                 # {xyz: [...], rpy: [...] | rpy_deg: [...] | quaternion: [...]}
    align_ground: true           # find the floor and make it z = 0, +z up
    ground: {max_tilt: 35, distance: 0.02}   # floor-search parameters (GroundParams)
    intrinsics: [525, 525, 319.5, 239.5]     # depth images: fx fy cx cy (pixels) or a preset name
    camera_info: camera.yaml     # depth images: ROS camera_info YAML (relative to the config)
    depth_scale: 0.001           # depth images: metres per unit
    depth_encoding: tum          # depth images: linear | mm | tum | sunrgbd | nyu
    units: us-ft                 # LAS/LAZ: coordinate units when the CRS does not say (m, ft, us-ft)
    fields: x,y,z,intensity,ring # headerless .bin: the float32 columns (_ skips one)

Precedence: method defaults < preset < config file < explicit options, for the
method parameters and the input keys alike.
"""

from __future__ import annotations

import difflib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import yaml
from pydantic import ValidationError

from cloud2grid.core.errors import ConfigError
from cloud2grid.core.safeyaml import YamlError, load_yaml, load_yaml_file, short_repr
from cloud2grid.frames.camera import CameraInfo, Intrinsics, load_camera_info, parse_intrinsics
from cloud2grid.frames.floor import CAMERA_GROUND, GroundParams
from cloud2grid.frames.prepare import default_ground_params
from cloud2grid.frames.presets import Preset, get_preset
from cloud2grid.frames.transforms import get_frame, matrix_to_rpy, parse_transform
from cloud2grid.methods import Method, MethodParams, get_method

__all__ = [
    "SOURCE_KEYS",
    "ResolvedConfig",
    "SourceOptions",
    "dump_config",
    "load_config_file",
    "parse_option_args",
    "resolve_config",
    "resolve_params",
]

#: top-level config keys that describe the input rather than the method
SOURCE_KEYS = (
    "preset",
    "frame",
    "sensor_pose",
    "align_ground",
    "ground",
    "intrinsics",
    "camera_info",
    "depth_scale",
    "depth_encoding",
    "units",
    "fields",
)
#: input keys passed to the reader as they are (the reader validates them)
READER_KEYS = ("depth_encoding", "units", "fields")


def load_config_file(path: str | Path) -> dict[str, Any]:
    """Read a YAML config file into a dict (ConfigError naming the file on any problem)."""
    p = Path(path)
    data = load_yaml_file(p, "config file")
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(
            f"config must be a mapping of parameter names to values, got {type(data).__name__}", p
        )
    return {str(k): v for k, v in data.items()}


def did_you_mean(key: str, known: Sequence[str]) -> str:
    """`` (did you mean a or b?)`` for the close matches of ``key`` among ``known``, else ``""``."""
    close = difflib.get_close_matches(str(key), list(known), n=2)
    return f" (did you mean {' or '.join(close)}?)" if close else ""


def check_keys(method: Method[Any], values: Mapping[str, Any], source: str) -> None:
    """ConfigError for keys the method does not have, with close matches suggested."""
    known = list(method.params.model_fields)
    for key in values:
        if key not in known:
            hint = did_you_mean(key, known)
            raise ConfigError(
                f"{source}: method {method.name!r} has no parameter {key!r}{hint}; see `cloud2grid methods {method.name}`"
            )


def _parse_value(text: str) -> Any:
    """An option value as YAML would read it; comma lists become lists."""
    if "," in text and not text.strip().startswith("["):
        return [_parse_value(t) for t in text.split(",")]
    try:
        return load_yaml(text)
    except YamlError:
        return text


def parse_option_args(method: Method[Any], args: Sequence[str]) -> dict[str, Any]:
    """Turn extra CLI tokens (``--ground-z -1.9``, ``--x=1``, ``--flag``, ``--no-flag``) into values."""
    fields = method.params.model_fields
    out: dict[str, Any] = {}
    i = 0
    while i < len(args):
        tok = args[i]
        if not tok.startswith("--") or tok == "--":
            raise ConfigError(f"unexpected argument {short_repr(tok)}")
        name, eq, value = tok[2:].partition("=")
        key = name.replace("-", "_")
        negated = key.startswith("no_") and key[3:] in fields and fields[key[3:]].annotation is bool
        if negated:
            out[key[3:]] = False
            i += 1
            continue
        check_keys(method, {key: None}, f"option --{name}")
        if eq:
            out[key] = _parse_value(value)
            i += 1
        elif fields[key].annotation is bool and (i + 1 == len(args) or args[i + 1].startswith("--")):
            out[key] = True
            i += 1
        elif i + 1 < len(args):
            out[key] = _parse_value(args[i + 1])
            i += 2
        else:
            raise ConfigError(f"option --{name} needs a value")
    return out


@dataclass(frozen=True)
class SourceOptions:
    """How to read and place the input: the validated input keys of a config.

    Attributes:
        preset: the sensor preset, if any.
        frame: frame convention named by an option or config file (None: use the cloud's
            frame name, then the preset's, then ``body``).
        sensor_pose: 4 × 4 pose of the sensor's body frame in the base frame, if given.
        align_ground: find the floor and align the cloud to it.
        ground_overrides: floor-search parameters given explicitly (over the profile).
        intrinsics, depth_scale: depth-image values given explicitly (option, config or
            camera file); ``preset`` may supply them otherwise.
        camera: the camera_info file read, if any.
        reader: further reader options given explicitly (``depth_encoding``, ``units``,
            ``fields``); a reader that does not take one says so.
    """

    preset: Preset | None = None
    frame: str | None = None
    sensor_pose: npt.NDArray[np.float64] | None = None
    align_ground: bool = False
    ground_overrides: Mapping[str, Any] = field(default_factory=dict)
    intrinsics: Intrinsics | None = None
    depth_scale: float | None = None
    camera: CameraInfo | None = None
    reader: Mapping[str, Any] = field(default_factory=dict)

    def ground_params(self, convention: str) -> GroundParams:
        """Floor-search parameters: the preset's (else the camera profile for optical clouds and
        the LiDAR profile otherwise), with the explicit overrides on top."""
        return _ground_params(default_ground_params(self.preset, convention), self.ground_overrides, "ground")

    def reader_options(self, accepted: Sequence[str]) -> dict[str, Any]:
        """Options for the input's reader: explicit values always (a reader that does not take
        them reports it), preset values only where the reader takes them."""
        out: dict[str, Any] = {}
        if self.intrinsics is not None:
            out["intrinsics"] = self.intrinsics
        elif self.preset is not None and self.preset.intrinsics is not None and "intrinsics" in accepted:
            out["intrinsics"] = self.preset.intrinsics
        if self.depth_scale is not None:
            out["depth_scale"] = self.depth_scale
        elif self.preset is not None and self.preset.depth_scale is not None and "depth_scale" in accepted:
            out["depth_scale"] = self.preset.depth_scale
        out.update(self.reader)
        return out


@dataclass(frozen=True)
class ResolvedConfig:
    """A method, its validated parameters and the input options.

    ``explicit`` names the method parameters given explicitly (options, keywords, node
    parameters) rather than by a default, a preset or a config file.
    """

    method: Method[Any]
    params: MethodParams
    source: SourceOptions
    explicit: frozenset[str] = frozenset()


def _ground_params(base: GroundParams, overrides: Mapping[str, Any], where: str) -> GroundParams:
    if not isinstance(overrides, Mapping):
        raise ConfigError(f"{where}: ground must be a mapping of floor-search parameters")
    known = list(GroundParams.model_fields)
    for key in overrides:
        if key not in known:
            hint = did_you_mean(key, known)
            raise ConfigError(f"{where}: ground has no parameter {key!r}{hint}; known: {', '.join(known)}")
    try:
        return GroundParams.model_validate({**base.model_dump(), **overrides})
    except ValidationError as exc:
        problems = "; ".join(f"{'.'.join(str(p) for p in e['loc'])}: {e['msg']}" for e in exc.errors())
        raise ConfigError(f"{where}: invalid ground parameters: {problems}") from None


def _source_values(
    file_values: Mapping[str, Any], overrides: Mapping[str, Any], config_path: Path | None
) -> SourceOptions:
    """Validate the input keys: config file values, then explicit overrides (None = not given)."""
    merged: dict[str, Any] = {k: v for k, v in file_values.items() if k in SOURCE_KEYS}
    ground_file = merged.pop("ground", None) or {}
    where = str(config_path) if config_path is not None else "options"
    if not isinstance(ground_file, Mapping):
        raise ConfigError(f"{where}: ground must be a mapping of floor-search parameters")
    ground = dict(ground_file)
    for k, v in overrides.items():
        if k == "ground":
            ground.update(v or {})
        elif v is not None:
            merged[k] = v
    preset = get_preset(str(merged["preset"])) if merged.get("preset") is not None else None
    frame = merged.get("frame")
    if frame is not None:
        frame = get_frame(str(frame)).name
    pose = None
    if merged.get("sensor_pose") is not None:
        pose = parse_transform(merged["sensor_pose"])
    align = merged.get("align_ground")
    if align is None:
        align = preset.align_ground if preset is not None else False
    elif not isinstance(align, bool):
        raise ConfigError(f"{where}: align_ground must be true or false, got {short_repr(align)}")
    camera = None
    if merged.get("camera_info") is not None:
        cam_path = Path(merged["camera_info"])
        from_file = overrides.get("camera_info") is None and "camera_info" in file_values
        if from_file and config_path is not None and not cam_path.is_absolute():
            cam_path = config_path.parent / cam_path  # relative to the config file
        camera = load_camera_info(cam_path)
    intr = parse_intrinsics(merged["intrinsics"]) if merged.get("intrinsics") is not None else None
    if intr is None and camera is not None:
        intr = camera.intrinsics
    scale = merged.get("depth_scale")
    if scale is not None:
        try:
            scale = float(scale)
        except (TypeError, ValueError, OverflowError):
            raise ConfigError(
                f"{where}: depth_scale must be a number (m per unit), got {short_repr(scale)}"
            ) from None
        if not scale > 0:
            raise ConfigError(f"{where}: depth_scale must be positive (m per unit), got {scale}")
    elif camera is not None:
        scale = camera.depth_scale
    _ground_params(CAMERA_GROUND, ground, where)  # unknown keys and bad values fail early
    reader: dict[str, Any] = {}
    for key in READER_KEYS:
        value = merged.get(key)
        if value is None:
            continue
        if isinstance(value, list) and key == "fields":
            value = ",".join(str(v) for v in value)
        if not isinstance(value, (str, int, float)) or isinstance(value, bool):
            raise ConfigError(f"{where}: {key} must be a name or a number, got {short_repr(value)}")
        reader[key] = value
    return SourceOptions(preset, frame, pose, bool(align), ground, intr, scale, camera, reader)


def resolve_config(
    method_name: str | None,
    config_path: str | Path | None = None,
    overrides: Mapping[str, Any] | None = None,
    option_args: Sequence[str] = (),
    source: Mapping[str, Any] | None = None,
) -> ResolvedConfig:
    """The method, its validated parameters and the input options from defaults, a preset,
    a config file and explicit options (``overrides``: method params; ``source``: input keys,
    None values meaning "not given").

    ``method_name`` wins over the config file's ``method:`` key; the default method is ``height``.
    """
    cfg = Path(config_path) if config_path is not None else None
    file_values = load_config_file(cfg) if cfg is not None else {}
    file_method = file_values.pop("method", None)
    if file_method is not None and not isinstance(file_method, str):
        raise ConfigError(f"'method' must be a method name, got {short_repr(file_method)}", cfg)
    if method_name is not None and file_method is not None and method_name != file_method:
        raise ConfigError(
            f"config file is for method {file_method!r} but --method {method_name!r} was given", cfg
        )
    method = get_method(method_name or file_method or "height")
    src = _source_values(file_values, source or {}, cfg)
    method_file = {k: v for k, v in file_values.items() if k not in SOURCE_KEYS}
    if cfg is not None:
        check_keys(method, method_file, str(cfg))
    preset_values = (
        src.preset.method_values(method.name, set(method.params.model_fields))
        if src.preset is not None
        else {}
    )
    explicit = {
        **parse_option_args(method, option_args),
        **{k: v for k, v in (overrides or {}).items() if v is not None},
    }
    values = _merged(_merged(preset_values, method_file), explicit)
    return ResolvedConfig(method, method.make_params(values), src, frozenset(explicit))


def _merged(base: Mapping[str, Any], top: Mapping[str, Any]) -> dict[str, Any]:
    """``top`` over ``base``; a mapping over a mapping is merged key by key (a config's
    ``terrain: {cell_size: 0.3}`` keeps the preset's other terrain values)."""
    out = dict(base)
    for key, value in top.items():
        below = out.get(key)
        if isinstance(value, Mapping) and isinstance(below, Mapping):
            out[key] = _merged(below, value)
        else:
            out[key] = value
    return out


def resolve_params(
    method_name: str | None,
    config_path: str | Path | None = None,
    overrides: Mapping[str, Any] | None = None,
    option_args: Sequence[str] = (),
) -> tuple[Method[Any], MethodParams]:
    """The method and its validated parameters from defaults, a config file and explicit options.

    ``method_name`` wins over the config file's ``method:`` key; the default method is ``height``.
    """
    r = resolve_config(method_name, config_path, overrides, option_args)
    return r.method, r.params


def _yaml_line(name: str, value: Any) -> str:
    text = yaml.safe_dump(
        {name: value}, default_flow_style=True, sort_keys=False, allow_unicode=True, width=1_000_000
    ).strip()
    return text[1:-1] if text.startswith("{") else text


_SOURCE_HELP = {
    "preset": "sensor preset (`cloud2grid presets`): frame, range, intrinsics, ground search, method defaults",
    "frame": "frame convention of the input cloud: optical (x right, y down, z forward) | body | enu | ned",
    "sensor_pose": "pose of the sensor (body axes) in the base frame: [x, y, z, roll, pitch, yaw] m, rad "
    "(append deg for degrees), [x, y, z, qx, qy, qz, qw], 12/16 matrix numbers, or a mapping",
    "align_ground": "find the floor, rotate and translate so that it is z = 0 with +z up",
    "ground": "floor-search parameters (max_tilt deg, distance m, below_margin m, ...; see the docs)",
    "intrinsics": "depth images: [fx, fy, cx, cy] pixels, or an intrinsics preset name",
    "camera_info": "depth images: ROS camera_info YAML file (path relative to this config)",
    "depth_scale": "depth images: metres per depth unit (0.001 mm, 0.0002 TUM)",
    "depth_encoding": "depth images: linear | mm | tum | sunrgbd (bit-rotated mm) | nyu (raw Kinect disparity)",
    "units": "LAS/LAZ: coordinate units when the CRS does not state them: m | ft | us-ft | metres per unit",
    "fields": "headerless .bin: names of the float32 columns, e.g. x,y,z,intensity,ring (_ skips one)",
}


def _source_dump(preset: Preset | None) -> list[str]:
    """Input keys: commented examples, or the preset's values (uncommented) when one is given.

    The preset's depth-image intrinsics and depth scale stay comments: ``preset:`` applies
    them where the reader takes them (depth images), while the same keys given explicitly are
    refused by a reader that takes no such option (a PCD from the same camera)."""
    lines = ["# --- input: frame, sensor pose, ground alignment, depth images ---"]
    if preset is None:
        examples: dict[str, Any] = {
            "preset": "kinect",
            "frame": "optical",
            "sensor_pose": [0.0, 0.0, 0.4, 0.0, 15.0, 0.0, "deg"],
            "align_ground": True,
            "ground": {"max_tilt": 35.0, "distance": 0.02},
            "intrinsics": [525.0, 525.0, 319.5, 239.5],
            "camera_info": "camera.yaml",
            "depth_scale": 0.001,
            "depth_encoding": "tum",
            "units": "us-ft",
            "fields": "x,y,z,intensity,ring",
        }
        for key in SOURCE_KEYS:
            lines.append(f"# {_SOURCE_HELP[key]}")
            lines.append("# " + _yaml_line(key, examples[key]))
        return lines
    values: dict[str, Any] = {
        "preset": preset.name,
        "frame": preset.frame,
        "align_ground": preset.align_ground,
        "ground": preset.ground.model_dump(mode="json", exclude_defaults=False),
    }
    for key, value in values.items():
        lines.append(f"# {_SOURCE_HELP[key]}")
        lines.append(_yaml_line(key, value))
    depth: dict[str, Any] = {}
    if preset.intrinsics is not None:
        depth["intrinsics"] = preset.intrinsics.as_list()
    if preset.depth_scale is not None:
        depth["depth_scale"] = preset.depth_scale
    for key, value in depth.items():
        lines.append(f"# {_SOURCE_HELP[key]} (the preset's, applied to depth images; uncomment to force)")
        lines.append("# " + _yaml_line(key, value))
    return lines


def dump_config(method: Method[Any], params: MethodParams | None = None, preset: Preset | None = None) -> str:
    """A commented YAML config of ``params`` (defaults, or the preset's values, when None) that
    ``--config`` reads back. The input keys are written as comments, or with the preset's
    values when ``preset`` is given."""
    if params is None:
        values = preset.method_values(method.name, set(method.params.model_fields)) if preset else {}
        params = method.make_params(values)
    lines = [f"# cloud2grid config for method {method.name!r}: {method.summary}", f"method: {method.name}"]
    lines += _source_dump(preset)
    lines.append(f"# --- method {method.name!r} parameters ---")
    data = params.model_dump(mode="json")
    for name, info in method.params.model_fields.items():
        if info.description:
            lines.append(f"# {info.description}")
        lines.append(_yaml_line(name, data[name]))
    return "\n".join(lines) + "\n"


def describe_pose(pose: npt.NDArray[np.float64]) -> str:
    """``xyz (m) rpy (deg)`` of a 4 × 4 pose, for messages."""
    r, p, y = matrix_to_rpy(pose, degrees=True)
    t = pose[:3, 3]
    return f"xyz {t[0]:.3f} {t[1]:.3f} {t[2]:.3f} m, rpy {r:.1f} {p:.1f} {y:.1f}°"
