"""Trajectory files in a folder: the names each format goes by, which file of a sequence to read,
and reading it in its format.

Sequence ``XX`` (two digits) of a folder is one of

* KITTI (12 numbers a line, :mod:`~hapose.trajectories.kitti_format`): ``XX.txt`` (KITTI's own,
  and what hapose writes by default), ``XX.kitti`` (evo's ``--save_as_kitti``),
  ``XX_poses_kitti.txt`` (kiss-icp's);
* TUM (``timestamp tx ty tz qx qy qz qw``, :mod:`~hapose.trajectories.tum_format`): ``XX.tum``
  (evo's ``--save_as_tum``, and what hapose writes with ``--pose-format tum``), ``XX_poses_tum.txt``
  (kiss-icp's).

Where a folder holds a sequence in several files (kiss-icp writes both of its own), the format
the caller prefers is read; without a preference, the one the folder's ``run.json`` names (the
run of ``hapose predict`` or ``hapose baseline`` that wrote it last), else KITTI; within a
format, the order above.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Literal, get_args

import numpy as np

from hapose.errors import ConfigError, DatasetNotFoundError
from hapose.trajectories.kitti_format import read_kitti_poses
from hapose.trajectories.tum_format import read_tum_poses

#: The formats hapose writes and reads.
PoseFormat = Literal["kitti", "tum"]
FORMATS: tuple[str, ...] = get_args(PoseFormat)
#: Per format, the names of sequence XX's file in order of preference; the first is what hapose writes.
NAMES = {
    "kitti": ("{}.txt", "{}.kitti", "{}_poses_kitti.txt"),
    "tum": ("{}.tum", "{}_poses_tum.txt"),
}
#: The accepted names in words, for messages and help texts.
NAMES_TEXT = "KITTI XX.txt, XX.kitti or XX_poses_kitti.txt, TUM XX.tum or XX_poses_tum.txt"

_SUFFIXES = {pattern[2:]: (fmt, rank) for fmt, patterns in NAMES.items() for rank, pattern in enumerate(patterns)}
_NAME = re.compile(r"(\d{2})(" + "|".join(re.escape(s) for s in _SUFFIXES) + ")")


def check_format(pose_format: str, *, auto: bool = False) -> str:
    """``pose_format`` when it is a format (or ``auto``, where ``auto`` is allowed).

    Raises:
        ConfigError: ``--pose-format 'x': expected kitti or tum`` (``auto, kitti or tum``).
    """
    allowed = ("auto", *FORMATS) if auto else FORMATS
    if pose_format not in allowed:
        expected = ", ".join(allowed[:-1]) + " or " + allowed[-1]
        raise ConfigError(f"--pose-format {pose_format!r}: expected {expected}")
    return pose_format


def trajectory_file_name(sequence: str, pose_format: str = "kitti") -> str:
    """The name hapose writes sequence ``sequence``'s trajectory under: ``XX.txt`` or ``XX.tum``."""
    return NAMES[check_format(pose_format)][0].format(sequence)


def accepted_names(sequence: str) -> str:
    """Every name a trajectory of ``sequence`` may have, in words (``07.txt, 07.kitti, ... or 07_poses_tum.txt``)."""
    names = [p.format(sequence) for fmt in FORMATS for p in NAMES[fmt]]
    return ", ".join(names[:-1]) + " or " + names[-1]


def format_of(path: str | Path) -> str:
    """The format a file's name says: ``tum`` for ``*.tum`` and ``*_tum.txt``, else ``kitti``
    (KITTI's ``XX.txt``, evo's ``.kitti``, any other pose file)."""
    name = Path(path).name
    return "tum" if name.endswith((".tum", "_tum.txt")) else "kitti"


def run_record(folder: str | Path) -> dict | None:
    """``folder/run.json`` as a mapping, or None when there is none that reads as one."""
    import json

    try:
        record = json.loads((Path(folder) / "run.json").read_text())
    except (OSError, ValueError):
        return None
    return record if isinstance(record, dict) else None


def run_format(folder: str | Path) -> str:
    """The format ``folder/run.json`` says its trajectories were written in (``kitti`` when it
    says none or there is no readable run.json)."""
    fmt = (run_record(folder) or {}).get("format")
    return fmt if fmt in FORMATS else "kitti"


def trajectory_files(folder: str | Path, prefer: str = "auto") -> dict[str, Path]:
    """The trajectory file of each sequence in ``folder``, by sequence name (sorted).

    Args:
        folder: an existing folder.
        prefer: the format to read where a sequence has files of both (``auto``: the ``format``
            that ``folder/run.json`` records, else KITTI).

    Returns:
        ``{"00": folder / "00.txt", "07": folder / "07_poses_tum.txt", ...}``.
    """
    preferred = run_format(folder) if check_format(prefer, auto=True) == "auto" else prefer
    found: dict[str, list[Path]] = {}
    for p in Path(folder).iterdir():
        if (m := _NAME.fullmatch(p.name)) and p.is_file():
            found.setdefault(m.group(1), []).append(p)

    def rank(p: Path) -> tuple[bool, int]:
        fmt, order = _SUFFIXES[p.name[2:]]
        return fmt != preferred, order

    return {seq: min(paths, key=rank) for seq, paths in sorted(found.items())}


def find_trajectory_file(folder: str | Path, sequence: str, prefer: str = "auto") -> Path:
    """The trajectory file of ``sequence`` in ``folder`` (:func:`trajectory_files`).

    Raises:
        DatasetNotFoundError: ``folder`` is no folder, or holds no file of ``sequence``; the
            message lists the names looked for and the sequences it holds.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise DatasetNotFoundError(f"{folder} does not exist or is not a folder; expected trajectory files "
                                   f"({NAMES_TEXT})")
    files = trajectory_files(folder, prefer)
    if sequence not in files:
        held = f"sequences {', '.join(files)}" if files else "no trajectory file"
        raise DatasetNotFoundError(
            f"{folder} holds no trajectory of sequence {sequence} ({accepted_names(sequence)}); it holds {held}"
        )
    return files[sequence]


def read_trajectory(path: str | Path, pose_format: str = "auto") -> tuple[np.ndarray, np.ndarray | None]:
    """Read a trajectory file in its format (``auto``: the one its name says, :func:`format_of`).

    Returns:
        ``(poses, timestamps)``: ``(F, 4, 4)`` float64 poses as written, and the ``(F,)``
        seconds of a TUM file (``None`` for KITTI, which has none).

    Raises:
        DatasetNotFoundError, InvalidDatasetError: see :func:`read_kitti_poses` and
            :func:`~hapose.trajectories.tum_format.read_tum_poses`.
    """
    fmt = format_of(path) if check_format(pose_format, auto=True) == "auto" else pose_format
    if fmt == "tum":
        timestamps, poses = read_tum_poses(path)
        return poses, timestamps
    return read_kitti_poses(path), None


def read_sequence_trajectory(
    folder: str | Path, sequence: str, prefer: str = "auto"
) -> tuple[np.ndarray, np.ndarray | None]:
    """Find sequence ``sequence``'s file in ``folder`` and read it: ``(poses (F, 4, 4), timestamps (F,) or None)``
    (:func:`find_trajectory_file`, :func:`read_trajectory`)."""
    return read_trajectory(find_trajectory_file(folder, sequence, prefer))
