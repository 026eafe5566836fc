"""``hapose map``: a drive's raw scans moved by a trajectory and voxel-merged into one point cloud.

Scan ``i`` goes into the map's frame, the first scan's LiDAR frame, by
``T_velo0_veloi = inv(T_cam0_velo) @ T_cam0_0_cam0_i @ T_cam0_velo`` (the trajectory is a KITTI pose
file in the camera-0 frame, as ``hapose predict``, ``hapose baseline`` and KITTI's GT write it) and
is merged into a running :class:`~hapose.mapping.VoxelGrid` right away, so memory follows the space
the drive covers, never the number of scans. Each voxel becomes one point, the mean of its points,
with their mean reflectance as the ``intensity`` attribute.

Every input is checked before a scan is read (options, the output's extension and folder, the drive,
the pose file and its length); both outputs go to temporary files in the output's folder and are
renamed into place at the very end, so an error or Ctrl-C leaves nothing half-written.
"""

from __future__ import annotations

import logging
import os
import secrets
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hapose.errors import ConfigError, DatasetNotFoundError, InvalidDatasetError, OutputError

logger = logging.getLogger(__name__)

#: What ``--out`` may end with: Open3D picks the format by the extension.
MAP_FORMATS = (".ply", ".pcd")
_POSES_RULE = (
    "POSES_DIR must be a folder of trajectory files (KITTI XX.txt or TUM XX.tum, as 'hapose predict' writes; "
    "kiss-icp's and evo's names too) or a KITTI root holding poses/XX.txt"
)


@dataclass(frozen=True)
class MapDrive:
    """The little of a drive the map needs; :func:`open_drive` makes it.

    Attributes:
        name: the sequence's name.
        num_scans: F, scans in the drive.
        T_cam0_velo: ``(4, 4)`` the LiDAR-to-camera-0 extrinsic the pose file's frame needs.
        scans: where the scans are, for messages (``.../sequences/XX/velodyne``).
        load_scan: scan ``i`` (0-based) as ``(N, 4)`` float32 x, y, z (m, LiDAR frame), reflectance.
    """

    name: str
    num_scans: int
    T_cam0_velo: np.ndarray
    scans: str
    load_scan: Callable[[int], np.ndarray]


@dataclass
class MapResult:
    """What ``hapose map`` wrote.

    Attributes:
        path: the map (PLY or PCD). trajectory_path: its ``<stem>_trajectory.ply`` line set.
        sequence: the sequence's name. scans: scans merged; num_scans: scans in the drive.
        points: points merged (within ``max_range``, finite). voxels: points written, one a voxel.
        voxel: the voxel edge (m). seconds: wall time from the first scan read to the rename.
        sharpness: the map's mean point-to-plane spread (m, :func:`~hapose.mapping.plane_spread`)
            when asked for, else ``None``.
    """

    path: Path
    trajectory_path: Path
    sequence: str
    scans: int
    num_scans: int
    points: int
    voxels: int
    voxel: float
    seconds: float
    sharpness: float | None = None

    @property
    def scans_per_second(self) -> float:
        return self.scans / self.seconds if self.seconds else 0.0


def open_drive(drive: str | Path, sequence: str, drive_options: dict | None = None) -> MapDrive:
    """Open ``sequence`` of the drive at ``drive``, validated up front: a KITTI root's sequence, or
    a drive of another format (a folder of scans, a bag) read as that sequence
    (:func:`hapose.datasets.open_drive`; ``drive_options``: its ``format``, ``topic``, ...).

    Raises:
        ConfigError, DatasetNotFoundError, InvalidDatasetError: from :func:`hapose.datasets.open_drive`.
    """
    from hapose.datasets import KittiSequence, open_sequence

    seq = open_sequence(drive, sequence, **(drive_options or {}))
    # a drive of another format is one sequence: its scans are at the drive's path
    where = str(seq.sequence_dir / "velodyne") if isinstance(seq, KittiSequence) else str(Path(drive).expanduser())
    return MapDrive(name=seq.name, num_scans=len(seq), T_cam0_velo=seq.T_cam0_velo, scans=where,
                    load_scan=seq.load_scan)


def read_trajectory(poses_dir: str | Path, sequence: str) -> tuple[Path, np.ndarray]:
    """The trajectory of ``sequence`` in ``POSES_DIR`` (or ``POSES_DIR/poses`` in a KITTI root), in
    any name and format :mod:`hapose.trajectories.files` knows (KITTI ``XX.txt``, TUM ``XX.tum``,
    kiss-icp's and evo's names).

    Returns:
        The file and its ``(F, 4, 4)`` ``T_cam0_0_cam0_i`` (KITTI camera-0 frame).

    Raises:
        DatasetNotFoundError: no such folder or file (the message lists the sequences there).
        InvalidDatasetError: a malformed file (file:line).
    """
    from hapose.pipelines.evaluate import resolve_gt_dir
    from hapose.trajectories.files import find_trajectory_file
    from hapose.trajectories.files import read_trajectory as read_file

    try:
        folder = resolve_gt_dir(poses_dir)
    except DatasetNotFoundError:
        raise DatasetNotFoundError(f"{poses_dir} does not exist or is not a folder; {_POSES_RULE}") from None
    try:
        path = find_trajectory_file(folder, sequence)
    except DatasetNotFoundError as exc:
        raise DatasetNotFoundError(
            f"{exc}; give --sequence one of those, or the folder of sequence {sequence}'s trajectory"
        ) from None
    return path, read_file(path)[0]


