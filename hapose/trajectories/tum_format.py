"""TUM trajectory files: one line per pose, ``timestamp tx ty tz qx qy qz qw`` (seconds, metres and
a unit Hamilton quaternion, scalar last), as evo (``--save_as_tum``) and kiss-icp
(``XX_poses_tum.txt``) write them. Lines starting with ``#`` are comments, as evo reads them.

Quaternions go to and from rotation matrices through scipy's ``Rotation`` (Hamilton, ``x y z w``
order), the convention of evo's ``transformations.quaternion_matrix`` on its ``w x y z`` order.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hapose.datasets.side_files import QUATERNION_NORM_ATOL, TUM_EXPECTED, read_tum_rows
from hapose.datasets.text import read_text_lines
from hapose.trajectories.kitti_format import renamed_for_hint, write_text_atomic


def read_tum_poses(
    path: str | Path, *, quaternion_atol: float = QUATERNION_NORM_ATOL
) -> tuple[np.ndarray, np.ndarray]:
    """Read a TUM trajectory file (:func:`hapose.datasets.side_files.read_tum_rows`, which drive
    GT files share); a first row of 12 numbers is named as a KITTI file to rename.

    Returns:
        ``(timestamps, poses)``: ``(F,)`` float64 seconds and ``(F, 4, 4)`` float64
        ``T_world_i`` (the frame the file was written in; hapose writes camera 0).

    Raises:
        DatasetNotFoundError, InvalidDatasetError: see :func:`~hapose.datasets.side_files.read_tum_rows`.
    """
    path = Path(path)

    def hint(n: int) -> str:
        return f" (this looks like a KITTI pose file: name it {renamed_for_hint(path, '.txt')})" if n == 12 else ""

    return read_tum_rows(path, quaternion_atol=quaternion_atol, width_hint=hint)


def tum_line_number(path: str | Path, index: int) -> int:
    """The line number (from 1) of pose ``index`` (from 0) of a TUM file, comments counted, for
    messages about a pose found after reading."""
    lines = [lineno for lineno, line in read_text_lines(Path(path), TUM_EXPECTED) if not line.lstrip().startswith("#")]
    return lines[index]


def write_tum_poses(path: str | Path, timestamps: np.ndarray, poses: np.ndarray) -> Path:
    """Write poses as a TUM trajectory file, atomically (see :func:`write_text_atomic`).

    Timestamps go with 9 decimals (1 ns), translations and quaternions with the shortest digits
    that read back as the same float64 (nothing lost). Each quaternion is the one with ``qw >= 0``.

    Args:
        path: the file.
        timestamps: ``(F,)`` seconds, strictly increasing (at 1 ns).
        poses: ``(F, 4, 4)`` rigid ``T_world_i``; a rotation orthonormal only to float32 precision
            (the network's, ~1e-7) is written as its nearest rotation, as a quaternion can only be.

    Raises:
        ValueError: shapes that do not match, or timestamps that do not increase.
    """
    from scipy.spatial.transform import Rotation

    poses = np.asarray(poses, dtype=np.float64)
    timestamps = np.asarray(timestamps, dtype=np.float64)
    if poses.ndim != 3 or poses.shape[1:] != (4, 4) or timestamps.shape != (len(poses),):
        raise ValueError(f"expected (F,) timestamps and (F, 4, 4) poses, got {timestamps.shape} and {poses.shape}")
    if not (np.diff(np.round(timestamps, 9)) > 0).all():
        raise ValueError("TUM timestamps must increase strictly (at the 1 ns written)")
    q = Rotation.from_matrix(poses[:, :3, :3]).as_quat()  # x y z w
    q[q[:, 3] < 0] *= -1  # q and -q are one rotation: one of them, so equal poses write equal lines
    lines = [
        f"{t:.9f} " + " ".join(repr(v) for v in (*xyz, *quat)) + "\n"
        for t, xyz, quat in zip(timestamps.tolist(), poses[:, :3, 3].tolist(), q.tolist(), strict=True)
    ]
    return write_text_atomic(path, "".join(lines))
