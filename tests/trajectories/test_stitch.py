"""Window layout, stitching (chain and pose graph), missing scans and the LiDAR <-> KITTI camera
conversion shared by prediction and the baselines."""

from __future__ import annotations

import numpy as np
import pytest
from drives import random_se3

from hapose.datasets import open_kitti
from hapose.geometry import change_frame, make_se3, relative_to_first, rotation_about_axis
from hapose.trajectories import (
    assemble_trajectory,
    interpolate_missing,
    kitti_camera_to_velo,
    read_kitti_poses,
    stitch_chain,
    stitch_graph,
    velo_to_kitti_camera,
    window_starts,
)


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


def drive(n, seed=0):
    """A curving trajectory ``(n, 4, 4)``, first pose identity."""
    rng = np.random.default_rng(seed)
    T = [np.eye(4)]
    for _ in range(n - 1):
        step = make_se3(
            rotation_about_axis(np.array([0, 0, 1.0]), rng.uniform(-0.05, 0.05)),
            [rng.uniform(0.5, 1.5), rng.normal(0, 0.05), 0],
        )
        T.append(T[-1] @ step)
    return np.stack(T)


def windows_of(T, starts, w, noise=0.0, seed=0):
    rng = np.random.default_rng(seed)
    out = []
    for s in starts:
        P = np.linalg.inv(T[s]) @ T[s : s + w]
        if noise:
            for k in range(1, len(P)):
                P[k] = P[k] @ make_se3(
                    rotation_about_axis(rng.normal(size=3), rng.normal(0, noise / 10)), rng.normal(0, noise, 3)
                )
        out.append(P)
    return out


def test_window_starts_cover_every_scan():
    assert window_starts(25, 10, 9) == [0, 9, 15]
    assert window_starts(19, 10, 9) == [0, 9]
    assert window_starts(7, 10, 9) == [0]
    assert window_starts(12, 4, 2) == [0, 2, 4, 6, 8]
    for F, w, s in [(100, 10, 9), (57, 10, 5), (33, 5, 1)]:
        st = window_starts(F, w, s)
        assert st[0] == 0 and st[-1] + w == F
        assert all(b - a <= s for a, b in zip(st, st[1:]))


@pytest.mark.parametrize("stitch", [stitch_chain, stitch_graph])
def test_exact_windows_rebuild_the_trajectory(stitch):
    T = drive(40)
    starts = window_starts(40, 10, 4)
    np.testing.assert_allclose(stitch(40, starts, windows_of(T, starts, 10)), T, atol=1e-6)


def test_graph_fusion_of_overlapping_noisy_windows_drifts_less_than_chaining():
    T = drive(200, seed=1)
    starts = window_starts(200, 10, 3)
    noisy = windows_of(T, starts, 10, noise=0.05, seed=2)
    chain = stitch_chain(200, starts, noisy)
    graph = stitch_graph(200, starts, noisy)
    err_chain = np.linalg.norm(chain[:, :3, 3] - T[:, :3, 3], axis=1)
    err_graph = np.linalg.norm(graph[:, :3, 3] - T[:, :3, 3], axis=1)
    assert np.sqrt(np.mean(err_graph**2)) < np.sqrt(np.mean(err_chain**2))


def test_interpolation_of_missing_scans():
    T = drive(5)
    valid = np.array([True, True, False, True, True])
    times = np.arange(5) * 0.1
    holes = T.copy()
    holes[2] = np.nan
    filled = interpolate_missing(holes, valid, times)
    np.testing.assert_allclose(filled[2, :3, 3], (T[1, :3, 3] + T[3, :3, 3]) / 2, atol=1e-9)
    np.testing.assert_array_equal(filled[valid], T[valid])


@pytest.mark.kitti
def test_gt_windows_give_back_kittis_own_camera_poses(kitti_sample):
    """With exact window outputs, the written trajectory is KITTI's poses/XX.txt: frames and
    directions of the camera conversion are right."""
    seq = open_kitti(kitti_sample, "00")[0]
    F = len(seq)
    starts = window_starts(F, 4, 3)
    T_cam = assemble_trajectory(
        windows_of(seq.poses_velo, starts, 4), starts, np.ones(F, bool), seq.timestamps, seq.T_cam0_velo
    )
    gt = read_kitti_poses(kitti_sample / "poses" / "00.txt")
    np.testing.assert_allclose(T_cam, np.linalg.inv(gt[0]) @ gt, atol=1e-6)
    assert np.array_equal(T_cam[0], np.eye(4))
