"""TUM trajectory files: one line per pose, ``timestamp tx ty tz qx qy qz qw`` (seconds, metres and
a unit Hamilton quaternion, scalar last), as evo (``--save_as_tum``) and kiss-icp
(``XX_poses_tum.txt``) write them. Lines starting with ``#`` are comments, as evo reads them.

Quaternions go to and from rotation matrices through scipy's ``Rotation`` (Hamilton, ``x y z w``
order), the convention of evo's ``transformations.quaternion_matrix`` on its ``w x y z`` order.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hapose.datasets.kitti import non_finite, read_text_lines
from hapose.errors import InvalidDatasetError
from hapose.trajectories.kitti_format import renamed_for_hint, write_text_atomic

#: How far ``|q|`` may be from 1 (a quaternion is normalised within it): kiss-icp writes 4
#: decimals, which leaves ``|q|`` up to about 2e-4 off.
QUATERNION_NORM_ATOL = 1e-3

_ROW = "TUM trajectory files must have 8 entries per row (timestamp tx ty tz qx qy qz qw)"
_EXPECTED = "a TUM trajectory file (timestamp tx ty tz qx qy qz qw per line)"


def _is_comment(line: str) -> bool:
    return line.lstrip().startswith("#")


def read_tum_poses(
    path: str | Path, *, quaternion_atol: float = QUATERNION_NORM_ATOL
) -> tuple[np.ndarray, np.ndarray]:
    """Read a TUM trajectory file.

    Args:
        path: the text file.
        quaternion_atol: how far a quaternion's norm may be from 1; within it, it is normalised.

    Returns:
        ``(timestamps, poses)``: ``(F,)`` float64 seconds and ``(F, 4, 4)`` float64
        ``T_world_i`` (the frame the file was written in; hapose writes camera 0).

    Raises:
        DatasetNotFoundError: no such file.
        InvalidDatasetError: a directory, a line without 8 numbers (a blank line before the last
            pose), a non-number, a non-finite value, a quaternion of norm off 1 by more than
            ``quaternion_atol``, a timestamp not after the previous one, or no pose at all; the
            message names the file and line. Comment lines (``#``) and blank lines at the end are
            allowed.
    """
    from scipy.spatial.transform import Rotation

    path = Path(path)
    rows: list[list[float]] = []
    previous = ""
    for lineno, line in read_text_lines(path, _EXPECTED):
        if _is_comment(line):
            continue
        parts = line.split()
        if not parts:
            raise InvalidDatasetError(f"{path}:{lineno} is empty; {_ROW}")
        if len(parts) != 8:
            hint = ""
            if not rows and len(parts) == 12:
                hint = f" (this looks like a KITTI pose file: name it {renamed_for_hint(path, '.txt')})"
            raise InvalidDatasetError(f"{path}:{lineno} has {len(parts)} numbers; {_ROW}{hint}")
        try:
            row = [float(x) for x in parts]
        except ValueError:
            raise InvalidDatasetError(f"{path}:{lineno} has a value that is not a number") from None
        if not np.isfinite(row).all():
            raise InvalidDatasetError(
                f"{path}:{lineno} has non-finite values ({non_finite(parts)}); TUM rows hold 8 finite numbers"
            )
        norm = float(np.linalg.norm(row[4:]))
        if abs(norm - 1.0) > quaternion_atol:
            raise InvalidDatasetError(
                f"{path}:{lineno} has a quaternion of norm {norm:.6g}; TUM rotations are unit quaternions "
                f"qx qy qz qw (norm 1 within {quaternion_atol:g})"
            )
        if rows and not row[0] > rows[-1][0]:
            raise InvalidDatasetError(
                f"{path}:{lineno} does not increase (timestamp {parts[0]} after {previous}); TUM timestamps must "
                "increase strictly"
            )
        previous = parts[0]
        rows.append(row)
    if not rows:
        raise InvalidDatasetError(f"{path} holds no pose; TUM trajectory files have one line per pose")
    mat = np.asarray(rows, dtype=np.float64)
    q = mat[:, 4:] / np.linalg.norm(mat[:, 4:], axis=1, keepdims=True)
    poses = np.tile(np.eye(4), (len(mat), 1, 1))
    poses[:, :3, :3] = Rotation.from_quat(q).as_matrix()
    poses[:, :3, 3] = mat[:, 1:4]
    return mat[:, 0].copy(), poses


def tum_line_number(path: str | Path, index: int) -> int:
    """The line number (from 1) of pose ``index`` (from 0) of a TUM file, comments counted, for
    messages about a pose found after reading."""
    lines = [lineno for lineno, line in read_text_lines(Path(path), _EXPECTED) if not _is_comment(line)]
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
