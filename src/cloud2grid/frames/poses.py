"""Trajectories: sensor / robot poses over time from files, interpolated at any stamp (numpy only).

A ``Trajectory`` holds N poses of ``child_frame_id`` in ``frame_id`` (4 × 4 matrices mapping
child points into the parent, REP-103), with optional time stamps. Readers:

* ``tum``: ``t x y z qx qy qz qw`` per line (TUM RGB-D benchmark; ``#`` comments), t in seconds;
* ``kitti``: 12 numbers per line, the row-major 3 × 4 matrix ``[R | t]`` (KITTI odometry
  ``poses/NN.txt``); no stamps (a ``times.txt`` with one time in seconds per line may add them);
* ``slambook``: ``tx ty tz qx qy qz qw`` per line (slambook2's ``pose.txt``); no stamps.

``format=None`` picks by the number of columns (8 → tum, 12 → kitti, 7 → slambook).
``at(stamp)`` interpolates linearly in translation and spherically in rotation between
the two poses around the stamp; outside the covered span (plus ``tolerance_ns``) it raises
``PoseLookupError`` naming the frames, the time and the span covered.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

from cloud2grid.core.errors import CorruptFileError, InputError, InputNotFoundError
from cloud2grid.frames.transforms import matrix_to_quaternion

__all__ = [
    "TRAJECTORY_FORMATS",
    "PoseLookupError",
    "Trajectory",
    "TrajectoryFormatError",
    "quaternions_to_matrices",
    "read_trajectory",
    "slerp",
    "tum_text",
]

F64 = npt.NDArray[np.float64]


class TrajectoryFormatError(CorruptFileError):
    """A trajectory file whose lines do not hold the numbers its format needs."""


class PoseLookupError(InputError):
    """No pose at the requested time or index: the message names the frames and the time."""


def quaternions_to_matrices(q: npt.ArrayLike) -> F64:
    """(N, 3, 3) rotations of (N, 4) quaternions ``(x, y, z, w)`` (normalised first)."""
    a = np.asarray(q, dtype=np.float64).reshape(-1, 4)
    a = a / np.linalg.norm(a, axis=1, keepdims=True)
    x, y, z, w = a.T
    r = np.empty((len(a), 3, 3))
    r[:, 0, 0] = 1 - 2 * (y * y + z * z)
    r[:, 0, 1] = 2 * (x * y - z * w)
    r[:, 0, 2] = 2 * (x * z + y * w)
    r[:, 1, 0] = 2 * (x * y + z * w)
    r[:, 1, 1] = 1 - 2 * (x * x + z * z)
    r[:, 1, 2] = 2 * (y * z - x * w)
    r[:, 2, 0] = 2 * (x * z - y * w)
    r[:, 2, 1] = 2 * (y * z + x * w)
    r[:, 2, 2] = 1 - 2 * (x * x + y * y)
    return r


def slerp(q0: npt.ArrayLike, q1: npt.ArrayLike, a: npt.ArrayLike) -> F64:
    """Spherical-linear interpolation of unit quaternions, row-wise: (N, 4), (N, 4), (N,) → (N, 4)."""
    p = np.asarray(q0, dtype=np.float64).reshape(-1, 4)
    q = np.asarray(q1, dtype=np.float64).reshape(-1, 4).copy()
    t = np.asarray(a, dtype=np.float64).reshape(-1, 1)
    d = np.einsum("ij,ij->i", p, q)
    q[d < 0] *= -1
    d = np.abs(d)[:, None]
    th = np.arccos(np.clip(d, -1.0, 1.0))
    s = np.sin(th)
    near = d > 0.9995
    with np.errstate(invalid="ignore", divide="ignore"):
        w0 = np.where(near, 1 - t, np.sin((1 - t) * th) / s)
        w1 = np.where(near, t, np.sin(t * th) / s)
    out: F64 = w0 * p + w1 * q
    out /= np.linalg.norm(out, axis=1, keepdims=True)
    return out


@dataclass(frozen=True, eq=False)
class Trajectory:
    """N poses of ``child_frame_id`` in ``frame_id``, optionally time-stamped.

    Attributes:
        positions: (N, 3) float64 translations, m.
        quaternions: (N, 4) float64 unit rotations ``(x, y, z, w)``.
        stamps_ns: (N,) int64 strictly increasing stamps, ns; None for index-only trajectories.
        frame_id: the fixed frame the poses are expressed in.
        child_frame_id: the frame whose pose this is (sensor or robot base).
        source: the file read, if any (named in errors).
    """

    positions: F64
    quaternions: F64
    stamps_ns: npt.NDArray[np.int64] | None = None
    frame_id: str = "map"
    child_frame_id: str = "sensor"
    source: Path | None = None

    def __post_init__(self) -> None:
        pos = np.asarray(self.positions, dtype=np.float64).reshape(-1, 3)
        quat = np.asarray(self.quaternions, dtype=np.float64).reshape(-1, 4)
        if len(pos) != len(quat):
            raise InputError(f"trajectory has {len(pos)} positions but {len(quat)} rotations", self.source)
        if len(pos) == 0:
            raise InputError("trajectory holds no poses", self.source)
        norm = np.linalg.norm(quat, axis=1)
        if not (np.isfinite(pos).all() and np.isfinite(norm).all()) or (norm < 1e-9).any():
            k = int(np.flatnonzero(~np.isfinite(pos).all(1) | ~np.isfinite(norm) | (norm < 1e-9))[0])
            raise InputError(f"pose {k} is not finite or its quaternion is zero", self.source)
        object.__setattr__(self, "positions", pos)
        object.__setattr__(self, "quaternions", quat / norm[:, None])
        if self.stamps_ns is not None:
            st = np.asarray(self.stamps_ns, dtype=np.int64).reshape(-1)
            if len(st) != len(pos):
                raise InputError(f"trajectory has {len(pos)} poses but {len(st)} stamps", self.source)
            bad = np.flatnonzero(np.diff(st) <= 0)
            if len(bad):
                k = int(bad[0]) + 1
                raise InputError(
                    f"trajectory stamps must increase: pose {k} at {st[k] / 1e9:.6f} s follows "
                    f"{st[k - 1] / 1e9:.6f} s",
                    self.source,
                )
            object.__setattr__(self, "stamps_ns", st)

    def __len__(self) -> int:
        return len(self.positions)

    @property
    def timed(self) -> bool:
        """True when the poses have stamps."""
        return self.stamps_ns is not None

    @classmethod
    def from_matrices(
        cls,
        matrices: npt.ArrayLike,
        stamps_ns: npt.ArrayLike | None = None,
        *,
        frame_id: str = "map",
        child_frame_id: str = "sensor",
        source: Path | None = None,
    ) -> Trajectory:
        """From (N, 4, 4) or (N, 3, 4) pose matrices."""
        m = np.asarray(matrices, dtype=np.float64)
        if m.ndim != 3 or m.shape[1:] not in ((4, 4), (3, 4)):
            raise InputError(f"pose matrices must be (N, 4, 4) or (N, 3, 4), got {m.shape}", source)
        if not np.isfinite(m).all():
            raise InputError("pose matrices must be finite", source)
        quats = np.array([matrix_to_quaternion(r[:3, :3]) for r in m])
        st = None if stamps_ns is None else np.asarray(stamps_ns, dtype=np.int64)
        return cls(m[:, :3, 3].copy(), quats, st, frame_id, child_frame_id, source)

    def matrices(self) -> F64:
        """(N, 4, 4) pose matrices."""
        out = np.zeros((len(self), 4, 4))
        out[:, :3, :3] = quaternions_to_matrices(self.quaternions)
        out[:, :3, 3] = self.positions
        out[:, 3, 3] = 1.0
        return out

    def matrix(self, index: int) -> F64:
        """4 × 4 pose number ``index`` (PoseLookupError when out of range)."""
        if not -len(self) <= index < len(self):
            raise PoseLookupError(
                f"no pose {index} of {self.child_frame_id!r} in {self.frame_id!r}: "
                f"the trajectory holds {len(self)} poses",
                self.source,
            )
        return _one(self, index)

    def span_ns(self) -> tuple[int, int] | None:
        """(first, last) stamp, or None for index-only trajectories."""
        if self.stamps_ns is None:
            return None
        return int(self.stamps_ns[0]), int(self.stamps_ns[-1])

    def at(self, stamp_ns: int, tolerance_ns: int = 0) -> F64:
        """4 × 4 pose at ``stamp_ns``, interpolated; held constant up to ``tolerance_ns``
        before the first / after the last pose.

        Raises:
            PoseLookupError: the trajectory has no stamps, or the time lies outside its span.
        """
        out: F64 = self.at_many(np.array([stamp_ns], dtype=np.int64), tolerance_ns)[0]
        return out

    def at_many(self, stamps_ns: npt.ArrayLike, tolerance_ns: int = 0) -> F64:
        """(M, 4, 4) poses at the given stamps (see ``at``)."""
        st = self.stamps_ns
        t = np.asarray(stamps_ns, dtype=np.int64).reshape(-1)
        if st is None:
            raise PoseLookupError(
                f"the trajectory of {self.child_frame_id!r} in {self.frame_id!r} has no time stamps: "
                "look poses up by index (one pose per scan, in order), or give a time-stamped (TUM) file",
                self.source,
            )
        lo = t < st[0] - tolerance_ns
        hi = t > st[-1] + tolerance_ns
        if lo.any() or hi.any():
            bad = int(t[np.flatnonzero(lo | hi)[0]])
            raise PoseLookupError(
                f"no pose of {self.child_frame_id!r} in {self.frame_id!r} at t = {bad / 1e9:.6f} s: "
                f"the trajectory covers {st[0] / 1e9:.6f} – {st[-1] / 1e9:.6f} s "
                f"(tolerance {tolerance_ns / 1e6:g} ms)",
                self.source,
            )
        k = np.clip(np.searchsorted(st, t, side="right"), 1, max(len(st) - 1, 1))
        if len(st) == 1:
            a = np.zeros(len(t))
            k0 = k1 = np.zeros(len(t), dtype=np.int64)
        else:
            k0, k1 = k - 1, k
            a = np.clip((t - st[k0]) / (st[k1] - st[k0]).astype(np.float64), 0.0, 1.0)
        pos = (1 - a)[:, None] * self.positions[k0] + a[:, None] * self.positions[k1]
        quat = slerp(self.quaternions[k0], self.quaternions[k1], a)
        out = np.zeros((len(t), 4, 4))
        out[:, :3, :3] = quaternions_to_matrices(quat)
        out[:, :3, 3] = pos
        out[:, 3, 3] = 1.0
        return out

    def with_extrinsic(self, extrinsic: npt.ArrayLike, child_frame_id: str | None = None) -> Trajectory:
        """Poses of a frame rigidly attached to the child: ``pose @ extrinsic`` (extrinsic: the
        attached frame in the child frame, e.g. the LiDAR in the camera frame of a KITTI trajectory)."""
        e = np.asarray(extrinsic, dtype=np.float64)
        if e.shape == (3, 4):
            e = np.vstack([e, [0, 0, 0, 1]])
        if e.shape != (4, 4):
            raise InputError(f"extrinsic must be 4 x 4 or 3 x 4, got {e.shape}", self.source)
        return Trajectory.from_matrices(
            self.matrices() @ e,
            self.stamps_ns,
            frame_id=self.frame_id,
            child_frame_id=child_frame_id or self.child_frame_id,
            source=self.source,
        )


def _one(traj: Trajectory, index: int) -> F64:
    m = np.eye(4)
    m[:3, :3] = quaternions_to_matrices(traj.quaternions[index])[0]
    m[:3, 3] = traj.positions[index]
    return m


# ------------------------------------------------------------------------------------------ readers


def _rows(path: Path) -> list[tuple[int, list[float]]]:
    """(line number, numbers) of every non-empty, non-comment line."""
    if not path.is_file():
        raise InputNotFoundError("no such trajectory file", path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise TrajectoryFormatError(f"cannot read trajectory: {exc}", path) from None
    out: list[tuple[int, list[float]]] = []
    for n, line in enumerate(text.splitlines(), 1):
        s = line.split("#", 1)[0].replace(",", " ").strip()
        if not s:
            continue
        try:
            vals = [float(v) for v in s.split()]
        except ValueError:
            raise TrajectoryFormatError(
                f"line {n}: not a row of numbers: {line.strip()[:60]!r}", path
            ) from None
        if not all(math.isfinite(v) for v in vals):
            raise TrajectoryFormatError(f"line {n}: non-finite number", path)
        out.append((n, vals))
    if not out:
        raise TrajectoryFormatError("trajectory file holds no poses", path)
    return out


def _columns(rows: list[tuple[int, list[float]]], want: int, fmt: str, path: Path) -> F64:
    for n, vals in rows:
        if len(vals) != want:
            raise TrajectoryFormatError(
                f"line {n}: {fmt} trajectories have {want} numbers per line, this one has {len(vals)}", path
            )
    return np.array([v for _, v in rows], dtype=np.float64)


def _read_tum(path: Path, rows: list[tuple[int, list[float]]], frame_id: str, child: str) -> Trajectory:
    a = _columns(rows, 8, "TUM (t x y z qx qy qz qw)", path)
    stamps = np.rint(a[:, 0] * 1e9).astype(np.int64)
    order = np.argsort(stamps, kind="stable")
    if (np.diff(stamps[order]) == 0).any():
        k = int(np.flatnonzero(np.diff(stamps[order]) == 0)[0])
        raise TrajectoryFormatError(
            f"line {rows[order[k + 1]][0]}: duplicate time stamp {a[order[k], 0]:.9f} s", path
        )
    return Trajectory(a[order, 1:4], a[order, 4:8], stamps[order], frame_id, child, path)


def _read_kitti(path: Path, rows: list[tuple[int, list[float]]], frame_id: str, child: str) -> Trajectory:
    a = _columns(rows, 12, "KITTI (3 x 4 row-major [R | t])", path).reshape(-1, 3, 4)
    det = np.linalg.det(a[:, :, :3])
    bad = np.flatnonzero(np.abs(det - 1.0) > 1e-3)
    if len(bad):
        raise TrajectoryFormatError(
            f"line {rows[int(bad[0])][0]}: the 3 x 3 block is not a rotation (determinant {det[bad[0]]:.4f})",
            path,
        )
    return Trajectory.from_matrices(a, frame_id=frame_id, child_frame_id=child, source=path)


def _read_slambook(path: Path, rows: list[tuple[int, list[float]]], frame_id: str, child: str) -> Trajectory:
    a = _columns(rows, 7, "slambook pose.txt (tx ty tz qx qy qz qw)", path)
    return Trajectory(a[:, 0:3], a[:, 3:7], None, frame_id, child, path)


_Reader = Callable[[Path, list[tuple[int, list[float]]], str, str], Trajectory]

#: format name → (numbers per line, reader)
TRAJECTORY_FORMATS: dict[str, tuple[int, _Reader]] = {
    "tum": (8, _read_tum),
    "kitti": (12, _read_kitti),
    "slambook": (7, _read_slambook),
}


def read_trajectory(
    path: str | Path,
    format: str | None = None,
    *,
    times: str | Path | Sequence[float] | None = None,
    frame_id: str = "map",
    child_frame_id: str = "sensor",
) -> Trajectory:
    """Read a trajectory file (see the module docstring for the formats).

    Args:
        path: the file.
        format: ``tum``, ``kitti`` or ``slambook``; None guesses from the column count.
        times: stamps for an index-only file: a ``times.txt`` (seconds, one per line) or a
            sequence of seconds, one per pose.
        frame_id, child_frame_id: the frame names the poses relate.

    Raises:
        InputNotFoundError, TrajectoryFormatError: missing file, bad lines (line number named).
    """
    p = Path(path)
    rows = _rows(p)
    if format is None:
        width = len(rows[0][1])
        found = [name for name, (w, _) in TRAJECTORY_FORMATS.items() if w == width]
        if not found:
            raise TrajectoryFormatError(
                f"line {rows[0][0]}: could not guess the trajectory format from {width} numbers per line "
                "(tum 8, kitti 12, slambook 7); pass the format",
                p,
            )
        format = found[0]
    if format not in TRAJECTORY_FORMATS:
        raise InputError(f"unknown trajectory format {format!r}; known: {', '.join(TRAJECTORY_FORMATS)}", p)
    traj = TRAJECTORY_FORMATS[format][1](p, rows, frame_id, child_frame_id)
    if times is not None:
        if traj.timed:
            raise InputError(f"{format} trajectories carry their own time stamps; do not pass times", p)
        if isinstance(times, (str, Path)):
            tp = Path(times)
            secs = [v[0] for _, v in _columns_any(_rows(tp), tp)]
        else:
            secs = [float(v) for v in times]
        if len(secs) != len(traj):
            raise InputError(f"{len(traj)} poses but {len(secs)} times", p)
        traj = Trajectory(
            traj.positions,
            traj.quaternions,
            np.rint(np.asarray(secs) * 1e9).astype(np.int64),
            frame_id,
            child_frame_id,
            p,
        )
    return traj


def _columns_any(rows: list[tuple[int, list[float]]], path: Path) -> list[tuple[int, list[float]]]:
    for n, vals in rows:
        if len(vals) != 1:
            raise TrajectoryFormatError(f"line {n}: a times file has one number (seconds) per line", path)
    return rows


def tum_text(traj: Trajectory) -> str:
    """The trajectory as TUM lines ``t x y z qx qy qz qw`` (stamps needed)."""
    if traj.stamps_ns is None:
        raise PoseLookupError("TUM output needs a time-stamped trajectory", traj.source)
    lines = ["# timestamp tx ty tz qx qy qz qw"]
    for t, p, q in zip(traj.stamps_ns, traj.positions, traj.quaternions, strict=True):
        lines.append(
            f"{int(t) // 1_000_000_000}.{int(t) % 1_000_000_000:09d} "
            + " ".join(f"{v:.9g}" for v in (*p, *q))
        )
    return "\n".join(lines) + "\n"
