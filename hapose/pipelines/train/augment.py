"""Augmentations of a training window: rigid changes of its scans' frames, applied to points
and GT alike so that every window stays exactly consistent.

Each draws from the window's generator only when it is on, in a fixed order (reverse, then
rotation about z, turns, speed, mirror), so that a window is determined by (seed, index) alone.
"""

from __future__ import annotations

import numpy as np

from hapose.geometry import inverse, make_se3, rotation_about_axis
from hapose.model.sampling import MIRROR, mirror_rows
from hapose.pipelines.train.config import AugmentConfig


def apply_yaw_rate(points: np.ndarray, poses: np.ndarray, omega: float) -> tuple[np.ndarray, np.ndarray]:
    """Turn scan k of a window by ``omega * k`` about its z axis, points and GT alike.

    A rigid change of each scan's frame, so the scans stay exactly consistent: scan k's new
    frame k' has ``p_k' = R_k p_k`` and ``T_first_k' = T_first_k @ inv(R_k)`` (``R_0`` is the identity, so the
    first scan and its frame are unchanged). It adds the turning windows that drives have few of.

    Args:
        points: ``(W, M, C)`` x y z, then normals in channels 3-5 when ``C >= 6``.
        poses: ``(W, 4, 4)`` ``T_first_k``.
        omega: radians per scan.

    Returns:
        New ``(points, poses)``.
    """
    points = points.copy()
    poses = poses.copy()
    for k in range(1, len(points)):
        R = rotation_about_axis(np.array([0.0, 0.0, 1.0]), omega * k)
        Rf = R.T.astype(points.dtype)
        points[k, :, :3] = points[k, :, :3] @ Rf
        if points.shape[-1] >= 6:
            points[k, :, 3:6] = points[k, :, 3:6] @ Rf
        poses[k] = poses[k] @ make_se3(R.T, np.zeros(3))
    return points, poses


def apply_speed(points: np.ndarray, poses: np.ndarray, velocity: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Move scan k's frame by ``velocity * k`` (in its own axes), points and GT alike.

    The translation counterpart of :func:`apply_yaw_rate`: scan k's new frame k' has its origin at
    ``d_k = velocity * k`` in frame k, so ``p_k' = p_k - d_k`` and ``T_first_k' = T_first_k @ [I | d_k]``; the
    first scan is unchanged and the window stays exactly consistent. It gives every scene every
    speed, so what a scene looks like no longer tells how fast the car went there.

    Args:
        points: ``(W, M, C)`` x y z first (normals do not change).
        poses: ``(W, 4, 4)`` ``T_first_k``.
        velocity: ``(3,)`` metres per scan.

    Returns:
        New ``(points, poses)``.
    """
    points = points.copy()
    poses = poses.copy()
    for k in range(1, len(points)):
        d = np.asarray(velocity, dtype=np.float64) * k
        points[k, :, :3] -= d.astype(points.dtype)
        poses[k] = poses[k] @ make_se3(np.eye(3), d)
    return points, poses


def rotate_about_z(points: np.ndarray, poses: np.ndarray, angle: float) -> tuple[np.ndarray, np.ndarray]:
    """Rotate every scan's sensor frame by the same ``angle`` about z: the points turn by ``R``
    and the relative poses are conjugated, ``R T_first_k R^T``.

    Args:
        points: ``(W, M, C)`` x y z, then normals in channels 3-5.
        poses: ``(W, 4, 4)`` ``T_first_k``.

    Returns:
        New ``(points, poses)``.
    """
    R = rotation_about_axis(np.array([0.0, 0.0, 1.0]), angle)
    points = points.copy()
    points[..., :3] = points[..., :3] @ R.T.astype(np.float32)
    points[..., 3:6] = points[..., 3:6] @ R.T.astype(np.float32)
    T = make_se3(R, np.zeros(3))
    return points, T @ poses @ inverse(T)


def mirror_left_right(points: np.ndarray, poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mirror every scan of a window left to right in its own frame: ``y`` negated, and the
    normals' ``ny`` when present. The result is the window of the mirrored drive (a left turn
    becomes a right turn), whose poses are ``M @ T_first_k @ M`` with ``M = diag(1, -1, 1, 1)``;
    it is what ``hapose predict --passes`` reads on its odd passes.

    Args:
        points: ``(W, M, C)`` x y z, then normals in channels 3-5 when ``C >= 6``.
        poses: ``(W, 4, 4)`` ``T_first_k``.

    Returns:
        New ``(points, poses)``.
    """
    return mirror_rows(points), MIRROR @ poses @ MIRROR


class WindowAugmenter:
    """The augmentations of an :class:`~hapose.pipelines.train.config.AugmentConfig`."""

    def __init__(self, cfg: AugmentConfig):
        self.cfg = cfg

    def order(self, indices: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """The window's scan indices, played backwards in a share ``reverse`` of the windows."""
        if self.cfg.reverse and rng.random() < self.cfg.reverse:
            return indices[::-1]
        return indices

    def __call__(self, points: np.ndarray, poses: np.ndarray, rng: np.random.Generator
                 ) -> tuple[np.ndarray, np.ndarray]:
        """``points`` ``(W, N, C)`` and GT ``poses`` ``(W, 4, 4)`` ``T_first_k`` -> augmented copies."""
        cfg = self.cfg
        if cfg.rotate_z:
            points, poses = rotate_about_z(points, poses, rng.uniform(-np.pi, np.pi))
        if cfg.yaw_rate and rng.random() < cfg.yaw_fraction:
            points, poses = apply_yaw_rate(points, poses, rng.uniform(-cfg.yaw_rate, cfg.yaw_rate))
        if cfg.speed and rng.random() < cfg.speed_fraction:
            points, poses = apply_speed(points, poses, np.array([rng.uniform(-cfg.speed, cfg.speed), 0.0, 0.0]))
        if cfg.mirror and rng.random() < cfg.mirror:
            points, poses = mirror_left_right(points, poses)
        return points, poses
