"""map_server / Nav2 map files: ``map.yaml`` plus an image (PGM or PNG) beside it.

Semantics follow ``nav2_map_server`` (``map_io`` ``loadMapFromFile`` /
``saveMapToFile``) and ROS 1 ``map_server`` (``image_loader.cpp``,
``map_saver.cpp``):

Loading (``read_map``), per pixel:

* ``shade`` = mean of the R, G, B channels / max value (grey images: the grey
  value); in *trinary* mode an alpha channel, when present, is averaged in
  as a fourth channel (Nav2 and ROS 1 both do this "to preserve existing
  behaviour").
* ``occ = shade`` when ``negate`` else ``1 - shade``.
* *trinary*: ``occ > occupied_thresh`` → 100, ``occ < free_thresh`` → 0,
  else -1 (strict inequalities, as in the C++ code).
* *scale*: alpha < max → -1; then as trinary for the two ends; in between
  ``rint((occ - free) / (occupied - free) · 100)``.
* *raw*: ``round(shade · 255)``; values outside 0..100 → -1 (negate ignored).
* The image's first row is the map's top row (highest grid y).

Writing (``write_map``):

* *trinary* exactly as map_saver: 0 ≤ v ≤ ``free_thresh·100`` → 254,
  v ≥ ``occupied_thresh·100`` → 0, everything else (-1, in-between) → 205.
  The thresholds are checked so that 254 / 0 / 205 load back as 0 / 100 / -1.
* *scale*: needs a PNG (unknown is stored as a transparent pixel, PGM has no
  alpha). Pixel grey = ``255 - v`` (opaque), unknown = grey 205 with alpha 0.
  The YAML gets ``free_thresh: 0.0`` and ``occupied_thresh: 99.9/255`` so
  that Nav2 reads every value 0..100 back exactly:
  ``occ = v/255``, ``rint(v · 100/99.9) = v`` for 1..99 (error ≤ 0.1), 100 is
  above ``occupied_thresh`` and 0 maps to 0. (ROS 1 ``map_server`` computes
  ``99 · ratio`` truncated instead, so there 0 and 100 survive but 1..99 may
  come back one lower; unknown survives too: ROS 1 treats alpha 0 as unknown
  when the grey lies between the thresholds, which 205 does.)
* *raw*: pixel = v, unknown → 255 (loads as -1, outside 0..100).
"""

from __future__ import annotations

import json
import math
import re
import stat
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, cast, get_args

import numpy as np
import numpy.typing as npt
import yaml

from cloud2grid.core.errors import ConfigError, CorruptFileError, InputNotFoundError, OutputError
from cloud2grid.core.grid import GridSpec, OccupancyGrid
from cloud2grid.core.safeyaml import YamlError, load_yaml, read_text_file, short_repr
from cloud2grid.io.atomic import AtomicGroup, atomic_group, check_output_target
from cloud2grid.io.imagesize import ImageSizeError, decode_image

__all__ = [
    "DEFAULT_FREE_THRESH",
    "DEFAULT_OCCUPIED_THRESH",
    "FREE_PIXEL",
    "OCCUPIED_PIXEL",
    "RAW_UNKNOWN_PIXEL",
    "SCALE_FREE_THRESH",
    "SCALE_OCCUPIED_THRESH",
    "UNKNOWN_PIXEL",
    "ImageFormat",
    "MapMetadata",
    "MapMode",
    "check_output_target",
    "decode_pixels",
    "encode_pixels",
    "load_image",
    "load_map_yaml",
    "map_files",
    "map_yaml_text",
    "metadata_text",
    "read_map",
    "write_map",
]

MapMode = Literal["trinary", "scale", "raw"]
ImageFormat = Literal["pgm", "png"]
MODES: tuple[str, ...] = get_args(MapMode)
IMAGE_FORMATS: tuple[str, ...] = get_args(ImageFormat)

FREE_PIXEL = 254
OCCUPIED_PIXEL = 0
UNKNOWN_PIXEL = 205
RAW_UNKNOWN_PIXEL = 255

