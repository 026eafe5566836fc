"""A trajectory run folder, as ``hapose predict`` and ``hapose baseline`` write it, so that
``hapose evaluate`` scores every method the same way.

``OUT_DIR/XX.txt`` per sequence (KITTI format; ``XX.tum`` in TUM format, with the scans'
timestamps; camera-0 frame through the sequence's ``T_cam0_velo``, identity first, written
atomically) and ``OUT_DIR/run.json``: the method, its resolved parameters, its sources, the
format, per-sequence figures (``seconds_per_window`` among them) and the totals.
"""

from __future__ import annotations

import json
import logging
import re
from pathlib import Path

import numpy as np

import hapose
from hapose.errors import OutputError
from hapose.trajectories.files import FORMATS, check_format, run_record, trajectory_file_name
from hapose.trajectories.kitti_format import write_kitti_poses, write_text_atomic
from hapose.trajectories.quality_file import quality_file_name, write_quality
from hapose.trajectories.stitch import drive_trajectory
from hapose.trajectories.tum_format import write_tum_poses

logger = logging.getLogger(__name__)

FRAME = "KITTI camera 0: T_cam0_0_cam0_i = T_cam0_velo @ T_velo0_veloi @ inv(T_cam0_velo)"


def make_output_dir(out_dir: Path, files: str = "XX.txt") -> None:
    """Create ``out_dir`` (and its parents) unless it is a folder already; ``files`` names what
    goes there, for the message.

    Raises:
        OutputError: it, or a folder above it, is a file, or it cannot be created.
    """
    for p in (out_dir, *out_dir.parents):
        if p.exists() and not p.is_dir():
            what = "a file" if p.is_file() else "not a folder"
            where = "" if p == out_dir else f" (in {out_dir})"
            raise OutputError(
                f"{p} is {what}{where}; expected a folder for {files} and run.json: choose another OUT_DIR"
            )
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"{out_dir} cannot be created ({exc.strerror}); choose another OUT_DIR") from None


def check_not_foreign(out_dir: Path, pose_format: str = "kitti") -> None:
    """Refuse a folder whose files of the names a run of ``pose_format`` writes (``XX.txt``,
    ``XX.tum``) another tool or a person wrote: one that holds such a file but no ``run.json`` of
    a hapose run. (Files of the other format are left as they are, and not replaced.)

    Raises:
        OutputError: naming the first such file.
    """
    written = re.compile(r"\d{2}" + re.escape(trajectory_file_name("", pose_format)))
    theirs = sorted(p for p in out_dir.iterdir() if written.fullmatch(p.name) and p.is_file())
    record = run_record(out_dir) if theirs else None
    if theirs and not (record and "hapose_version" in record and "method" in record):
        raise OutputError(
            f"{theirs[0]} was not written by hapose ({out_dir} holds no run.json of a hapose run), and a trajectory "
            "file hapose did not write is never replaced; choose another OUT_DIR"
        )


class TrajectoryRun:
    """Writes one run folder: :meth:`write_sequence` for each sequence, then :meth:`finish`.

    Args:
        out_dir: the folder (created with its parents when missing; an existing one is written
            into, its other files left as they are).
        method: the method's name (``hapose``, ``kiss-icp``, ...).
        pose_format: ``kitti`` (``XX.txt``) or ``tum`` (``XX.tum``, with the scans' timestamps);
            the poses are the same.

    Raises:
        ConfigError: an unknown format.
        OutputError: ``out_dir`` or a folder above it is a file, or it cannot be created, or it
            holds a trajectory file under a name this run writes (``XX.txt``, ``XX.tum``) but no
            ``run.json`` of a hapose run: a file hapose did not write (a folder of GT poses) is
            never replaced.
    """

    def __init__(self, out_dir: str | Path, method: str, pose_format: str = "kitti"):
        self.pose_format = check_format(pose_format)
        self.out_dir = Path(out_dir)
        make_output_dir(self.out_dir, trajectory_file_name("XX", pose_format))
        check_not_foreign(self.out_dir, self.pose_format)
        self.method = method
        self.sequences: dict[str, dict] = {}
        self.paths: dict[str, Path] = {}
        self.scans = 0

    def write_sequence(self, name: str, poses_velo: np.ndarray, valid: np.ndarray, timestamps: np.ndarray,
                       T_cam0_velo: np.ndarray, info: dict) -> Path:
        """Write ``XX.txt`` (or ``XX.tum``) from the valid scans' poses (missing ones
        interpolated in time, :func:`~hapose.trajectories.stitch.drive_trajectory`) and keep
        ``info`` for run.json. A sequence's file in the other format, left by an earlier run into
        the same folder, is left as it is (hapose deletes nothing it may not have written):
        ``hapose evaluate`` reads the format ``run.json`` names
        (:func:`~hapose.trajectories.files.trajectory_files`).

        Args:
            poses_velo: ``(valid.sum(), 4, 4)`` ``T_velo0_veloi`` of the scans that took part.
            valid: ``(F,)``; timestamps: ``(F,)`` s; T_cam0_velo: the extrinsic.
            info: the sequence's figures (``num_scans``, ``windows``, ``seconds_per_window``, ...).
        """
        T_world_cam0 = drive_trajectory(poses_velo, valid, timestamps, T_cam0_velo)
        path = self.out_dir / trajectory_file_name(name, self.pose_format)
        if self.pose_format == "tum":
            write_tum_poses(path, timestamps, T_world_cam0)
        else:
            write_kitti_poses(path, T_world_cam0)
        for other in FORMATS:
            older = self.out_dir / trajectory_file_name(name, other)
            if other != self.pose_format and older.is_file():
                logger.info("%s, of an earlier run, is left as it is; run.json names %s as this run's format",
                            older, self.pose_format)
        self.sequences[name] = info
        self.paths[name] = path
        self.scans += len(valid)
        return path

    def write_quality(self, name: str, columns: dict[str, np.ndarray]) -> Path:
        """Write ``XX.quality.csv``, the sequence's per-scan quality (one row a scan of the
        sequence), beside its trajectory file."""
        return write_quality(self.out_dir / quality_file_name(name), columns)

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
            "format": self.pose_format,
            **sources,
            "parameters": parameters,
            "sequences": self.sequences,
            "seconds": seconds,
            "scans_per_second": self.scans / seconds if seconds else 0.0,
            **(notes or {}),
            "frame": FRAME,
        }
        return write_text_atomic(self.out_dir / "run.json", json.dumps(record, indent=2))
