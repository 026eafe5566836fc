"""SE(3) helpers on batched homogeneous matrices.

Conventions: ``T_a_b`` maps points from frame ``b`` into frame ``a`` (``p_a = T_a_b @ p_b``), so
``T_a_c = T_a_b @ T_b_c``. All functions accept any leading batch shape ``(..., 4, 4)``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike


def make_se3(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Build homogeneous transforms.

    Args:
        R: rotations, ``(..., 3, 3)``.
        t: translations, ``(..., 3)``.

    Returns:
        ``(..., 4, 4)`` float64 transforms.
    """
    R = np.asarray(R, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)
    batch = np.broadcast_shapes(R.shape[:-2], t.shape[:-1])
    T = np.zeros(batch + (4, 4), dtype=np.float64)
    T[..., :3, :3] = R
    T[..., :3, 3] = t
    T[..., 3, 3] = 1.0
    return T


def inverse(T: np.ndarray) -> np.ndarray:
    """Invert rigid transforms exactly (``R^T, -R^T t``), ``(..., 4, 4)`` -> ``(..., 4, 4)``."""
    T = np.asarray(T, dtype=np.float64)
    R_t = np.swapaxes(T[..., :3, :3], -1, -2)
    t = T[..., :3, 3]
    return make_se3(R_t, -np.einsum("...ij,...j->...i", R_t, t))


def compose(*transforms: np.ndarray) -> np.ndarray:
    """Chain transforms left to right: ``compose(T_a_b, T_b_c) == T_a_c``."""
    if not transforms:
        raise ValueError("compose needs at least one transform")
    out = np.asarray(transforms[0], dtype=np.float64)
    for T in transforms[1:]:
        out = out @ np.asarray(T, dtype=np.float64)
    return out


def change_frame(T_cam_i: np.ndarray, T_cam_velo: np.ndarray) -> np.ndarray:
    """Express poses given in one sensor frame in another rigidly attached frame.

    KITTI's ground truth ``P_i = T_cam0_0_cam0_i``; with ``Tr = T_cam0_velo`` the LiDAR poses are
    ``T_velo_0_velo_i = inv(Tr) @ P_i @ Tr``.

    Args:
        T_cam_i: poses of the first frame, ``(..., 4, 4)``.
        T_cam_velo: the fixed extrinsic ``(4, 4)`` mapping the second frame into the first.

    Returns:
        The same motions in the second frame, ``(..., 4, 4)``.
    """
    # A general inverse on purpose: calibrated extrinsics such as KITTI's Tr are orthonormal only
    # to ~1e-6, and the transpose would then turn an identity pose into a slightly scaled one.
    T_cam_velo = np.asarray(T_cam_velo, dtype=np.float64)
    return np.linalg.inv(T_cam_velo) @ np.asarray(T_cam_i, dtype=np.float64) @ T_cam_velo


def relative_to_first(T_world_i: np.ndarray) -> np.ndarray:
    """Re-anchor a trajectory ``(F, 4, 4)`` at its first pose: ``inv(T_world_0) @ T_world_i``.

    Uses a general inverse, so the first pose comes out as the identity even for GT files whose
    rotations are orthonormal only to their printed precision (KITTI's: ~1e-7).
    """
    T_world_i = np.asarray(T_world_i, dtype=np.float64)
    return np.linalg.inv(T_world_i[0]) @ T_world_i


def consecutive_relative(T_world_i: np.ndarray) -> np.ndarray:
    """Motions between consecutive poses, ``(F, 4, 4)`` -> ``(F-1, 4, 4)``.

    Entry ``i`` is ``T_i_(i+1) = inv(T_world_i) @ T_world_(i+1)``: scan ``i+1`` in scan ``i``'s frame.
    """
    T_world_i = np.asarray(T_world_i, dtype=np.float64)
    return np.linalg.inv(T_world_i[:-1]) @ T_world_i[1:]


def is_rigid(T: np.ndarray, atol: float = 1e-4) -> np.ndarray:
    """Whether each ``(..., 4, 4)`` matrix is a proper rigid transform.

    Checks ``R^T R = I``, ``det R = +1`` and the last row ``[0, 0, 0, 1]`` within ``atol``.

    Returns:
        A boolean array of the batch shape.
    """
    T = np.asarray(T, dtype=np.float64)
    R = T[..., :3, :3]
    eye = np.eye(3)
    orth = np.abs(np.swapaxes(R, -1, -2) @ R - eye).max(axis=(-1, -2)) <= atol
    det = np.abs(np.linalg.det(R) - 1.0) <= atol
    last = np.abs(T[..., 3, :] - np.array([0.0, 0.0, 0.0, 1.0])).max(axis=-1) <= atol
    finite = np.isfinite(T).all(axis=(-1, -2))
    return orth & det & last & finite


