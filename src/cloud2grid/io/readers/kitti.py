"""Headerless float32 point ``.bin`` files: KITTI (N x 4), nuScenes (N x 5), SUN RGB-D / ScanNet (N x 6).

Little-endian float32 records, one per point. The layout is not in the file, so:

* ``fields`` (reader option, CLI ``--fields x,y,z,intensity,ring``) names the columns; ``_``
  skips one. Then the file size must be a whole number of such records.
* Without it the column count is detected among the common layouts
  (``LAYOUTS``: 4 = KITTI ``x y z intensity``, 5 = nuScenes ``x y z intensity ring``,
  6 = ``x y z red green blue`` as mmdetection3d writes SUN RGB-D and ScanNet): the candidates
  are the counts that divide the file size, and each is scored by how well the column
  position explains the values (``column_score``: the share of the variance of per-value
  features — sign, integrality, magnitude — explained by ``index mod k``; the true layout
  keeps every column one field, a wrong one mixes fields cyclically). The best candidate must
  score clearly above the others; otherwise the file is refused with the candidates listed,
  never read as garbage.

Coordinates are metres in the sensor frame; the other columns become float32 fields. A file
whose points mostly lie beyond 1e8 m is some other binary data read as floats and is refused.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from cloud2grid.core.cloud import PointCloud
from cloud2grid.core.errors import ConfigError, CorruptFileError
from cloud2grid.io.readers._common import XYZ, file_size

__all__ = ["LAYOUTS", "RECORD_BYTES", "column_score", "detect_columns", "parse_fields", "read_kitti"]

#: bytes per point of the KITTI layout (four float32)
RECORD_BYTES = 16
#: the layouts detected without ``fields``: column count → (names, who writes it)
LAYOUTS: dict[int, tuple[tuple[str, ...], str]] = {
    4: (("x", "y", "z", "intensity"), "KITTI Velodyne"),
    5: (("x", "y", "z", "intensity", "ring"), "nuScenes LIDAR_TOP .pcd.bin"),
    6: (("x", "y", "z", "red", "green", "blue"), "mmdetection3d SUN RGB-D / ScanNet"),
}
_IMPLAUSIBLE_M = 1e8
#: the best layout must score at least this and this many times the runner-up
MIN_SCORE = 0.1
MIN_MARGIN = 2.0
_SAMPLE = 600_000  # values scored (a few hundred thousand are plenty)


def parse_fields(value: str | Sequence[str]) -> tuple[str, ...]:
    """``"x,y,z,intensity"`` or a list → names (``_`` = skip); x, y and z must be there once."""
    names = [n.strip().lower() for n in (value.split(",") if isinstance(value, str) else value)]
    if any(not n for n in names):
        raise ConfigError(f"fields {value!r}: empty column name")
    real = [n for n in names if n != "_"]
    if len(set(real)) != len(real):
        raise ConfigError(f"fields {value!r} names a column twice")
    missing = [c for c in XYZ if c not in real]
    if missing:
        raise ConfigError(f"fields {value!r} has no {'/'.join(missing)} column")
    return tuple(names)


def _features(v: np.ndarray) -> np.ndarray:
    a = np.abs(v)
    with np.errstate(all="ignore"):
        return np.stack(
            [
                (v < 0).astype(np.float64),
                (np.isfinite(v) & (v == np.round(v))).astype(np.float64),
                (a <= 1).astype(np.float64),
                np.clip(np.log10(a + 1e-6), -6, 10) / 16,
            ],
            axis=1,
        )


def column_score(flat: np.ndarray, k: int) -> float:
    """How well ``index mod k`` explains the values of ``flat`` (0 = not at all, 1 = fully)."""
    n = (min(len(flat), _SAMPLE) // k) * k
    if n < 2 * k:
        return 0.0
    with np.errstate(all="ignore"):  # random bytes hold signalling NaNs
        f = _features(flat[:n].astype(np.float64))
    total = f.var(axis=0)
    means = f.reshape(-1, k, f.shape[1]).mean(axis=0)  # (k, features): the mean per column
    between = ((means - f.mean(axis=0)) ** 2).mean(axis=0)
    with np.errstate(all="ignore"):
        share = np.where(total > 1e-12, between / total, 0.0)
    return float(share.mean())


def detect_columns(flat: np.ndarray, size: int) -> tuple[int, dict[int, float]]:
    """The layout (column count) of a headerless float32 file, and every candidate's score.

    Raises:
        CorruptFileError: no layout fits the size, or several fit about equally well.
    """
    candidates = [k for k in LAYOUTS if size % (4 * k) == 0]
    if not candidates:
        raise CorruptFileError(
            f".bin size {size} bytes is not a whole number of float32 records of "
            + ", ".join(f"{k} ({LAYOUTS[k][1]})" for k in LAYOUTS)
            + " values; pass --fields to name the columns"
        )
    scores = {k: column_score(flat, k) for k in candidates}
    if len(candidates) == 1:
        return candidates[0], scores
    ranked = sorted(candidates, key=lambda k: scores[k], reverse=True)
    best, second = ranked[0], ranked[1]
    if scores[best] >= MIN_SCORE and scores[best] >= MIN_MARGIN * scores[second]:
        return best, scores
    listed = "; ".join(
        f"N x {k} ({LAYOUTS[k][1]}: {' '.join(LAYOUTS[k][0])}, score {scores[k]:.2f})" for k in ranked
    )
    raise CorruptFileError(
        f"cannot tell the columns of this .bin: {size} bytes fit {listed}; "
        "pass --fields, e.g. --fields x,y,z,intensity (KITTI) or --fields x,y,z,intensity,ring (nuScenes)"
    )


def read_kitti(path: Path, *, fields: str | Sequence[str] | None = None) -> PointCloud:
    """Read a headerless float32 ``.bin`` scan (see the module docstring for the layouts)."""
    size = file_size(path, "KITTI", empty_ok=True)
    names = parse_fields(fields) if fields is not None else None
    if names is not None and size % (4 * len(names)):
        raise CorruptFileError(
            f".bin size {size} bytes is not a multiple of {4 * len(names)} ({len(names)} float32 columns "
            f"{','.join(names)}): {size // (4 * len(names))} records and {size % (4 * len(names))} stray bytes"
        )
    flat = np.fromfile(path, dtype="<f4")
    notes: list[str] = []
    if names is None:
        if size == 0:
            return PointCloud(np.empty((0, 3), dtype=np.float32))
        k, scores = detect_columns(flat, size)
        names = LAYOUTS[k][0]
        if len(scores) > 1:
            notes.append(
                f"columns detected as {LAYOUTS[k][1]} ({','.join(names)}; scores "
                + ", ".join(f"{c}: {s:.2f}" for c, s in sorted(scores.items()))
                + "); --fields overrides"
            )
    records = flat.reshape(-1, len(names))
    cols = {n: i for i, n in enumerate(names) if n != "_"}
    xyz = np.ascontiguousarray(records[:, [cols["x"], cols["y"], cols["z"]]], dtype=np.float32)
    if len(xyz):
        with np.errstate(invalid="ignore"):
            far = np.count_nonzero((np.abs(xyz) > _IMPLAUSIBLE_M).any(axis=1))
        if far * 2 > len(xyz):
            raise CorruptFileError(
                f"not point data: {far} of {len(xyz)} points lie beyond {_IMPLAUSIBLE_M:.0e} m "
                f"(the bytes are not float32 {','.join(names)} records)"
            )
    extra = {
        n: np.ascontiguousarray(records[:, i], dtype=np.float32) for n, i in cols.items() if n not in XYZ
    }
    return PointCloud(xyz, extra, notes=tuple(notes))
