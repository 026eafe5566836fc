"""KITTI odometry pose files: one line per scan, the row-major top 3x4 block of ``T_world_cam0_i``
(12 numbers), the convention of KITTI's ``poses/XX.txt`` that evo and the devkit read."""

from __future__ import annotations

import os
import re
import secrets
from pathlib import Path

import numpy as np

from hapose.datasets.text import number_row, read_text_lines
from hapose.errors import InvalidDatasetError
from hapose.geometry import from_kitti_rows, is_rigid, to_kitti_rows


def read_kitti_poses(path: str | Path, *, rigid_atol: float = 1e-3) -> np.ndarray:
    """Read a KITTI pose file.

    Args:
        path: the text file.
        rigid_atol: tolerance of the rigidity check (KITTI's own GT prints 6-7 digits).

    Returns:
        ``(F, 4, 4)`` float64 poses.

    Raises:
        DatasetNotFoundError: no such file.
        InvalidDatasetError: a directory, a line without 12 numbers (a blank line before the last
            pose), a non-number, a non-finite value, a non-rigid matrix or an empty file; the
            message names the file and line. Blank lines at the end are allowed.
    """
    path = Path(path)
    rows: list[list[float]] = []
    for lineno, line in read_text_lines(path, "a KITTI pose file (12 numbers per line)"):
        parts = line.split()
        if not parts:
            raise InvalidDatasetError(f"{path}:{lineno} is empty; KITTI pose files must have 12 entries per row")
        if len(parts) != 12:
            hint = ""
            if not rows and len(parts) == 8:
                hint = f" (this looks like a TUM file: name it {renamed_for_hint(path, '.tum')})"
            raise InvalidDatasetError(
                f"{path}:{lineno} has {len(parts)} numbers; KITTI pose files must have 12 entries per row{hint}"
            )
        rows.append(number_row(path, lineno, parts, "KITTI pose rows hold 12"))
    if not rows:
        raise InvalidDatasetError(f"{path} holds no pose; KITTI pose files have one line per scan")
    T = from_kitti_rows(np.asarray(rows))
    bad = np.flatnonzero(~is_rigid(T, atol=rigid_atol))
    if bad.size:
        raise InvalidDatasetError(f"{path}:{int(bad[0]) + 1} is not a rigid transform (rotation not orthonormal)")
    return T


def renamed_for_hint(path: Path, suffix: str) -> str:
    """The name to suggest for ``path`` in the other format (suffix ``.tum`` or ``.txt``):
    ``00_poses_kitti.txt`` -> ``00.tum``, ``est.txt`` -> ``est.tum``."""
    m = re.fullmatch(r"(\d{2})(\..*|_poses_.*)", path.name)
    return (m.group(1) if m else path.stem) + suffix


def write_kitti_poses(path: str | Path, poses: np.ndarray) -> Path:
    """Write ``(F, 4, 4)`` poses as a KITTI pose file, atomically (see :func:`write_text_atomic`)."""
    rows = to_kitti_rows(np.asarray(poses, dtype=np.float64))
    return write_text_atomic(path, "".join(" ".join(f"{v:.9e}" for v in row) + "\n" for row in rows))


def write_text_atomic(path: str | Path, text: str) -> Path:
    """Write ``text`` to ``path`` so that a reader never sees a truncated file.

    The text goes to a temporary file in the same folder, is flushed to disk, then renamed over
    ``path``, even if the writer is killed half-way, ``path`` holds the old or the new content.
    The file's mode is what the umask leaves of 0666 (0644 under umask 022), as for any file a
    tool creates.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    while True:
        # os.open with mode 0o666 lets the kernel apply the umask (tempfile.mkstemp makes 0600).
        tmp = path.parent / f".{path.name}.{secrets.token_hex(6)}.tmp"
        try:
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
            break
        except FileExistsError:
            continue
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path
