"""Whole-drive trajectories from window estimates, and the LiDAR-to-KITTI-camera conversion.

Pure array functions shared by ``hapose predict`` (the network's windows) and the classical
baselines (``hapose.baselines``), so both write exactly the same kind of trajectory. Poses are
``(..., 4, 4)`` float64; "velo" is the LiDAR frame, "cam0" KITTI's camera 0.
"""

from __future__ import annotations

import numpy as np

from hapose.geometry import change_frame, make_se3


def window_starts(num_scans: int, window: int, stride: int) -> list[int]:
    """Starts of windows of ``window`` scans every ``stride`` scans covering ``num_scans`` scans.

    The last window is moved back so it ends on the last scan; a sequence shorter than a window
    gets one window of all its scans.
    """
    if num_scans <= window:
        return [0]
    starts = list(range(0, num_scans - window + 1, stride))
    if starts[-1] + window < num_scans:
        starts.append(num_scans - window)
    return starts


def stitch_chain(num_scans: int, starts: list[int], window_poses: list[np.ndarray]) -> np.ndarray:
    """Chain window outputs through each window's first scan.

    Args:
        num_scans: F.
        starts: window starts, increasing, each inside an earlier window (or 0).
        window_poses: per window ``(w, 4, 4)`` poses ``T_first_k`` of its scans.

    Returns:
        ``(F, 4, 4)`` poses in the first scan's frame.
    """
    T = np.full((num_scans, 4, 4), np.nan)
    T[0] = np.eye(4)
    for s, P in zip(starts, window_poses):
        if np.isnan(T[s, 0, 0]):
            raise ValueError(f"window at {s} starts on a scan no earlier window reached")
        T[s + 1 : s + len(P)] = T[s] @ P[1:]
    return T


def interpolate_missing(T: np.ndarray, valid: np.ndarray, times: np.ndarray) -> np.ndarray:
    """Fill the poses of invalid scans by interpolation in time between valid neighbours
    (linear in translation, spherical in rotation); ends take the nearest valid pose."""
    from scipy.spatial.transform import Rotation, Slerp

    if valid.all():
        return T
    idx = np.flatnonzero(valid)
    out = T.copy()
    slerp = Slerp(times[idx], Rotation.from_matrix(T[idx, :3, :3])) if len(idx) > 1 else None
    for i in np.flatnonzero(~valid):
        t = np.clip(times[i], times[idx[0]], times[idx[-1]])
        R = slerp(t).as_matrix() if slerp is not None else T[idx[0], :3, :3]
        pos = np.array([np.interp(t, times[idx], T[idx, :3, 3][:, d]) for d in range(3)])
        out[i] = make_se3(R, pos)
    return out


def velo_to_kitti_camera(T_velo: np.ndarray, T_cam0_velo: np.ndarray) -> np.ndarray:
    """LiDAR poses -> the KITTI pose-file convention.

    Args:
        T_velo: ``(F, 4, 4)`` LiDAR poses in any world frame.
        T_cam0_velo: ``(4, 4)`` the ``Tr`` extrinsic.

    Returns:
        ``(F, 4, 4)`` ``T_cam0_0_cam0_i = T_cam0_velo @ T_velo0_veloi @ inv(T_cam0_velo)``, the
        first exactly the identity.
    """
    T_velo = np.linalg.inv(T_velo[0]) @ T_velo
    # change_frame(T, X) = inv(X) @ T @ X; with X = inv(T_cam0_velo) that is Tr @ T @ inv(Tr).
    T_cam = change_frame(T_velo, np.linalg.inv(T_cam0_velo))
    T_cam[0] = np.eye(4)
    return T_cam


def kitti_camera_to_velo(T_cam: np.ndarray, T_cam0_velo: np.ndarray) -> np.ndarray:
    """The inverse of :func:`velo_to_kitti_camera`: ``(F, 4, 4)`` KITTI-format poses ->
    LiDAR poses ``inv(T_cam0_velo) @ T_cam0_0_cam0_i @ T_cam0_velo`` relative to the first scan."""
    T_velo = change_frame(T_cam, T_cam0_velo)
    return np.linalg.inv(T_velo[0]) @ T_velo
