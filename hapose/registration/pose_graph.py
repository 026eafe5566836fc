"""A sparse pose graph over a whole drive: Gauss-Newton on SE(3), one sparse solve a step.

Open3D's ``global_optimization`` solves its normal equations densely (6F x 6F), so its cost grows
with the cube of the drive's length, where a drive's graph of pairs a few scans apart is a band a
few blocks wide. This solver keeps the band sparse, so that a whole drive is one graph, and stays
pure numpy/scipy (its cost on a 2,000-scan drive: ``experiments/2026-12-20-refine-ground/``).

Each node k is a pose ``T_world_k``; an edge ``(i, j)`` measures ``T_i_j`` with a 6 x 6
information matrix over (rotation, translation) in frame i, Open3D's order. The error of an edge
is ``(Log(R_ij^T R_i^T R_j), R_i^T (t_j - t_i) - t_ij)``; node 0 is fixed; each step updates
``R_k <- R_k Exp(phi_k)`` and ``t_k <- t_k + rho_k``. Edges marked robust get Cauchy weights on
their chi-square, so one wrong loop-like pair cannot bend the drive.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hapose.geometry import nearest_rigid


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
    """``poses`` ``(F, 4, 4)`` ``T_world_k`` with node 0 as given; the Gauss-Newton steps taken;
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


def _right_jacobian_inv(phi: np.ndarray) -> np.ndarray:
    """``(E, 3, 3)`` the inverse right Jacobian of SO(3) at rotation vectors ``(E, 3)``."""
    theta = np.linalg.norm(phi, axis=1)[:, None, None]
    K = skew(phi)
    small = theta < 1e-6
    th = np.where(small, 1.0, theta)
    coef = np.where(small, 1.0 / 12.0, 1.0 / th**2 - (1.0 + np.cos(th)) / (2.0 * th * np.sin(th)))
    return np.eye(3) + 0.5 * K + coef * (K @ K)


def _errors(R: np.ndarray, t: np.ndarray, ii: np.ndarray, jj: np.ndarray, Z: np.ndarray) -> tuple[np.ndarray, ...]:
    from scipy.spatial.transform import Rotation

    Ri, Rj = R[ii], R[jj]
    RiT = np.swapaxes(Ri, 1, 2)
    v = np.einsum("eab,eb->ea", RiT, t[jj] - t[ii])
    E_rot = np.einsum("eba,ebc,ecd->ead", Z[:, :3, :3], RiT, Rj)  # R_ij^T R_i^T R_j
    e = np.concatenate([Rotation.from_matrix(E_rot).as_rotvec(), v - Z[:, :3, 3]], axis=1)
    return e, v, RiT, Rj


