"""sensor_msgs/LaserScan → returns as a ``PointCloud`` plus the beams that returned nothing.

Works on any message object with the LaserScan attributes (rospy, rosbags, rclpy):
``angle_min``, ``angle_increment``, ``range_min``, ``range_max``, ``ranges``,
``intensities`` (may be empty) and ``header``. No ROS import happens here.

Beam ``k`` points along ``angle_min + k · angle_increment`` (rad, about +z of the scan
frame). Ranges are read as REP-117 says:

* ``range_min <= r < range_max``: a return, at ``(r cos a, r sin a, 0)``;
* ``+inf``, or ``r >= range_max``: no return within range — the beam is free up to
  ``range_max`` (many drivers report "nothing seen" as ``range_max`` itself);
* ``-inf`` or ``r < range_min`` (too close), and NaN (erroneous): no information, dropped.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from cloud2grid.core.cloud import PointCloud
from cloud2grid.core.errors import CorruptFileError
from cloud2grid.ros.pointcloud2 import stamp_ns

__all__ = ["LaserScanData", "decode_scan", "scan_arrays"]


@dataclass(frozen=True)
class LaserScanData:
    """One decoded scan.

    Attributes:
        cloud: the returns (z = 0 in the scan frame), with an ``intensity`` field when the
            scan has one value per beam, and ``beam`` (int32 beam index).
        no_return: (M, 3) float32 points at ``range_max`` along the beams that returned
            nothing (+inf or >= range_max), in the scan frame.
        range_max: the scan's ``range_max``, m.
        dropped: beams with no information (NaN, -inf, below range_min).
    """

    cloud: PointCloud
    no_return: npt.NDArray[np.float32]
    range_max: float
    dropped: int


def scan_arrays(
    ranges: npt.ArrayLike,
    angle_min: float,
    angle_increment: float,
    range_min: float,
    range_max: float,
) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.float32], npt.NDArray[np.intp], int]:
    """(returns (N, 3), no-return points (M, 3) at range_max, beam index of each return, dropped).

    Raises:
        CorruptFileError: non-finite or zero angle increment with several beams, bad range limits.
    """
    r = np.asarray(ranges, dtype=np.float64).reshape(-1)
    n = r.size
    if n > 1 and not (math.isfinite(angle_increment) and angle_increment != 0.0):
        raise CorruptFileError(f"LaserScan angle_increment {angle_increment} is not usable with {n} beams")
    if not math.isfinite(angle_min):
        raise CorruptFileError(f"LaserScan angle_min {angle_min} is not finite")
    if not (
        math.isfinite(range_max) and range_max > 0 and math.isfinite(range_min) and range_min <= range_max
    ):
        raise CorruptFileError(f"LaserScan range limits [{range_min}, {range_max}] are not usable")
    angles = angle_min + angle_increment * np.arange(n, dtype=np.float64)
    c, s = np.cos(angles), np.sin(angles)
    with np.errstate(invalid="ignore"):
        hit = (r >= range_min) & (r < range_max)
        none = (r >= range_max) & ~np.isnan(r)  # +inf included
    beams = np.flatnonzero(hit)
    pts = np.zeros((beams.size, 3), dtype=np.float32)
    pts[:, 0] = r[beams] * c[beams]
    pts[:, 1] = r[beams] * s[beams]
    free = np.zeros((int(none.sum()), 3), dtype=np.float32)
    free[:, 0] = range_max * c[none]
    free[:, 1] = range_max * s[none]
    return pts, free, beams, int(n - beams.size - free.shape[0])


def decode_scan(msg: Any) -> LaserScanData:
    """Decode a LaserScan message (see the module docstring)."""
    ranges = np.asarray(msg.ranges, dtype=np.float64)
    pts, free, beams, dropped = scan_arrays(
        ranges, float(msg.angle_min), float(msg.angle_increment), float(msg.range_min), float(msg.range_max)
    )
    fields: dict[str, np.ndarray] = {"beam": beams.astype(np.int32)}
    intens = np.asarray(getattr(msg, "intensities", ()), dtype=np.float32).reshape(-1)
    if intens.size == ranges.size and intens.size:
        fields["intensity"] = intens[beams]
    cloud = PointCloud(pts, fields, frame_id=str(msg.header.frame_id), stamp_ns=stamp_ns(msg.header))
    return LaserScanData(cloud, free, float(msg.range_max), dropped)
