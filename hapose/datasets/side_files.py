"""The text files that may come with a drive that is not in the KITTI layout: timestamps, ground
truth (KITTI or TUM rows) and a KITTI ``calib.txt``, validated with one line naming file and rule.

* timestamps: one number (s) per scan, strictly increasing;
* ground truth: one pose per scan, either KITTI rows (12 numbers: the row-major top 3x4 block of
  ``T_world_i``) or TUM rows (8 numbers: ``timestamp tx ty tz qx qy qz qw``, as evo and kiss-icp
  write them); the width of the first row tells which. ``#`` lines are comments.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hapose.datasets.text import number_row, read_pose_rows, read_text_lines
from hapose.errors import InvalidDatasetError
from hapose.geometry import change_frame, is_rigid, relative_to_first, rigid_problem

_POSE_RULE = ("a pose file holds one pose per scan: KITTI rows of 12 numbers or TUM rows "
              "'timestamp tx ty tz qx qy qz qw'")


def _rows(path: Path, expected: str) -> list[tuple[int, list[str]]]:
    return [(n, line.split()) for n, line in read_text_lines(path, expected) if not line.lstrip().startswith("#")]


def read_timestamps(path: str | Path, num_scans: int) -> np.ndarray:
    """``(F,)`` float64 seconds from a file of one timestamp per scan.

    Raises:
        DatasetNotFoundError: no such file.
        InvalidDatasetError: a blank line before the last, a non-number, a count other than
            ``num_scans``, or timestamps that do not increase; the message names file and line.
    """
    path = Path(path)
    stamps = []
    for lineno, parts in _rows(path, "one timestamp (s) per scan"):
        if len(parts) != 1:
            raise InvalidDatasetError(
                f"{path}:{lineno} has {len(parts)} values; a timestamps file holds one timestamp (s) per line"
            )
        try:
            value = float(parts[0])
        except ValueError:
            raise InvalidDatasetError(f"{path}:{lineno} is not a number; a timestamps file holds one timestamp (s) "
                                      "per line") from None
        if not np.isfinite(value):
            raise InvalidDatasetError(f"{path}:{lineno} is {parts[0]}, not a finite number")
        stamps.append(value)
    if len(stamps) != num_scans:
        raise InvalidDatasetError(f"{path} has {len(stamps)} timestamps but the drive holds {num_scans} scans; "
                                  "a timestamps file needs one line per scan")
    times = np.asarray(stamps, dtype=np.float64)
    _check_increasing(path, times)
    return times


def _check_increasing(path: Path, times: np.ndarray) -> None:
    if np.any(np.diff(times) <= 0):
        first = int(np.flatnonzero(np.diff(times) <= 0)[0]) + 2
        raise InvalidDatasetError(f"{path}: timestamp {first} does not increase; timestamps must increase strictly")


def read_pose_file(path: str | Path, num_scans: int | None = None) -> tuple[np.ndarray, np.ndarray | None]:
    """Read a KITTI or TUM pose file (told apart by the width of its first row).

    Args:
        path: the text file.
        num_scans: the number of poses required, or None for any.

    Returns:
        ``(T_world_i, timestamps)``: ``(F, 4, 4)`` float64 poses, and ``(F,)`` seconds for a TUM
        file (None for KITTI).

    Raises:
        DatasetNotFoundError: no such file.
        InvalidDatasetError: the rules of :func:`~hapose.datasets.text.read_pose_rows` (KITTI) or
            :func:`read_tum_rows` (TUM), a first row of another width, or a count other than
            ``num_scans``; the message names file and line.
    """
    path = Path(path)
    rows = _rows(path, _POSE_RULE)
    if not rows:
        raise InvalidDatasetError(f"{path} holds no pose; {_POSE_RULE}")
    width = len(rows[0][1])
    if width == 12:
        return read_pose_rows(path, num_scans), None
    if width != 8:
        raise InvalidDatasetError(f"{path}:{rows[0][0]} has {width} numbers; {_POSE_RULE}")
    times, T = read_tum_rows(path)
    if num_scans is not None and len(T) != num_scans:
        raise InvalidDatasetError(f"{path} has {len(T)} poses but the drive holds {num_scans} scans; "
                                  "a pose file needs one line per scan")
    return T, times


def read_gt(path: Path, num_scans: int, T_cam0_velo: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
    """A drive's ground-truth file (:func:`read_pose_file`) as the LiDAR's poses.

    Returns:
        ``(poses_velo, timestamps)``: ``(F, 4, 4)`` ``T_velo0_veloi`` relative to the first scan,
        and the TUM file's ``(F,)`` seconds (None for KITTI rows).
    """
    T_world_i, times = read_pose_file(path, num_scans)
    # GT is of the camera when a calibration says where it is (KITTI's convention), else of the sensor
    return relative_to_first(change_frame(T_world_i, T_cam0_velo)), times


#: How far ``|q|`` may be from 1 (a quaternion is normalised within it): kiss-icp writes 4
#: decimals, which leaves ``|q|`` up to about 2e-4 off.
QUATERNION_NORM_ATOL = 1e-3

TUM_ROW = "TUM trajectory files must have 8 entries per row (timestamp tx ty tz qx qy qz qw)"
TUM_EXPECTED = "a TUM trajectory file (timestamp tx ty tz qx qy qz qw per line)"


def read_tum_rows(path: str | Path, *, quaternion_atol: float = QUATERNION_NORM_ATOL,
                  width_hint=None) -> tuple[np.ndarray, np.ndarray]:
    """Read TUM rows ``timestamp tx ty tz qx qy qz qw`` (Hamilton quaternion, scalar last, as evo
    and kiss-icp write them; scipy's ``Rotation`` converts). ``#`` lines are comments.

    Args:
        path: the text file.
        quaternion_atol: how far a quaternion's norm may be from 1; within it, it is normalised.
        width_hint: ``width_hint(n)`` -> text added to the message when the first row has ``n``
            numbers instead of 8 (a file of the other format).

    Returns:
        ``(timestamps, poses)``: ``(F,)`` float64 seconds and ``(F, 4, 4)`` float64 ``T_world_i``.

    Raises:
        DatasetNotFoundError: no such file.
        InvalidDatasetError: a directory, a line without 8 numbers (a blank line before the last
            pose), a non-number, a non-finite value, a quaternion of norm off 1 by more than
            ``quaternion_atol``, a timestamp not after the previous one, or no pose at all; the
            message names the file and line. Blank lines at the end are allowed.
    """
    from scipy.spatial.transform import Rotation

    path = Path(path)
    values: list[list[float]] = []
    previous = ""
    for lineno, line in read_text_lines(path, TUM_EXPECTED):
        if line.lstrip().startswith("#"):
            continue
        parts = line.split()
        if not parts:
            raise InvalidDatasetError(f"{path}:{lineno} is empty; {TUM_ROW}")
        if len(parts) != 8:
            hint = width_hint(len(parts)) if width_hint is not None and not values else ""
            raise InvalidDatasetError(f"{path}:{lineno} has {len(parts)} numbers; {TUM_ROW}{hint}")
        row = number_row(path, lineno, parts, "TUM rows hold 8")
        norm = float(np.linalg.norm(row[4:]))
        if abs(norm - 1.0) > quaternion_atol:
            raise InvalidDatasetError(
                f"{path}:{lineno} has a quaternion of norm {norm:.6g}; TUM rotations are unit quaternions "
                f"qx qy qz qw (norm 1 within {quaternion_atol:g})"
            )
        if values and not row[0] > values[-1][0]:
            raise InvalidDatasetError(
                f"{path}:{lineno} does not increase (timestamp {parts[0]} after {previous}); TUM timestamps must "
                "increase strictly"
            )
        previous = parts[0]
        values.append(row)
    if not values:
        raise InvalidDatasetError(f"{path} holds no pose; TUM trajectory files have one line per pose")
    mat = np.asarray(values, dtype=np.float64)
    q = mat[:, 4:] / np.linalg.norm(mat[:, 4:], axis=1, keepdims=True)
    poses = np.tile(np.eye(4), (len(mat), 1, 1))
    poses[:, :3, :3] = Rotation.from_quat(q).as_matrix()
    poses[:, :3, 3] = mat[:, 1:4]
    return mat[:, 0].copy(), poses


def read_extrinsic(path: str | Path) -> np.ndarray:
    """``(4, 4)`` ``T_cam0_velo`` from a KITTI-style ``calib.txt``: its ``Tr:`` line of 12 numbers
    (other lines, such as KITTI's P0-P3, are ignored).

    Raises:
        DatasetNotFoundError: no such file.
        InvalidDatasetError: no ``Tr:`` line, not 12 finite numbers, or not a rigid transform.
    """
    path = Path(path)
    rule = "a calib.txt holds a line 'Tr: ' with the 12 numbers of T_cam0_velo (row-major 3x4, as KITTI's)"
    for lineno, line in read_text_lines(path, rule):
        key, sep, rest = line.partition(":")
        if not sep or key.strip() != "Tr":
            continue
        try:
            values = np.array([float(x) for x in rest.split()])
        except ValueError:
            raise InvalidDatasetError(f"{path}:{lineno} has a value that is not a number; {rule}") from None
        if values.size != 12 or not np.isfinite(values).all():
            raise InvalidDatasetError(f"{path}:{lineno} has {values.size} numbers or non-finite ones; {rule}")
        T = np.eye(4)
        T[:3] = values.reshape(3, 4)
        if not is_rigid(T, atol=1e-3):
            raise InvalidDatasetError(f"{path}:{lineno}: Tr is not a rigid transform ({rigid_problem(T, atol=1e-3)})")
        return T
    raise InvalidDatasetError(f"{path} has no 'Tr:' line; {rule}")
