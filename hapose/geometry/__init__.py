"""Pure SE(3)/SO(3) functions on ``(..., 4, 4)`` and ``(..., 3, 3)`` numpy arrays; no IO.

This layer imports nothing else of hapose.
"""

from hapose.geometry.se3 import (
    change_frame,
    compose,
    consecutive_relative,
    from_kitti_rows,
    inverse,
    is_rigid,
    make_se3,
    nearest_rigid,
    relative_to_first,
    rigid_problem,
    rotation_about_axis,
    to_kitti_rows,
    velo_to_kitti_camera,
)

__all__ = [
    "change_frame",
    "compose",
    "consecutive_relative",
    "from_kitti_rows",
    "inverse",
    "is_rigid",
    "rigid_problem",
    "make_se3",
    "nearest_rigid",
    "relative_to_first",
    "velo_to_kitti_camera",
    "rotation_about_axis",
    "to_kitti_rows",
]
