"""The simulated ego drive: speeds, stops, turns, slopes, and its seeds."""

from __future__ import annotations

import numpy as np
import pytest

from hapose.datasets import sim
from hapose.geometry import is_rigid


def test_trajectory_is_kitti_like():
    """A 2000-scan drive (trajectory only): speeds, stops, turns, gentle slopes, small roll/pitch."""
    _, terrain, traj = sim.sequence_trajectory(0, "00", 2000)
    v = traj.speed
    assert v.min() >= 0.0 and v.max() <= sim.MAX_SPEED
    assert v.max() > 9.0 and np.any(v < 0.05)  # cruising and stopping
    acc = np.diff(v) / sim.SCAN_PERIOD
    assert np.abs(acc).max() <= 3.0  # braking at 2.5 m/s^2, then the last 5 cm/s of a halt
    yaw_rate = np.degrees(traj.yaw_rate)
    assert np.abs(yaw_rate).max() > 15.0 and np.mean(np.abs(yaw_rate) < 0.5) > 0.5  # turns, mostly straight
    R = traj.T_world_velo[:, :3, :3]
    tilt = np.degrees(np.arccos(np.clip(R[:, 2, 2], -1, 1)))  # angle of the LiDAR z axis from vertical
    assert tilt.max() < 4.0 and tilt.max() > 0.1
    z = traj.T_world_velo[:, 2, 3]
    assert np.ptp(z) > 0.5  # the road goes up and down
    steps = np.linalg.norm(np.diff(traj.T_world_velo[:, :3, 3], axis=0), axis=1)
    assert steps.max() <= sim.MAX_SPEED * sim.SCAN_PERIOD + 1e-6
    np.testing.assert_array_equal(traj.poses_velo[0], np.eye(4))
    assert is_rigid(traj.poses_velo, atol=1e-9).all()


def test_seeds_and_sequences_give_different_drives():
    _, _, a = sim.sequence_trajectory(0, "00", 300)
    _, _, a2 = sim.sequence_trajectory(0, "00", 300)
    _, _, b = sim.sequence_trajectory(1, "00", 300)
    _, _, c = sim.sequence_trajectory(0, "01", 300)
    np.testing.assert_array_equal(a.T_world_velo, a2.T_world_velo)
    assert not np.allclose(a.poses_velo[-1], b.poses_velo[-1], atol=1.0)
    assert not np.allclose(a.poses_velo[-1], c.poses_velo[-1], atol=1.0)


# (seed, sequence, frames): metres driven, the last LiDAR position (world), the sum of the speeds
BEFORE_REVISITS = [
    ((0, "00", 300), 323.7644977853497, (268.71432907787795, -39.85257034315595, 1.3506156258176099), 3247.64076370378),
    ((7, "03", 2000), 1493.322071208012, (-359.3323800504396, -250.9593206473617, -0.69787589574865), 14936.9766188993),
    ((28, "00", 30), 22.84207258935688, (11.222443957029133, -17.373165143741765, 1.594632876514701), 236.189066993745),
]


@pytest.mark.parametrize("args, length, last, speed_sum", BEFORE_REVISITS)
def test_a_drive_without_revisits_is_the_drive_it_always_was(args, length, last, speed_sum):
    """The figures the simulator gave before revisits existed (``revisits=0`` draws as it did)."""
    _, _, traj = sim.sequence_trajectory(*args)
    assert traj.length == pytest.approx(length, rel=1e-12)
    np.testing.assert_allclose(traj.T_world_velo[-1, :3, 3], last, rtol=1e-12)
    assert traj.speed.sum() == pytest.approx(speed_sum, rel=1e-12)
    assert traj.revisits == () and traj.revisit_frames == 0
