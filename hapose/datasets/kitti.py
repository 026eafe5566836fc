"""KITTI odometry drives in the official layout, parsed through pykitti.

Layout::

    ROOT/sequences/XX/velodyne/NNNNNN.bin   float32 x y z reflectance
    ROOT/sequences/XX/calib.txt             P0-P3 and Tr (= T_cam0_velo), 12 numbers each
    ROOT/sequences/XX/times.txt             one timestamp (s) a scan
    ROOT/poses/XX.txt                       optional GT, T_cam0_0_cam0_i, 12 numbers a line

Everything is validated before a scan is read, so a bad drive fails in a second with one line
naming the file and the rule, instead of hours into a preprocessing run.

KITTI pairs line i of ``times.txt`` and ``poses/XX.txt`` with scan ``i``: the scans of a sequence
must be numbered 0 to F - 1 without a gap, one file a frame. A gap (a removed scan) is an error
naming the first missing frame, or with ``skip_bad_scans`` a scan recorded as missing, so that no
later scan takes another scan's time and pose. Text files may end with blank lines; a blank line
before the last value is an error naming its line.
"""

from __future__ import annotations

import datetime as dt
import hashlib
import logging
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hapose.datasets.text import read_pose_rows, read_text_lines
from hapose.errors import CorruptScanError, DatasetNotFoundError, InvalidDatasetError
from hapose.geometry import change_frame, is_rigid, relative_to_first, rigid_problem

logger = logging.getLogger(__name__)

POINT_BYTES = 16  # float32 x, y, z, reflectance
_CALIB_KEYS = ("P0", "P1", "P2", "P3", "Tr")
_SEQ_NAME = re.compile(r"^\d{2}$")


def parse_sequences(spec: str | None) -> list[str] | None:
    """Parse a sequence selection such as ``"00,07"``, ``"00-10"`` or ``"0-2,7"``.

    Returns:
        Two-digit names in the given order, duplicates dropped; ``None`` for ``None``/empty
        (meaning: every sequence found).
    """
    if spec is None or not spec.strip():
        return None
    names: list[str] = []
    for part in spec.split(","):
        part = part.strip()
        m = re.fullmatch(r"(\d{1,2})(?:-(\d{1,2}))?", part)
        if not m:
            raise InvalidDatasetError(
                f"sequence selection {spec!r}: {part!r} is not a sequence number or range; "
                "use a list and ranges of KITTI sequence numbers such as 00,07 or 00-10"
            )
        lo = int(m.group(1))
        hi = int(m.group(2)) if m.group(2) is not None else lo
        if hi < lo:
            raise InvalidDatasetError(
                f"sequence selection {spec!r}: range {part!r} runs backwards; write it as {hi:02d}-{lo:02d}"
            )
        for n in range(lo, hi + 1):
            name = f"{n:02d}"
            if name not in names:
                names.append(name)
    return names


@dataclass(frozen=True)
class KittiSequence:
    """One validated KITTI odometry sequence, a :class:`~hapose.datasets.drive.Drive`.

    Attributes:
        root: the KITTI root.
        name: two-digit sequence name.
        scan_paths: one ``.bin`` path a scan, sorted by frame id; a frame skipped as absent keeps
            the path its scan would have (``NNNNNN.bin``).
        frame_ids: ``(F,)`` int64, the numbers in the scan file names: ``0 .. F - 1``.
        timestamps: ``(F,)`` float64 seconds from ``times.txt``.
        T_cam0_velo: ``(4, 4)`` the ``Tr`` extrinsic (LiDAR into camera 0).
        poses_velo: ``(F, 4, 4)`` GT poses of the LiDAR relative to the first scan, or ``None``.
        bad_scans: frame index -> why the scan cannot be used (one line naming the file), for scans
            skipped with ``skip_bad_scans``.
        simulated: ``hapose simulate`` wrote the sequence (its record ``simulate/XX.json`` is
            beside ``sequences/``): its scans have none of the elevation error KITTI's fix corrects.
    """

    root: Path
    name: str
    scan_paths: tuple[Path, ...]
    frame_ids: np.ndarray
    timestamps: np.ndarray
    T_cam0_velo: np.ndarray
    poses_velo: np.ndarray | None
    bad_scans: dict[int, str] = field(default_factory=dict)
    fingerprint: str = ""
    simulated: bool = False

    def __len__(self) -> int:
        return len(self.scan_paths)

    @property
    def sequence_dir(self) -> Path:
        return self.root / "sequences" / self.name

    #: What every format gives (the :class:`~hapose.datasets.drive.Drive` protocol): the source's name, what was
    #: assumed for lack of a file (nothing, here), whether KITTI's vertical-angle fix applies
    #: (:attr:`kitti_correction`) and whether scans may be read in any order at no cost.
    source = "kitti-odometry"
    random_access = True

    @property
    def kitti_correction(self) -> bool:
        """Whether KITTI's vertical-angle fix applies: KITTI's own data, not a drive ``hapose
        simulate`` wrote in KITTI's layout (the fix would bend its ground into a shallow cone)."""
        return not self.simulated

    @property
    def assumed(self) -> dict[str, str]:
        return {}

    def load_scan(self, index: int) -> np.ndarray:
        """Read scan ``index`` (0-based position, not frame id) as ``(N, 4)`` float32 x y z r."""
        return read_scan_file(self.scan_paths[index])

    def scan_origin(self, index: int) -> str:
        """Where scan ``index`` comes from, for messages."""
        return str(self.scan_paths[index])


