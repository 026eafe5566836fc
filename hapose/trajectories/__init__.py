"""Trajectories on disk and in memory: KITTI-format pose files (validated reader, atomic writer)
and the window stitching and frame conversion shared by prediction and the baselines."""

from hapose.trajectories.kitti_format import (
    read_kitti_poses,
    write_kitti_poses,
    write_text_atomic,
)
from hapose.trajectories.stitch import (
    interpolate_missing,
    kitti_camera_to_velo,
    stitch_chain,
    velo_to_kitti_camera,
    window_starts,
)

__all__ = [
    "interpolate_missing",
    "kitti_camera_to_velo",
    "read_kitti_poses",
    "stitch_chain",
    "velo_to_kitti_camera",
    "window_starts",
    "write_kitti_poses",
    "write_text_atomic",
]
