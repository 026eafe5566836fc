"""Whole-drive trajectories from window estimates, and the LiDAR-to-KITTI-camera conversion.

Pure array functions shared by ``hapose predict`` (the network's windows) and the classical
baselines (``hapose.baselines``), so both write exactly the same kind of trajectory. Poses are
``(..., 4, 4)`` float64; "velo" is the LiDAR frame, "cam0" KITTI's camera 0.
"""

from __future__ import annotations

import numpy as np

from hapose.geometry import change_frame, inverse, make_se3, relative_to_first, velo_to_kitti_camera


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
        ``(F, 4, 4)`` ``T_velo0_veloi``, poses in the first scan's frame.
    """
    T = np.full((num_scans, 4, 4), np.nan)
    T[0] = np.eye(4)
    for s, P in zip(starts, window_poses):
        if np.isnan(T[s, 0, 0]):
            raise ValueError(f"window at {s} starts on a scan no earlier window reached")
        T[s + 1 : s + len(P)] = T[s] @ P[1:]
    return T


def stitch_graph(
    num_scans: int, starts: list[int], window_poses: list[np.ndarray], *, iterations: int = 100
) -> np.ndarray:
    """Fuse all windows' pair estimates in one pose graph (Open3D, Levenberg-Marquardt).

    Every window contributes an edge for each pair (i, j) of its scans with the estimated
    ``T_i_j``; the chained trajectory is the initial guess; scan 0 is fixed.

    Args:
        num_scans, starts, window_poses: as for :func:`stitch_chain`.
        iterations: Levenberg-Marquardt iterations at most.

    Returns:
        ``(F, 4, 4)`` ``T_velo0_veloi``.
    """
    import open3d as o3d

    init = stitch_chain(num_scans, starts, window_poses)
    graph = o3d.pipelines.registration.PoseGraph()
    for k in range(num_scans):
        graph.nodes.append(o3d.pipelines.registration.PoseGraphNode(init[k]))
    info = np.eye(6)
    for s, P in zip(starts, window_poses):
        for a in range(len(P)):
            for b in range(a + 1, len(P)):
                # Open3D's edge maps the source node (s + b) into the target node (s + a).
                T_a_b = inverse(P[a]) @ P[b]
                graph.edges.append(o3d.pipelines.registration.PoseGraphEdge(s + b, s + a, T_a_b, info, uncertain=False))
    option = o3d.pipelines.registration.GlobalOptimizationOption(
        max_correspondence_distance=1.0, edge_prune_threshold=1.0, reference_node=0
    )
    criteria = o3d.pipelines.registration.GlobalOptimizationConvergenceCriteria()
    criteria.max_iteration = iterations
    with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
        o3d.pipelines.registration.global_optimization(
            graph, o3d.pipelines.registration.GlobalOptimizationLevenbergMarquardt(), criteria, option
        )
    return relative_to_first(np.stack([np.asarray(n.pose) for n in graph.nodes]))


STITCHERS = {"chain": stitch_chain, "graph": stitch_graph}


def drive_trajectory(
    poses_velo: np.ndarray, valid: np.ndarray, timestamps: np.ndarray, T_cam0_velo: np.ndarray
) -> np.ndarray:
    """The KITTI-format trajectory of a whole sequence from the poses of its valid scans.

    Args:
        poses_velo: ``(valid.sum(), 4, 4)`` ``T_velo0_veloi`` of the scans that took part.
        valid: ``(F,)`` which scans took part (False: missing, interpolated in time).
        timestamps: ``(F,)`` seconds.
        T_cam0_velo: the extrinsic.

    Returns:
        ``(F, 4, 4)`` ``T_cam0_0_cam0_i`` (:func:`velo_to_kitti_camera`), the first exactly the
        identity.
    """
    T_velo = np.full((len(valid), 4, 4), np.nan)
    T_velo[valid] = poses_velo
    return velo_to_kitti_camera(interpolate_missing(T_velo, valid, timestamps), T_cam0_velo)


def assemble_trajectory(
    window_poses: list[np.ndarray],
    starts: list[int],
    valid: np.ndarray,
    timestamps: np.ndarray,
    T_cam0_velo: np.ndarray,
    stitch: str = "chain",
) -> np.ndarray:
    """Window outputs -> the KITTI-format trajectory of a whole sequence.

    Args:
        window_poses: per window ``(w, 4, 4)`` LiDAR poses ``T_first_k`` of its scans.
        starts: window starts, as indices into the valid scans.
        valid, timestamps, T_cam0_velo: as for :func:`drive_trajectory`.
        stitch: ``chain`` or ``graph`` (:data:`STITCHERS`).

    Returns:
        ``(F, 4, 4)`` ``T_cam0_0_cam0_i``, the first exactly the identity.
    """
    return drive_trajectory(STITCHERS[stitch](int(valid.sum()), starts, window_poses), valid, timestamps, T_cam0_velo)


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


def kitti_camera_to_velo(T_cam: np.ndarray, T_cam0_velo: np.ndarray) -> np.ndarray:
    """The inverse of :func:`velo_to_kitti_camera`: ``(F, 4, 4)`` KITTI-format poses ->
    LiDAR poses ``inv(T_cam0_velo) @ T_cam0_0_cam0_i @ T_cam0_velo`` relative to the first scan."""
    return relative_to_first(change_frame(T_cam, T_cam0_velo))
