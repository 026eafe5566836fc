"""``hapose render``: the seed paper's alignment figure for one window of a drive (a KITTI root,
a folder of scans or a ROS bag: :func:`hapose.datasets.open_drive`).

Top views of the window's scans, one colour per scan: unaligned (each in its own frame), aligned
with each given trajectory (``NAME=DIR``, DIR holding ``XX.txt`` or ``XX.tum`` as ``hapose predict``
and ``hapose baseline`` write, or another name of :mod:`hapose.trajectories.files`; or a pose
file, TUM when named ``*.tum`` or ``*_tum.txt``, else KITTI), and aligned with the GT when the drive has
it. Every trajectory is re-anchored at the window's first scan, so the panels share its frame.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hapose.errors import ConfigError, InvalidDatasetError

logger = logging.getLogger(__name__)


@dataclass
class RenderResult:
    """What was drawn: the PNG, its panel titles in order and, per given trajectory, its window
    APE against the GT ``(translation m, rotation rad)`` when the GT exists."""

    path: Path
    panels: list[str] = field(default_factory=list)
    window_ape: dict[str, tuple[float, float]] = field(default_factory=dict)
    frames: list[int] = field(default_factory=list)


def parse_pose_specs(specs: list[str]) -> list[tuple[str, Path]]:
    """``["NAME=DIR", ...]`` -> ``[(name, path), ...]``.

    Raises:
        ConfigError: a spec without a name or a path, or a name given twice.
    """
    out: list[tuple[str, Path]] = []
    for spec in specs:
        name, sep, path = spec.partition("=")
        if not sep or not name.strip() or not path.strip():
            raise ConfigError(
                f"--poses {spec!r}: expected NAME=DIR, a panel name and a folder of trajectory files XX.txt or XX.tum "
                "(or one pose file)"
            )
        name = name.strip()
        if any(n == name for n, _ in out):
            raise ConfigError(f"--poses: the name {name!r} is given twice; give each trajectory its own name")
        out.append((name, Path(path.strip())))
    return out


def run_render(
    drive: str | Path,
    sequence: str,
    start: int,
    out_png: str | Path,
    *,
    window: int = 10,
    poses: list[str] | None = None,
    max_range: float = 40.0,
    voxel_size: float = 0.2,
    max_points: int = 20_000,
    panel_px: int = 600,
    drive_options: dict | None = None,
) -> RenderResult:
    """Draw the alignment figure of frames ``start .. start + window - 1`` of ``sequence``.

    Args:
        drive: a KITTI odometry root (GT from its ``poses/XX.txt`` when present), or a drive of
            another format read as ``sequence`` (GT from its pose file, when it has one).
        sequence: e.g. ``"07"``.
        start: index of the window's first scan.
        out_png: the PNG to write.
        window: W, scans drawn.
        poses: ``NAME=DIR`` specs, one panel each, in order.
        max_range: points farther than this (m) from their sensor are not drawn.
        voxel_size: drawn points are thinned to one per voxel of this size (m) ...
        max_points: ... and at most this many per scan (a seeded random subset).
        panel_px: each panel's size in pixels (the image is ``panels * panel_px`` wide).
        drive_options: :func:`hapose.datasets.open_drive`'s ``format``, ``topic``, ...

    Raises:
        ConfigError: a bad spec or window.
        DatasetNotFoundError, InvalidDatasetError: a bad drive or pose file.
    """
    from hapose.datasets import open_sequence, parse_sequences
    from hapose.eval.metrics import window_ape
    from hapose.eval.plots import plot_alignment, pyplot
    from hapose.preprocess.steps import crop_range, voxel_downsample
    from hapose.trajectories import (
        find_trajectory_file,
        kitti_camera_to_velo,
        read_trajectory,
        velo_to_kitti_camera,
    )

    specs = parse_pose_specs(poses or [])
    if window < 2:
        raise ConfigError(f"--window {window}: a window needs at least 2 scans")
    if not (max_range > 0 and voxel_size > 0 and max_points > 0):
        raise ConfigError("max_range, voxel_size and max_points must be positive")
    pyplot()  # a missing matplotlib fails before any reading
    names = parse_sequences(str(sequence))
    if names is None or len(names) != 1:
        raise ConfigError(f"--sequence {sequence!r}: the figure shows one sequence; give one, e.g. 07")
    seq = open_sequence(drive, names[0], **(drive_options or {}))
    F = len(seq)
    if window > F:
        raise ConfigError(f"--window {window}: sequence {seq.name} holds {F} scans; use --window 2 to {F}")
    if not 0 <= start <= F - window:
        raise ConfigError(
            f"--start {start}: a window of {window} scans must lie inside sequence {seq.name}'s {F} scans; "
            f"use --start 0 to {F - window}"
        )
    sl = slice(start, start + window)

    trajectories: list[tuple[str, np.ndarray]] = []
    for name, path in specs:
        file = find_trajectory_file(path, seq.name) if path.is_dir() else path
        T_cam, _ = read_trajectory(file)
        if len(T_cam) != F:
            raise InvalidDatasetError(
                f"{file} has {len(T_cam)} poses but sequence {seq.name} holds {F} scans; "
                "a trajectory needs one pose per scan (line i for scan i)"
            )
        trajectories.append((name, kitti_camera_to_velo(T_cam, seq.T_cam0_velo)))

    clouds = []
    for i in range(start, start + window):
        pts = crop_range(seq.load_scan(i), 0.0, max_range)
        pts = voxel_downsample(pts, voxel_size)[:, :3]
        if len(pts) > max_points:
            keep = np.random.default_rng([0, i]).choice(len(pts), max_points, replace=False)
            pts = pts[np.sort(keep)]
        clouds.append(pts.astype(np.float64))

    def window_poses(T: np.ndarray) -> np.ndarray:
        return np.linalg.inv(T[start]) @ T[sl]

    result = RenderResult(path=Path(out_png), frames=[int(f) for f in seq.frame_ids[sl]])
    panels: list[tuple[str, np.ndarray | None]] = [("unaligned (each scan in its own frame)", None)]
    gt = seq.poses_velo
    for name, T in trajectories:
        title = name
        if gt is not None:
            ape = window_ape(
                velo_to_kitti_camera(T, seq.T_cam0_velo)[sl], velo_to_kitti_camera(gt, seq.T_cam0_velo)[sl]
            )
            result.window_ape[name] = ape
            title = f"{name}: APE {ape[0]:.3f} m, {ape[1]:.4f} rad"
        panels.append((title, window_poses(T)))
    if gt is not None:
        panels.append(("ground truth", window_poses(gt)))
    else:
        logger.warning("no ground truth for sequence %s of %s; no GT panel", seq.name, drive)
    result.panels = [t for t, _ in panels]
    frames = result.frames
    plot_alignment(
        clouds,
        panels,
        out_png,
        frame_ids=frames,
        panel_px=panel_px,
        title=f"sequence {seq.name}, frames {frames[0]}-{frames[-1]}: top view in frame {frames[0]}'s LiDAR frame",
    )
    return result
