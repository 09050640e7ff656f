"""TransformBuffer: chains, inverses, interpolation, and clear errors."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cloud2grid.ros.tf import TransformBuffer, TransformLookupError


def _yaw_q(yaw: float) -> tuple[float, float, float, float]:
    return (0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2))


def test_static_chain_and_inverse() -> None:
    tf = TransformBuffer()
    tf.add("base_link", "lidar", (1.0, 0.0, 2.0), _yaw_q(math.pi / 2), static=True)
    tf.add("map", "odom", (10.0, 0.0, 0.0), (0, 0, 0, 1), static=True)
    tf.add("odom", "base_link", (0.0, 5.0, 0.0), (0, 0, 0, 1), static=True)
    m = tf.lookup("map", "lidar", 0)
    p = m @ np.array([1.0, 0.0, 0.0, 1.0])  # lidar x axis points along base y
    np.testing.assert_allclose(p[:3], [11.0, 6.0, 2.0], atol=1e-12)
    back = tf.lookup("lidar", "map", 0) @ p
    np.testing.assert_allclose(back[:3], [1.0, 0.0, 0.0], atol=1e-12)


def test_dynamic_interpolation_and_tolerance() -> None:
    tf = TransformBuffer(tolerance_ns=10)
    tf.add("odom", "base", (0, 0, 0), _yaw_q(0.0), 1000)
    tf.add("odom", "base", (2, 0, 0), _yaw_q(math.pi / 2), 3000)
    m = tf.lookup("odom", "base", 2000)
    np.testing.assert_allclose(m[:3, 3], [1, 0, 0])
    np.testing.assert_allclose(math.atan2(m[1, 0], m[0, 0]), math.pi / 4)
    np.testing.assert_allclose(tf.lookup("odom", "base", 3005)[:3, 3], [2, 0, 0])  # within tolerance
    with pytest.raises(TransformLookupError, match=r"'base' to 'odom' at t = 0\.000 s.*no sample within"):
        tf.lookup("odom", "base", 5000 - 4990)


def test_unknown_and_disconnected_frames_name_both() -> None:
    tf = TransformBuffer()
    tf.add("map", "odom", (0, 0, 0), (0, 0, 0, 1), static=True)
    tf.add("base", "lidar", (0, 0, 0), (0, 0, 0, 1), static=True)
    with pytest.raises(TransformLookupError, match=r"from 'camera' to 'map': frame 'camera' is not in /tf"):
        tf.lookup("map", "camera", 0)
    with pytest.raises(TransformLookupError, match=r"from 'lidar' to 'map': the frames are not connected"):
        tf.lookup("map", "lidar", 0)
    np.testing.assert_array_equal(tf.lookup("/map", "map", 0), np.eye(4))


def test_prune_keeps_the_sample_before_the_cut_and_static_links() -> None:
    tf = TransformBuffer(tolerance_ns=0)
    tf.add("base", "lidar", (0, 0, 1), (0, 0, 0, 1), static=True)
    for k in range(10):
        tf.add("odom", "base", (float(k), 0, 0), (0, 0, 0, 1), k * 100)
    tf.prune(550)
    np.testing.assert_allclose(tf.lookup("odom", "lidar", 550)[:3, 3], [5.5, 0, 1])  # 500 and 600 kept
    with pytest.raises(TransformLookupError, match="no sample within"):
        tf.lookup("odom", "base", 400)  # pruned