def rigid_problem(T: np.ndarray, atol: float = 1e-4) -> str:
    """What keeps one ``(4, 4)`` matrix from being a proper rigid transform, in words (for
    messages), or ``""`` when it is one (:func:`is_rigid`)."""
    T = np.asarray(T, dtype=np.float64)
    if not np.isfinite(T).all():
        return "non-finite values"
    R = T[:3, :3]
    if np.abs(R.T @ R - np.eye(3)).max() > atol:
        return "rotation not orthonormal"
    if np.linalg.det(R) < 0:
        return "a reflection: its rotation part has determinant -1"
    if np.abs(T[3] - np.array([0.0, 0.0, 0.0, 1.0])).max() > atol:
        return "last row not 0 0 0 1"
    return ""


def velo_to_kitti_camera(T_velo: np.ndarray, T_cam0_velo: np.ndarray) -> np.ndarray:
    """LiDAR poses -> the KITTI pose-file convention.

    Args:
        T_velo: ``(F, 4, 4)`` LiDAR poses in any world frame.
        T_cam0_velo: ``(4, 4)`` the ``Tr`` extrinsic.

    Returns:
        ``(F, 4, 4)`` ``T_cam0_0_cam0_i = T_cam0_velo @ T_velo0_veloi @ inv(T_cam0_velo)``, the
        first exactly the identity.
    """
    T_velo = relative_to_first(T_velo)
    # change_frame(T, X) = inv(X) @ T @ X; with X = inv(T_cam0_velo) that is Tr @ T @ inv(Tr).
    T_cam = change_frame(T_velo, np.linalg.inv(T_cam0_velo))
    T_cam[0] = np.eye(4)
    return T_cam


def from_kitti_rows(rows: np.ndarray) -> np.ndarray:
    """KITTI pose rows ``(F, 12)`` (row-major 3x4) -> ``(F, 4, 4)`` transforms."""
    rows = np.asarray(rows, dtype=np.float64).reshape(-1, 12)
    T = np.zeros((rows.shape[0], 4, 4), dtype=np.float64)
    T[:, :3, :] = rows.reshape(-1, 3, 4)
    T[:, 3, 3] = 1.0
    return T


def to_kitti_rows(T: np.ndarray) -> np.ndarray:
    """``(F, 4, 4)`` transforms -> KITTI rows ``(F, 12)`` (the top 3x4 block, row-major)."""
    T = np.asarray(T, dtype=np.float64)
    return T[..., :3, :].reshape(*T.shape[:-2], 12)


def nearest_rigid(T: np.ndarray) -> np.ndarray:
    """The rigid transforms nearest to ``T`` (Frobenius norm of the rotation block): each ``(3, 3)``
    block projected onto SO(3) through its SVD, translations kept.

    Open3D's ICP returns rotation blocks off orthonormal by up to 2e-5 (single-precision
    accumulation); chained over a drive those drift apart from any rigid trajectory, and a pose
    graph fitted to them moves poses along the directions the scans constrain least.

    Args:
        T: ``(..., 4, 4)`` near-rigid transforms.

    Returns:
        ``(..., 4, 4)`` float64 rigid transforms.
    """
    T = np.asarray(T, dtype=np.float64)
    U, _, Vt = np.linalg.svd(T[..., :3, :3])
    d = np.sign(np.linalg.det(U @ Vt))
    U = U.copy()
    U[..., :, 2] *= d[..., None]  # a reflection's nearest rotation flips the least singular direction
    return make_se3(U @ Vt, T[..., :3, 3])


def rotation_about_axis(axes: ArrayLike, angles: ArrayLike) -> np.ndarray:
    """Rodrigues' formula, batched.

    Args:
        axes: ``(..., 3)`` rotation axes; normalised here, zero axes give the identity.
        angles: ``(...)`` angles in radians (right-handed about the axis).

    Returns:
        ``(..., 3, 3)`` rotation matrices.
    """
    axes = np.asarray(axes, dtype=np.float64)
    angles = np.asarray(angles, dtype=np.float64)
    # Scale by the largest component before the norm: the square of a tiny axis (1e-161) falls
    # into denormals and its norm would be off by parts in 1e4, leaving K non-unit.
    peak = np.max(np.abs(axes), axis=-1, keepdims=True)
    scaled = np.divide(axes, peak, out=np.zeros_like(axes), where=peak > 0)
    norm = np.linalg.norm(scaled, axis=-1, keepdims=True)
    k = np.divide(scaled, norm, out=np.zeros_like(axes), where=norm > 0)
    angles = np.where(norm[..., 0] > 0, angles, 0.0)
    K = np.zeros(k.shape[:-1] + (3, 3))
    K[..., 0, 1], K[..., 0, 2] = -k[..., 2], k[..., 1]
    K[..., 1, 0], K[..., 1, 2] = k[..., 2], -k[..., 0]
    K[..., 2, 0], K[..., 2, 1] = -k[..., 1], k[..., 0]
    s = np.sin(angles)[..., None, None]
    c = np.cos(angles)[..., None, None]
    return np.eye(3) + s * K + (1.0 - c) * (K @ K)