def check_options(voxel: float, max_range: float, every: int, k: int) -> None:
    """The options' rules, checked before anything is read.

    Raises:
        ConfigError: one line naming the option, the rule and a valid value.
    """
    if not (np.isfinite(voxel) and voxel > 0):
        raise ConfigError(f"--voxel {voxel:g}: a voxel edge must be a positive length in metres, e.g. 0.2")
    if not (np.isfinite(max_range) and max_range > 0):
        raise ConfigError(f"--max-range {max_range:g}: the range limit must be a positive distance in metres, e.g. 50")
    if every < 1:
        raise ConfigError(f"--every {every}: take every Nth scan with N at least 1 (1: every scan)")
    if k < 3:
        raise ConfigError(f"k = {k}: the sharpness's plane fit needs at least 3 neighbours")


def check_output(out: str | Path) -> tuple[Path, Path]:
    """The map's path and its trajectory's, ``<stem>_trajectory.ply`` beside it.

    Raises:
        ConfigError: an extension Open3D is not asked to write here.
        OutputError: the path is a folder, or a folder above it is a file.
    """
    out = Path(out)
    if out.suffix.lower() not in MAP_FORMATS:
        raise ConfigError(
            f"--out {out}: a map is written as {' or '.join(MAP_FORMATS)} (chosen by the extension); "
            f"name it e.g. {out.with_suffix('.ply').name}"
        )
    if out.is_dir():
        raise OutputError(f"{out} is a folder; --out names the map's file, e.g. {out / 'map.ply'}")
    for p in out.parents:
        if p.exists() and not p.is_dir():
            raise OutputError(f"{p} is a file, not a folder (in {out}); choose another --out")
    return out, out.with_name(f"{out.stem}_trajectory.ply")


