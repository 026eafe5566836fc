"""The one interface every baseline implements: scans in, LiDAR poses out.

A baseline reads scans from a :class:`ScanSource` (a validated KITTI sequence, or scans held in
memory) in order and returns :class:`BaselineResult`, whose ``poses_velo`` are the ``(F, 4, 4)``
LiDAR poses ``T_velo0_veloi`` relative to the first scan. Writing them as KITTI files is the
pipeline's job (:mod:`hapose.pipelines.baselines`), so a baseline has no side effects.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class ScanSource(Protocol):
    """Random access to a drive's scans; :class:`~hapose.datasets.kitti.KittiSequence` is one.

    Must pickle cheaply: parallel baselines send it to worker processes, which read the scans
    they need themselves.
    """

    def __len__(self) -> int: ...

    def load_scan(self, index: int) -> np.ndarray:
        """Scan ``index`` as ``(N, 4)`` float32 x y z reflectance in its LiDAR frame."""
        ...


@dataclass(frozen=True)
class ArrayScans:
    """Scans held in memory as a :class:`ScanSource` (synthetic drives, tests).

    Attributes:
        scans: one ``(N_i, 3 or 4)`` array per scan, LiDAR frame; a missing reflectance is 0.
    """

    scans: tuple[np.ndarray, ...]

    def __len__(self) -> int:
        return len(self.scans)

    def load_scan(self, index: int) -> np.ndarray:
        s = np.asarray(self.scans[index], dtype=np.float32)
        if s.shape[1] == 3:
            s = np.hstack([s, np.zeros((len(s), 1), dtype=np.float32)])
        return s


@dataclass(frozen=True)
class SubsetScans:
    """The scans ``indices`` of another source, renumbered ``0 .. len(indices) - 1`` (a drive
    without its broken scans)."""

    source: ScanSource
    indices: tuple[int, ...]

    def __len__(self) -> int:
        return len(self.indices)

    def load_scan(self, index: int) -> np.ndarray:
        return self.source.load_scan(self.indices[index])


#: The fewest usable points (finite, within the method's range) a raw scan must keep to be
#: registered: hapose's floor under ``padding.min_points``, Open3D's 30-neighbour normals and an ICP
#: that is more than a guess. A real LiDAR scan keeps tens of thousands; below it a scan is an
#: all-NaN, all-zero or all-out-of-range file, which kiss-icp would pass over by extrapolating
#: the motion and Open3D's ICP would register as the identity, silently either way.
MIN_USABLE_POINTS = 32


def unusable_reason(points: np.ndarray, usable_range: tuple[float, float], method: str) -> str | None:
    """Why a raw scan cannot be registered by ``method``: fewer than :data:`MIN_USABLE_POINTS`
    points that are finite and strictly within ``usable_range`` (m from the sensor; kiss-icp's own
    rule); ``None`` when it can.

    Args:
        points: ``(N, 3+)`` x y z [reflectance] in the LiDAR frame.
        usable_range: ``(min, max)`` distance from the sensor, both excluded.
        method: the baseline's name, for the reason.

    Returns:
        ``"keeps 0 points kiss-icp can register, fewer than 32 (all 2000 are NaN or inf)"``, or ``None``.
    """
    xyz = np.asarray(points)[:, :3].astype(np.float64)
    with np.errstate(over="ignore", invalid="ignore"):
        r = np.linalg.norm(xyz, axis=1)  # NaN or inf for a point that is not finite: never within the range
    lo, hi = usable_range
    n = int(np.count_nonzero((r > lo) & (r < hi)))
    if n >= MIN_USABLE_POINTS:
        return None
    total, finite = len(xyz), int(np.count_nonzero(np.isfinite(xyz).all(axis=1)))
    span = f"{lo:g}-{hi:g} m"
    if total == 0:
        why = "the file holds no point"
    elif finite == 0:
        why = f"all {total} are NaN or inf"
    elif n == 0:
        why = f"none of its {finite} finite points lies in the range {span}"
    else:
        why = f"{n} of its {total} points are finite and within {span}"
    return f"keeps {n} point{'' if n == 1 else 's'} {method} can register, fewer than {MIN_USABLE_POINTS} ({why})"


@dataclass
class BaselineResult:
    """What one baseline run on one drive produced.

    Attributes:
        poses_velo: ``(F, 4, 4)`` float64 ``T_velo0_veloi``, the first exactly the identity.
        windows: the windows of W scans the drive was cut into (stride W - 1). A method that is
            not windowed reports the same tiling, so time per window compares like with like.
        seconds: wall time of the whole estimate, reading and per-scan preparation included.
        worker_seconds: summed time of the work items (one core's cost); equals ``seconds``
            for a serial run.
        details: method-specific figures (per-window edge counts, ...), JSON-serialisable.
    """

    poses_velo: np.ndarray
    windows: int
    seconds: float
    worker_seconds: float
    details: dict = field(default_factory=dict)

    @property
    def seconds_per_window(self) -> float:
        return self.seconds / self.windows if self.windows else 0.0

    @property
    def worker_seconds_per_window(self) -> float:
        return self.worker_seconds / self.windows if self.windows else 0.0


class Baseline(Protocol):
    """A classical odometry method behind the common interface.

    Attributes:
        name: the name ``hapose baseline`` knows it by.
        config: its resolved, validated parameters (a pydantic model).
    """

    name: str

    @property
    def config(self): ...

    def version(self) -> str:
        """The version of the library doing the work, for ``run.json``."""
        ...

    def estimate(self, source: ScanSource, *, progress: bool = False, desc: str = "") -> BaselineResult:
        """Estimate the poses of every scan of ``source`` relative to its first scan."""
        ...