def read_scan_file(path: Path | str) -> np.ndarray:
    """Read one Velodyne ``.bin`` through pykitti, checking its size first.

    Returns:
        ``(N, 4)`` float32 x, y, z (m, LiDAR frame), reflectance.
    """
    import pykitti.utils

    path = Path(path)
    problem = scan_problem(path)
    if problem:
        raise CorruptScanError(f"{problem}; {SCAN_ADVICE}")
    return pykitti.utils.load_velo_scan(str(path))


SCAN_ADVICE = "re-extract it from the KITTI archive or skip it with --skip-bad-scans"


def scan_problem(path: Path) -> str | None:
    """Why ``path`` cannot be a KITTI scan (naming it; :data:`SCAN_ADVICE` says what to do), or
    ``None`` when its size is plausible."""
    try:
        if not path.is_file():
            return f"{path} is not a file" if path.exists() else f"{path} does not exist"
        size = path.stat().st_size
    except OSError as exc:
        return f"{path} cannot be read ({exc.strerror})"
    if size == 0:
        return f"{path} is empty, 0 points (a KITTI scan holds float32 x, y, z, reflectance per point)"
    if size % POINT_BYTES:
        return (
            f"{path} has {size} bytes, not a multiple of {POINT_BYTES} "
            "(float32 x, y, z, reflectance per point)"
        )
    return None


def available_sequences(root: Path) -> list[str]:
    """Sequence names under ``root/sequences`` that hold a ``velodyne`` folder."""
    seq_dir = root / "sequences"
    if not seq_dir.is_dir():
        return []
    return sorted(
        p.name for p in seq_dir.iterdir() if _SEQ_NAME.match(p.name) and (p / "velodyne").is_dir()
    )


def open_kitti(
    root: Path | str,
    sequences: list[str] | str | None = None,
    *,
    skip_bad_scans: bool = False,
) -> list[KittiSequence]:
    """Validate and open KITTI odometry sequences.

    Args:
        root: the KITTI odometry root (holding ``sequences/`` and optionally ``poses/``).
        sequences: names, a selection string (``"00,07"``, ``"00-10"``) or ``None`` for all.
        skip_bad_scans: record scans that cannot be valid as missing instead of failing.

    Returns:
        The sequences in the order asked.

    Raises:
        DatasetNotFoundError: the root, a sequence or a required file is missing.
        InvalidDatasetError: a file breaks its format rule; the message names file and rule.
    """
    root = Path(root).expanduser()
    if root.exists() and not root.is_dir():
        raise InvalidDatasetError(
            f"{root} is a file; expected the KITTI odometry root folder holding sequences/XX/velodyne/*.bin"
        )
    if not root.is_dir():
        raise DatasetNotFoundError(
            f"{root} does not exist; expected a KITTI odometry root holding sequences/XX/velodyne/*.bin"
        )
    found = available_sequences(root)
    if not found:
        raise DatasetNotFoundError(
            f"{root / 'sequences'} holds no sequence with a velodyne folder; expected the KITTI "
            "odometry layout sequences/XX/velodyne/*.bin"
        )
    names = parse_sequences(sequences) if isinstance(sequences, str) else sequences
    if names is None:
        names = found
    missing = [n for n in names if n not in found]
    if missing:
        raise DatasetNotFoundError(
            f"{root / 'sequences' / missing[0]} does not exist or has no velodyne folder; "
            f"sequences available under {root}: {', '.join(found)}"
        )
    return [_open_sequence(root, n, skip_bad_scans) for n in names]


