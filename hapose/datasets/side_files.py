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

from hapose.datasets.kitti import non_finite, read_text_lines
from hapose.errors import InvalidDatasetError
from hapose.geometry import from_kitti_rows, is_rigid

#: How far from unit length a TUM quaternion may be (printed with 4+ digits) before it is refused;
#: within it, it is normalised.
QUATERNION_ATOL = 1e-3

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
    """Read a KITTI or TUM pose file (told apart by the width of its rows).

    Args:
        path: the text file.
        num_scans: the number of poses required, or None for any.

    Returns:
        ``(T_world_i, timestamps)``: ``(F, 4, 4)`` float64 poses, and ``(F,)`` seconds for a TUM
        file (None for KITTI).

    Raises:
        DatasetNotFoundError: no such file.
        InvalidDatasetError: rows of mixed or other widths, non-numbers, non-finite values, a
            non-rigid matrix, a quaternion far from unit length, TUM timestamps that do not
            increase, or a count other than ``num_scans``; the message names file and line.
    """
    from scipy.spatial.transform import Rotation

    path = Path(path)
    rows = _rows(path, _POSE_RULE)
    if not rows:
        raise InvalidDatasetError(f"{path} holds no pose; {_POSE_RULE}")
    width = len(rows[0][1])
    if width not in (8, 12):
        raise InvalidDatasetError(f"{path}:{rows[0][0]} has {width} numbers; {_POSE_RULE}")
    kind = "KITTI" if width == 12 else "TUM"
    values = []
    for lineno, parts in rows:
        if len(parts) != width:
            raise InvalidDatasetError(
                f"{path}:{lineno} has {len(parts)} numbers, the first row {width}; {kind} pose files have {width} "
                "entries per row"
            )
        try:
            row = [float(x) for x in parts]
        except ValueError:
            raise InvalidDatasetError(f"{path}:{lineno} has a value that is not a number") from None
        if not np.isfinite(row).all():
            raise InvalidDatasetError(f"{path}:{lineno} has non-finite values ({non_finite(parts)}); {kind} pose rows "
                                      f"hold {width} finite numbers")
        values.append(row)
    values = np.asarray(values, dtype=np.float64)
    if num_scans is not None and len(values) != num_scans:
        raise InvalidDatasetError(f"{path} has {len(values)} poses but the drive holds {num_scans} scans; "
                                  "a pose file needs one line per scan")
    if kind == "KITTI":
        T = from_kitti_rows(values)
        bad = np.flatnonzero(~is_rigid(T, atol=1e-3))
        if bad.size:
            raise InvalidDatasetError(f"{path}:{rows[int(bad[0])][0]} is not a rigid transform (rotation not "
                                      "orthonormal)")
        return T, None
    q = values[:, 4:8]
    norm = np.linalg.norm(q, axis=1)
    bad = np.flatnonzero(np.abs(norm - 1.0) > QUATERNION_ATOL)
    if bad.size:
        raise InvalidDatasetError(
            f"{path}:{rows[int(bad[0])][0]} has a quaternion of length {norm[bad[0]]:.4f}; TUM rows hold a unit "
            "quaternion qx qy qz qw"
        )
    T = np.tile(np.eye(4), (len(values), 1, 1))
    T[:, :3, :3] = Rotation.from_quat(q / norm[:, None]).as_matrix()  # scalar last, as TUM writes it
    T[:, :3, 3] = values[:, 1:4]
    times = values[:, 0].copy()
    _check_increasing(path, times)
    return T, times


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
            raise InvalidDatasetError(f"{path}:{lineno}: Tr is not a rigid transform (rotation not orthonormal)")
        return T
    raise InvalidDatasetError(f"{path} has no 'Tr:' line; {rule}")
