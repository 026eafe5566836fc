"""The loss pins its conventions: relative poses are scan j in scan i's frame, MSE over x y z."""

import numpy as np
import pytest
import torch

from hapose.geometry import make_se3, rotation_about_axis
from hapose.model.loss import LossConfig, pair_indices, pose_loss, relative_poses


def se3(axis, angle, t):
    return torch.tensor(make_se3(rotation_about_axis(np.asarray(axis, float), angle), t), dtype=torch.float64)


def window(*poses):
    return torch.stack(poses).unsqueeze(0)


def test_relative_pose_is_scan_j_in_scan_i_frame():
    T12 = se3([0, 0, 1], np.pi / 2, [1.0, 0, 0])
    T13 = se3([0, 0, 1], np.pi / 2, [1.0, 1.0, 0])
    R, t = relative_poses(window(torch.eye(4, dtype=torch.float64), T12, T13), *pair_indices(3))
    # Pairs (0,1), (0,2), (1,2). Scan 3 sits 1 m along the first frame's y axis from scan 2,
    # whose 90 deg yaw turned its own x axis onto that y axis: 1 m straight ahead of scan 2.
    np.testing.assert_allclose(t[0, 2].numpy(), [1.0, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(R[0, 2].numpy(), np.eye(3), atol=1e-12)
    np.testing.assert_allclose(t[0, 0].numpy(), [1.0, 0.0, 0.0], atol=1e-12)
    ref = np.linalg.inv(T12.numpy()) @ T13.numpy()
    np.testing.assert_allclose(t[0, 2].numpy(), ref[:3, 3], atol=1e-12)


def test_pairs():
    assert [p.tolist() for p in pair_indices(4)] == [[0, 0, 0, 1, 1, 2], [1, 2, 3, 2, 3, 3]]
    assert [p.tolist() for p in pair_indices(4, "consecutive")] == [[0, 1, 2], [1, 2, 3]]


def test_zero_for_the_truth_with_finite_gradients():
    gt = window(
        torch.eye(4, dtype=torch.float64), se3([0, 0, 1], 0.2, [1.0, 0.1, 0]), se3([0, 1, 0], 0.1, [2.0, 0.3, 0.1])
    )
    pred = gt.clone().requires_grad_(True)
    loss, parts = pose_loss(pred, gt)
    assert parts["translation"] == pytest.approx(0.0, abs=1e-12)
    assert parts["rotation"] == pytest.approx(0.0, abs=3e-3)  # the clamping floor: asin(1 - 1e-6)... ~ 0
    loss.backward()
    assert torch.isfinite(pred.grad).all()


def test_translation_error_is_mse_over_xyz():
    gt = window(torch.eye(4), se3([0, 0, 1], 0.0, [1.0, 0, 0]).float())
    pred = window(torch.eye(4), se3([0, 0, 1], 0.0, [1.1, 0, 0]).float())
    loss, parts = pose_loss(pred, gt, LossConfig(clamping=1.0))
    assert parts["translation"] == pytest.approx(0.01 / 3, rel=1e-4)
    assert parts["rotation"] == pytest.approx(0.0, abs=1e-3)


def test_rotation_error_is_the_geodesic_angle_and_weights_apply():
    gt = window(torch.eye(4), torch.eye(4))
    pred = window(torch.eye(4), se3([0, 0, 1], 0.1, [0, 0, 0]).float())
    loss, parts = pose_loss(pred, gt, LossConfig(alpha=1.0, beta=2.0, clamping=1.0))
    assert parts["rotation"] == pytest.approx(0.1, rel=1e-4)
    assert float(loss) == pytest.approx(0.2, rel=1e-4)


def test_all_pairs_see_an_error_that_consecutive_pairs_share_out():
    # A rotation error of scan 2 alone shows in pairs (1,2) and (2,3) but not in (1,3).
    gt = window(torch.eye(4), torch.eye(4), torch.eye(4))
    pred = window(torch.eye(4), se3([1, 0, 0], 0.3, [0, 0, 0]).float(), torch.eye(4))
    _, all_parts = pose_loss(pred, gt, LossConfig(clamping=1.0))
    _, cons = pose_loss(pred, gt, LossConfig(pairs="consecutive", clamping=1.0))
    assert all_parts["rotation"] == pytest.approx(0.2, rel=1e-3)  # (0.3 + 0.3 + 0) / 3
    assert cons["rotation"] == pytest.approx(0.3, rel=1e-3)