def _scan_files(velo_dir: Path, name: str, skip_bad_scans: bool) -> tuple[list[Path], dict[int, str]]:
    """The scan path of each frame ``0 .. F - 1`` and the frames absent (with ``skip_bad_scans``).

    Raises:
        InvalidDatasetError: a file not named by its frame number, two files for one frame, or a
            gap in the numbering without ``skip_bad_scans``.
    """
    by_frame: dict[int, Path] = {}
    for p in sorted(velo_dir.glob("*.bin")):
        if not p.stem.isdigit():
            raise InvalidDatasetError(
                f"{p} is not named by its frame number; KITTI scans are named NNNNNN.bin"
            )
        frame = int(p.stem)
        if frame in by_frame:
            raise InvalidDatasetError(
                f"{by_frame[frame]} and {p} are both scan {frame}; keep one of them "
                "(KITTI names each scan by its frame number, NNNNNN.bin)"
            )
        by_frame[frame] = p
    num_frames = max(by_frame) + 1
    absent = [f for f in range(num_frames) if f not in by_frame]
    if absent and not skip_bad_scans:
        first = absent[0]
        more = f" (and {len(absent) - 1} more)" if len(absent) > 1 else ""
        raise InvalidDatasetError(
            f"{velo_dir / f'{first:06d}.bin'} is missing{more}, a gap in scans 000000 to {num_frames - 1:06d}: "
            f"KITTI pairs line i of times.txt and poses/{name}.txt with scan i, so every later scan would take "
            "another scan's time and pose; restore the scan, or pass --skip-bad-scans to record it as missing"
        )
    bad: dict[int, str] = {}
    paths = []
    for f in range(num_frames):
        if f in by_frame:
            paths.append(by_frame[f])
        else:
            paths.append(velo_dir / f"{f:06d}.bin")
            bad[f] = f"{paths[-1]} is missing (a gap in the scan numbering)"
    return paths, bad


def _open_sequence(root: Path, name: str, skip_bad_scans: bool) -> KittiSequence:
    seq_dir = root / "sequences" / name
    velo_dir = seq_dir / "velodyne"
    if not any(velo_dir.glob("*.bin")):
        raise DatasetNotFoundError(f"{velo_dir} holds no .bin scans; expected NNNNNN.bin files")
    scan_paths, bad_scans = _scan_files(velo_dir, name, skip_bad_scans)
    for i, p in enumerate(scan_paths):
        if i in bad_scans:
            continue
        problem = scan_problem(p)
        if problem:
            if not skip_bad_scans:
                raise CorruptScanError(f"{problem}; {SCAN_ADVICE}")
            bad_scans[i] = problem
    for i in sorted(bad_scans):
        logger.warning("skipping bad scan: %s", bad_scans[i])
    frame_ids = list(range(len(scan_paths)))

    calib_path = seq_dir / "calib.txt"
    T_cam0_velo = _read_calib(calib_path)
    times_path = seq_dir / "times.txt"
    timestamps = _read_times(times_path, len(scan_paths), name)
    poses_path = root / "poses" / f"{name}.txt"
    has_gt = poses_path.exists()
    poses_velo = None
    if has_gt:
        T_cam0_0_cam0_i = read_pose_rows(poses_path, len(scan_paths))
        poses_velo = relative_to_first(change_frame(T_cam0_0_cam0_i, T_cam0_velo))
    else:
        logger.info("no ground truth for sequence %s (%s absent)", name, poses_path)

    fingerprint = _fingerprint(name, scan_paths, calib_path, times_path, poses_path if has_gt else None)
    return KittiSequence(
        root=root,
        name=name,
        scan_paths=tuple(scan_paths),
        frame_ids=np.asarray(frame_ids, dtype=np.int64),
        timestamps=timestamps,
        T_cam0_velo=T_cam0_velo,
        poses_velo=poses_velo,
        bad_scans=bad_scans,
        fingerprint=fingerprint,
        simulated=(root / "simulate" / f"{name}.json").is_file(),
    )


