"""``cloud2grid fuse`` on a folder of scans with a trajectory file, and ``bag --fuse``."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from cloud2grid.cli import app
from cloud2grid.frames.poses import Trajectory, tum_text
from cloud2grid.fusion import Fuser
from cloud2grid.io.mapfile import read_map
from cloud2grid.synthetic import laser_frame, room_world, yaw_pose
from tests.test_fuse_bag import _write_bag

runner = CliRunner()
N = 20


def _folder(tmp_path: Path) -> tuple[Path, Path, list[np.ndarray]]:
    scans = tmp_path / "scans"
    scans.mkdir()
    poses = []
    for k in range(N):
        pose = yaw_pose(1.0 + 0.3 * k, 2.0 + 0.5 * math.sin(k / 4), 0.3, 0.15 * k)
        fr = laser_frame(room_world(), k, pose, beams=720, range_max=20.0)
        np.save(scans / f"scan_{k:03d}.npy", fr.cloud.xyz)
        poses.append(pose)
    traj = Trajectory.from_matrices(np.array(poses), np.arange(N) * 100_000_000 + 10**9)
    f = tmp_path / "traj.tum"
    f.write_text(tum_text(traj))
    return scans, f, poses


def test_fuse_folder_with_tum_trajectory(tmp_path: Path) -> None:
    scans, traj, poses = _folder(tmp_path)
    out = tmp_path / "out"
    res = runner.invoke(
        app,
        ["fuse", str(scans), "--poses", str(traj), "-r", "0.1", "-o", str(out), "--holdout", "5", "--npz"],
    )
    assert res.exit_code == 0, res.output
    assert "fused 16 frames" in res.output and "held-out 4 frames" in res.output
    grid = read_map(out / "map.yaml")
    # the same scans and poses through the Python API (every 5th held out) give the same map
    f = Fuser({"resolution": 0.1})
    for k, pose in enumerate(poses):
        if k % 5 != 4:
            f.insert(laser_frame(room_world(), k, pose, beams=720, range_max=20.0).cloud, pose)
    np.testing.assert_array_equal(grid.data, f.grid(layers=False).data)
    assert (out / "map.png").is_file() and (out / "map.npz").is_file()
    import yaml

    meta = yaml.safe_load((out / "map.yaml").read_text())["cloud2grid"]
    assert meta["pose_source"] == str(traj) and meta["world"] == "body" and meta["frames_fused"] == 16


def test_fuse_folder_errors(tmp_path: Path) -> None:
    scans, traj, _ = _folder(tmp_path)
    short = tmp_path / "short.txt"
    short.write_text("\n".join(traj.read_text().splitlines()[:5]) + "\n")  # header + 4 poses, by index
    (short.with_suffix(".kitti")).write_text("1 0 0 0 0 1 0 0 0 0 1 0\n" * 3)
    res = runner.invoke(
        app, ["fuse", str(scans), "--poses", str(short.with_suffix(".kitti")), "-o", str(tmp_path / "o")]
    )
    assert res.exit_code == 3
    assert "20 scans" in res.output and "3 poses" in res.output
    res = runner.invoke(app, ["fuse", str(tmp_path / "none"), "--poses", str(traj)])
    assert res.exit_code == 3 and "no such folder" in res.output
    res = runner.invoke(app, ["fuse", str(scans), "--poses", str(traj), "--fusion-param", "p_hit=2"])
    assert res.exit_code == 2 and "p_hit" in res.output


def test_bag_fuse_command(tmp_path: Path) -> None:
    bag = _write_bag(tmp_path / "room.bag")
    res = runner.invoke(
        app,
        ["bag", str(bag), "--fuse", "-t", "/scan", "--frame", "odom", "-r", "0.1", "-o", str(tmp_path / "o")],
    )
    assert res.exit_code == 0, res.output
    assert "fused 30 frames" in res.output
    assert read_map(tmp_path / "o" / "map.yaml").counts()["occupied"] > 200
    res = runner.invoke(app, ["bag", str(bag), "--fuse", "--frame", "odom"])
    assert res.exit_code == 2 and "/scan" in res.output and "LaserScan" in res.output
    res = runner.invoke(app, ["bag", str(bag), "--fuse", "-t", "/scan"])
    assert res.exit_code == 2 and "--odom-topic" in res.output


@pytest.mark.shared
def test_fuse_slambook_depth_sequence_levelled_on_its_floor(shared: Path, tmp_path: Path) -> None:
    seq = shared / "sequences" / "slambook2_rgbd"
    args = [
        "fuse",
        str(seq / "depth"),
        "--poses",
        str(seq / "pose.txt"),
        "--intrinsics",
        "518,519,325.5,253.5",
    ]
    args += ["--depth-scale", "0.001", "-r", "0.05", "--clear-band=0.1,2.0", "-o", str(tmp_path)]
    res = runner.invoke(app, [*args, "--world", "floor"])
    assert res.exit_code == 0, res.output
    c = read_map(tmp_path / "map.yaml").counts()
    assert c["free"] > 1000 and c["occupied"] > 1000  # the floor cleared, furniture and walls marked


def test_scans_named_by_frame_number_take_their_poses_in_order(tmp_path: Path) -> None:
    """KITTI: velodyne/000000.bin … with poses 00.txt and --times times.txt. Whole-number names are
    frame numbers: read as seconds they gave scan k the pose at k s (frame ≈ 10 k at 10 Hz),
    silently. Names with a fraction (TUM) are times and take the pose at that time."""
    from cloud2grid.frames.poses import PoseLookupError, read_trajectory
    from cloud2grid.pipelines.fuse import folder_frames

    n = 30  # the sensor moves 0.1 m along x per frame, frames 0.1037 s apart
    (tmp_path / "00.txt").write_text("".join(f"1 0 0 {0.1 * i:.3f} 0 1 0 0 0 0 1 0\n" for i in range(n)))
    (tmp_path / "times.txt").write_text("".join(f"{0.1037 * i:.6f}\n" for i in range(n)))
    traj = read_trajectory(tmp_path / "00.txt", times=tmp_path / "times.txt")
    assert traj.timed
    pts = np.array([[2.0, 0.0, 0.3], [2.0, 0.1, 0.3]], np.float32)
    scans = tmp_path / "velodyne"
    scans.mkdir()
    for k in range(n):
        np.save(scans / f"{k:06d}.npy", pts)
    xs = [float(f.pose[0, 3]) for f in folder_frames(scans, traj)]
    assert xs == pytest.approx([0.1 * k for k in range(n)], abs=1e-6)
    for k in range(10, n):  # a part of the sequence: which poses is not known, refused
        (scans / f"{k:06d}.npy").unlink()
    with pytest.raises(PoseLookupError, match=r"10 scans in .* but 30 poses"):
        list(folder_frames(scans, traj))
    timed = tmp_path / "timed"
    timed.mkdir()
    for t in ("0.3111", "1.0370"):  # frames 3 and 10
        np.save(timed / f"{t}.npy", pts)
    xs = [float(f.pose[0, 3]) for f in folder_frames(timed, traj)]
    assert xs == pytest.approx([0.3, 1.0], abs=1e-6)


def test_a_camera_world_without_a_ground_is_refused(tmp_path: Path) -> None:
    """--world optical: the map frame is the first camera's; with ground_z = 0 there the height
    method took everything lower than the camera for ground (a 0.4 m box in front of a camera 1 m
    up vanished, exit 0). Refused unless --ground-z places the ground; --world floor levels it."""
    import cv2

    from cloud2grid.frames.transforms import get_frame, invert, transform_cloud
    from cloud2grid.synthetic import kinect_frame

    world = kinect_frame(height=1.0, tilt_deg=0.0, noise=0.0, wall_x=4.025)
    assert world.sensor_pose is not None
    cam = transform_cloud(world, get_frame("optical").transform.T @ invert(world.sensor_pose))
    z = cam.xyz[:, 2].reshape(480, 640)
    scans = tmp_path / "depth"
    scans.mkdir()
    assert cv2.imwrite(str(scans / "1.png"), np.where(np.isfinite(z), np.rint(z * 1000), 0).astype(np.uint16))
    poses = tmp_path / "one.tum"
    poses.write_text("1 0 0 0 0 0 0 1\n")
    base = ["fuse", str(scans), "--poses", str(poses), "--intrinsics", "525,525,319.5,239.5", "-r", "0.05"]
    res = runner.invoke(app, [*base, "--world", "optical", "-o", str(tmp_path / "a")])
    assert res.exit_code == 2, res.output
    assert "--world optical" in res.stderr and "--ground-z" in res.stderr and "--world floor" in res.stderr
    assert not (tmp_path / "a" / "map.yaml").exists()
    box = (1.7, -0.4)  # the 0.4 m box of synthetic.rgbd.DEFAULT_BOXES, 1.5-1.9 x -0.6..-0.2
    for extra, out in ((["--world", "optical", "--ground-z", "-1.0"], "b"), (["--world", "floor"], "c")):
        res = runner.invoke(app, [*base, *extra, "-o", str(tmp_path / out)])
        assert res.exit_code == 0, res.output
        grid = read_map(tmp_path / out / "map.yaml")
        i, j = grid.spec.world_to_grid(np.array([box]))[0]
        assert grid.data[int(j), int(i)] == 100, extra