DEFAULT_OCCUPIED_THRESH = 0.65
DEFAULT_FREE_THRESH = 0.196
#: thresholds written for ``mode: scale`` so that 0..100 load back exactly (see module doc).
SCALE_FREE_THRESH = 0.0
SCALE_OCCUPIED_THRESH = 99.9 / 255.0

# Tolerance on threshold·100 so that 0.65 · 100 = 65.00000000000001 still counts 65 as occupied.
_THRESH_EPS = 1e-9

#: largest map image read (a 20000 x 20000 PGM is 400 MB)
MAX_IMAGE_BYTES = 2 << 30

UInt8Array = npt.NDArray[np.uint8]
Int8Array = npt.NDArray[np.int8]


@dataclass(frozen=True)
class MapMetadata:
    """The contents of a map YAML file.

    Attributes:
        image: path of the image file (a relative name is resolved against the YAML's directory).
        resolution: metres per cell.
        origin: (x m, y m, yaw rad) of the lower-left pixel's outer corner.
        negate: True when black means free.
        occupied_thresh: occupancy probability above which a cell is occupied.
        free_thresh: occupancy probability below which a cell is free.
        mode: ``trinary``, ``scale`` or ``raw``.
    """

    image: Path
    resolution: float
    origin: tuple[float, float, float]
    negate: bool
    occupied_thresh: float
    free_thresh: float
    mode: MapMode = "trinary"


# --------------------------------------------------------------------------- writing


def map_files(yaml_path: str | Path, image_format: ImageFormat = "pgm") -> tuple[Path, Path]:
    """(image path, yaml path) that ``write_map`` writes for ``yaml_path``."""
    yp = Path(yaml_path)
    if image_format not in IMAGE_FORMATS:
        raise ConfigError(f"map image format must be one of {', '.join(IMAGE_FORMATS)}, got {image_format!r}")
    image = yp.with_suffix("." + image_format)
    if image == yp:
        raise ConfigError(f"map yaml path {yp} would be overwritten by its own .{image_format} image")
    return image, yp


def encode_pixels(
    data: npt.ArrayLike,
    mode: MapMode = "trinary",
    *,
    occupied_thresh: float = DEFAULT_OCCUPIED_THRESH,
    free_thresh: float = DEFAULT_FREE_THRESH,
) -> UInt8Array:
    """Grid values (height, width) int8 → image pixels, already flipped (row 0 = top).

    Returns (height, width) uint8 grey for trinary / raw, (height, width, 4)
    uint8 BGRA for scale.
    """
    if mode == "trinary":  # a lookup over every int8 value (fast on large maps)
        v = np.arange(-128, 128, dtype=np.int16)
        unk = (v < 0) | (v > 100)
        free_v = ~unk & (v <= free_thresh * 100.0 + _THRESH_EPS)
        occ_v = ~unk & ~free_v & (v >= occupied_thresh * 100.0 - _THRESH_EPS)
        lut = np.where(free_v, FREE_PIXEL, np.where(occ_v, OCCUPIED_PIXEL, UNKNOWN_PIXEL)).astype(np.uint8)
        a = np.asarray(data)
        if a.dtype != np.int8:
            a = np.clip(a.astype(np.int16), -128, 127).astype(np.int8)
        return np.ascontiguousarray(lut[a.view(np.uint8) ^ 0x80][::-1])
    d = np.asarray(data).astype(np.int16)
    unknown = (d < 0) | (d > 100)
    if mode == "raw":
        px = np.where(unknown, RAW_UNKNOWN_PIXEL, d).astype(np.uint8)
    elif mode == "scale":
        grey = np.where(unknown, UNKNOWN_PIXEL, 255 - d).astype(np.uint8)
        alpha = np.where(unknown, 0, 255).astype(np.uint8)
        px = np.stack([grey, grey, grey, alpha], axis=-1)
    else:
        raise ConfigError(f"map mode must be one of {', '.join(MODES)}, got {mode!r}")
    return np.ascontiguousarray(px[::-1])