def run_map(
    drive: str | Path,
    poses_dir: str | Path,
    sequence: str,
    out: str | Path,
    *,
    voxel: float = 0.2,
    max_range: float = 50.0,
    every: int = 1,
    sharpness: bool = False,
    k: int = 20,
    progress: bool = True,
    drive_options: dict | None = None,
) -> MapResult:
    """Move every ``every``-th scan of ``sequence`` by the trajectory and merge them into one map.

    Args:
        drive: the drive: a KITTI odometry root, a folder of scans or a bag (docs/drives.md).
        poses_dir: a folder of KITTI pose files ``XX.txt`` or a KITTI root holding ``poses/XX.txt``.
        sequence: the sequence, e.g. ``"07"`` (or ``"7"``).
        out: the map, ``.ply`` or ``.pcd``; the trajectory goes to ``<stem>_trajectory.ply`` beside it
            (an Open3D line set through the used scans' positions, in order). Both are replaced.
        voxel: the voxel edge (m): each voxel becomes the mean of its points.
        max_range: points farther than this (m) from their sensor are dropped.
        every: use scans ``0, every, 2 * every, ...``.
        sharpness: also measure the map's mean point-to-plane spread (``k`` neighbours, 20,000
            sampled points).
        k: the sharpness's neighbours.
        progress: show a tqdm bar (scans, scans/s, points merged so far).
        drive_options: how to read a drive that is not a KITTI root (``format``, ``topic``: see
            :func:`hapose.datasets.open_drive`).

    Returns:
        What was written, with counts and time.

    Raises:
        ConfigError: a bad option or extension.
        OutputError: ``out`` cannot be written there.
        DatasetNotFoundError, InvalidDatasetError: a missing or malformed drive or pose file, or a
            trajectory whose length is not the drive's.
    """
    from hapose.datasets.kitti import parse_sequences
    from hapose.mapping import VoxelGrid, max_coordinate
    from hapose.trajectories import kitti_camera_to_velo

    check_options(voxel, max_range, every, k)
    names = parse_sequences(str(sequence))
    if names is None or len(names) != 1:
        raise ConfigError(f"--sequence {sequence!r}: a map is made of one sequence; give one, e.g. 07")
    (name,) = names
    out, traj_out = check_output(out)

    seq = open_drive(drive, name, drive_options)
    pose_path, T_cam = read_trajectory(poses_dir, name)
    if len(T_cam) != seq.num_scans:
        raise InvalidDatasetError(
            f"{pose_path} has {len(T_cam)} poses but {seq.scans} holds {seq.num_scans} scans; "
            "a trajectory needs one pose per scan (line i for scan i)"
        )
    T_velo0_veloi = kitti_camera_to_velo(T_cam, seq.T_cam0_velo)
    indices = np.arange(0, seq.num_scans, every)
    positions = T_velo0_veloi[indices, :3, 3]
    reach = float(np.abs(positions).max()) + max_range
    if reach > max_coordinate(voxel):
        raise ConfigError(
            f"--voxel {voxel:g}: {pose_path} reaches {reach:.0f} m from its first scan (with --max-range "
            f"{max_range:g}), beyond the {max_coordinate(voxel):.0f} m a {voxel:g} m voxel grid spans; "
            "use a larger --voxel"
        )
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"{out.parent} cannot be created ({exc.strerror}); choose another --out") from None

    from tqdm.auto import tqdm

    t0 = time.perf_counter()
    grid = VoxelGrid(voxel, with_values=True)
    bar = tqdm(total=len(indices), unit="scan", desc=f"map {name}", disable=not progress, smoothing=0.1)
    try:
        for i in indices:
            scan = seq.load_scan(int(i))
            xyz = scan[:, :3].astype(np.float64)
            near = np.einsum("ij,ij->i", xyz, xyz) <= max_range * max_range  # NaN rows drop out too
            T = T_velo0_veloi[i]
            grid.add(xyz[near] @ T[:3, :3].T + T[:3, 3], scan[near, 3])
            bar.update()
            bar.set_postfix_str(f"{grid.num_points:,} points", refresh=False)
    finally:
        bar.close()
    means, reflectance = grid.means()
    if reflectance is None:  # a grid made with_values keeps them
        raise TypeError("the map's voxel grid kept no reflectance")
    if not len(means):
        raise InvalidDatasetError(
            f"{seq.scans} holds no finite point within --max-range {max_range:g} m of its sensor in the scans "
            "used; raise --max-range"
        )
    logger.info("sequence %s: %d points of %d scans in %d voxels", name, grid.num_points, len(indices), len(means))
    result = MapResult(path=out, trajectory_path=traj_out, sequence=name, scans=len(indices),
                       num_scans=seq.num_scans, points=grid.num_points, voxels=len(means), voxel=voxel, seconds=0.0)
    if sharpness and len(means) >= k:
        from hapose.mapping import plane_spread

        result.sharpness = plane_spread(means, k=k)
    _write_outputs(out, traj_out, means, reflectance, positions)
    result.seconds = time.perf_counter() - t0
    return result


def _temporary(path: Path) -> Path:
    # Open3D picks the format by the extension, so the temporary name keeps it.
    return path.with_name(f".{path.stem}.{secrets.token_hex(6)}.tmp{path.suffix}")


def _write_outputs(out: Path, traj_out: Path, points: np.ndarray, reflectance: np.ndarray,
                   positions: np.ndarray) -> None:
    """Write the map and the trajectory line set to temporary files, then rename both into place.

    Raises:
        OutputError: Open3D could not write a file.
    """
    import open3d as o3d

    cloud = o3d.t.geometry.PointCloud()
    cpu = o3d.core.Device("CPU:0")
    cloud.point.positions = o3d.core.Tensor(points.astype(np.float32), o3d.core.float32, cpu)
    cloud.point.intensity = o3d.core.Tensor(reflectance.astype(np.float32)[:, None], o3d.core.float32, cpu)
    # an Open3D line set needs a line; one scan's trajectory is a zero-length one
    lines = np.stack([np.arange(len(positions) - 1), np.arange(1, len(positions))], axis=1)
    if not len(lines):
        lines = np.zeros((1, 2), dtype=np.int64)
    line_set = o3d.geometry.LineSet(o3d.utility.Vector3dVector(positions.astype(np.float64)),
                                    o3d.utility.Vector2iVector(lines.astype(np.int32)))
    tmps = [_temporary(out), _temporary(traj_out)]
    try:
        # open3d takes a path as str; its stubs name os.PathLike only
        for tmp, ok in ((tmps[0], lambda p: o3d.t.io.write_point_cloud(str(p), cloud)),  # type: ignore[arg-type]
                        (tmps[1], lambda p: o3d.io.write_line_set(str(p), line_set))):  # type: ignore[arg-type]
            if not ok(tmp):
                raise OutputError(f"{tmp} could not be written (Open3D refused it); check the folder's space "
                                  "and permissions, or choose another --out")
            with open(tmp, "rb") as f:
                os.fsync(f.fileno())
        os.replace(tmps[0], out)
        os.replace(tmps[1], traj_out)
    finally:
        for tmp in tmps:
            tmp.unlink(missing_ok=True)
