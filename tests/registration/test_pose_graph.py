"""The sparse pose graph (hapose.registration.pose_graph) on graphs whose answer is known: a loop
edge's disagreement spread over the chain as least squares says, exact recovery from consistent
edges, node 0 held where the start puts it, a wrong robust edge ignored, and fusion of noisy pairs."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from street import perturbed

from hapose.geometry import inverse, is_rigid, make_se3
from hapose.registration.pose_graph import PoseEdge, optimize_pose_graph, skew

INFO = np.diag([1e4] * 3 + [1e3] * 3)


def _chained(first: np.ndarray, steps: list[np.ndarray]) -> np.ndarray:
    """The poses that ``steps`` ``(4, 4)`` give, chained from ``first``."""
    out = [first]
    for S in steps:
        out.append(out[-1] @ S)
    return np.stack(out)


def _steps(poses: np.ndarray) -> np.ndarray:
    return np.linalg.solve(poses[:-1], poses[1:])


@pytest.mark.parametrize("loop_weight", [1.0, 3.0])
def test_a_loop_edge_spreads_its_error_evenly_along_the_chain(loop_weight):
    """Five 2 m steps along x and a loop edge from node 0 to node 5 that says 10.6 m. With the
    rotations identical (the error is along the motion, so no turn can help), the problem is linear:
    each step takes ``w_l d / (w_o + n w_l)`` of the loop's error ``d``, and the loop edge keeps the rest."""
    n, step, d = 5, 2.0, 0.6
    odometry = [PoseEdge(i, i + 1, make_se3(np.eye(3), [step, 0, 0]), INFO) for i in range(n)]
    loop = PoseEdge(0, n, make_se3(np.eye(3), [n * step + d, 0, 0]), INFO * loop_weight)
    start = _chained(np.eye(4), [e.T_i_j for e in odometry])
    res = optimize_pose_graph(start, odometry + [loop])
    share = loop_weight * d / (1 + n * loop_weight)
    np.testing.assert_allclose(_steps(res.poses)[:, 0, 3], step + share, atol=1e-9)
    np.testing.assert_allclose(res.poses[:, 1:3, 3], 0, atol=1e-12)
    np.testing.assert_allclose(res.poses[:, :3, :3], np.tile(np.eye(3), (n + 1, 1, 1)), atol=1e-12)
    # chi-square: the loop's whole error before; after, n steps off by `share`, the loop by d - n share
    assert res.chi2_initial == pytest.approx(1e3 * loop_weight * d**2)
    want = 1e3 * (n * share**2 + loop_weight * (d - n * share) ** 2)
    assert res.chi2_final == pytest.approx(want, rel=1e-6)


def test_a_loop_edge_spreads_a_heading_error_evenly():
    """The same with turns: six nodes at one place turning 0.1 rad about z each, the loop edge
    says 0.56 rad in all. Turns about one axis add, so each step takes a sixth of the 0.06 rad."""
    n, yaw, d = 5, 0.1, 0.06
    turn = make_se3(Rotation.from_rotvec([0, 0, yaw]).as_matrix(), [0, 0, 0])
    odometry = [PoseEdge(i, i + 1, turn, INFO) for i in range(n)]
    loop = PoseEdge(0, n, make_se3(Rotation.from_rotvec([0, 0, n * yaw + d]).as_matrix(), [0, 0, 0]), INFO)
    res = optimize_pose_graph(_chained(np.eye(4), [e.T_i_j for e in odometry]), odometry + [loop])
    got = Rotation.from_matrix(_steps(res.poses)[:, :3, :3]).as_rotvec()
    np.testing.assert_allclose(got, np.tile([0, 0, yaw + d / (n + 1)], (n, 1)), atol=1e-9)
    np.testing.assert_allclose(res.poses[:, :3, 3], 0, atol=1e-12)


def _random_drive(rng: np.random.Generator, n: int) -> np.ndarray:
    steps = [make_se3(Rotation.from_rotvec(rng.normal(0, 0.1, 3)).as_matrix(), rng.normal([1.5, 0, 0], 0.3))
             for _ in range(n - 1)]
    return _chained(np.eye(4), steps)


def _consistent_edges(truth: np.ndarray, offsets=(1, 2, 5)) -> list[PoseEdge]:
    n = len(truth)
    edges = [PoseEdge(i, i + d, inverse(truth[i]) @ truth[i + d], INFO) for d in offsets for i in range(n - d)]
    return edges + [PoseEdge(0, n - 1, inverse(truth[0]) @ truth[-1], INFO, robust=True)]


