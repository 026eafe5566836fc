"""What every drive format gives (:func:`hapose.datasets.open_drive`): the :class:`Drive` protocol,
and :class:`DriveSequence`, the drive that formats other than KITTI's layout read as one sequence.

:class:`~hapose.datasets.kitti.KittiSequence` (a sequence of a KITTI root) and
:class:`DriveSequence` (a folder of scans, a bag) are both a :class:`Drive`: the pipelines read
every drive through it alone, and ask for ``KittiSequence`` only where the KITTI layout lets them do
better (workers that read their own ``.bin`` files).
"""

from __future__ import annotations

import hashlib
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class Drive(Protocol):
    """One validated sequence of a drive, in any format.

    Attributes:
        name: the two-digit name it is stored under.
        source: its format as the store records it (``kitti-odometry``, ``point-cloud-folder``,
            ``rosbag``).
        frame_ids: ``(F,)`` int64 ``0 .. F - 1``, the scans' order.
        timestamps: ``(F,)`` float64 seconds.
        T_cam0_velo: ``(4, 4)`` the LiDAR-to-camera-0 extrinsic (identity where there is no
            calibration, recorded in ``assumed``).
        poses_velo: ``(F, 4, 4)`` GT ``T_velo0_veloi`` (LiDAR frame, relative to the first scan),
            or ``None``.
        bad_scans: 0-based index -> why the scan cannot be used (one line naming the file), for
            scans skipped with ``skip_bad_scans``.
        fingerprint: a cheap identity of the sources (``sha256:...``).
        assumed: what was assumed for lack of a file (``T_cam0_velo``, ``timestamps``) -> how.
        kitti_correction: whether KITTI's vertical-angle fix applies (KITTI's own data only).
        random_access: whether scans read out of order cost no more than in order.
    """

    @property
    def name(self) -> str: ...

    @property
    def source(self) -> str: ...

    @property
    def frame_ids(self) -> np.ndarray: ...

    @property
    def timestamps(self) -> np.ndarray: ...

    @property
    def T_cam0_velo(self) -> np.ndarray: ...

    @property
    def poses_velo(self) -> np.ndarray | None: ...

    @property
    def bad_scans(self) -> dict[int, str]: ...

    @property
    def fingerprint(self) -> str: ...

    @property
    def assumed(self) -> dict[str, str]: ...

    @property
    def kitti_correction(self) -> bool: ...

    @property
    def random_access(self) -> bool: ...

    def __len__(self) -> int: ...

    def load_scan(self, index: int) -> np.ndarray:
        """Scan ``index`` (0-based) as ``(N, 4)`` float32 x y z reflectance in the LiDAR frame."""
        ...

    def scan_origin(self, index: int) -> str:
        """Where scan ``index`` comes from, for messages."""
        ...


class ScanReader(Protocol):
    """How a :class:`DriveSequence` reads its scans (a folder's files, a bag's messages)."""

    @property
    def random_access(self) -> bool: ...

    def load(self, i: int) -> np.ndarray:
        """Scan ``i`` as ``(N, 4)`` float32 x y z reflectance."""
        ...

    def origin(self, i: int) -> str:
        """Where scan ``i`` comes from, for messages."""
        ...


@dataclass(frozen=True)
class DriveSequence:
    """One validated drive that is not in the KITTI layout, read as a sequence: a :class:`Drive`.

    Attributes:
        name: the two-digit name it is stored under.
        source: its format (``point-cloud-folder``, ``rosbag``).
        path: the drive.
        scans: the scan reader (:class:`~hapose.datasets.formats.folder.ScanFiles` or
            :class:`~hapose.datasets.formats.rosbag.BagScans`).
        frame_ids: ``(F,)`` int64 ``0 .. F - 1``, the scans' order.
        timestamps: ``(F,)`` float64 s.
        T_cam0_velo: ``(4, 4)`` from ``calib.txt``, or identity (recorded in ``assumed``).
        poses_velo: ``(F, 4, 4)`` GT ``T_velo0_veloi`` or None.
        bad_scans: index -> why (skipped with ``skip_bad_scans``).
        fingerprint: identity of the sources (names, sizes, side files).
        assumed: what was assumed for lack of a file (``T_cam0_velo``, ``timestamps``) -> how.
    """

    name: str
    source: str
    path: Path
    scans: ScanReader
    frame_ids: np.ndarray
    timestamps: np.ndarray
    T_cam0_velo: np.ndarray
    poses_velo: np.ndarray | None
    bad_scans: dict[int, str] = field(default_factory=dict)
    fingerprint: str = ""
    assumed: dict[str, str] = field(default_factory=dict)

    #: KITTI's vertical-angle fix belongs to KITTI's own data.
    kitti_correction = False

    def __len__(self) -> int:
        return len(self.frame_ids)

    @property
    def random_access(self) -> bool:
        """Whether scans read out of order cost no more than in order."""
        return self.scans.random_access

    def load_scan(self, index: int) -> np.ndarray:
        """Scan ``index`` (0-based) as ``(N, 4)`` float32 x y z reflectance in the LiDAR frame."""
        return self.scans.load(index)

    def scan_origin(self, index: int) -> str:
        """Where scan ``index`` comes from, for messages."""
        return self.scans.origin(index)


def source_fingerprint(source: str, name: str, side: list[Path], lines: Iterable[str]) -> str:
    """A :attr:`DriveSequence.fingerprint`: the source and name, each side file's name and
    contents, then ``lines`` (what names the scans: file names and sizes, a topic's span)."""
    h = hashlib.sha256(f"{source}:{name}\n".encode())
    for p in side:
        h.update(p.name.encode() + b"\n" + p.read_bytes() + b"\n")
    for line in lines:
        h.update(line.encode())
    return "sha256:" + h.hexdigest()
