"""Readers of raw drives, each validated up front before any work starts: the KITTI odometry
layout, folders of point clouds and ROS bags, all behind :func:`open_drive`."""

from hapose.datasets.drives import FORMATS, DriveSequence, detect_format, open_drive, open_sequence
from hapose.datasets.kitti import KittiSequence, open_kitti, parse_sequences

__all__ = [
    "FORMATS", "DriveSequence", "KittiSequence", "detect_format", "open_drive", "open_kitti", "open_sequence",
    "parse_sequences",
]
