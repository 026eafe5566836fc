"""Trajectories on disk and in memory: KITTI-format pose files (validated reader, atomic writer),
the window stitching and frame conversion shared by prediction and the baselines, and the run
folder both write."""

from hapose.trajectories.kitti_format import (
    read_kitti_poses,
    write_kitti_poses,
    write_text_atomic,
)
from hapose.trajectories.run import TrajectoryRun
from hapose.trajectories.stitch import (
    STITCHERS,
    assemble_trajectory,
    drive_trajectory,
    interpolate_missing,
    kitti_camera_to_velo,
    stitch_chain,
    stitch_graph,
    velo_to_kitti_camera,
    window_starts,
)

__all__ = [
    "STITCHERS",
    "TrajectoryRun",
    "assemble_trajectory",
    "drive_trajectory",
    "interpolate_missing",
    "kitti_camera_to_velo",
    "read_kitti_poses",
    "stitch_chain",
    "stitch_graph",
    "velo_to_kitti_camera",
    "window_starts",
    "write_kitti_poses",
    "write_text_atomic",
]
