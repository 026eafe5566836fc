"""Point-to-plane ICP of one pair of stored scans from an initial guess (Open3D).

The scans come from the store as preprocessing left them: voxel-downsampled, ground removed,
with their normals (x y z nx ny nz ... rows), so no per-scan preparation is left to do. One call
is one stage at one correspondence distance: the guess (the network's, or the composed refined
steps) is expected to be close, which makes an all-pairs search unnecessary. Where it is not,
the caller runs a coarse stage first (:mod:`.guesses`, :mod:`.loops`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from hapose.geometry import nearest_rigid


@dataclass(frozen=True)
class PairResult:
    """ICP of scan ``j`` onto scan ``i``.

    Attributes:
        i, j: scan indices (i < j).
        T_i_j: ``(4, 4)`` the refined pose of scan j in scan i's frame (maps j's points into i).
        init_T_i_j: ``(4, 4)`` the guess it started from.
        information: ``(6, 6)`` the point-to-plane information (rotation, translation) in frame
            i, per correspondence (:func:`plane_information`).
        fitness: share of scan j's points with a correspondence.
        rmse: RMSE (m) of those correspondences.
        correspondences: their number.
        accepted: the result passed the refinement's checks (fitness, size of the correction).
        seconds: wall time.
    """

    i: int
    j: int
    T_i_j: np.ndarray
    init_T_i_j: np.ndarray
    information: np.ndarray
    fitness: float
    rmse: float
    correspondences: int
    accepted: bool
    seconds: float


def to_cloud(rows: np.ndarray):
    """A stored scan's rows ``(N, >=6)`` (x y z nx ny nz ..., LiDAR frame) as an Open3D cloud
    with normals."""
    import open3d as o3d

    rows = np.asarray(rows)
    if rows.ndim != 2 or rows.shape[1] < 6:
        raise ValueError(f"ICP needs rows of x y z nx ny nz, got shape {rows.shape}")
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.ascontiguousarray(rows[:, :3], dtype=np.float64)))
    pcd.normals = o3d.utility.Vector3dVector(np.ascontiguousarray(rows[:, 3:6], dtype=np.float64))
    return pcd


def plane_information(points: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """The point-to-plane information of a registration, per correspondence: the mean of
    ``J^T J`` with ``J = [q x n, n]`` for target points ``q`` and normals ``n`` ``(K, 3)``, the
    Jacobian of ``n . (T p - q)`` for a perturbation ``Exp(delta) T`` (rotation, translation) in
    the target's frame. Unlike Open3D's point-to-point information it sees the directions a scene
    leaves unconstrained (a corridor's length)."""
    J = np.hstack([np.cross(points, normals), normals])
    return J.T @ J / max(len(J), 1)


def correction_size(T_a: np.ndarray, T_b: np.ndarray) -> tuple[float, float]:
    """How far apart two poses are: ``(translation m, rotation rad)`` of ``inv(T_a) @ T_b``."""
    D = np.linalg.solve(T_a, T_b)
    angle = float(np.arccos(np.clip((np.trace(D[:3, :3]) - 1.0) / 2.0, -1.0, 1.0)))
    return float(np.linalg.norm(D[:3, 3])), angle


def register_pair(
    i: int,
    j: int,
    target,
    source,
    init_T_i_j: np.ndarray,
    *,
    max_distance: float,
    max_iterations: int,
    min_fitness: float,
    max_correction: tuple[float, float],
    min_correspondences: int = 1,
    tolerance: float = 1e-6,
) -> PairResult:
    """Point-to-plane ICP of ``source`` (scan j) onto ``target`` (scan i) from ``init_T_i_j``.

    Args:
        i, j: the scans' indices, recorded in the result.
        target, source: Open3D clouds with normals (:func:`to_cloud`).
        init_T_i_j: ``(4, 4)`` the guess.
        max_distance: correspondence distance (m).
        max_iterations: ICP iterations at most.
        min_fitness: below this share of matched points the result is not accepted.
        min_correspondences: nor below this number of them (a scan of a few points matches whole).
        tolerance: ICP stops once an iteration changes its fitness and RMSE by less than this share.
        max_correction: ``(m, rad)``: a result further than this from the guess is not accepted
            (ICP slid along a corridor or locked onto another structure).

    Returns:
        The :class:`PairResult`; ``accepted`` says whether to trust it.
    """
    import open3d as o3d

    reg = o3d.pipelines.registration
    t0 = time.perf_counter()
    init = np.asarray(init_T_i_j, dtype=np.float64)
    res = reg.registration_icp(
        source, target, max_distance, init, reg.TransformationEstimationPointToPlane(),
        reg.ICPConvergenceCriteria(relative_fitness=tolerance, relative_rmse=tolerance, max_iteration=max_iterations),
    )
    # projected onto SE(3): Open3D's rotation is off orthonormal by up to 2e-5 (geometry.nearest_rigid)
    T = nearest_rigid(res.transformation)
    pairs = np.asarray(res.correspondence_set)
    n = len(pairs)
    info = plane_information(np.asarray(target.points)[pairs[:, 1]], np.asarray(target.normals)[pairs[:, 1]]) \
        if n else np.zeros((6, 6))
    dt, dr = correction_size(init, T)
    accepted = bool(res.fitness >= min_fitness and n >= min_correspondences
                    and dt <= max_correction[0] and dr <= max_correction[1])
    return PairResult(i, j, T, init, info, float(res.fitness), float(res.inlier_rmse), int(n), accepted,
                      time.perf_counter() - t0)
