"""Point-to-plane ICP of one pair (hapose.registration.icp): a cloud of planes and its moved copy give
back the known motion, each of the checks refuses what it should, and the information matrix sees
what the scene constrains. Then the same on two scans of the synthetic street (street.py)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from street import drive, pose_errors

from hapose.geometry import inverse, make_se3
from hapose.registration.icp import PairResult, correction_size, plane_information, register_pair, to_cloud

#: The motion the moved copy is taken at: ``T_i_j``, scan j's pose in scan i's frame.
T_TRUE = make_se3(Rotation.from_rotvec([0.01, -0.02, 0.05]).as_matrix(), [0.3, -0.2, 0.05])

ICP = {"max_distance": 1.0, "max_iterations": 50, "min_fitness": 0.3, "max_correction": (2.0, 0.3)}


def _room(rng: np.random.Generator) -> np.ndarray:
    """Rows ``(N, 6)`` x y z nx ny nz of 4,200 points on planes: the floor, four walls of a
    12 x 8 x 4 m room and two boxes on the floor, every direction of motion constrained."""
    parts = []

    def plane(origin, u, v, n):
        a, b = rng.uniform(0, 1, (2, n))
        pts = np.asarray(origin, float) + a[:, None] * np.asarray(u, float) + b[:, None] * np.asarray(v, float)
        normal = np.cross(u, v).astype(float)
        parts.append(np.hstack([pts, np.tile(normal / np.linalg.norm(normal), (n, 1))]))

    plane([-6, -4, 0], [12, 0, 0], [0, 8, 0], 1000)  # floor
    plane([-6, -4, 0], [0, 8, 0], [0, 0, 4], 500)  # the walls
    plane([6, -4, 0], [0, 0, 4], [0, 8, 0], 500)
    plane([-6, -4, 0], [0, 0, 4], [12, 0, 0], 700)
    plane([-6, 4, 0], [12, 0, 0], [0, 0, 4], 700)
    plane([1, 1, 1.2], [2, 0, 0], [0, 1, 0], 200)  # a box's top and two of its sides
    plane([1, 1, 0], [0, 0, 1.2], [2, 0, 0], 150)
    plane([3, 1, 0], [0, 0, 1.2], [0, 1, 0], 150)
    plane([-3, -2, 0.8], [1, 0, 0], [0, 1.5, 0], 150)  # a lower box's top and a side
    plane([-3, -2, 0], [0, 1.5, 0], [0, 0, 0.8], 150)
    return np.concatenate(parts)


def _moved(rows: np.ndarray, T_i_j: np.ndarray) -> np.ndarray:
    """The rows of frame i seen from frame j: ``inv(T_i_j)`` applied to points and normals."""
    T_j_i = inverse(T_i_j)
    return np.hstack([rows[:, :3] @ T_j_i[:3, :3].T + T_j_i[:3, 3], rows[:, 3:6] @ T_j_i[:3, :3].T])


@pytest.fixture(scope="module")
def room():
    rows = _room(np.random.default_rng(0))
    return rows, _moved(rows, T_TRUE)


def _register(target: np.ndarray, source: np.ndarray, guess: np.ndarray, **kw) -> PairResult:
    return register_pair(2, 5, to_cloud(target), to_cloud(source), guess, **{**ICP, **kw})


def test_icp_recovers_a_known_motion_to_a_millimetre(room):
    target, source = room
    r = _register(target, source, np.eye(4))
    assert r.accepted
    t_err, r_err = pose_errors(r.T_i_j[None], T_TRUE[None])
    assert t_err < 1e-3 and r_err < 1e-4, (t_err, r_err)
    # a copy: every point of j finds its twin in i
    assert r.fitness == pytest.approx(1.0) and r.correspondences == len(source)
    assert r.rmse < 1e-3
    assert (r.i, r.j) == (2, 5)
    np.testing.assert_array_equal(r.init_T_i_j, np.eye(4))
    assert r.seconds > 0
    # rigid, as the pose graph needs it
    np.testing.assert_allclose(r.T_i_j[:3, :3].T @ r.T_i_j[:3, :3], np.eye(3), atol=1e-12)


def test_the_information_matrix_is_symmetric_positive_definite(room):
    target, source = room
    r = _register(target, source, np.eye(4))
    info = r.information
    assert info.shape == (6, 6)
    np.testing.assert_allclose(info, info.T, atol=1e-12)
    assert np.linalg.eigvalsh(info).min() > 1e-3
    # the information of the matched points of the target, per correspondence (frame i)
    np.testing.assert_allclose(info, plane_information(target[:, :3], target[:, 3:6]), rtol=1e-6)


def test_a_pair_below_min_fitness_is_not_accepted(room):
    target, source = room
    # as many points again 50 m away, beyond any correspondence: half of scan j matches
    far = source + np.r_[50.0, 0, 0, 0, 0, 0]
    half = np.concatenate([source, far])
    low = _register(target, half, T_TRUE, min_fitness=0.6)
    assert low.fitness == pytest.approx(0.5) and low.correspondences == len(source)
    assert not low.accepted
    # the same pair with a lower bar: accepted, and the same pose
    ok = _register(target, half, T_TRUE, min_fitness=0.4)
    assert ok.accepted
    np.testing.assert_allclose(low.T_i_j, ok.T_i_j)
    assert pose_errors(low.T_i_j[None], T_TRUE[None])[0] < 1e-3


def test_a_pair_of_too_few_points_is_not_accepted(room):
    target, source = room
    few = source[np.random.default_rng(1).choice(len(source), 30, replace=False)]
    # all 30 points match (fitness 1), but 30 correspondences are too few to trust
    r = _register(target, few, T_TRUE, min_correspondences=31)
    assert r.fitness == pytest.approx(1.0) and r.correspondences == 30
    assert not r.accepted
    assert _register(target, few, T_TRUE, min_correspondences=30).accepted


@pytest.mark.parametrize(
    ("offset", "cap", "accepted"),
    [
        (make_se3(np.eye(3), [0.3, 0, 0]), (0.25, 0.3), False),  # 0.3 m from the guess, a cap of 0.25 m
        (make_se3(np.eye(3), [0.3, 0, 0]), (0.35, 0.3), True),
        (make_se3(Rotation.from_rotvec([0, 0, 0.04]).as_matrix(), [0, 0, 0]), (2.0, 0.03), False),  # 0.04 rad
        (make_se3(Rotation.from_rotvec([0, 0, 0.04]).as_matrix(), [0, 0, 0]), (2.0, 0.05), True),
    ],
)
def test_a_correction_above_the_limit_is_not_accepted(room, offset, cap, accepted):
    target, source = room
    guess = T_TRUE @ offset
    r = _register(target, source, guess, max_correction=cap)
    assert r.accepted is accepted
    # refused or not, ICP found the right pose: the correction is the guess's error
    assert pose_errors(r.T_i_j[None], T_TRUE[None])[0] < 1e-3
    dt, dr = correction_size(guess, r.T_i_j)
    want_dt, want_dr = np.linalg.norm(offset[:3, 3]), Rotation.from_matrix(offset[:3, :3]).magnitude()
    assert dt == pytest.approx(want_dt, abs=1e-3) and dr == pytest.approx(want_dr, abs=1e-4)


def test_correction_size_of_known_poses():
    A = make_se3(Rotation.from_rotvec([0.1, 0.2, -0.3]).as_matrix(), [1.0, 2.0, 3.0])
    D = make_se3(Rotation.from_rotvec([0.0, 0.3, 0.0]).as_matrix(), [3.0, 0.0, 4.0])
    dt, dr = correction_size(A, A @ D)
    assert dt == pytest.approx(5.0) and dr == pytest.approx(0.3)
    assert correction_size(A, A) == pytest.approx((0.0, 0.0), abs=1e-7)


def test_plane_information_of_a_floor_leaves_its_free_directions_at_zero():
    """A floor (z = 0, normal +z) says nothing of a slide along x or y or a turn about z."""
    rng = np.random.default_rng(2)
    pts = np.c_[rng.uniform(-5, 5, (400, 2)), np.zeros(400)]
    info = plane_information(pts, np.tile([0.0, 0, 1], (400, 1)))
    free = np.zeros((6, 3))
    free[2, 0] = free[3, 1] = free[4, 2] = 1  # (rotation about z, translation x, translation y)
    np.testing.assert_allclose(info @ free, 0, atol=1e-12)
    # what it does constrain: the height (J = [q x n, n] = [qy, -qx, 0, 0, 0, 1], so exactly 1)
    # and the tilts
    assert info[5, 5] == pytest.approx(1.0)
    assert np.linalg.matrix_rank(info, tol=1e-9) == 3
    np.testing.assert_array_equal(plane_information(np.zeros((0, 3)), np.zeros((0, 3))), np.zeros((6, 6)))


def test_to_cloud_needs_normals():
    with pytest.raises(ValueError, match=r"x y z nx ny nz, got shape \(5, 3\)"):
        to_cloud(np.zeros((5, 3)))
    pcd = to_cloud(np.arange(14, dtype=np.float32).reshape(2, 7))
    np.testing.assert_array_equal(np.asarray(pcd.points), [[0, 1, 2], [7, 8, 9]])
    np.testing.assert_array_equal(np.asarray(pcd.normals), [[3, 4, 5], [10, 11, 12]])


# --- two scans of the synthetic street: noisy points, partial overlap


@pytest.fixture(scope="module")
def window():
    rng = np.random.default_rng(7)
    poses, scans = drive(10, rng)
    return poses, scans


def test_icp_pair_recovers_the_step(window):
    poses, scans = window
    truth = inverse(poses[3]) @ poses[4]
    guess = truth @ make_se3(Rotation.from_rotvec([0.0, 0.0, 0.03]).as_matrix(), [0.4, -0.3, 0.1])
    r = register_pair(3, 4, to_cloud(scans[3]), to_cloud(scans[4]), guess, max_distance=1.0, max_iterations=30,
                      min_fitness=0.3, max_correction=(2.0, 0.2))
    assert r.accepted and r.fitness > 0.8
    t_err, r_err = pose_errors(r.T_i_j[None], truth[None])
    assert t_err < 0.02 and r_err < 0.002
    assert r.information.shape == (6, 6) and np.all(np.linalg.eigvalsh(r.information) > 0)


def test_icp_pair_far_from_its_guess_is_not_accepted(window):
    poses, scans = window
    truth = inverse(poses[3]) @ poses[4]
    # the guess 0.6 m off, but a correction cap of 0.3 m: the correct answer is refused
    guess = truth @ make_se3(np.eye(3), [0.6, 0.0, 0.0])
    r = register_pair(3, 4, to_cloud(scans[3]), to_cloud(scans[4]), guess, max_distance=1.0, max_iterations=30,
                      min_fitness=0.3, max_correction=(0.3, 0.2))
    assert not r.accepted
