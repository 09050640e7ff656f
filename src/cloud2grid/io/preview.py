"""PNG preview of a grid: free white, occupied black, unknown grey, +y up, with a scale bar."""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
import numpy.typing as npt

from cloud2grid.core.errors import ConfigError, OutputError
from cloud2grid.core.grid import GridSpec, OccupancyGrid
from cloud2grid.io.atomic import AtomicGroup, atomic_write_bytes
from cloud2grid.io.mapfile import check_output_target

__all__ = [
    "BAR_COLOUR",
    "UNKNOWN_GREY",
    "auto_scale",
    "render_preview",
    "scale_bar_length",
    "shrink_factor",
    "write_png",
]

UNKNOWN_GREY = 205
#: BGR colour of the scale bar (pure red).
BAR_COLOUR = (0, 0, 255)
_NICE = (1.0, 2.0, 5.0)
# Smallest image (pixels, after upscaling) that gets a scale bar, and the bar's limits.
_MIN_BAR_IMAGE = (32, 64)  # (height, width)
_MIN_BAR_PX = 10
_LABEL_IMAGE = (64, 160)

UInt8Array = npt.NDArray[np.uint8]
#: longest preview side, pixels; wider grids are previewed scaled down
MAX_PREVIEW_SIDE = 8192


def auto_scale(spec: GridSpec, target_px: int = 512, max_scale: int = 8) -> int:
    """Integer upscale (1..max_scale) that brings the longer image side near ``target_px``."""
    longest = max(spec.width, spec.height)
    return int(min(max_scale, max(1, target_px // longest)))


def scale_bar_length(image_width_px: int, px_per_m: float) -> float | None:
    """Longest 1-2-5 x 10^k length (m) whose bar fits in a quarter of the image width.

    None when even that bar would be shorter than 10 px.
    """
    limit_m = 0.25 * image_width_px / px_per_m
    if limit_m <= 0:
        return None
    k = math.floor(math.log10(limit_m))
    best = None
    for e in (k - 1, k):
        for m in _NICE:
            length = m * 10.0**e
            if length <= limit_m * (1 + 1e-9):
                best = length
    if best is None or best * px_per_m < _MIN_BAR_PX:
        return None
    return float(f"{best:.6g}")


def _label(length_m: float) -> str:
    if length_m >= 1000:
        return f"{length_m / 1000:g} km"
    if length_m >= 1:
        return f"{length_m:g} m"
    return f"{length_m * 100:g} cm"


def shrink_factor(spec: GridSpec, max_side: int = MAX_PREVIEW_SIDE) -> int:
    """Cells per preview pixel (1 unless the grid's longer side exceeds ``max_side``)."""
    return max(1, math.ceil(max(spec.width, spec.height) / max_side))


def _shrink(data: npt.NDArray[np.int8], f: int) -> npt.NDArray[np.int8]:
    """Each f x f block as one value: the block's maximum, i.e. occupied if any cell is, then the
    highest probability, free if any cell is known, unknown only where every cell is."""
    h, w = data.shape
    hp, wp = -(-h // f) * f, -(-w // f) * f
    padded = np.full((hp, wp), -1, dtype=np.int8)
    padded[:h, :w] = data
    out: npt.NDArray[np.int8] = padded.reshape(hp // f, f, wp // f, f).max(axis=(1, 3))
    return out


def render_preview(
    grid: OccupancyGrid, *, scale: int = 1, scale_bar: bool = True, max_side: int = MAX_PREVIEW_SIDE
) -> UInt8Array:
    """The preview image, (height·scale, width·scale, 3) uint8 BGR, row 0 = highest grid y.

    Grey levels: unknown 205; value v in 0..100 → ``255 - round(2.55·v)`` (free
    255 white, occupied 0 black). The scale bar (red, bottom-left) is drawn
    when the image is at least 64x32 px and the bar at least 10 px long; its
    label (e.g. ``1 m``) when the image is at least 160x64 px. A grid wider or
    taller than ``max_side`` cells is shown scaled down (``shrink_factor`` cells
    per pixel, occupied winning in each block) instead of as an image no PNG
    writer takes; ``scale`` is then ignored.
    """
    if isinstance(scale, bool) or not isinstance(scale, int) or scale < 1:
        raise ConfigError(f"preview scale must be an integer >= 1, got {scale!r}")
    f = shrink_factor(grid.spec, max_side)
    data = _shrink(grid.data, f) if f > 1 else grid.data
    if f > 1:
        scale = 1
    v = np.arange(-128, 128, dtype=np.int16)  # every int8 value, looked up (fast on large maps)
    lut = np.where(v < 0, UNKNOWN_GREY, 255 - np.rint(v * 2.55)).astype(np.uint8)
    grey = lut[data.astype(np.int8).view(np.uint8) ^ 0x80]
    img = grey[::-1]
    if scale > 1:
        img = np.repeat(np.repeat(img, scale, axis=0), scale, axis=1)
    bgr: UInt8Array = np.asarray(cv2.cvtColor(np.ascontiguousarray(img), cv2.COLOR_GRAY2BGR), np.uint8)
    if scale_bar:
        _draw_scale_bar(bgr, scale / (grid.spec.resolution * f))
    return bgr


def _draw_scale_bar(img: UInt8Array, px_per_m: float) -> None:
    h, w = img.shape[:2]
    if h < _MIN_BAR_IMAGE[0] or w < _MIN_BAR_IMAGE[1]:
        return
    length = scale_bar_length(w, px_per_m)
    if length is None:
        return
    bar_px = round(length * px_per_m)
    margin = max(4, min(h, w) // 32)
    thick = max(2, h // 128)
    y1 = h - margin
    img[y1 - thick : y1, margin : margin + bar_px] = BAR_COLOUR
    if h >= _LABEL_IMAGE[0] and w >= _LABEL_IMAGE[1]:
        cv2.putText(
            img, _label(length), (margin, y1 - thick - 4), cv2.FONT_HERSHEY_PLAIN, 1.0,
            BAR_COLOUR, 1, cv2.LINE_8,
        )  # fmt: skip


def write_png(
    grid: OccupancyGrid,
    path: str | Path,
    *,
    scale: int = 1,
    scale_bar: bool = True,
    group: AtomicGroup | None = None,
) -> Path:
    """Write the ``render_preview`` image as a PNG (atomically, or into ``group``)."""
    target = Path(path)
    check_output_target(target)
    img = render_preview(grid, scale=scale, scale_bar=scale_bar)
    ok, buf = cv2.imencode(".png", img)
    if not ok:
        raise OutputError("cannot encode PNG", target)
    data = bytes(np.asarray(buf).tobytes())
    atomic_write_bytes(target, data, group)
    return target
