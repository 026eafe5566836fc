"""The small text files of drives and trajectories, read line by line with one error line naming
``file:line`` and the rule: what KITTI's reader, the side files of other drives and
:mod:`hapose.trajectories` share.

* :func:`read_text_lines`: a file's lines, trailing blank lines dropped;
* :func:`number_row`: one line's numbers, finite;
* :func:`read_pose_rows`: a KITTI pose file, 12 numbers a line (``poses/XX.txt``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hapose.errors import DatasetNotFoundError, InvalidDatasetError
from hapose.geometry import from_kitti_rows, is_rigid, rigid_problem


def read_text_lines(path: Path | str, expected: str) -> list[tuple[int, str]]:
    """The lines of a small text file as ``(line number, text)``, trailing blank lines dropped
    (real files often end with one); blank lines before the last value are kept for the caller
    to refuse.

    Args:
        path: the file.
        expected: what it should hold, for the messages (``"one timestamp (s) per scan"``).

    Raises:
        DatasetNotFoundError: nothing is at ``path``.
        InvalidDatasetError: a directory, an unreadable file or one that is not text.
    """
    path = Path(path)
    if not path.exists():
        raise DatasetNotFoundError(f"{path} does not exist; expected {expected}")
    if path.is_dir():
        raise InvalidDatasetError(f"{path} is a directory, not a file; expected {expected}")
    try:
        text = path.read_text()
    except UnicodeDecodeError:
        raise InvalidDatasetError(f"{path} is not a text file; expected {expected}") from None
    except OSError as exc:
        raise InvalidDatasetError(f"{path} cannot be read ({exc.strerror}); expected {expected}") from None
    lines = text.splitlines()
    while lines and not lines[-1].strip():
        lines.pop()
    return list(enumerate(lines, start=1))


def read_pose_rows(path: Path, num_scans: int | None) -> np.ndarray:
    """``(F, 4, 4)`` float64 ``T_cam0_0_cam0_i`` of ``poses/XX.txt`` (or any KITTI pose file),
    validated against the F scans (``num_scans``; None: any count)."""
    rows = []
    for lineno, line in read_text_lines(path, "the sequence's KITTI ground truth, 12 numbers per line"):
        parts = line.split()
        if len(parts) != 12:
            raise InvalidDatasetError(
                f"{path}:{lineno} has {len(parts)} numbers; KITTI pose files must have 12 entries per row"
            )
        rows.append(number_row(path, lineno, parts, "KITTI pose rows hold 12"))
    if num_scans is not None and len(rows) != num_scans:
        raise InvalidDatasetError(
            f"{path} has {len(rows)} poses but the sequence holds {num_scans} scans; "
            "a KITTI pose file needs one line per scan"
        )
    T = from_kitti_rows(np.asarray(rows, dtype=np.float64))
    bad = np.flatnonzero(~is_rigid(T, atol=1e-3))
    if bad.size:
        raise InvalidDatasetError(
            f"{path}:{int(bad[0]) + 1} is not a rigid transform ({rigid_problem(T[bad[0]], atol=1e-3)})"
        )
    return T


def number_row(path: Path, lineno: int, parts: list[str], rows: str) -> list[float]:
    """The numbers of one line of a pose file, or one line naming ``path:lineno`` for a value that is
    not a number or not finite (``rows``: what a row holds, ``"KITTI pose rows hold 12"``)."""
    try:
        row = [float(x) for x in parts]
    except ValueError:
        raise InvalidDatasetError(f"{path}:{lineno} has a value that is not a number") from None
    if not np.isfinite(row).all():
        raise InvalidDatasetError(f"{path}:{lineno} has non-finite values ({non_finite(parts)}); {rows} finite numbers")
    return row


def non_finite(parts: list[str]) -> str:
    """The distinct non-finite entries among number strings, for messages (``"nan, inf"``)."""
    return ", ".join(dict.fromkeys(p for p in parts if not np.isfinite(float(p))))