def _pgm_bytes(pixels: UInt8Array, resolution: float) -> bytes:
    h, w = pixels.shape
    header = f"P5\n# CREATOR: cloud2grid {resolution:.3f} m/pix\n{w} {h}\n255\n".encode("ascii")
    return header + pixels.tobytes()


def _png_bytes(pixels: UInt8Array, path: Path) -> bytes:
    import cv2  # OpenCV loads only for PNG maps

    ok, buf = cv2.imencode(".png", pixels)
    if not ok:
        raise OutputError("cannot encode PNG", path)
    return bytes(cast("np.ndarray", buf).tobytes())


_PLAIN_SCALAR = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.\-]*")


def _yaml_float(x: float) -> str:
    """A float as a YAML 1.1 / yaml-cpp compatible plain scalar that reads back exactly."""
    s = repr(float(x))
    if "e" in s:
        mant, exp = s.split("e")
        if "." not in mant:
            mant += ".0"
        s = f"{mant}e{exp}"
    return s


def _yaml_str(s: str) -> str:
    if _PLAIN_SCALAR.fullmatch(s) and s.lower() not in {"true", "false", "yes", "no", "on", "off", "null"}:
        return s
    return json.dumps(s)  # a JSON string is a valid YAML double-quoted scalar


def _yaml_text(image_name: str, mode: str, spec: GridSpec, occupied_thresh: float, free_thresh: float) -> str:
    origin = ", ".join(_yaml_float(v) for v in (spec.origin_x, spec.origin_y, spec.origin_yaw))
    return (
        f"image: {_yaml_str(image_name)}\n"
        f"mode: {mode}\n"
        f"resolution: {_yaml_float(spec.resolution)}\n"
        f"origin: [{origin}]\n"
        f"negate: 0\n"
        f"occupied_thresh: {_yaml_float(occupied_thresh)}\n"
        f"free_thresh: {_yaml_float(free_thresh)}\n"
    )


def _metadata_text(grid: OccupancyGrid) -> str:
    """The ``cloud2grid:`` block (where the map lies: ``grid.extras['frame']``, the method);
    map_server / Nav2 read only their own keys and ignore it."""
    meta: dict[str, Any] = {"method": grid.method} if grid.method else {}
    frame = grid.extras.get("frame")
    if isinstance(frame, dict):
        meta.update(frame)
    if not meta:
        return ""
    return yaml.safe_dump({"cloud2grid": meta}, default_flow_style=None, sort_keys=False, width=1_000_000)


#: the map yaml's text (map_server keys) and the ``cloud2grid:`` block, for writers of big maps
map_yaml_text = _yaml_text
metadata_text = _metadata_text


def _check_thresholds(occupied_thresh: float, free_thresh: float) -> None:
    if not (math.isfinite(occupied_thresh) and math.isfinite(free_thresh)):
        raise ConfigError("map thresholds must be finite")
    if not (0.0 <= free_thresh < occupied_thresh <= 1.0):
        raise ConfigError(
            f"map thresholds must satisfy 0 <= free_thresh < occupied_thresh <= 1, "
            f"got free_thresh={free_thresh}, occupied_thresh={occupied_thresh}"
        )


