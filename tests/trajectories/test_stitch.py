"""The LiDAR <-> KITTI camera conversion shared by prediction and the baselines."""

from __future__ import annotations

import numpy as np
from drives import random_se3

from hapose.geometry import change_frame, relative_to_first
from hapose.trajectories import kitti_camera_to_velo, velo_to_kitti_camera


def test_round_trip_and_convention():
    rng = np.random.default_rng(3)
    Tr = random_se3(rng, scale=0.3)
    T_velo = np.stack([random_se3(rng) for _ in range(6)])
    T_cam = velo_to_kitti_camera(T_velo, Tr)
    assert np.array_equal(T_cam[0], np.eye(4))
    # Line i of a KITTI file: T_cam0_0_cam0_i = Tr @ T_velo0_veloi @ inv(Tr).
    rel = relative_to_first(T_velo)
    assert np.allclose(T_cam[3], Tr @ rel[3] @ np.linalg.inv(Tr))
    # ... and the datasets reader's conversion of GT back to the LiDAR frame inverts it.
    assert np.allclose(relative_to_first(change_frame(T_cam, Tr)), rel)
    assert np.allclose(kitti_camera_to_velo(T_cam, Tr), rel)
