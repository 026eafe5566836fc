"""``--drive-format folder``: a folder of point clouds, one file a scan, sorted by name (natural
order): ``.bin`` (KITTI's float32 x y z reflectance), ``.ply`` or ``.pcd``.

Optional beside them: ``times.txt`` (one timestamp a scan), ``poses.txt`` (ground truth, KITTI or
TUM rows) and ``calib.txt`` (a KITTI ``Tr:`` line, ``T_cam0_velo``); ``--timestamps`` and ``--gt``
name other files. ``.ply``/``.pcd`` scans are read through kiss-icp's ``generic`` loader, ``.bin``
files through hapose's KITTI reader, which keeps their reflectance; points without reflectance get
0. Without a calibration the scans are taken as in the sensor frame (``T_cam0_velo`` identity);
without timestamps (nor a TUM ``poses.txt``) as 10 Hz in file order; both recorded in ``assumed``.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import numpy as np

from hapose.datasets.drive import DriveSequence, source_fingerprint
from hapose.datasets.formats.kiss_loaders import kiss_dataset, quiet, with_reflectance
from hapose.datasets.formats.registry import DriveFormat
from hapose.datasets.kitti import SCAN_ADVICE, read_scan_file, scan_problem
from hapose.datasets.side_files import read_extrinsic, read_gt, read_timestamps
from hapose.errors import CorruptScanError, DatasetNotFoundError, InvalidDatasetError

logger = logging.getLogger(__name__)

DESCRIPTION = "a folder of point clouds, one .bin, .ply or .pcd file a scan"
SCAN_SUFFIXES = (".bin", ".ply", ".pcd")
DEFAULT_RATE_HZ = 10.0


class ScanFiles:
    """Random access to a folder's point cloud files (one file a scan)."""

    random_access = True

    def __init__(self, folder: Path, files: tuple[Path, ...]):
        self.folder, self.files = folder, files
        self._generic: Any = None  # kiss-icp's GenericDataset, made on first use (it picks a reader for the folder)

    def __getstate__(self) -> dict[str, Any]:
        return {**self.__dict__, "_generic": None}

    def origin(self, i: int) -> str:
        return str(self.files[i])

    def load(self, i: int) -> np.ndarray:
        path = self.files[i]
        if path.suffix == ".bin":
            return read_scan_file(path)
        if self._generic is None:
            self._generic = quiet(lambda: kiss_dataset("generic", self.folder), self.folder)
        generic = self._generic
        try:
            xyz, _ = quiet(lambda: generic.read_point_cloud(str(path)), path)
        except CorruptScanError:
            raise
        except Exception as exc:  # open3d and trimesh raise anything on a broken file
            raise CorruptScanError(f"{path} cannot be read as a point cloud ({exc}); {SCAN_ADVICE}") from None
        return with_reflectance(xyz)


def detect(path: Path) -> bool:
    """A folder holding a point cloud file (tried last: a bag folder may hold some too)."""
    return path.is_dir() and any(p.suffix in SCAN_SUFFIXES for p in path.iterdir() if p.is_file())


def open_folder(
    folder: Path,
    *,
    name: str,
    timestamps: str | Path | None = None,
    gt: str | Path | None = None,
    skip_bad_scans: bool = False,
) -> list[DriveSequence]:
    """Validate and open a folder of point clouds as sequence ``name``.

    Raises:
        DatasetNotFoundError: no scan file, or a side file named that does not exist.
        InvalidDatasetError: not a folder, scans of several formats, a malformed side file.
        CorruptScanError: without ``skip_bad_scans``, an empty or misshapen scan file.
    """
    import natsort

    if not folder.is_dir():
        raise InvalidDatasetError(f"{folder} is not a folder; expected {DESCRIPTION}")
    files = [p for p in folder.iterdir() if p.is_file() and p.suffix in SCAN_SUFFIXES]
    if not files:
        raise DatasetNotFoundError(f"{folder} holds no .bin, .ply or .pcd file; expected {DESCRIPTION}")
    suffixes = sorted({p.suffix for p in files})
    if len(suffixes) > 1:
        raise InvalidDatasetError(
            f"{folder} mixes {', '.join(suffixes)} files; a drive folder holds scans of one format "
            "(move the others out)"
        )
    files = [Path(p) for p in natsort.natsorted(files, key=lambda p: p.name)]
    bad: dict[int, str] = {}
    for i, p in enumerate(files):
        problem = scan_problem(p) if p.suffix == ".bin" else (f"{p} is empty" if p.stat().st_size == 0 else None)
        if problem:
            if not skip_bad_scans:
                raise CorruptScanError(f"{problem}; {SCAN_ADVICE}")
            bad[i] = problem
            logger.warning("skipping bad scan: %s", problem)
    F = len(files)
    assumed: dict[str, str] = {}
    side = []
    calib = folder / "calib.txt"
    if calib.is_file():
        T_cam0_velo = read_extrinsic(calib)
        side.append(calib)
    else:
        T_cam0_velo = np.eye(4)
        assumed["T_cam0_velo"] = "identity: no calib.txt, the scans are taken as in the sensor frame"
    times_path = Path(timestamps) if timestamps is not None else folder / "times.txt"
    gt_path = Path(gt) if gt is not None else folder / "poses.txt"
    times = read_timestamps(times_path, F) if timestamps is not None or times_path.is_file() else None
    poses_velo, gt_times = read_gt(gt_path, F, T_cam0_velo) if gt is not None or gt_path.is_file() else (None, None)
    if times is not None:
        side.append(times_path)
    elif gt_times is not None:
        times = gt_times
    else:
        times = np.arange(F) / DEFAULT_RATE_HZ
        assumed["timestamps"] = f"{DEFAULT_RATE_HZ:g} Hz from the file order: no timestamps file"
    if poses_velo is not None:
        side.append(gt_path)
    sizes = (f"{p.name}:{p.stat().st_size}\n" for p in files)
    fingerprint = source_fingerprint("point-cloud-folder", name, side, sizes)
    return [DriveSequence(
        name=name, source="point-cloud-folder", path=folder, scans=ScanFiles(folder, tuple(files)),
        frame_ids=np.arange(F, dtype=np.int64), timestamps=times, T_cam0_velo=T_cam0_velo, poses_velo=poses_velo,
        bad_scans=bad, fingerprint=fingerprint, assumed=assumed,
    )]


FORMAT = DriveFormat(
    name="folder", description=DESCRIPTION, options=("name", "timestamps", "gt"), detect=detect, open=open_folder,
    priority=90,
)
