"""Refinement on a synthetic street: ICP from a perturbed start recovers the known poses, the pose
graph fuses the pairs, and bad settings are refused."""

from __future__ import annotations

import numpy as np
import pytest
from pydantic import ValidationError
from scipy.spatial.transform import Rotation

from hapose.geometry import inverse, is_rigid, make_se3
from hapose.registration.icp import register_pair, to_cloud
from hapose.registration.pose_graph import PoseEdge, optimize_pose_graph
from hapose.registration.refine import RefineConfig, refine_trajectory


def _street(rng: np.random.Generator) -> np.ndarray:
    """World points with normals ``(N, 6)``: two facades with recesses, poles and boxes along a
    90 m street, so every direction of motion is constrained (no ground: the store removes it)."""
    parts = []

    def plane(origin, u, v, normal, n):
        a, b = rng.uniform(0, 1, (2, n))
        pts = origin + a[:, None] * u + b[:, None] * v
        parts.append(np.hstack([pts, np.tile(normal, (n, 1))]))

    for x0 in range(-10, 90, 10):
        depth = rng.uniform(0, 2)
        for side in (-1, 1):
            y = side * (8 + depth)
            plane(np.array([x0, y, 0]), np.array([7, 0, 0]), np.array([0, 0, rng.uniform(4, 12)]),
                  np.array([0, -side, 0.0]), 500)
            plane(np.array([x0 + 7, side * 8, 0]), np.array([0, side * depth, 0]), np.array([0, 0, 6]),
                  np.array([-1.0, 0, 0]), 100)
        for _ in range(2):  # poles: cylinders
            c = np.array([rng.uniform(x0, x0 + 10), rng.choice([-6.0, 6.0]), 0])
            th, z = rng.uniform(0, 2 * np.pi, 150), rng.uniform(0, 5, 150)
            nrm = np.stack([np.cos(th), np.sin(th), np.zeros_like(th)], 1)
            parts.append(np.hstack([c + 0.2 * nrm + np.stack([0 * z, 0 * z, z], 1), nrm]))
        box = np.array([rng.uniform(x0, x0 + 10), rng.uniform(-4, 4), 0.0])
        plane(box + [0, 0, 1.5], np.array([2, 0, 0]), np.array([0, 1.5, 0]), np.array([0, 0, 1.0]), 150)
        plane(box, np.array([2, 0, 0]), np.array([0, 0, 1.5]), np.array([0, -1.0, 0]), 150)
    return np.concatenate(parts)


def _drive(num: int, rng: np.random.Generator, step: float = 1.5, yaw: float = 0.01):
    """True poses ``T_world_k`` along the street and each scan's rows in its own frame."""
    world = _street(rng)
    poses = [np.eye(4)]
    for k in range(1, num):
        S = make_se3(Rotation.from_euler("zyx", [yaw, 0.002 * np.sin(k), 0.0]).as_matrix(), [step, 0.05 * np.cos(k), 0])
        poses.append(poses[-1] @ S)
    poses = np.stack(poses)
    scans = []
    for T in poses:
        T_k_w = inverse(T)
        p = world[:, :3] @ T_k_w[:3, :3].T + T_k_w[:3, 3]
        n = world[:, 3:] @ T_k_w[:3, :3].T
        near = np.linalg.norm(p, axis=1) < 40
        idx = np.flatnonzero(near)
        idx = rng.choice(idx, size=min(len(idx), 3000), replace=False)
        scans.append(np.hstack([p[idx] + rng.normal(0, 0.01, (len(idx), 3)), n[idx]]).astype(np.float32))
    return poses, scans


def _perturbed(poses: np.ndarray, rng: np.random.Generator, t_sigma: float, r_sigma: float) -> np.ndarray:
    out = [np.eye(4)]
    for k in range(1, len(poses)):
        step = inverse(poses[k - 1]) @ poses[k]
        noise = make_se3(Rotation.from_rotvec(rng.normal(0, r_sigma, 3)).as_matrix(), rng.normal(0, t_sigma, 3))
        out.append(out[-1] @ step @ noise)
    return np.stack(out)


def _errors(est: np.ndarray, truth: np.ndarray) -> tuple[float, float]:
    d = np.einsum("kba,kbc->kac", est[:, :3, :3], truth[:, :3, :3])
    angles = np.arccos(np.clip((np.trace(d, axis1=1, axis2=2) - 1) / 2, -1, 1))
    return float(np.abs(est[:, :3, 3] - truth[:, :3, 3]).max()), float(angles.max())