def write_map(
    grid: OccupancyGrid,
    yaml_path: str | Path,
    *,
    mode: MapMode = "trinary",
    image_format: ImageFormat | None = None,
    occupied_thresh: float | None = None,
    free_thresh: float | None = None,
    group: AtomicGroup | None = None,
) -> list[Path]:
    """Write ``yaml_path`` and its image (same stem) as a map_server / Nav2 map.

    Args:
        grid: the grid to save.
        yaml_path: the ``.yaml`` file; the image goes beside it.
        mode: ``trinary`` (map_saver's 254 / 0 / 205), ``scale`` (exact 0..100
            plus transparent unknown; PNG only) or ``raw`` (pixel = value, 255 unknown).
        image_format: ``pgm`` or ``png``; default ``png`` for scale, ``pgm`` otherwise.
        occupied_thresh, free_thresh: written to the YAML and, in trinary mode,
            used to classify 1..99 (defaults 0.65 / 0.196). Scale mode writes
            its own exact thresholds and rejects explicit ones.
        group: add the two files to this group instead of committing them here.

    Returns:
        [image path, yaml path], in write order.

    Raises:
        ConfigError: bad mode, format or thresholds.
        OutputError: a file cannot be written (nothing is left behind).
    """
    if mode not in MODES:
        raise ConfigError(f"map mode must be one of {', '.join(MODES)}, got {mode!r}")
    fmt: ImageFormat = image_format if image_format is not None else ("png" if mode == "scale" else "pgm")
    if mode == "scale":
        if fmt != "png":
            raise ConfigError(
                "map mode 'scale' needs image_format 'png': unknown cells are stored as "
                "transparent pixels and PGM has no alpha channel"
            )
        if occupied_thresh is not None or free_thresh is not None:
            raise ConfigError(
                "map mode 'scale' writes its own thresholds (free 0.0, occupied 99.9/255) so that "
                "values 0..100 load back exactly; do not pass occupied_thresh / free_thresh"
            )
        occ_t, free_t = SCALE_OCCUPIED_THRESH, SCALE_FREE_THRESH
    else:
        occ_t = DEFAULT_OCCUPIED_THRESH if occupied_thresh is None else float(occupied_thresh)
        free_t = DEFAULT_FREE_THRESH if free_thresh is None else float(free_thresh)
    _check_thresholds(occ_t, free_t)
    if mode == "trinary":
        probe = decode_pixels(
            np.array([[FREE_PIXEL, OCCUPIED_PIXEL, UNKNOWN_PIXEL]], dtype=np.uint8), 255,
            mode="trinary", negate=False, occupied_thresh=occ_t, free_thresh=free_t,
        )[0]  # fmt: skip
        if probe.tolist() != [0, 100, -1]:
            raise ConfigError(
                f"with free_thresh={free_t} and occupied_thresh={occ_t} the map_saver pixels "
                f"254 / 0 / 205 would load as {probe.tolist()} instead of free / occupied / unknown; "
                f"use 1/255 < free_thresh <= 50/255 <= occupied_thresh < 1"
            )

    image_path, yp = map_files(yaml_path, fmt)
    check_output_target(image_path)
    check_output_target(yp)
    pixels = encode_pixels(grid.data, mode, occupied_thresh=occ_t, free_thresh=free_t)
    image_bytes = _pgm_bytes(pixels, grid.spec.resolution) if fmt == "pgm" else _png_bytes(pixels, image_path)
    text = _yaml_text(image_path.name, mode, grid.spec, occ_t, free_t) + _metadata_text(grid)

    def _write(g: AtomicGroup) -> None:
        g.write_bytes(image_path, image_bytes)
        g.write_bytes(yp, text.encode("utf-8"))

    if group is not None:
        _write(group)
    else:
        with atomic_group() as g:
            _write(g)
    return [image_path, yp]


# --------------------------------------------------------------------------- reading


def _number(doc: dict[str, Any], key: str, path: Path) -> float:
    if key not in doc:
        raise CorruptFileError(f"map file has no '{key}' key", path)
    v = doc[key]
    if isinstance(v, bool) or not isinstance(v, (int, float, str)):
        raise CorruptFileError(f"'{key}' must be a number, got {short_repr(v)}", path)
    try:
        x = float(v)  # strings too: PyYAML reads "1e-05" as a string, yaml-cpp as a double
    except (ValueError, OverflowError):
        raise CorruptFileError(f"'{key}' must be a number, got {short_repr(v)}", path) from None
    if not math.isfinite(x):
        raise CorruptFileError(f"'{key}' must be finite, got {short_repr(v)}", path)
    return x