def test_consistent_edges_are_recovered_exactly_from_a_perturbed_start():
    rng = np.random.default_rng(4)
    truth = _random_drive(rng, 20)
    start = perturbed(truth, rng, 0.2, 0.03)
    assert np.abs(start[:, :3, 3] - truth[:, :3, 3]).max() > 0.5
    res = optimize_pose_graph(start, _consistent_edges(truth))
    np.testing.assert_allclose(res.poses, truth, atol=1e-8)
    assert res.chi2_final < 1e-12 < res.chi2_initial
    np.testing.assert_allclose(res.weights, 1.0)
    assert 1 <= res.iterations <= 20


def test_the_gauge_is_fixed_at_the_first_pose():
    """Node 0 stays where the start puts it, wherever that is; the others follow it rigidly: moving
    the whole start by G moves the whole answer by G."""
    rng = np.random.default_rng(5)
    truth = _random_drive(rng, 12)
    edges = _consistent_edges(truth, offsets=(1, 3))
    start = perturbed(truth, rng, 0.2, 0.03)
    G = make_se3(Rotation.from_rotvec([0.3, -1.0, 2.0]).as_matrix(), [100.0, -20.0, 5.0])
    moved = optimize_pose_graph(G @ start, edges)
    np.testing.assert_allclose(moved.poses[0], G @ start[0], atol=1e-9)
    np.testing.assert_allclose(moved.poses, G @ truth, atol=1e-7)
    # with noisy edges too: the answer is the same up to G
    noisy = [PoseEdge(e.i, e.j, e.T_i_j @ make_se3(Rotation.from_rotvec(rng.normal(0, 0.01, 3)).as_matrix(),
                                                   rng.normal(0, 0.05, 3)), e.information) for e in edges]
    plain = optimize_pose_graph(start, noisy)
    np.testing.assert_allclose(optimize_pose_graph(G @ start, noisy).poses, G @ plain.poses, atol=1e-7)
    np.testing.assert_allclose(plain.poses[0], start[0], atol=1e-12)


def test_a_wrong_robust_edge_barely_moves_the_solution():
    """Odometry along x with a little noise, and a loop-like edge 4 m wrong: marked robust, its
    Cauchy weight falls below 1e-3 and it moves no pose by more than 2 cm (least squares with that
    weight); the same edge not robust bends the drive by metres."""
    rng = np.random.default_rng(6)
    truth = np.tile(np.eye(4), (6, 1, 1))
    truth[:, 0, 3] = 2.0 * np.arange(6)
    odometry = [PoseEdge(i, i + 1, inverse(truth[i]) @ truth[i + 1] @ make_se3(np.eye(3), rng.normal(0, 0.01, 3)),
                         INFO) for i in range(5)]
    wrong = make_se3(np.eye(3), [14.0, 0, 0])  # the truth: 10 m
    start = _chained(np.eye(4), [e.T_i_j for e in odometry])
    without = optimize_pose_graph(start, odometry).poses
    robust = optimize_pose_graph(start, odometry + [PoseEdge(0, 5, wrong, INFO, robust=True)])
    plain = optimize_pose_graph(start, odometry + [PoseEdge(0, 5, wrong, INFO)])
    shift = robust.poses[:, :3, 3] - without[:, :3, 3]
    assert np.abs(shift).max() < 0.02
    w = robust.weights[-1]
    assert w < 1e-3 and np.all(robust.weights[:-1] == 1.0)
    # as the linear case: the n = 5 steps share w d / (1 + n w) each of the d = 4 m
    d = wrong[0, 3] - without[5, 0, 3]
    assert shift[5, 0] == pytest.approx(5 * w * d / (1 + 5 * w), rel=0.05)
    # not robust (w = 1): node 5 moves by 5/6 of the edge's disagreement, about 4 m
    assert plain.poses[5, 0, 3] - without[5, 0, 3] == pytest.approx(d * 5 / 6, rel=1e-3)
    assert d == pytest.approx(4.0, abs=0.1)


def test_a_graph_with_nothing_to_solve_returns_the_start():
    start = _random_drive(np.random.default_rng(8), 3)
    res = optimize_pose_graph(start, [])
    np.testing.assert_allclose(res.poses, start, atol=1e-12)
    assert (res.iterations, res.chi2_initial, res.chi2_final, len(res.weights)) == (0, 0.0, 0.0, 0)
    one = optimize_pose_graph(start[:1], [PoseEdge(0, 0, np.eye(4), INFO)])
    assert one.iterations == 0 and one.weights.tolist() == [1.0]


def test_skew_is_the_cross_product():
    rng = np.random.default_rng(9)
    v, w = rng.normal(size=(2, 7, 3))
    np.testing.assert_allclose(np.einsum("kab,kb->ka", skew(v), w), np.cross(v, w), atol=1e-12)


# --- moved from test_refine.py


def test_pose_graph_fuses_noisy_pairs_better_than_the_chain():
    rng = np.random.default_rng(0)
    n = 300
    truth = perturbed(np.tile(np.eye(4), (n, 1, 1)), rng, 0.0, 0.0)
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
