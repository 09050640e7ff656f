"""Rigid transforms and frame conventions (numpy only, no I/O).

Conventions (ROS REP-103):

* A transform is a 4 × 4 float64 homogeneous matrix ``T`` mapping points of a
  child frame into a parent frame, ``p_parent = T @ [p_child, 1]``; it is also the
  pose of the child frame in the parent. ``compose(A, B) = A @ B`` applies B first.
* Roll-pitch-yaw are fixed-axis rotations about x, then y, then z:
  ``R = Rz(yaw) @ Ry(pitch) @ Rx(roll)`` (tf's ``setRPY``), in radians unless
  ``degrees=True``.
* Quaternions are ``(x, y, z, w)`` as in ``geometry_msgs/Quaternion``.
* Body frames: x forward, y left, z up. Camera optical frames: x right, y down,
  z forward. ``FRAMES`` names the conventions a cloud can arrive in, with the
  rotation into the body convention and the "up" direction in the native frame.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from cloud2grid.core.cloud import PointCloud
from cloud2grid.core.errors import ConfigError

__all__ = [
    "FRAMES",
    "FrameConvention",
    "body_frame_id",
    "compose",
    "convention_of",
    "get_frame",
    "invert",
    "is_rigid",
    "make_transform",
    "matrix_to_quaternion",
    "matrix_to_rpy",
    "parse_transform",
    "quaternion_to_matrix",
    "rotation_between",
    "rpy_to_matrix",
    "to_body",
    "transform_cloud",
]

F64 = npt.NDArray[np.float64]

#: normals stored as three per-point fields are rotated along with the points
_NORMAL_FIELDS = (("normal_x", "normal_y", "normal_z"), ("nx", "ny", "nz"))


def rpy_to_matrix(roll: float, pitch: float, yaw: float, *, degrees: bool = False) -> F64:
    """3 × 3 rotation ``Rz(yaw) Ry(pitch) Rx(roll)`` (fixed axes x, y, z; radians by default)."""
    if degrees:
        roll, pitch, yaw = (math.radians(v) for v in (roll, pitch, yaw))
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def matrix_to_rpy(rotation: npt.ArrayLike, *, degrees: bool = False) -> tuple[float, float, float]:
    """(roll, pitch, yaw) of a rotation matrix, pitch in [-90°, 90°] (radians by default).

    At pitch = ±90° (gimbal lock) roll is set to 0 and yaw absorbs the rotation.
    """
    r = np.asarray(rotation, dtype=np.float64)[:3, :3]
    pitch = math.asin(max(-1.0, min(1.0, -r[2, 0])))
    if abs(r[2, 0]) < 1.0 - 1e-12:
        roll = math.atan2(r[2, 1], r[2, 2])
        yaw = math.atan2(r[1, 0], r[0, 0])
    else:
        roll = 0.0
        yaw = math.atan2(-r[0, 1], r[1, 1])
    out = (roll, pitch, yaw)
    return tuple(math.degrees(v) for v in out) if degrees else out  # type: ignore[return-value]


def quaternion_to_matrix(x: float, y: float, z: float, w: float) -> F64:
    """3 × 3 rotation of the quaternion (x, y, z, w); it is normalised first.

    Raises:
        ConfigError: the quaternion is zero or not finite.
    """
    q = np.array([x, y, z, w], dtype=np.float64)
    norm = float(np.linalg.norm(q))
    if not math.isfinite(norm) or norm < 1e-12:
        raise ConfigError(f"quaternion ({x:g}, {y:g}, {z:g}, {w:g}) is not a rotation (zero or non-finite)")
    x, y, z, w = q / norm
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def matrix_to_quaternion(rotation: npt.ArrayLike) -> tuple[float, float, float, float]:
    """Unit quaternion (x, y, z, w) of a rotation matrix, with w >= 0."""
    r = np.asarray(rotation, dtype=np.float64)[:3, :3]
    tr = float(np.trace(r))
    if tr > 0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = [(r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s, 0.25 * s]
    elif r[0, 0] > r[1, 1] and r[0, 0] > r[2, 2]:
        s = 2.0 * math.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2])
        q = [0.25 * s, (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s, (r[2, 1] - r[1, 2]) / s]
    elif r[1, 1] > r[2, 2]:
        s = 2.0 * math.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2])
        q = [(r[0, 1] + r[1, 0]) / s, 0.25 * s, (r[1, 2] + r[2, 1]) / s, (r[0, 2] - r[2, 0]) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1])
        q = [(r[0, 2] + r[2, 0]) / s, (r[1, 2] + r[2, 1]) / s, 0.25 * s, (r[1, 0] - r[0, 1]) / s]
    arr = np.asarray(q)
    arr /= np.linalg.norm(arr)
    if arr[3] < 0:
        arr = -arr
    return float(arr[0]), float(arr[1]), float(arr[2]), float(arr[3])


def is_rigid(matrix: npt.ArrayLike, tol: float = 1e-6) -> bool:
    """True for a 4 × 4 matrix with an orthonormal, right-handed rotation and last row 0 0 0 1."""
    m = np.asarray(matrix, dtype=np.float64)
    if m.shape != (4, 4) or not np.isfinite(m).all():
        return False
    r = m[:3, :3]
    return bool(
        np.allclose(r @ r.T, np.eye(3), atol=tol)
        and np.linalg.det(r) > 0
        and np.allclose(m[3], [0, 0, 0, 1], atol=tol)
    )


def make_transform(
    xyz: Sequence[float] = (0.0, 0.0, 0.0),
    *,
    rpy: Sequence[float] | None = None,
    quaternion: Sequence[float] | None = None,
    rotation: npt.ArrayLike | None = None,
    degrees: bool = False,
) -> F64:
    """4 × 4 transform from a translation (m) and at most one of ``rpy`` (roll, pitch, yaw),
    ``quaternion`` (x, y, z, w) or a 3 × 3 ``rotation``; identity rotation when none is given.

    Raises:
        ConfigError: more than one rotation given, wrong lengths, or a non-rigid rotation.
    """
    given = [r for r in (rpy, quaternion, rotation) if r is not None]
    if len(given) > 1:
        raise ConfigError("give at most one of rpy, quaternion and rotation")
    t = np.asarray(xyz, dtype=np.float64).reshape(-1)
    if t.shape != (3,) or not np.isfinite(t).all():
        raise ConfigError(f"translation must be 3 finite numbers (x, y, z in m), got {list(t)}")
    m = np.eye(4)
    m[:3, 3] = t
    if rpy is not None:
        if len(rpy) != 3:
            raise ConfigError(f"rpy must be 3 numbers (roll, pitch, yaw), got {len(rpy)}")
        m[:3, :3] = rpy_to_matrix(*(float(v) for v in rpy), degrees=degrees)
    elif quaternion is not None:
        if len(quaternion) != 4:
            raise ConfigError(f"quaternion must be 4 numbers (x, y, z, w), got {len(quaternion)}")
        m[:3, :3] = quaternion_to_matrix(*(float(v) for v in quaternion))
    elif rotation is not None:
        r = np.asarray(rotation, dtype=np.float64)
        if r.shape != (3, 3):
            raise ConfigError(f"rotation must be 3 x 3, got {r.shape}")
        m[:3, :3] = r
    if not np.isfinite(m).all():
        raise ConfigError("transform has non-finite values")
    if not is_rigid(m, 1e-4):
        raise ConfigError("rotation is not orthonormal with determinant +1 (not a rigid transform)")
    return m


def compose(*transforms: npt.ArrayLike) -> F64:
    """``T1 @ T2 @ …``: the last one is applied first."""
    out = np.eye(4)
    for t in transforms:
        out = out @ np.asarray(t, dtype=np.float64)
    return out


def invert(transform: npt.ArrayLike) -> F64:
    """Inverse of a rigid 4 × 4 transform (``R.T``, ``-R.T t``)."""
    m = np.asarray(transform, dtype=np.float64)
    out = np.eye(4)
    out[:3, :3] = m[:3, :3].T
    out[:3, 3] = -m[:3, :3].T @ m[:3, 3]
    return out


def rotation_between(a: npt.ArrayLike, b: npt.ArrayLike) -> F64:
    """The smallest 3 × 3 rotation taking direction ``a`` onto direction ``b`` (Rodrigues)."""
    u = np.asarray(a, dtype=np.float64)
    v = np.asarray(b, dtype=np.float64)
    u = u / np.linalg.norm(u)
    v = v / np.linalg.norm(v)
    axis = np.cross(u, v)
    s = float(np.linalg.norm(axis))
    c = float(np.dot(u, v))
    if s < 1e-12:
        if c > 0:
            return np.eye(3)
        # opposite: half a turn about any axis perpendicular to u
        perp = np.cross(u, [1.0, 0.0, 0.0] if abs(u[0]) < 0.9 else [0.0, 1.0, 0.0])
        perp /= np.linalg.norm(perp)
        return 2.0 * np.outer(perp, perp) - np.eye(3)
    k = axis / s
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    out: F64 = np.eye(3) + s * kx + (1 - c) * (kx @ kx)
    return out


_NUMBER = re.compile(r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?")


def parse_transform(value: str | Sequence[Any] | Mapping[str, Any], *, degrees: bool = False) -> F64:
    """A 4 × 4 transform from a CLI string, a list of numbers or a config mapping.

    Strings and lists hold numbers separated by commas or spaces (brackets are ignored):

    * 3: ``x y z`` (no rotation)
    * 6: ``x y z roll pitch yaw`` (radians; a trailing ``deg`` token means degrees)
    * 7: ``x y z qx qy qz qw`` (quaternion as ROS)
    * 12: a 3 × 4 matrix ``[R | t]``, row-major; 16: a 4 × 4 matrix, row-major.

    Mappings: ``{xyz: [x, y, z], rpy: [r, p, y]}`` (radians), ``rpy_deg: [...]`` (degrees),
    ``quaternion: [qx, qy, qz, qw]``, or ``matrix: [[...], ...]`` (3 × 4 or 4 × 4).

    Raises:
        ConfigError: anything else, naming what was expected.
    """
    if isinstance(value, Mapping):
        return _from_mapping(value)
    tokens: list[Any]
    if isinstance(value, str):
        text = value.strip()
        unit = re.search(r"(deg|degrees|rad|radians)\s*$", text, re.IGNORECASE)
        if unit:
            degrees = unit.group(1).lower().startswith("deg")
            text = text[: unit.start()]
        tokens = re.split(r"[\s,;\[\]()]+", text.strip(" \t[]()"))
        tokens = [t for t in tokens if t]
        bad = [t for t in tokens if not _NUMBER.fullmatch(t)]
        if bad:
            raise ConfigError(f"transform {value!r}: {bad[0]!r} is not a number; {_FORMS}")
    else:
        tokens = list(np.asarray(value, dtype=object).reshape(-1))
        if tokens and isinstance(tokens[-1], str) and tokens[-1].lower() in ("deg", "degrees", "rad"):
            degrees = tokens.pop().lower().startswith("deg")
    try:
        nums = [float(t) for t in tokens]
    except (TypeError, ValueError, OverflowError):
        raise ConfigError(f"transform {value!r} must be numbers; {_FORMS}") from None
    n = len(nums)
    if n == 3:
        return make_transform(nums)
    if n == 6:
        return make_transform(nums[:3], rpy=nums[3:], degrees=degrees)
    if n == 7:
        return make_transform(nums[:3], quaternion=nums[3:])
    if n in (12, 16):
        return _from_matrix(np.asarray(nums).reshape(-1, 4))
    raise ConfigError(f"transform {value!r} has {n} numbers; {_FORMS}")


_FORMS = (
    "expected 3 (x,y,z), 6 (x,y,z,roll,pitch,yaw; radians, or append 'deg'), "
    "7 (x,y,z,qx,qy,qz,qw), 12 (3x4 row-major) or 16 (4x4 row-major) numbers"
)


def _from_matrix(rows: npt.ArrayLike) -> F64:
    m = np.asarray(rows, dtype=np.float64)
    if m.shape not in ((3, 4), (4, 4)):
        raise ConfigError(f"transform matrix must be 3 x 4 or 4 x 4, got {m.shape}")
    full = np.eye(4)
    full[: m.shape[0]] = m
    if not is_rigid(full, 1e-4):
        raise ConfigError(
            "transform matrix is not rigid (rotation must be orthonormal with determinant +1, last row 0 0 0 1)"
        )
    return full


def _from_mapping(value: Mapping[str, Any]) -> F64:
    known = {"xyz", "rpy", "rpy_deg", "quaternion", "matrix"}
    extra = set(value) - known
    if extra:
        raise ConfigError(f"transform mapping has unknown keys {sorted(extra)}; known: {sorted(known)}")
    if "matrix" in value:
        if len(value) > 1:
            raise ConfigError("transform mapping: 'matrix' cannot be combined with other keys")
        return _from_matrix(value["matrix"])
    rots = [k for k in ("rpy", "rpy_deg", "quaternion") if k in value]
    if len(rots) > 1:
        raise ConfigError(f"transform mapping: give one of rpy, rpy_deg, quaternion (got {rots})")
    try:
        xyz = [float(v) for v in value.get("xyz", (0.0, 0.0, 0.0))]
        rot = [float(v) for v in value[rots[0]]] if rots else None
    except (TypeError, ValueError, OverflowError):
        raise ConfigError(f"transform mapping {dict(value)!r} must hold lists of numbers") from None
    if not rots:
        return make_transform(xyz)
    if rots[0] == "quaternion":
        return make_transform(xyz, quaternion=rot)
    return make_transform(xyz, rpy=rot, degrees=rots[0] == "rpy_deg")


@dataclass(frozen=True)
class FrameConvention:
    """How a sensor frame's axes are laid out.

    Attributes:
        name: ``optical``, ``body``, ``enu``, ``ned``.
        description: the axes in words.
        to_body: 3 × 3 rotation taking vectors of this convention into the body
            convention (x forward, y left, z up).
        up: the "up" direction in this convention for a level sensor.
    """

    name: str
    description: str
    to_body: F64
    up: tuple[float, float, float]

    @property
    def transform(self) -> F64:
        """``to_body`` as a 4 × 4 transform (no translation)."""
        m = np.eye(4)
        m[:3, :3] = self.to_body
        return m


FRAMES: dict[str, FrameConvention] = {
    c.name: c
    for c in (
        FrameConvention(
            "optical",
            "camera optical frame: x right, y down, z forward (REP-103 *_optical_frame)",
            np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]]),
            (0.0, -1.0, 0.0),
        ),
        FrameConvention("body", "body frame: x forward, y left, z up (REP-103)", np.eye(3), (0.0, 0.0, 1.0)),
        FrameConvention("enu", "world frame: x east, y north, z up (REP-103)", np.eye(3), (0.0, 0.0, 1.0)),
        FrameConvention(
            "ned",
            "aerospace frame: x north/forward, y east/right, z down",
            np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]]),
            (0.0, 0.0, -1.0),
        ),
    )
}


def get_frame(name: str) -> FrameConvention:
    """The named frame convention (ConfigError listing the known ones otherwise)."""
    try:
        return FRAMES[name.lower()]
    except KeyError:
        raise ConfigError(f"unknown frame convention {name!r}; known: {', '.join(FRAMES)}") from None


_OPTICAL_ID = re.compile(r"_optical(_frame)?$")


def convention_of(frame_id: str) -> str | None:
    """``"optical"`` for a REP-103 optical frame name (``*_optical_frame`` / ``*_optical``), else None."""
    return "optical" if _OPTICAL_ID.search(frame_id) else None


def body_frame_id(frame_id: str) -> str:
    """The body-convention sibling of an optical frame name (``camera_optical_frame`` → ``camera_link``)."""
    return _OPTICAL_ID.sub("_link", frame_id) if frame_id else frame_id


def transform_cloud(cloud: PointCloud, transform: npt.ArrayLike, frame_id: str | None = None) -> PointCloud:
    """``cloud`` with every point mapped by ``transform`` (child → parent), NaNs and the organized
    shape kept, normal fields rotated, and ``sensor_pose`` composed (``T @ pose``; a cloud with no
    pose has its sensor at its frame origin, so the result's pose is ``T``).

    ``frame_id`` names the parent frame (default: keep the cloud's).
    """
    m = np.asarray(transform, dtype=np.float64)
    if m.shape == (3, 4):
        m = np.vstack([m, [0.0, 0.0, 0.0, 1.0]])
    if m.shape != (4, 4):
        raise ConfigError(f"transform must be 4 x 4 or 3 x 4, got {m.shape}")
    from cloud2grid.kernels.rigid import transform_points  # numba: loaded when first needed

    xyz = transform_points(cloud.xyz, m)
    fields = dict(cloud.fields)
    rot = m[:3, :3]
    for names in _NORMAL_FIELDS:
        if all(n in fields for n in names):
            nrm = np.stack([fields[n] for n in names], axis=1).astype(np.float64) @ rot.T
            for i, n in enumerate(names):
                fields[n] = nrm[:, i].astype(fields[n].dtype)
    pose = m @ (cloud.sensor_pose if cloud.sensor_pose is not None else np.eye(4))
    out = PointCloud(
        xyz,
        fields,
        cloud.shape,
        cloud.frame_id if frame_id is None else frame_id,
        cloud.stamp_ns,
        pose,
    )
    out.dropped_nonfinite = cloud.dropped_nonfinite
    return out


def to_body(cloud: PointCloud, frame: str | FrameConvention, frame_id: str | None = None) -> PointCloud:
    """``cloud`` re-expressed in the body convention (x forward, y left, z up) from ``frame``.

    The sensor frame changes convention with the cloud: a pose P (sensor axes in ``frame``'s
    convention) becomes C P C⁻¹, so the result's sensor pose has body axes too — its x column
    is the sensor's viewing direction whatever the input convention (identity for a cloud
    with no pose, whose sensor sits at the frame origin)."""
    conv = frame if isinstance(frame, FrameConvention) else get_frame(frame)
    if np.array_equal(conv.to_body, np.eye(3)):
        return (
            cloud
            if frame_id is None or frame_id == cloud.frame_id
            else transform_cloud(cloud, np.eye(4), frame_id)
        )
    out = transform_cloud(cloud, conv.transform, frame_id)
    pose = cloud.sensor_pose if cloud.sensor_pose is not None else np.eye(4)
    out.sensor_pose = conv.transform @ pose @ conv.transform.T
    return out
