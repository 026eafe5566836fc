"""Every drive layout hapose reads, behind one call: :func:`open_drive`.

The formats (``--drive-format``; without it :func:`detect_format` tells the layout from what it
finds) are registered in :mod:`hapose.datasets.formats`, one module a format:

* ``kitti``: the KITTI odometry layout (:mod:`hapose.datasets.formats.kitti`, read by
  :mod:`hapose.datasets.kitti`).
* ``folder``: a folder of point clouds, one file a scan (:mod:`hapose.datasets.formats.folder`).
* ``rosbag``: a ROS 1 ``.bag`` or a ROS 2 bag folder (:mod:`hapose.datasets.formats.rosbag`).

A drive that is not in the KITTI layout is one sequence, stored under a two-digit name (``--name``,
default ``00``). What a format assumed for lack of a file (no calibration, no timestamps) is
recorded (:attr:`~hapose.datasets.drive.Drive.assumed`, and in the store). KITTI's vertical-angle
correction (``correction.kitti_vertical_angle``) fixes KITTI's own HDL-64 data and applies to the
KITTI layout only (:attr:`~hapose.datasets.drive.Drive.kitti_correction`).
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

from hapose.datasets.drive import Drive
from hapose.datasets.formats import FORMATS, by_priority, formats_line, lookup
from hapose.errors import ConfigError, DatasetNotFoundError, InvalidDatasetError

__all__ = ["FORMATS", "detect_format", "open_drive", "open_sequence"]

_NAME = re.compile(r"^\d{2}$")


def detect_format(path: str | Path) -> str:
    """The format of the drive at ``path``, told from what it holds: the first registered format
    whose ``detect`` says so, by priority.

    Raises:
        DatasetNotFoundError: nothing is at ``path``.
        InvalidDatasetError: a layout none of :data:`FORMATS` (the message lists them).
    """
    path = Path(path).expanduser()
    if not path.exists():
        raise DatasetNotFoundError(f"{path} does not exist; expected a drive: {formats_line()}")
    for fmt in by_priority():
        if fmt.detect(path):
            return fmt.name
    what = "a file, not a drive hapose reads" if path.is_file() else "not a drive hapose reads"
    raise InvalidDatasetError(f"{path} is {what}; it reads {formats_line()}; name the format with --drive-format")


def open_drive(
    path: str | Path,
    *,
    format: str | None = None,
    sequences: list[str] | str | None = None,
    name: str | None = None,
    topic: str | None = None,
    timestamps: str | Path | None = None,
    gt: str | Path | None = None,
    skip_bad_scans: bool = False,
) -> list[Drive]:
    """Validate and open a drive of any format hapose reads (see the module docstring).

    Args:
        path: the drive.
        format: one of :data:`FORMATS`; None tells it from the layout (:func:`detect_format`).
        sequences: KITTI only: the sequences (names or ``"00,07"``); None for all.
        name: other formats: the two-digit name the drive is stored under (default ``00``).
        topic: rosbag: the PointCloud2 topic (needed when the bag has several).
        timestamps: folder: a timestamps file (default ``times.txt`` beside the scans, if any).
        gt: folder or rosbag: a ground-truth pose file, KITTI or TUM (folder default:
            ``poses.txt`` beside the scans, if any).
        skip_bad_scans: record broken scans as missing instead of failing.

    Returns:
        The sequences, each a :class:`~hapose.datasets.drive.Drive`: ``name``, ``frame_ids``,
        ``timestamps``, ``T_cam0_velo``, ``poses_velo``, ``bad_scans``, ``fingerprint``, ``source``,
        ``assumed``, ``kitti_correction``, ``random_access``, ``load_scan(i)`` and ``scan_origin(i)``.

    Raises:
        ConfigError: an unknown format, or an option the format does not take.
        DatasetNotFoundError, InvalidDatasetError: a missing or malformed drive or side file; the
            message names the file and the rule.
    """
    path = Path(path).expanduser()
    fmt_name = format or detect_format(path)
    fmt = lookup(fmt_name)
    if fmt is None:
        raise ConfigError(f"--drive-format {fmt_name!r}: expected one of {', '.join(FORMATS)}")
    given: dict[str, Any] = {"name": name, "topic": topic, "timestamps": timestamps, "gt": gt}
    for option, value in given.items():
        if value is not None and option not in fmt.options:
            raise ConfigError(f"--{option} does not apply to a {fmt.name} drive ({path})")
    if "sequences" in fmt.options:
        return list(fmt.open(path, sequences=sequences, skip_bad_scans=skip_bad_scans))
    if sequences is not None:
        raise ConfigError(
            f"--sequences selects sequences of a KITTI root; {path} is a {fmt.name} drive, one sequence: name it "
            "with --name"
        )
    name = "00" if name is None else name
    if not _NAME.match(name):
        raise ConfigError(f"--name {name!r}: expected two digits, such as 00 or 07 (the store's sequence names)")
    if not path.exists():
        raise DatasetNotFoundError(f"{path} does not exist; expected {fmt.description}")
    options = {k: v for k, v in given.items() if k in fmt.options and k != "name"}
    return list(fmt.open(path, name=name, skip_bad_scans=skip_bad_scans, **options))


def open_sequence(path: str | Path, sequence: str, **options: Any) -> Drive:
    """One sequence of a drive of any format: sequence ``sequence`` of a KITTI root, or a drive of
    another format read as that sequence (``options``: :func:`open_drive`'s, ``format`` among them).

    Raises:
        ConfigError, DatasetNotFoundError, InvalidDatasetError: from :func:`open_drive`.
    """
    fmt_name = options.pop("format", None) or detect_format(path)
    fmt = lookup(fmt_name)
    if fmt is not None and "sequences" in fmt.options:
        (seq,) = open_drive(path, format=fmt_name, sequences=[sequence], **options)
    else:
        (seq,) = open_drive(path, format=fmt_name, name=sequence, **options)
    return seq
