"""Trajectory files (TUM, KITTI, slambook), interpolation, and errors naming file, frames and time."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from cloud2grid.core.errors import InputNotFoundError
from cloud2grid.frames.poses import (
    PoseLookupError,
    Trajectory,
    TrajectoryFormatError,
    read_trajectory,
    slerp,
    tum_text,
)
from tests.conftest import SHARED

SLAMBOOK = SHARED / "sequences" / "slambook2_rgbd" / "pose.txt"


def _yaw_q(yaw: float) -> list[float]:
    return [0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)]


def test_tum_read_and_interpolate(tmp_path: Path) -> None:
    f = tmp_path / "traj.tum"
    f.write_text(
        "# timestamp tx ty tz qx qy qz qw\n"
        f"10.0 0 0 0 {' '.join(map(str, _yaw_q(0.0)))}\n"
        f"12.0 2 4 0 {' '.join(map(str, _yaw_q(math.pi / 2)))}\n"
    )
    t = read_trajectory(f, frame_id="map", child_frame_id="base_link")
    assert t.timed and len(t) == 2
    m = t.at(11_000_000_000)
    np.testing.assert_allclose(m[:3, 3], [1, 2, 0], atol=1e-12)
    assert math.atan2(m[1, 0], m[0, 0]) == pytest.approx(math.pi / 4)
    np.testing.assert_allclose(t.at(12_000_000_000)[:3, 3], [2, 4, 0])
    with pytest.raises(
        PoseLookupError, match=r"'base_link' in 'map' at t = 12\.500000 s.*10\.000000 – 12\.000000"
    ):
        t.at(12_500_000_000)
    np.testing.assert_allclose(t.at(12_500_000_000, tolerance_ns=600_000_000)[:3, 3], [2, 4, 0])
    # round trip through the TUM writer
    g = tmp_path / "back.tum"
    g.write_text(tum_text(t))
    np.testing.assert_allclose(read_trajectory(g).matrices(), t.matrices(), atol=1e-8)


def test_kitti_rows_and_times(tmp_path: Path) -> None:
    rows = []
    for k in range(3):
        c, s = math.cos(0.1 * k), math.sin(0.1 * k)
        rows.append(f"{c} {-s} 0 {k} {s} {c} 0 {2 * k} 0 0 1 0.5")
    f = tmp_path / "00.txt"
    f.write_text("\n".join(rows) + "\n")
    t = read_trajectory(f)
    assert not t.timed and len(t) == 3
    np.testing.assert_allclose(t.matrix(2)[:3, 3], [2, 4, 0.5])
    np.testing.assert_allclose(math.atan2(t.matrix(2)[1, 0], t.matrix(2)[0, 0]), 0.2)
    with pytest.raises(PoseLookupError, match="no time stamps"):
        t.at(0)
    with pytest.raises(PoseLookupError, match="holds 3 poses"):
        t.matrix(3)
    times = tmp_path / "times.txt"
    times.write_text("0.0\n0.1\n0.2\n")
    tt = read_trajectory(f, "kitti", times=times)
    np.testing.assert_allclose(tt.at(50_000_000)[:3, 3], [0.5, 1.0, 0.5], atol=1e-9)


def test_bad_files_name_file_and_line(tmp_path: Path) -> None:
    f = tmp_path / "bad.txt"
    f.write_text("1 2 3 4 5 6 7 8\n1 2 3\n")
    with pytest.raises(
        TrajectoryFormatError, match=r"bad\.txt: line 2: TUM .* 8 numbers per line, this one has 3"
    ):
        read_trajectory(f)
    f.write_text("1 2 3 4 5\n")
    with pytest.raises(TrajectoryFormatError, match="could not guess"):
        read_trajectory(f)
    f.write_text("1 2 x 4 5 6 7 8\n")
    with pytest.raises(TrajectoryFormatError, match="line 1: not a row of numbers"):
        read_trajectory(f)
    f.write_text("1 0 0 0 0 0 0 0 1 0 0 0\n")  # a 3 x 3 block that is not a rotation
    with pytest.raises(TrajectoryFormatError, match="not a rotation"):
        read_trajectory(f)
    f.write_text("2 0 0 0 0 0 0 1\n1 0 0 0 0 0 0 1\n1 0 0 0 0 0 0 1\n")
    with pytest.raises(TrajectoryFormatError, match="duplicate time stamp"):
        read_trajectory(f)
    with pytest.raises(InputNotFoundError):
        read_trajectory(tmp_path / "none.txt")


def test_slerp_is_constant_speed_and_shortest() -> None:
    q0 = np.array(_yaw_q(0.0))
    q1 = -np.array(_yaw_q(math.radians(90)))  # same rotation as +q, opposite hemisphere
    out = slerp(np.repeat(q0[None], 5, 0), np.repeat(q1[None], 5, 0), np.linspace(0, 1, 5))
    yaws = [2 * math.atan2(q[2], q[3]) for q in out]
    np.testing.assert_allclose(np.abs(yaws), np.radians([0, 22.5, 45, 67.5, 90]), atol=1e-9)


def test_with_extrinsic_and_from_matrices() -> None:
    base = Trajectory(np.array([[1.0, 0, 0]]), np.array([_yaw_q(math.pi / 2)]))
    ext = np.eye(4)
    ext[:3, 3] = (1.0, 0.0, 0.0)  # sensor 1 m ahead of the base
    m = base.with_extrinsic(ext).matrix(0)
    np.testing.assert_allclose(m[:3, 3], [1, 1, 0], atol=1e-12)


@pytest.mark.skipif(not SLAMBOOK.is_file(), reason="../shared/data not present")
def test_slambook_pose_file() -> None:
    t = read_trajectory(SLAMBOOK)
    assert len(t) == 5 and not t.timed
    np.testing.assert_allclose(t.positions[0], [-0.228993, 0.00645704, 0.0287837])
    r = t.matrices()[:, :3, :3]
    np.testing.assert_allclose(r @ r.transpose(0, 2, 1), np.repeat(np.eye(3)[None], 5, 0), atol=1e-9)