def load_map_yaml(yaml_path: str | Path) -> MapMetadata:
    """Parse and validate a map YAML file (Nav2 ``loadMapYaml`` rules).

    Required keys: image, resolution, origin [x, y, yaw], negate,
    occupied_thresh, free_thresh; ``mode`` defaults to trinary. A relative
    image path is resolved against the YAML file's directory.
    """
    path = Path(yaml_path)
    try:
        exists, regular = path.exists(), path.is_file()
    except OSError as exc:  # a name too long for the file system
        raise InputNotFoundError(f"cannot use the map file path: {exc.strerror or exc}", path) from None
    if not exists:
        raise InputNotFoundError("map file does not exist", path)
    if not regular:
        raise InputNotFoundError("map file is not a regular file", path)
    try:
        doc = load_yaml(read_text_file(path))
    except OSError as exc:
        raise InputNotFoundError(f"cannot read map file: {exc.strerror or exc}", path) from exc
    except (YamlError, UnicodeDecodeError) as exc:
        raise CorruptFileError(f"not valid YAML: {' '.join(str(exc).split())}", path) from exc
    if not isinstance(doc, dict):
        raise CorruptFileError(
            "not a map file: expected a YAML mapping with image, resolution, origin, negate, "
            "occupied_thresh and free_thresh",
            path,
        )
    image = doc.get("image")
    if "image" not in doc:
        raise CorruptFileError("map file has no 'image' key", path)
    if not isinstance(image, str) or not image:
        raise CorruptFileError(f"'image' must be a non-empty file name, got {short_repr(image)}", path)
    resolution = _number(doc, "resolution", path)
    if resolution <= 0:
        raise CorruptFileError(f"'resolution' must be > 0 m/cell, got {resolution}", path)
    if "origin" not in doc:
        raise CorruptFileError("map file has no 'origin' key", path)
    origin = doc["origin"]
    if not isinstance(origin, list) or len(origin) != 3:
        raise CorruptFileError(f"'origin' must be a list [x, y, yaw], got {short_repr(origin)}", path)
    o = tuple(_number({"origin": v}, "origin", path) for v in origin)
    if "negate" not in doc:
        raise CorruptFileError("map file has no 'negate' key", path)
    negate = doc["negate"]
    if not isinstance(negate, (bool, int)):
        raise CorruptFileError(f"'negate' must be 0 or 1, got {short_repr(negate)}", path)
    occ_t = _number(doc, "occupied_thresh", path)
    free_t = _number(doc, "free_thresh", path)
    mode = doc.get("mode", "trinary")
    if mode not in MODES:
        raise CorruptFileError(f"unknown mode {short_repr(mode)} (expected {', '.join(MODES)})", path)
    if mode == "scale" and not occ_t > free_t:
        raise CorruptFileError(
            f"scale mode needs occupied_thresh > free_thresh, got {occ_t} <= {free_t}", path
        )
    return MapMetadata(
        image=path.parent / image,
        resolution=resolution,
        origin=(o[0], o[1], o[2]),
        negate=bool(negate),
        occupied_thresh=occ_t,
        free_thresh=free_t,
        mode=cast("MapMode", mode),
    )


_PGM_TOKEN = re.compile(rb"\s*(?:#[^\n\r]*[\n\r]\s*)*([^\s#]+)")


