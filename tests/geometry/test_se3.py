import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from hapose.geometry import (
    change_frame,
    compose,
    consecutive_relative,
    from_kitti_rows,
    inverse,
    is_rigid,
    make_se3,
    relative_to_first,
    rotation_about_axis,
    to_kitti_rows,
)

finite = st.floats(-10, 10, allow_nan=False, allow_infinity=False)
vec3 = arrays(np.float64, (3,), elements=finite)


def se3_from(axis, angle, t):
    return make_se3(rotation_about_axis(axis, angle), t)


se3 = st.builds(se3_from, vec3, st.floats(-np.pi, np.pi), vec3)


@given(se3)
def test_inverse_undoes_transform(T):
    np.testing.assert_allclose(inverse(T) @ T, np.eye(4), atol=1e-9)
    np.testing.assert_allclose(inverse(T), np.linalg.inv(T), atol=1e-9)


@given(se3, se3, se3)
def test_compose_chains_left_to_right(A, B, C):
    np.testing.assert_allclose(compose(A, B, C), A @ B @ C, atol=1e-9)


@given(st.lists(se3, min_size=2, max_size=6))
def test_relative_poses_rebuild_trajectory(poses):
    T_world_i = np.stack(poses)
    rel = consecutive_relative(T_world_i)
    assert rel.shape == (len(poses) - 1, 4, 4)
    anchored = relative_to_first(T_world_i)
    np.testing.assert_allclose(anchored[0], np.eye(4), atol=1e-9)
    chained = [np.eye(4)]
    for r in rel:
        chained.append(chained[-1] @ r)
    np.testing.assert_allclose(np.stack(chained), anchored, atol=1e-7)


@given(se3, se3)
def test_change_frame_is_conjugation(P, Tr):
    np.testing.assert_allclose(change_frame(P, Tr), np.linalg.inv(Tr) @ P @ Tr, atol=1e-7)


@given(st.lists(se3, min_size=1, max_size=4))
def test_kitti_rows_round_trip(poses):
    T = np.stack(poses)
    rows = to_kitti_rows(T)
    assert rows.shape == (len(poses), 12)
    np.testing.assert_array_equal(from_kitti_rows(rows), T)


@given(vec3, st.floats(-np.pi, np.pi))
def test_rotation_about_axis_is_rotation(axis, angle):
    R = rotation_about_axis(axis, angle)
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-9)
    assert np.linalg.det(R) == pytest.approx(1.0)
    if np.linalg.norm(axis) > 1e-6:
        np.testing.assert_allclose(R @ axis, axis, atol=1e-9)


def test_rotation_about_z_by_90_deg_maps_x_to_y():
    R = rotation_about_axis(np.array([0.0, 0.0, 2.0]), np.pi / 2)
    np.testing.assert_allclose(R @ [1.0, 0, 0], [0, 1.0, 0], atol=1e-12)


def test_rotation_about_a_tiny_axis_stays_orthonormal():
    # hypothesis found it: the squared norm of a 2.5e-161 axis is a denormal, and normalising by
    # its square root left the axis 3e-4 off unit length
    R = rotation_about_axis(np.array([2.46701924e-161, 0.0, 0.0]), 1.0)
    np.testing.assert_allclose(
        R, [[1, 0, 0], [0, np.cos(1.0), -np.sin(1.0)], [0, np.sin(1.0), np.cos(1.0)]], atol=1e-15
    )


def test_is_rigid_rejects_scaled_reflected_and_bad_last_row():
    T = make_se3(np.eye(3), [1.0, 2.0, 3.0])
    bad_scale = T.copy()
    bad_scale[:3, :3] *= 1.01
    reflect = T.copy()
    reflect[0, 0] = -1
    last = T.copy()
    last[3, 0] = 0.5
    nan = T.copy()
    nan[0, 3] = np.nan
    assert is_rigid(np.stack([T, bad_scale, reflect, last, nan])).tolist() == [True, False, False, False, False]


def test_nearest_rigid_projects_onto_se3():
    from scipy.spatial.transform import Rotation

    from hapose.geometry import nearest_rigid

    rng = np.random.default_rng(3)
    R = Rotation.from_rotvec(rng.normal(0, 0.5, (20, 3))).as_matrix()
    T = make_se3(R, rng.normal(0, 5, (20, 3)))
    np.testing.assert_allclose(nearest_rigid(T), T, atol=1e-12)  # rigid ones stay
    off = T.copy()
    off[:, :3, :3] *= 1 - 2e-5  # as Open3D's ICP returns them: a scale off by 2e-5
    off[:, 0, 1] += 1e-5  # and a shear
    got = nearest_rigid(off)
    assert is_rigid(got, atol=1e-12).all()
    np.testing.assert_allclose(got[:, :3, :3], R, atol=2e-5)
    np.testing.assert_array_equal(got[:, :3, 3], off[:, :3, 3])
    flip = np.eye(4)
    flip[2, 2] = -1  # a reflection has no rotation above it: the nearest is the identity's neighbour
    assert np.linalg.det(nearest_rigid(flip)[:3, :3]) == pytest.approx(1.0)


def test_rigid_problem_names_what_is_wrong():
    from hapose.geometry import rigid_problem

    T = np.eye(4)
    assert rigid_problem(T) == ""
    assert rigid_problem(np.diag([1.0, 1.0, -1.0, 1.0])) == "a reflection: its rotation part has determinant -1"
    assert rigid_problem(np.diag([1.0, 2.0, 1.0, 1.0])) == "rotation not orthonormal"
    last = T.copy()
    last[3, 0] = 0.5
    assert rigid_problem(last) == "last row not 0 0 0 1"
    assert rigid_problem(np.full((4, 4), np.nan)) == "non-finite values"