@pytest.fixture(scope="module")
def window():
    rng = np.random.default_rng(7)
    poses, scans = _drive(10, rng)
    return poses, scans


def test_icp_pair_recovers_the_step(window):
    poses, scans = window
    truth = inverse(poses[3]) @ poses[4]
    guess = truth @ make_se3(Rotation.from_rotvec([0.0, 0.0, 0.03]).as_matrix(), [0.4, -0.3, 0.1])
    r = register_pair(3, 4, to_cloud(scans[3]), to_cloud(scans[4]), guess, max_distance=1.0, max_iterations=30,
                      min_fitness=0.3, max_correction=(2.0, 0.2))
    assert r.accepted and r.fitness > 0.8
    t_err, r_err = _errors(r.T_i_j[None], truth[None])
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


@pytest.mark.parametrize("seed", ["poses", "constant-velocity"])
def test_refinement_recovers_a_window_from_a_perturbed_start(window, seed):
    poses, scans = window
    truth = np.einsum("ab,kbc->kac", inverse(poses[0]), poses)
    start = _perturbed(truth, np.random.default_rng(1), 0.25, 0.01)
    assert _errors(start, truth)[0] > 0.5
    res = refine_trajectory(lambda k: scans[k], len(scans), start, RefineConfig(threads=2), init=seed)
    t_err, r_err = _errors(res.poses_velo, truth)
    assert t_err < 0.05, t_err
    assert r_err < 0.002, r_err
    np.testing.assert_array_equal(res.poses_velo[0], np.eye(4))
    s = res.summary()
    # the default offsets 1, 2, 4 (and 10, 20 and 40, which a window of 10 scans does not reach)
    assert s["pairs"] == 9 + 8 + 6 and s["pairs_accepted"] == 23 and s["pairs_dropped"] == []


def test_long_pairs_start_at_every_few_scans_only():
    poses, scans = _drive(45, np.random.default_rng(3), yaw=0.0)
    truth = np.einsum("ab,kbc->kac", inverse(poses[0]), poses)
    start = _perturbed(truth, np.random.default_rng(2), 0.1, 0.005)
    res = refine_trajectory(lambda k: scans[k], len(scans), start, RefineConfig(offsets=(1, 8, 20), threads=2))
    pairs = sorted((p.i, p.j) for p in res.pairs)
    # 8 apart: at every 2nd scan (8 // 4); 20 apart: at every 5th
    assert pairs == sorted([(i, i + 1) for i in range(44)] + [(j - 8, j) for j in range(8, 45, 2)]
                           + [(j - 20, j) for j in range(20, 45, 5)])
    assert res.summary()["pairs_dropped"] == []
    assert _errors(start, truth)[0] > 2.0
    t_err, r_err = _errors(res.poses_velo, truth)
    assert t_err < 0.08 and r_err < 0.001, (t_err, r_err)
    # the long pairs hold the drift down: without them, 3x the error at the end of the 66 m
    short = refine_trajectory(lambda k: scans[k], len(scans), start, RefineConfig(offsets=(1, 2, 4), threads=2))
    assert _errors(short.poses_velo, truth)[0] > 2 * t_err
    every = refine_trajectory(lambda k: scans[k], len(scans), start,
                              RefineConfig(offsets=(1, 8, 20), pairs_spanning=0, threads=2))
    assert len(every.pairs) == 44 + 37 + 25


def test_refinement_keeps_the_guess_where_icp_fails(window):
    poses, scans = window
    truth = np.einsum("ab,kbc->kac", inverse(poses[0]), poses)
    blank = [s if k != 5 else s[:40] for k, s in enumerate(scans)]  # scan 5 has 40 points left
    res = refine_trajectory(lambda k: blank[k], len(blank), truth,
                            RefineConfig(threads=1, min_fitness=0.5, offsets=(1, 2, 5)))
    dropped = res.summary()["pairs_dropped"]
    # every pair with scan 5: (0, 5) matches most of its 40 points, above min_fitness, below min_correspondences
    # (with 5 points left, that pair's fitness went from 0 to 1 from run to run of the same process)
    assert dropped == [[4, 5], [5, 6], [3, 5], [0, 5], [5, 7]]
    far = next(p for p in res.pairs if (p.i, p.j) == (0, 5))
    assert far.fitness > 0.8 and far.correspondences < RefineConfig().min_correspondences
    # the graph stays connected through the kept guesses (here the truth) and the far pairs
    t_err, r_err = _errors(res.poses_velo, truth)
    assert t_err < 0.05 and r_err < 0.002


