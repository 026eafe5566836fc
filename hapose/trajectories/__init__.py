"""Trajectories on disk and in memory: KITTI pose files and TUM trajectory files (validated
readers, atomic writers), the names they go by in a folder, the window stitching and frame
conversion shared by prediction and the baselines, and the run folder both write."""

from hapose.trajectories.files import (
    FORMATS,
    find_trajectory_file,
    read_sequence_trajectory,
    read_trajectory,
    trajectory_file_name,
    trajectory_files,
)
from hapose.trajectories.kitti_format import (
    read_kitti_poses,
    write_kitti_poses,
    write_text_atomic,
)
from hapose.trajectories.quality_file import QUALITY_SUFFIX, quality_file_name, read_quality, write_quality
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
from hapose.trajectories.tum_format import read_tum_poses, write_tum_poses

__all__ = [
    "QUALITY_SUFFIX",
    "quality_file_name",
    "read_quality",
    "write_quality",
    "FORMATS",
    "STITCHERS",
    "TrajectoryRun",
    "assemble_trajectory",
    "drive_trajectory",
    "find_trajectory_file",
    "interpolate_missing",
    "kitti_camera_to_velo",
    "read_kitti_poses",
    "read_sequence_trajectory",
    "read_trajectory",
    "read_tum_poses",
    "stitch_chain",
    "stitch_graph",
    "trajectory_file_name",
    "trajectory_files",
    "velo_to_kitti_camera",
    "window_starts",
    "write_kitti_poses",
    "write_text_atomic",
    "write_tum_poses",
]
