"""A pose graph over a whole drive, solved by GTSAM's Levenberg-Marquardt on SE(3).

Each node k is a pose ``T_world_k``; an edge ``(i, j)`` measures ``T_i_j`` with a 6 x 6
information matrix over (rotation, translation) in frame i, Open3D's order. The error of an edge,
as this module states it (:func:`edge_errors`), is ``(Log(R_ij^T R_i^T R_j), R_i^T (t_j - t_i) -
t_ij)``; node 0 stays where the start puts it. Edges marked robust get Cauchy weights on their
chi-square (scale ``robust_scale``), so one wrong loop-like pair cannot bend the drive.

The solver is GTSAM 4.3 (BSD; ``BetweenFactorPose3`` edges, ``LevenbergMarquardtOptimizer``),
chosen by measurement over the sparse Gauss-Newton this module had (SciPy's ``spsolve``): the same
solution, 20x faster on a 2,000-scan graph with loops and 47x on a 10,000-scan one, where that
LU's fill-in grew with every loop (experiments/2026-12-22-slam-libraries). GTSAM's error of an
edge is ``Log(Z^-1 T_i^-1 T_j)``: the same rotation part, and to first order the translation part
turned by ``R_ij^T``, so an edge's information reaches it as ``D^T Omega D``, ``D = diag(I, R_ij)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hapose.geometry import inverse, nearest_rigid


@dataclass(frozen=True)
class PoseEdge:
    """One measurement between nodes ``i`` and ``j``.

    Attributes:
        i, j: node indices.
        T_i_j: ``(4, 4)`` the measured pose of node j in node i's frame.
        information: ``(6, 6)`` over (rotation rad, translation m) in frame i.
        robust: down-weight the edge when it disagrees with the others (Cauchy kernel).
    """

    i: int
    j: int
    T_i_j: np.ndarray
    information: np.ndarray
    robust: bool = False


@dataclass(frozen=True)
class GraphResult:
    """``poses`` ``(F, 4, 4)`` ``T_world_k`` with node 0 as given; the Levenberg-Marquardt steps taken;
    the total chi-square before and after; and per edge its final robust weight (1 when not robust)."""

    poses: np.ndarray
    iterations: int
    chi2_initial: float
    chi2_final: float
    weights: np.ndarray


def skew(v: np.ndarray) -> np.ndarray:
    """``(..., 3, 3)`` the cross-product matrices ``[v]x`` of vectors ``(..., 3)``."""
    out = np.zeros(v.shape[:-1] + (3, 3))
    out[..., 0, 1], out[..., 0, 2] = -v[..., 2], v[..., 1]
    out[..., 1, 0], out[..., 1, 2] = v[..., 2], -v[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -v[..., 1], v[..., 0]
    return out


def edge_information(T_i_j: np.ndarray, information: np.ndarray, sigma: float) -> np.ndarray:
    """A registration's information (left perturbation of ``T_i_j`` in frame i, per correspondence,
    :func:`hapose.registration.icp.plane_information`) in the coordinates of this graph's error,
    ``e = M delta`` with ``M = [[R^T, 0], [-[t]x, I]]``, scaled by ``1 / sigma**2``."""
    R, t = T_i_j[:3, :3], T_i_j[:3, 3]
    M_inv = np.zeros((6, 6))
    M_inv[:3, :3] = R
    M_inv[3:, :3] = skew(t) @ R
    M_inv[3:, 3:] = np.eye(3)
    return M_inv.T @ information @ M_inv / sigma**2


def edge_errors(poses: np.ndarray, edges: list[PoseEdge]) -> np.ndarray:
    """``(E, 6)`` each edge's error at ``poses`` ``(F, 4, 4)`` (the module docstring's)."""
    from scipy.spatial.transform import Rotation

    ii = np.array([e.i for e in edges])
    jj = np.array([e.j for e in edges])
    Z = nearest_rigid(np.stack([e.T_i_j for e in edges]))
    R, t = poses[:, :3, :3], poses[:, :3, 3]
    RiT = np.swapaxes(R[ii], 1, 2)
    v = np.einsum("eab,eb->ea", RiT, t[jj] - t[ii])
    E_rot = np.einsum("eba,ebc,ecd->ead", Z[:, :3, :3], RiT, R[jj])  # R_ij^T R_i^T R_j
    return np.concatenate([Rotation.from_matrix(E_rot).as_rotvec(), v - Z[:, :3, 3]], axis=1)


def _chi2(poses: np.ndarray, edges: list[PoseEdge]) -> np.ndarray:
    e = edge_errors(poses, edges)
    return np.einsum("ea,eab,eb->e", e, np.stack([x.information for x in edges]).astype(np.float64), e)


def optimize_pose_graph(
    init_poses: np.ndarray,
    edges: list[PoseEdge],
    *,
    iterations: int = 20,
    robust_scale: float = 10.0,
    tolerance: float = 1e-5,
) -> GraphResult:
    """Fit all node poses to the edges; node 0 stays where ``init_poses`` puts it.

    Args:
        init_poses: ``(F, 4, 4)`` initial ``T_world_k`` (rigid).
        edges: measurements; every node must be reached from node 0 through them.
        iterations: Levenberg-Marquardt steps at most.
        robust_scale: the Cauchy kernel's chi-square scale for robust edges (weight
            ``1 / (1 + chi2 / robust_scale)``; GTSAM's Cauchy of ``k = sqrt(robust_scale)``).
        tolerance: stop when a step lowers the error by less than this share of it (GTSAM's
            relative error tolerance).

    Returns:
        The optimised poses and the solver's figures (:class:`GraphResult`).
    """
    import gtsam

    # rigid, as the measurements below: a start chained from near-rigid steps is not, and the
    # solver would take its rotations' scale out of the translations
    poses = nearest_rigid(init_poses)
    F = len(poses)
    if F < 2 or not edges:
        return GraphResult(poses, 0, 0.0, 0.0, np.ones(len(edges)))
    # rigid measurements: a rotation off orthonormal (Open3D's ICP: 2e-5) makes edges that a chain
    # satisfies exactly disagree with every rigid trajectory (geometry.nearest_rigid)
    Z = nearest_rigid(np.stack([e.T_i_j for e in edges]))
    graph = gtsam.NonlinearFactorGraph()
    cauchy = gtsam.noiseModel.mEstimator.Cauchy.Create(float(np.sqrt(robust_scale)))
    graph.add(gtsam.PriorFactorPose3(0, gtsam.Pose3(poses[0]), gtsam.noiseModel.Isotropic.Sigma(6, 1e-6)))
    D = np.tile(np.eye(6), (len(edges), 1, 1))
    D[:, 3:, 3:] = Z[:, :3, :3]
    for e, Z_e, D_e in zip(edges, Z, D, strict=True):
        info = D_e.T @ np.asarray(e.information, dtype=np.float64) @ D_e
        noise: gtsam.noiseModel.Base = gtsam.noiseModel.Gaussian.Information(0.5 * (info + info.T))
        if e.robust:
            noise = gtsam.noiseModel.Robust.Create(cauchy, noise)
        graph.add(gtsam.BetweenFactorPose3(int(e.i), int(e.j), gtsam.Pose3(Z_e), noise))
    values = gtsam.Values()
    for k, T in enumerate(poses):
        values.insert(k, gtsam.Pose3(T))
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(int(iterations))
    params.setRelativeErrorTol(float(tolerance))
    optimizer = gtsam.LevenbergMarquardtOptimizer(graph, values, params)
    result = optimizer.optimize()
    out = np.stack([result.atPose3(k).matrix() for k in range(F)])
    # node 0 exactly where it started (the prior holds it to 1e-6): the solution moved rigidly back
    out = nearest_rigid(np.einsum("ab,kbc->kac", poses[0] @ inverse(out[0]), out))
    out[0] = poses[0]
    chi2_initial, chi2 = float(_chi2(poses, edges).sum()), _chi2(out, edges)
    robust = np.array([e.robust for e in edges])
    weights = np.where(robust, 1.0 / (1.0 + chi2 / robust_scale), 1.0)
    return GraphResult(out, int(optimizer.iterations()), chi2_initial, float(chi2.sum()), weights)