def _read_calib(path: Path) -> np.ndarray:
    """Validate ``calib.txt`` and return its ``Tr`` as ``(4, 4)`` ``T_cam0_velo``."""
    if not path.exists():
        raise DatasetNotFoundError(
            f"{path} does not exist; use the calibration files of the KITTI odometry calib archive"
        )
    values: dict[str, np.ndarray] = {}
    for lineno, line in read_text_lines(path, "the KITTI calibration P0-P3 and Tr, 12 numbers each"):
        if ":" not in line:
            raise InvalidDatasetError(
                f"{path}:{lineno} is not a 'KEY: numbers' line; KITTI calib files hold P0-P3 and Tr, "
                "12 numbers each"
            )
        key, rest = line.split(":", 1)
        try:
            values[key.strip()] = np.array([float(x) for x in rest.split()])
        except ValueError:
            raise InvalidDatasetError(
                f"{path}:{lineno} has a value that is not a number; KITTI calib files hold P0-P3 "
                "and Tr, 12 numbers each"
            ) from None
    if "Tr" not in values:
        raise InvalidDatasetError(
            f"{path} has no 'Tr:' line; use the calibration files of the KITTI odometry calib archive"
        )
    for key in _CALIB_KEYS:
        if key not in values:
            raise InvalidDatasetError(
                f"{path} has no '{key}:' line; use the calibration files of the KITTI odometry calib archive"
            )
        if values[key].size != 12:
            raise InvalidDatasetError(
                f"{path}: '{key}:' has {values[key].size} numbers, expected 12 (a row-major 3x4 matrix)"
            )
        if not np.isfinite(values[key]).all():
            raise InvalidDatasetError(
                f"{path}: '{key}:' has non-finite values; use the calibration files of the KITTI odometry calib archive"
            )
    # The numbers pykitti.utils.read_calib_file reads, without its traceback on a blank line.
    T_cam0_velo = np.eye(4)
    T_cam0_velo[:3] = values["Tr"].reshape(3, 4)
    if not is_rigid(T_cam0_velo, atol=1e-3):
        raise InvalidDatasetError(
            f"{path}: Tr is not a rigid transform ({rigid_problem(T_cam0_velo, atol=1e-3)}); "
            "use the calibration files of the KITTI odometry calib archive"
        )
    return T_cam0_velo


def _read_times(path: Path, num_scans: int, name: str) -> np.ndarray:
    """``(F,)`` float64 seconds of ``times.txt``, validated against the F scans."""
    stamps = []
    for lineno, line in read_text_lines(path, "one timestamp (s) per scan"):
        if not line.strip():
            raise InvalidDatasetError(
                f"{path}:{lineno} is empty; times.txt holds one timestamp (s) per scan (blank lines only at the end)"
            )
        try:
            value = float(line)
        except ValueError:
            raise InvalidDatasetError(
                f"{path}:{lineno} is not a number; times.txt holds one timestamp (s) per scan"
            ) from None
        if not np.isfinite(value):
            raise InvalidDatasetError(
                f"{path}:{lineno} is {line.strip()}, not a finite number; times.txt holds one timestamp (s) per scan"
            )
        # as pykitti reads it (a timedelta: whole microseconds), so stores keep the same numbers
        stamps.append(dt.timedelta(seconds=value).total_seconds())
    if len(stamps) > num_scans:
        velo = path.parent / "velodyne"
        raise InvalidDatasetError(
            f"{path} has {len(stamps)} lines but {velo} holds {num_scans} scans (000000.bin to "
            f"{num_scans - 1:06d}.bin); times.txt needs one line per scan: restore the scans after "
            f"{num_scans - 1:06d}.bin, or cut times.txt (and poses/{name}.txt) to {num_scans} lines"
        )
    if len(stamps) != num_scans:
        raise InvalidDatasetError(
            f"{path} has {len(stamps)} lines but {path.parent / 'velodyne'} holds {num_scans} scans; "
            "times.txt needs one line per scan"
        )
    times = np.asarray(stamps, dtype=np.float64)
    if np.any(np.diff(times) <= 0):
        first = int(np.flatnonzero(np.diff(times) <= 0)[0]) + 2
        raise InvalidDatasetError(f"{path}:{first} does not increase; timestamps must increase strictly")
    return times


def _fingerprint(
    name: str, scan_paths: list[Path], calib: Path, times: Path, poses: Path | None
) -> str:
    """A cheap identity of the sources: metadata contents plus scan names and sizes."""
    h = hashlib.sha256()
    h.update(f"kitti-odometry:{name}\n".encode())
    for p in (calib, times, poses):
        h.update(p.read_bytes() if p is not None else b"<no gt>")
        h.update(b"\n")
    for p in scan_paths:
        size = p.stat().st_size if p.is_file() else "absent"
        h.update(f"{p.name}:{size}\n".encode())
    return "sha256:" + h.hexdigest()