def _read_pgm(raw: bytes, path: Path) -> tuple[np.ndarray, int]:
    """Decode a binary (P5) or plain (P2) PGM: (height, width) array and its max value."""
    pos = 2
    fields: list[int] = []
    for name in ("width", "height", "maxval"):
        m = _PGM_TOKEN.match(raw, pos)
        if m is None:
            raise CorruptFileError(f"truncated PGM header: no {name}", path)
        try:
            fields.append(int(m.group(1)))
        except ValueError:
            raise CorruptFileError(f"bad PGM header: {name} is {m.group(1)[:20]!r}", path) from None
        pos = m.end()
    w, h, maxval = fields
    if w < 1 or h < 1:
        raise CorruptFileError(f"PGM has no pixels ({w}x{h})", path)
    if not 1 <= maxval <= 65535:
        raise CorruptFileError(f"bad PGM max value {maxval}", path)
    n = w * h
    if raw[:2] == b"P5":
        pos += 1  # exactly one whitespace character ends the header
        dtype = np.dtype(np.uint8) if maxval < 256 else np.dtype(">u2")
        need = n * dtype.itemsize
        have = len(raw) - pos
        if have < need:
            raise CorruptFileError(
                f"truncated PGM: header says {w}x{h} pixels ({need} bytes), file holds {max(have, 0)}", path
            )
        px = np.frombuffer(raw, dtype=dtype, count=n, offset=pos).astype(
            np.uint16 if maxval > 255 else np.uint8
        )
    else:
        body = re.sub(rb"#[^\n\r]*", b" ", raw[pos:])
        try:
            values = np.array(body.split()[:n], dtype=np.int64)
        except (ValueError, OverflowError):
            raise CorruptFileError(
                f"bad plain PGM: a pixel value is not a number in 0..{maxval}", path
            ) from None
        if len(values) < n:
            raise CorruptFileError(f"truncated PGM: header says {n} pixels, file holds {len(values)}", path)
        if values.min() < 0 or values.max() > maxval:
            raise CorruptFileError(f"plain PGM pixel outside 0..{maxval}", path)
        px = values.astype(np.uint16 if maxval > 255 else np.uint8)
    if np.any(px > maxval):
        raise CorruptFileError(f"PGM pixel above its max value {maxval}", path)
    return px.reshape(h, w), maxval


def load_image(image_path: str | Path) -> tuple[np.ndarray, int]:
    """Read a map image: ((h, w) or (h, w, c) array, max value).

    PGM P5 / P2 are parsed here (8 or 16 bit); every other format (PNG, BMP,
    PPM …) goes through OpenCV, giving grey, BGR or BGRA (grey+alpha PNGs
    come back as BGRA).
    """
    path = Path(image_path)
    try:
        st = path.stat()
        if not stat.S_ISREG(st.st_mode):
            raise InputNotFoundError("map image is not a regular file", path)
        if st.st_size > MAX_IMAGE_BYTES:
            raise CorruptFileError(
                f"map image is {st.st_size:,} bytes, over the {MAX_IMAGE_BYTES:,}-byte limit", path
            )
        raw = path.read_bytes()
    except FileNotFoundError:
        raise InputNotFoundError("map image does not exist", path) from None
    except OSError as exc:
        raise InputNotFoundError(f"cannot read map image: {exc.strerror or exc}", path) from exc
    if raw[:2] in (b"P5", b"P2"):
        return _read_pgm(raw, path)
    if not raw:
        raise CorruptFileError("map image is empty", path)
    import cv2  # OpenCV loads only for PNG maps

    try:
        img, printed = decode_image(raw, cv2.IMREAD_UNCHANGED)
    except ImageSizeError as exc:
        raise CorruptFileError(f"cannot decode map image: {exc}", path) from None
    if img is None:
        raise CorruptFileError(
            "cannot decode map image (truncated or unsupported format)" + (f": {printed}" if printed else ""),
            path,
        )
    arr = np.asarray(img)
    if arr.dtype == np.uint8:
        maxval = 255
    elif arr.dtype == np.uint16:
        maxval = 65535
    else:
        raise CorruptFileError(f"unsupported map image pixel type {arr.dtype}", path)
    if arr.ndim == 3 and arr.shape[2] not in (1, 2, 3, 4):
        raise CorruptFileError(f"unsupported map image with {arr.shape[2]} channels", path)
    if arr.size == 0:
        raise CorruptFileError("map image has no pixels", path)
    return arr, maxval


