"""``XX.quality.csv``: a refined trajectory's per-scan quality, one row a scan, beside ``XX.txt``.

A plain CSV with a header row; its columns are documented in docs/prediction.md (they come from
:data:`hapose.registration.quality.COLUMNS`). A number that does not apply (the first scan's
fitness, a missing scan's) is an empty field, read back as NaN.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from hapose.errors import OutputError
from hapose.trajectories.kitti_format import write_text_atomic

#: What follows the sequence's name in a quality file's name.
QUALITY_SUFFIX = ".quality.csv"


def quality_file_name(name: str) -> str:
    """``XX.quality.csv`` of sequence ``name``."""
    return f"{name}{QUALITY_SUFFIX}"


def _field(v: object) -> str:
    if isinstance(v, (float, np.floating)):
        return "" if not np.isfinite(v) else f"{float(v):.6g}"
    return str(v)


def write_quality(path: str | Path, columns: Mapping[str, np.ndarray]) -> Path:
    """Write a quality table (equal-length columns, in their order) atomically.

    Raises:
        ValueError: columns of different lengths.
    """
    names = list(columns)
    lengths = {len(columns[n]) for n in names}
    if len(lengths) > 1:
        raise ValueError(f"quality columns of different lengths: {sorted(lengths)}")
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(names)
    for row in zip(*(columns[n] for n in names), strict=True):
        w.writerow([_field(v) for v in row])
    return write_text_atomic(Path(path), buf.getvalue())


def read_quality(path: str | Path, required: tuple[str, ...] = ("frame",)) -> dict[str, np.ndarray]:
    """A quality table back: numeric columns as float (empty fields NaN) or int arrays, the
    others as str arrays.

    Args:
        required: the columns it must hold.

    Raises:
        OutputError: the file is missing or is not such a table, or lacks a required column
            (one line naming it).
    """
    path = Path(path)
    try:
        rows = list(csv.reader(path.read_text().splitlines()))
    except (OSError, UnicodeDecodeError) as exc:
        raise OutputError(f"{path} cannot be read ({exc}); expected a quality table hapose predict wrote") from None
    if not rows or "frame" not in rows[0] or any(len(r) != len(rows[0]) for r in rows[1:]):
        raise OutputError(f"{path} is not a quality table: expected a header with 'frame' and rows of as many fields")
    missing = [c for c in required if c not in rows[0]]
    if missing:
        raise OutputError(f"{path} has no column {missing[0]}; expected the columns hapose predict --refine icp "
                          f"writes ({', '.join(required)} among them)")
    out: dict[str, np.ndarray] = {}
    for k, name in enumerate(rows[0]):
        values = [r[k] for r in rows[1:]]
        try:
            nums = np.array([float(v) if v != "" else np.nan for v in values])
        except ValueError:
            out[name] = np.array(values, dtype=object)
            continue
        integral = bool(values) and all(v != "" and float(v).is_integer() and "." not in v for v in values)
        out[name] = nums.astype(np.int64) if integral else nums
    return out
