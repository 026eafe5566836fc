"""Readers of raw drives, each validated up front before any work starts: the KITTI odometry
layout, folders of point clouds and ROS bags (:mod:`hapose.datasets.formats`, one module a format),
all behind :func:`open_drive`, each giving a :class:`Drive`."""

from hapose.datasets.drive import Drive, DriveSequence
from hapose.datasets.drives import FORMATS, detect_format, open_drive, open_sequence
from hapose.datasets.kitti import KittiSequence, open_kitti, parse_sequences

__all__ = [
    "FORMATS", "Drive", "DriveSequence", "KittiSequence", "detect_format", "open_drive", "open_kitti", "open_sequence",
    "parse_sequences",
]
