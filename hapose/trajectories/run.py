"""A trajectory run folder, as ``hapose predict`` and ``hapose baseline`` write it, so that
``hapose evaluate`` scores every method the same way.

``OUT_DIR/XX.txt`` per sequence (KITTI format, camera-0 frame through the sequence's
``T_cam0_velo``, identity first, written atomically) and ``OUT_DIR/run.json``: the method, its
resolved parameters, its sources, per-sequence figures (``seconds_per_window`` among them) and
the totals.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

import hapose
from hapose.trajectories.kitti_format import write_kitti_poses, write_text_atomic
from hapose.trajectories.stitch import drive_trajectory

FRAME = "KITTI camera 0: T_cam0_0_cam0_i = T_cam0_velo @ T_velo0_veloi @ inv(T_cam0_velo)"


class TrajectoryRun:
    """Writes one run folder: :meth:`write_sequence` for each sequence, then :meth:`finish`.

    Args:
        out_dir: the folder (created when missing).
        method: the method's name (``hapose``, ``kiss-icp``, ...).
    """

    def __init__(self, out_dir: str | Path, method: str):
        self.out_dir = Path(out_dir)
        self.out_dir.mkdir(parents=True, exist_ok=True)
        self.method = method
        self.sequences: dict[str, dict] = {}
        self.scans = 0

    def write_sequence(self, name: str, poses_velo: np.ndarray, valid: np.ndarray, timestamps: np.ndarray,
                       T_cam0_velo: np.ndarray, info: dict) -> Path:
        """Write ``XX.txt`` from the valid scans' poses (missing ones interpolated in time,
        :func:`~hapose.trajectories.stitch.drive_trajectory`) and keep ``info`` for run.json.

        Args:
            poses_velo: ``(valid.sum(), 4, 4)`` ``T_velo0_veloi`` of the scans that took part.
            valid: ``(F,)``; timestamps: ``(F,)`` s; T_cam0_velo: the extrinsic.
            info: the sequence's figures (``num_scans``, ``windows``, ``seconds_per_window``, ...).
        """
        path = write_kitti_poses(
            self.out_dir / f"{name}.txt", drive_trajectory(poses_velo, valid, timestamps, T_cam0_velo)
        )
        self.sequences[name] = info
        self.scans += len(valid)
        return path

    def finish(self, *, parameters: dict, sources: dict, seconds: float, notes: dict | None = None) -> Path:
        """Write ``run.json``.

        Args:
            parameters: the method's resolved parameters (plain data).
            sources: what the trajectories were made from (checkpoint, store, KITTI root, ...).
            seconds: wall time of the whole run.
            notes: definitions a reader needs (how a timing is measured).
        """
        record = {
            "hapose_version": hapose.__version__,
            "method": self.method,
            **sources,
            "parameters": parameters,
            "sequences": self.sequences,
            "seconds": seconds,
            "scans_per_second": self.scans / seconds if seconds else 0.0,
            **(notes or {}),
            "frame": FRAME,
        }
        return write_text_atomic(self.out_dir / "run.json", json.dumps(record, indent=2))
