"""Umeyama alignment recovers known transforms; anchored APE is invariant to rigid motions."""

from __future__ import annotations

import numpy as np
import pytest
from drives import chain, random_se3
from hypothesis import given, settings
from hypothesis import strategies as st

from hapose.eval import align_origin, align_umeyama, ape_errors, umeyama_alignment, window_ape
from hapose.geometry import make_se3, rotation_about_axis


def test_umeyama_recovers_a_known_rigid_transform(rng):
    x = rng.normal(size=(200, 3)) * 20
    T = random_se3(rng)
    y = x @ T[:3, :3].T + T[:3, 3]
    R, t, s = umeyama_alignment(x, y)
    np.testing.assert_allclose(R, T[:3, :3], atol=1e-10)
    np.testing.assert_allclose(t, T[:3, 3], atol=1e-9)
    assert s == 1.0
    assert np.linalg.det(R) == pytest.approx(1.0)


def test_umeyama_recovers_a_known_similarity(rng):
    x = rng.normal(size=(100, 3))
    T = random_se3(rng)
    y = 2.5 * x @ T[:3, :3].T + T[:3, 3]
    R, t, s = umeyama_alignment(x, y, with_scale=True)
    assert s == pytest.approx(2.5)
    np.testing.assert_allclose(R, T[:3, :3], atol=1e-10)
    np.testing.assert_allclose(t, T[:3, 3], atol=1e-9)


def test_umeyama_least_squares_with_noise(rng):
    x = rng.normal(size=(500, 3)) * 10
    T = random_se3(rng)
    y = x @ T[:3, :3].T + T[:3, 3] + rng.normal(size=x.shape) * 0.01
    R, t, _ = umeyama_alignment(x, y)
    resid = np.linalg.norm(y - (x @ R.T + t), axis=1)
    # The true transform can only be worse in least squares.
    resid_true = np.linalg.norm(y - (x @ T[:3, :3].T + T[:3, 3]), axis=1)
    assert np.sum(resid**2) <= np.sum(resid_true**2) + 1e-12


def test_umeyama_refuses_collinear_points():
    x = np.outer(np.arange(10.0), [0.0, 0.0, 1.0])
    with pytest.raises(ValueError, match="fewer than two directions"):
        umeyama_alignment(x, x + 1.0)


def test_align_umeyama_undoes_a_rigid_motion_of_the_estimate(rng):
    gt = chain(100, step_m=1.0, yaw_rad=0.03)
    T = random_se3(rng)
    est_aligned, T_found = align_umeyama(T @ gt, gt)
    np.testing.assert_allclose(T_found @ T, np.eye(4), atol=1e-9)
    t, r = ape_errors(est_aligned, gt)
    assert t.max() < 1e-9 and r.max() < 1e-6


angles = st.floats(-np.pi, np.pi, allow_nan=False)
coords = st.floats(-100, 100, allow_nan=False)


@settings(max_examples=40, deadline=None)
@given(
    axis=st.tuples(coords, coords, coords),
    angle=angles,
    trans=st.tuples(coords, coords, coords),
    seed=st.integers(0, 2**16),
)
def test_anchored_and_window_ape_are_invariant_to_a_common_rigid_motion(axis, angle, trans, seed):
    rng = np.random.default_rng(seed)
    gt = chain(30, step_m=1.0, yaw_rad=0.05)
    noise = np.stack([random_se3(rng, scale=0.1) for _ in range(30)])
    est = chain(30, step_m=1.05, yaw_rad=0.04) @ np.stack(
        [make_se3(rotation_about_axis(n[:3, 0], 0.01), n[:3, 3]) for n in noise]
    )
    T = make_se3(rotation_about_axis(np.array(axis), np.array(angle)), np.array(trans))
    t0, r0 = ape_errors(align_origin(est, gt), gt)
    t1, r1 = ape_errors(align_origin(T @ est, T @ gt), T @ gt)
    np.testing.assert_allclose(t1, t0, atol=1e-9)
    np.testing.assert_allclose(r1, r0, atol=1e-7)
    w0 = window_ape(est[5:15], gt[5:15])
    w1 = window_ape(T @ est[5:15], T @ gt[5:15])
    np.testing.assert_allclose(w1, w0, atol=1e-7)
