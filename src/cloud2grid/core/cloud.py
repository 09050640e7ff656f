"""The point cloud the whole library passes around (numpy only, no I/O)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from cloud2grid.core.errors import EmptyCloudError, InputError

__all__ = ["PointCloud"]

FloatArray = npt.NDArray[np.float32]


@dataclass(eq=False)
class PointCloud:
    """A 3D point cloud.

    Attributes:
        xyz: (N, 3) float32 coordinates in metres, in ``frame_id``.
        fields: extra per-point arrays keyed by name (``rgb``, ``intensity``,
            ``ring``, ``time``, ``label`` …); each has N rows.
        shape: ``(height, width)`` for organized (camera / ring-ordered) clouds,
            with ``height * width == N`` and invalid points kept as NaN so the
            image structure survives; ``None`` for unorganized clouds.
        frame_id: name of the coordinate frame of ``xyz``.
        stamp_ns: acquisition time in nanoseconds since the epoch, if known.
        sensor_pose: (4, 4) float64 pose of the sensor in ``frame_id``
            (its translation is the sensor origin), if known.
        dropped_nonfinite: how many non-finite points a reader dropped
            (unorganized clouds only; organized ones keep them as NaN).
        file_to_cloud: (4, 4) float64 affine map from the coordinates stored in the input
            file (its CRS and units) to ``xyz`` (metres) — e.g. for a LAS tile in feet,
            translate(−local origin) · scale(0.3048); None = identity.
        notes: what the reader wants the user to know about how it read the file
            (units assumed or converted, the local origin, a detected column layout).
        warnings: what looks wrong in data the reader could still read (depths
            implausible for the encoding); shown as warnings, never errors.
    """

    xyz: FloatArray
    fields: dict[str, np.ndarray] = field(default_factory=dict)
    shape: tuple[int, int] | None = None
    frame_id: str = ""
    stamp_ns: int | None = None
    sensor_pose: npt.NDArray[np.float64] | None = None
    dropped_nonfinite: int = 0
    file_to_cloud: npt.NDArray[np.float64] | None = None
    notes: tuple[str, ...] = ()
    warnings: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        xyz = np.asarray(self.xyz)
        if xyz.ndim != 2 or xyz.shape[1] != 3:
            raise InputError(f"xyz must have shape (N, 3), got {xyz.shape}")
        if not np.issubdtype(xyz.dtype, np.number):
            raise InputError(f"xyz must be numeric, got dtype {xyz.dtype}")
        self.xyz = np.ascontiguousarray(xyz, dtype=np.float32)
        n = len(self.xyz)
        fields = dict(self.fields)
        for name, values in fields.items():
            arr = np.asarray(values)
            if arr.shape[:1] != (n,):
                raise InputError(f"field {name!r} has {arr.shape[:1]} rows, cloud has {n} points")
            fields[name] = arr
        self.fields = fields
        if self.shape is not None:
            h, w = (int(s) for s in self.shape)
            if h * w != n:
                raise InputError(f"organized shape {h}x{w} does not match {n} points")
            self.shape = (h, w)
        if self.sensor_pose is not None:
            pose = np.asarray(self.sensor_pose, dtype=np.float64)
            if pose.shape != (4, 4):
                raise InputError(f"sensor_pose must be 4x4, got {pose.shape}")
            self.sensor_pose = pose
        if self.file_to_cloud is not None:
            m = np.asarray(self.file_to_cloud, dtype=np.float64)
            if m.shape != (4, 4) or not np.isfinite(m).all():
                raise InputError(f"file_to_cloud must be a finite 4x4 matrix, got shape {m.shape}")
            self.file_to_cloud = m
        self.notes = tuple(self.notes)
        self.warnings = tuple(self.warnings)

    def __len__(self) -> int:
        return len(self.xyz)

    @property
    def is_organized(self) -> bool:
        """True for image-structured clouds (``shape`` set)."""
        return self.shape is not None

    @property
    def sensor_origin(self) -> npt.NDArray[np.float64] | None:
        """Sensor position (3,) in metres in ``frame_id``, if known."""
        return None if self.sensor_pose is None else self.sensor_pose[:3, 3].copy()

    def finite_mask(self) -> npt.NDArray[np.bool_]:
        """(N,) True where all three coordinates are finite."""
        m = np.isfinite(self.xyz)
        out: npt.NDArray[np.bool_] = m[:, 0] & m[:, 1] & m[:, 2]  # 6x faster than .all(axis=1)
        return out

    @property
    def n_valid(self) -> int:
        """Number of points with finite coordinates."""
        return int(np.count_nonzero(self.finite_mask()))

    def select(self, mask: npt.NDArray[np.bool_] | npt.NDArray[np.intp]) -> PointCloud:
        """A new unorganized cloud of the points picked by a boolean mask or indices."""
        return PointCloud(
            self.xyz[mask],
            {k: v[mask] for k, v in self.fields.items()},
            None,
            self.frame_id,
            self.stamp_ns,
            self.sensor_pose,
            file_to_cloud=self.file_to_cloud,
            notes=self.notes,
            warnings=self.warnings,
        )

    def valid(self) -> PointCloud:
        """This cloud without non-finite points (unorganized)."""
        return self.select(self.finite_mask())

    def with_fields(self, **new_fields: np.ndarray) -> PointCloud:
        """A copy sharing coordinates, with fields added or replaced."""
        return PointCloud(
            self.xyz,
            {**self.fields, **new_fields},
            self.shape,
            self.frame_id,
            self.stamp_ns,
            self.sensor_pose,
            self.dropped_nonfinite,
            self.file_to_cloud,
            self.notes,
            self.warnings,
        )

    def bounds(self) -> tuple[FloatArray, FloatArray]:
        """(min, max) of the finite coordinates; raises EmptyCloudError when none are finite."""
        pts = self.xyz[self.finite_mask()]
        if len(pts) == 0:
            raise EmptyCloudError("cloud has no finite points")
        return pts.min(axis=0), pts.max(axis=0)

    @classmethod
    def from_arrays(
        cls,
        xyz: npt.ArrayLike,
        fields: Mapping[str, npt.ArrayLike] | None = None,
        **kwargs: object,
    ) -> PointCloud:
        """Build a cloud from array-likes (convenience for the Python API)."""
        return cls(
            np.asarray(xyz, dtype=np.float32),
            {k: np.asarray(v) for k, v in (fields or {}).items()},
            **kwargs,  # type: ignore[arg-type]
        )