def test_pose_graph_fuses_noisy_pairs_better_than_the_chain():
    rng = np.random.default_rng(0)
    n = 300
    truth = _perturbed(np.tile(np.eye(4), (n, 1, 1)), rng, 0.0, 0.0)
    steps = [make_se3(Rotation.from_euler("z", 0.02 * np.sin(k / 10)).as_matrix(), [1.0, 0, 0]) for k in range(n - 1)]
    for k, S in enumerate(steps):
        truth[k + 1] = truth[k] @ S
    info = np.diag([1e4] * 3 + [400.0] * 3)
    edges = []
    for d in (1, 2, 3):
        for i in range(n - d):
            Z = inverse(truth[i]) @ truth[i + d]
            noise = make_se3(Rotation.from_rotvec(rng.normal(0, 0.01, 3)).as_matrix(), rng.normal(0, 0.05, 3))
            edges.append(PoseEdge(i, i + d, Z @ noise, info, robust=d > 1))
    chain = [np.eye(4)]
    for e in edges[: n - 1]:
        chain.append(chain[-1] @ e.T_i_j)
    chain = np.stack(chain)
    res = optimize_pose_graph(chain, edges)
    chain_err = np.linalg.norm(chain[:, :3, 3] - truth[:, :3, 3], axis=1).mean()
    graph_err = np.linalg.norm(res.poses[:, :3, 3] - truth[:, :3, 3], axis=1).mean()
    assert res.chi2_final < res.chi2_initial
    assert graph_err < 0.6 * chain_err, (graph_err, chain_err)
    np.testing.assert_allclose(res.poses[0], np.eye(4), atol=1e-12)


def test_pose_graph_of_near_rigid_steps_keeps_the_steps():
    """Open3D's ICP returns rotations off orthonormal by up to 2e-5, so a start chained from its
    steps is not rigid either. A graph of consecutive pairs only is a chain: its poses must give
    back each measured step. Before the start and the measurements were projected onto SE(3), the
    solver moved a 1,000-scan drive by up to 9 mm a step along the street (the direction a street
    constrains least), which turned 0.2 % drift into 0.8 %."""
    rng = np.random.default_rng(1)
    n = 600
    steps = [make_se3(Rotation.from_euler("zyx", [0.01 * np.sin(k / 20), 0.002, 0.0]).as_matrix(), [0.9, 0.02, 0])
             for k in range(n - 1)]
    info = np.diag([1e4, 2e4, 5e4, 0.5, 30.0, 40.0])  # along the street (x) weakly constrained
    edges = []
    for i, S in enumerate(steps):
        Z = S.copy()
        Z[:3, :3] *= 1 - 1e-5 + rng.normal(0, 5e-6)  # a scale below 1, as Open3D's
        edges.append(PoseEdge(i, i + 1, Z, info))
    chain = [np.eye(4)]
    for e in edges:
        chain.append(chain[-1] @ e.T_i_j)
    res = optimize_pose_graph(np.stack(chain), edges)
    assert is_rigid(res.poses, atol=1e-9).all()
    got = np.linalg.solve(res.poses[:-1], res.poses[1:])
    np.testing.assert_allclose(got[:, :3, 3], np.stack([S[:3, 3] for S in steps]), atol=1e-6)


def test_pose_graph_down_weights_a_wrong_robust_edge():
    truth = np.tile(np.eye(4), (6, 1, 1))
    truth[:, 0, 3] = np.arange(6.0)
    info = np.diag([1e4] * 3 + [1e3] * 3)
    edges = [PoseEdge(i, i + 1, inverse(truth[i]) @ truth[i + 1], info) for i in range(5)]
    edges.append(PoseEdge(0, 5, make_se3(np.eye(3), [9.0, 0, 0]), info, robust=True))  # 4 m wrong
    res = optimize_pose_graph(truth, edges)
    assert abs(res.poses[5, 0, 3] - 5.0) < 0.02
    assert res.weights[-1] < 1e-3


def test_refine_config_needs_the_consecutive_pairs():
    with pytest.raises(ValidationError, match="must include 1"):
        RefineConfig(offsets=(2, 3))
    assert RefineConfig(offsets=(3, 1, 1)).offsets == (1, 3)