def _classify(
    shade: npt.NDArray[np.float64], mode: str, negate: bool, occ_t: float, free_t: float
) -> Int8Array:
    """Brightness in 0..1 → cell value, per Nav2's rule for ``mode`` (alpha handled by the caller)."""
    if mode == "raw":
        v = np.floor(shade * 255.0 + 0.5)  # std::round: half away from zero
        return np.where((v >= 0) & (v <= 100), v, -1).astype(np.int8)
    if mode not in ("trinary", "scale"):
        raise ConfigError(f"map mode must be one of {', '.join(MODES)}, got {mode!r}")
    occ = shade if negate else 1.0 - shade
    if mode == "trinary":
        mid = np.full(shade.shape, -1.0)
    else:
        with np.errstate(divide="ignore", invalid="ignore"):
            mid = np.rint((occ - free_t) / (occ_t - free_t) * 100.0)
        mid = np.clip(np.nan_to_num(mid, nan=-1.0), -1, 100)
    return np.where(occ_t < occ, 100.0, np.where(occ < free_t, 0.0, mid)).astype(np.int8)


def decode_pixels(
    pixels: np.ndarray[Any, Any],
    maxval: int,
    *,
    mode: MapMode,
    negate: bool,
    occupied_thresh: float,
    free_thresh: float,
) -> Int8Array:
    """Image pixels (row 0 = top) → grid values (row 0 = lowest y) with Nav2's rules.

    ``pixels`` is (h, w) grey or (h, w, c) with c = 2 grey+alpha, 3 colour,
    4 colour+alpha, integers in 0..maxval. The brightness depends only on the
    integer channel sum, so each possible sum is classified once (a lookup
    table) and the image is mapped through it.
    """
    px = np.asarray(pixels)
    if px.ndim == 2:
        px = px[:, :, None]
    c = px.shape[2]
    alpha = px[:, :, c - 1] if c in (2, 4) else None
    if c >= 3:
        total = px[:, :, 0].astype(np.int32) + px[:, :, 1] + px[:, :, 2]
        n = 3
    else:  # grey: R = G = B = grey, so the mean is the grey value itself
        total = px[:, :, 0].astype(np.int32)
        n = 1
    if mode == "trinary" and alpha is not None:  # alpha averaged in as a fourth channel
        total = (total * 3 if n == 1 else total) + alpha
        n = 4
    shade = np.arange(n * maxval + 1, dtype=np.float64) / n / maxval
    out = _classify(shade, mode, negate, occupied_thresh, free_thresh)[total]
    if mode == "scale" and alpha is not None:
        out[alpha != maxval] = -1
    return np.ascontiguousarray(out[::-1])


def read_map(yaml_path: str | Path, *, frame_id: str = "map") -> OccupancyGrid:
    """Load a map_server / Nav2 map (YAML + image) with Nav2's loader semantics.

    Args:
        yaml_path: the map's YAML file.
        frame_id: frame of the returned grid (Nav2 publishes ``map``).

    Raises:
        InputNotFoundError: the YAML or its image does not exist.
        CorruptFileError: bad YAML, missing / invalid keys, unreadable or truncated image.
    """
    meta = load_map_yaml(yaml_path)
    try:
        exists = meta.image.exists()
    except OSError as exc:  # e.g. a name too long for the file system
        raise CorruptFileError(
            f"map image name {short_repr(str(meta.image.name))} is unusable: {exc.strerror or exc}",
            Path(yaml_path),
        ) from None
    if not exists:
        raise InputNotFoundError(
            f"image {meta.image} named by map file {Path(yaml_path)} does not exist", meta.image
        )
    pixels, maxval = load_image(meta.image)
    data = decode_pixels(
        pixels, maxval, mode=meta.mode, negate=meta.negate,
        occupied_thresh=meta.occupied_thresh, free_thresh=meta.free_thresh,
    )  # fmt: skip
    h, w = data.shape
    spec = GridSpec(meta.resolution, w, h, meta.origin[0], meta.origin[1], meta.origin[2], frame_id)
    return OccupancyGrid(spec, data)
