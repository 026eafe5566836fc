"""``--drive-format kitti``: the KITTI odometry layout, ``ROOT/sequences/XX/velodyne/NNNNNN.bin``
with ``calib.txt``, ``times.txt`` and optional ``ROOT/poses/XX.txt``; a root of several sequences,
chosen with ``--sequences``. Its reader is :mod:`hapose.datasets.kitti` (through pykitti)."""

from __future__ import annotations

from pathlib import Path

from hapose.datasets.formats.registry import DriveFormat
from hapose.datasets.kitti import KittiSequence, open_kitti

DESCRIPTION = "the KITTI odometry layout, ROOT/sequences/XX/velodyne/NNNNNN.bin"


def detect(path: Path) -> bool:
    """A folder holding ``sequences/``."""
    return path.is_dir() and (path / "sequences").is_dir()


def open_root(
    path: Path, *, sequences: list[str] | str | None = None, skip_bad_scans: bool = False
) -> list[KittiSequence]:
    """The sequences of the KITTI root at ``path`` (:func:`~hapose.datasets.kitti.open_kitti`)."""
    return open_kitti(path, sequences, skip_bad_scans=skip_bad_scans)


FORMAT = DriveFormat(name="kitti", description=DESCRIPTION, options=("sequences",), detect=detect, open=open_root,
                     priority=10)