def optimize_pose_graph(
    init_poses: np.ndarray,
    edges: list[PoseEdge],
    *,
    iterations: int = 20,
    robust_scale: float = 10.0,
    tolerance: float = 1e-9,
) -> GraphResult:
    """Fit all node poses to the edges; node 0 stays where ``init_poses`` puts it.

    Args:
        init_poses: ``(F, 4, 4)`` initial ``T_world_k`` (rigid).
        edges: measurements; every node must be reached from node 0 through them.
        iterations: Gauss-Newton steps at most.
        robust_scale: the Cauchy kernel's chi-square scale for robust edges.
        tolerance: stop when a step lowers the chi-square by less than this share of it.

    Returns:
        The optimised poses and the solver's figures (:class:`GraphResult`).
    """
    import scipy.sparse as sp
    import scipy.sparse.linalg as spla
    from scipy.spatial.transform import Rotation

    # rigid, as the measurements below: a start chained from near-rigid steps is not, and the
    # solver would take its rotations' scale out of the translations
    poses = nearest_rigid(init_poses)
    F = len(poses)
    if F < 2 or not edges:
        return GraphResult(poses, 0, 0.0, 0.0, np.ones(len(edges)))
    ii = np.array([e.i for e in edges])
    jj = np.array([e.j for e in edges])
    # rigid measurements: a rotation off orthonormal (Open3D's ICP: 2e-5) makes edges that a chain
    # satisfies exactly disagree with every rigid trajectory (geometry.nearest_rigid)
    Z = nearest_rigid(np.stack([e.T_i_j for e in edges]))
    Omega = np.stack([e.information for e in edges]).astype(np.float64)
    robust = np.array([e.robust for e in edges])
    R, t = poses[:, :3, :3].copy(), poses[:, :3, 3].copy()

    def chi2_of(R, t):
        e = _errors(R, t, ii, jj, Z)[0]
        return e, np.einsum("ea,eab,eb->e", e, Omega, e)

    def cost(chi2):  # the objective IRLS minimises: Cauchy's rho on robust edges
        return float(np.where(robust, robust_scale * np.log1p(chi2 / robust_scale), chi2).sum())

    e, chi2 = chi2_of(R, t)
    chi2_initial = float(chi2.sum())
    weights = np.ones(len(edges))
    steps = 0
    for steps in range(1, iterations + 1):  # noqa: B007 (the count is returned)
        e, v, RiT, Rj = _errors(R, t, ii, jj, Z)
        chi2 = np.einsum("ea,eab,eb->e", e, Omega, e)
        weights = np.where(robust, 1.0 / (1.0 + chi2 / robust_scale), 1.0)
        # d e / d (phi_i, rho_i) and d e / d (phi_j, rho_j), 6 x 6 per edge
        Ai = np.zeros((len(edges), 6, 6))
        Aj = np.zeros((len(edges), 6, 6))
        Jr_inv = _right_jacobian_inv(e[:, :3])
        Ai[:, :3, :3] = -Jr_inv @ np.einsum("eba,ebc->eac", Rj, np.swapaxes(RiT, 1, 2))  # -Jr^-1 R_j^T R_i
        Ai[:, 3:, :3] = skew(v)
        Ai[:, 3:, 3:] = -RiT
        Aj[:, :3, :3] = Jr_inv
        Aj[:, 3:, 3:] = RiT
        W = Omega * weights[:, None, None]
        blocks, rows, cols = [], [], []
        for A, a in ((Ai, ii), (Aj, jj)):
            for B, b in ((Ai, ii), (Aj, jj)):
                blocks.append(np.einsum("eka,ekl,elb->eab", A, W, B))
                rows.append(a)
                cols.append(b)
        g = np.zeros((F, 6))
        np.add.at(g, ii, np.einsum("eka,ekl,el->ea", Ai, W, e))
        np.add.at(g, jj, np.einsum("eka,ekl,el->ea", Aj, W, e))
        blk = np.concatenate(blocks)
        r = np.concatenate(rows)
        c = np.concatenate(cols)
        rr = (r[:, None, None] * 6 + np.arange(6)[None, :, None]).repeat(6, axis=2)
        cc = (c[:, None, None] * 6 + np.arange(6)[None, None, :]).repeat(6, axis=1)
        H = sp.coo_matrix((blk.ravel(), (rr.ravel(), cc.ravel())), shape=(6 * F, 6 * F)).tocsc()
        # node 0 fixed: solve for the others only
        H = H[6:, 6:] + sp.identity(6 * (F - 1), format="csc") * 1e-9
        dx = -spla.spsolve(H, g[1:].ravel())
        dx = np.concatenate([np.zeros(6), dx]).reshape(F, 6)
        R_new = R @ Rotation.from_rotvec(dx[:, :3]).as_matrix()
        t_new = t + dx[:, 3:]
        _, chi2_new = chi2_of(R_new, t_new)
        old, new = cost(chi2), cost(chi2_new)
        if new > old:  # a step that does not help: the linearisation no longer holds
            break
        R, t = R_new, t_new
        if old - new <= tolerance * max(old, 1e-300):
            break
    _, chi2 = chi2_of(R, t)
    out = np.tile(np.eye(4), (F, 1, 1))
    out[:, :3, :3], out[:, :3, 3] = R, t
    return GraphResult(out, steps, chi2_initial, float(chi2.sum()), weights)
