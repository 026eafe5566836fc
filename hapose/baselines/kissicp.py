"""``kiss-icp``: KISS-ICP (Vizzo et al., RA-L 2023) through its Python API, ``KissICP.register_frame``.

Each scan is read through the :class:`~hapose.baselines.base.ScanSource`, gets hapose's KITTI
vertical-angle correction (:func:`hapose.preprocess.steps.correct_vertical_angle`, on by default)
and goes to ``register_frame``; the pose after each frame is the scan's pose. ``register_frame``
itself never applies the correction (kiss-icp does it in its KITTI dataset loader, which hapose
does not use), so it is applied exactly once.

Deskewing needs a time per point, which KITTI's scans do not store. With ``deskew`` on, each point
gets the time at which the HDL-64E, spinning clockwise seen from above and starting behind the
car, swept its azimuth (:func:`kitti_point_times`); kiss-icp normalises the times of a scan to
``[0, 1]`` and references the deskewed scan to the time of its last point. Off (the default), no
times are passed and kiss-icp leaves the scan as it is, which is what its own KITTI loader does.
"""

from __future__ import annotations

import time

import numpy as np
from pydantic import Field

from hapose.baselines.base import BaselineResult, ScanSource
from hapose.config import StrictModel
from hapose.geometry import relative_to_first
from hapose.trajectories.stitch import window_starts


class KissICPConfig(StrictModel):
    """Parameters of ``kiss-icp``; ``None`` and the rest are kiss-icp's own defaults."""

    voxel_size: float | None = Field(None, gt=0.0, description="map voxel (m); None: max_range / 100, kiss-icp's rule")
    max_range: float = Field(100.0, gt=0.0)
    min_range: float = Field(0.0, ge=0.0)
    max_points_per_voxel: int = Field(20, ge=1)
    deskew: bool = False
    kitti_correction: bool = True
    correction_angle_deg: float = 0.205
    max_num_threads: int = Field(0, ge=0, description="kiss-icp's threads; 0 lets it choose")
    window: int = Field(10, ge=2, description="W of the time-per-window accounting (kiss-icp is not windowed)")

    @property
    def resolved_voxel_size(self) -> float:
        return self.voxel_size if self.voxel_size is not None else self.max_range / 100.0

    @property
    def usable_range(self) -> tuple[float, float]:
        """The distances (m, both excluded) of the points kiss-icp registers: its own range filter."""
        return self.min_range, self.max_range


def kitti_point_times(points: np.ndarray) -> np.ndarray:
    """Per-point acquisition time within a KITTI sweep, from the point's azimuth.

    The scanner turns clockwise seen from above (azimuth ``atan2(y, x)`` decreasing) and a sweep
    starts and ends behind the car, so it faces forward (``+x``) half-way, when KITTI triggers
    its cameras.

    Args:
        points: ``(N, 3+)`` x y z in the LiDAR frame (x forward, y left, z up).

    Returns:
        ``(N,)`` float64 in ``[0, 1]``: 0 behind (left side), 0.5 ahead, 1 behind (right side).
    """
    azimuth = np.arctan2(points[:, 1].astype(np.float64), points[:, 0].astype(np.float64))
    return 0.5 - azimuth / (2.0 * np.pi)


class KissICPBaseline:
    """The ``kiss-icp`` baseline.

    Args:
        config: its parameters (default: kiss-icp's defaults, hapose's KITTI correction on).
    """

    name = "kiss-icp"

    def __init__(self, config: KissICPConfig | None = None):
        self._config = config or KissICPConfig()

    @property
    def config(self) -> KissICPConfig:
        return self._config

    def version(self) -> str:
        from importlib.metadata import version

        return f"kiss-icp {version('kiss-icp')}"

    def kiss_config(self):
        """The kiss-icp ``KISSConfig`` these parameters stand for (fresh sections, nothing shared)."""
        from kiss_icp.config import KISSConfig
        from kiss_icp.config.config import (
            AdaptiveThresholdConfig,
            DataConfig,
            MappingConfig,
            RegistrationConfig,
        )

        c = self.config
        return KISSConfig(
            data=DataConfig(max_range=c.max_range, min_range=c.min_range, deskew=c.deskew),
            mapping=MappingConfig(voxel_size=c.resolved_voxel_size, max_points_per_voxel=c.max_points_per_voxel),
            registration=RegistrationConfig(max_num_threads=c.max_num_threads),
            adaptive_threshold=AdaptiveThresholdConfig(),
        )

    def frame_input(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """What ``register_frame`` receives for one raw scan: ``(N, 3)`` float64 corrected
        points and ``(N,)`` point times (``(0,)`` without deskewing)."""
        from hapose.preprocess.steps import correct_vertical_angle

        c = self.config
        pts = correct_vertical_angle(points, c.correction_angle_deg) if c.kitti_correction else points
        xyz = np.ascontiguousarray(pts[:, :3], dtype=np.float64)
        times = kitti_point_times(xyz) if c.deskew else np.zeros(0, dtype=np.float64)
        return xyz, times

    def estimate(self, source: ScanSource, *, progress: bool = False, desc: str = "") -> BaselineResult:
        """Run KISS-ICP over every scan of ``source`` in order.

        Returns:
            Poses ``T_velo0_veloi``; ``windows`` is the tiling into windows of ``config.window``
            scans with one shared scan, for the time-per-window figure.
        """
        from kiss_icp.kiss_icp import KissICP
        from tqdm.auto import tqdm

        F = len(source)
        t0 = time.perf_counter()
        odometry = KissICP(self.kiss_config())
        poses = np.empty((F, 4, 4))
        for i in tqdm(range(F), desc=desc or self.name, unit="scan", disable=not progress):
            xyz, times = self.frame_input(source.load_scan(i))
            odometry.register_frame(xyz, times)
            poses[i] = odometry.last_pose
        poses = relative_to_first(poses)
        poses[0] = np.eye(4)
        seconds = time.perf_counter() - t0
        w = min(self.config.window, F)
        windows = len(window_starts(F, w, max(w - 1, 1)))
        return BaselineResult(poses_velo=poses, windows=windows, seconds=seconds, worker_seconds=seconds)
