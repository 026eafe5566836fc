"""Every drive layout hapose reads, behind one call: :func:`open_drive`.

Formats (``--format``; without it :func:`detect_format` tells the layout from what it finds):

* ``kitti``: the KITTI odometry layout (:mod:`hapose.datasets.kitti`).
* ``folder``: a folder of point clouds, one file a scan, sorted by name (natural order): ``.bin``
  (KITTI's float32 x y z reflectance), ``.ply`` or ``.pcd``. Optional beside them: ``times.txt``
  (one timestamp a scan), ``poses.txt`` (ground truth, KITTI or TUM rows) and ``calib.txt``
  (a KITTI ``Tr:`` line, ``T_cam0_velo``); ``--timestamps`` and ``--gt`` name other files.
* ``rosbag``: a ROS 1 ``.bag`` (or a folder of split ``.bag`` files) or a ROS 2 bag folder
  (``metadata.yaml`` beside its ``.db3`` or ``.mcap`` file); the ``sensor_msgs/PointCloud2``
  topic named by ``--topic`` (needed only when the bag has several). Timestamps are the bag's
  receive time of each message, as kiss-icp records them.

The scans of ``.ply``/``.pcd`` folders and of bags are read through kiss-icp's dataset loaders
(``kiss_icp.datasets.dataset_factory``: its ``generic`` and ``rosbag`` loaders); ``.bin`` files
through hapose's KITTI reader, which keeps their reflectance. Points without reflectance get 0.

A drive that is not in the KITTI layout is one sequence, stored under a two-digit name (``--name``,
default ``00``). Without a calibration its scans are taken as in the sensor frame
(``T_cam0_velo`` identity, and poses are the sensor's); without timestamps the scans are 10 Hz in
file order. Both assumptions are recorded (:attr:`DriveSequence.assumed`, and in the store).
KITTI's vertical-angle correction (``correction.kitti_vertical_angle``) fixes KITTI's own HDL-64
data and applies to the KITTI layout only (:attr:`DriveSequence.kitti_correction`).
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import logging
import re
from collections import OrderedDict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hapose.datasets.kitti import SCAN_ADVICE, KittiSequence, open_kitti, read_scan_file, scan_problem
from hapose.datasets.side_files import read_extrinsic, read_pose_file, read_timestamps
from hapose.errors import ConfigError, CorruptScanError, DatasetNotFoundError, InvalidDatasetError
from hapose.geometry import change_frame, relative_to_first

logger = logging.getLogger(__name__)

#: What each ``--format`` reads, for help texts and messages.
FORMATS = {
    "kitti": "the KITTI odometry layout, ROOT/sequences/XX/velodyne/NNNNNN.bin",
    "folder": "a folder of point clouds, one .bin, .ply or .pcd file a scan",
    "rosbag": "a ROS 1 .bag file or a ROS 2 bag folder (metadata.yaml with .db3 or .mcap) with PointCloud2 "
              "messages",
}
SCAN_SUFFIXES = (".bin", ".ply", ".pcd")
DEFAULT_RATE_HZ = 10.0
POINT_CLOUD2 = "sensor_msgs/msg/PointCloud2"
_NAME = re.compile(r"^\d{2}$")


def _formats_line() -> str:
    return "; ".join(f"{k} ({v})" for k, v in FORMATS.items())


def detect_format(path: str | Path) -> str:
    """The format of the drive at ``path`` (see the module docstring), told from what it holds.

    Raises:
        DatasetNotFoundError: nothing is at ``path``.
        InvalidDatasetError: a layout none of :data:`FORMATS` (the message lists them).
    """
    path = Path(path).expanduser()
    if not path.exists():
        raise DatasetNotFoundError(f"{path} does not exist; expected a drive: {_formats_line()}")
    if path.is_file():
        if path.suffix == ".bag":
            return "rosbag"
        if path.suffix in (".mcap", ".db3") and (path.parent / "metadata.yaml").is_file():
            raise InvalidDatasetError(
                f"{path} is the storage file of the ROS 2 bag {path.parent}; give the bag's folder (with "
                "metadata.yaml) as the drive"
            )
    else:
        if (path / "sequences").is_dir():
            return "kitti"
        if (path / "metadata.yaml").is_file() or any(path.glob("*.bag")):
            return "rosbag"
        if any(p.suffix in SCAN_SUFFIXES for p in path.iterdir() if p.is_file()):
            return "folder"
    what = "a file, not a drive hapose reads" if path.is_file() else "not a drive hapose reads"
    raise InvalidDatasetError(f"{path} is {what}; it reads {_formats_line()}; name the format with --format")


class ScanFiles:
    """Random access to a folder's point cloud files (one file a scan)."""

    random_access = True

    def __init__(self, folder: Path, files: tuple[Path, ...]):
        self.folder, self.files = folder, files
        self._generic = None  # kiss-icp's GenericDataset, made on first use (it picks a reader for the folder)

    def __getstate__(self):
        return {**self.__dict__, "_generic": None}

    def origin(self, i: int) -> str:
        return str(self.files[i])

    def load(self, i: int) -> np.ndarray:
        path = self.files[i]
        if path.suffix == ".bin":
            return read_scan_file(path)
        if self._generic is None:
            self._generic = _quiet(lambda: _kiss_dataset("generic", self.folder), self.folder)
        try:
            xyz, _ = _quiet(lambda: self._generic.read_point_cloud(str(path)), path)
        except CorruptScanError:
            raise
        except Exception as exc:  # open3d and trimesh raise anything on a broken file
            raise CorruptScanError(f"{path} cannot be read as a point cloud ({exc}); {SCAN_ADVICE}") from None
        return _with_reflectance(xyz)


class BagScans:
    """The messages of one PointCloud2 topic of a bag, read in order through kiss-icp's rosbag
    loader (which reads sequentially): a read behind the cursor reopens the bag, and the last few
    scans are kept, so windows that overlap by a scan or two read each message once."""

    random_access = False
    KEEP = 16

    def __init__(self, path: Path, topic: str, num_scans: int):
        self.path, self.topic, self.num_scans = path, topic, num_scans
        self._dataset = None
        self._next = 0
        self._recent: OrderedDict[int, np.ndarray] = OrderedDict()

    def __getstate__(self):
        return {**self.__dict__, "_dataset": None, "_next": 0, "_recent": OrderedDict()}

    def origin(self, i: int) -> str:
        return f"{self.path} (message {i} of {self.topic})"

    def load(self, i: int) -> np.ndarray:
        if i in self._recent:
            self._recent.move_to_end(i)
            return self._recent[i]
        if not 0 <= i < self.num_scans:
            raise IndexError(i)
        if self._dataset is None or i < self._next:
            self._dataset = _quiet(lambda: _kiss_dataset("rosbag", self.path, topic=self.topic), self.path)
            self._next = 0
        while self._next <= i:
            try:
                xyz, _ = self._dataset[self._next]
            except StopIteration:
                raise CorruptScanError(
                    f"{self.path} ends after {self._next} messages of {self.topic}, its index says {self.num_scans}; "
                    "the bag is truncated: re-record or reindex it"
                ) from None
            self._recent[self._next] = _with_reflectance(xyz)
            if len(self._recent) > self.KEEP:
                self._recent.popitem(last=False)
            self._next += 1
        return self._recent[i]


def _with_reflectance(xyz: np.ndarray) -> np.ndarray:
    out = np.zeros((len(xyz), 4), dtype=np.float32)
    out[:, :3] = xyz
    return out


def _kiss_dataset(loader: str, path: Path, **kwargs):
    from kiss_icp.datasets import dataset_factory

    return dataset_factory(loader, data_dir=Path(path), **kwargs)


def _quiet(fn, path: Path):
    """Run a kiss-icp loader call with its prints sent to the log, and its ``sys.exit`` turned
    into an error naming ``path``."""
    buf = io.StringIO()
    try:
        with contextlib.redirect_stdout(buf):
            return fn()
    except SystemExit:
        said = " ".join(buf.getvalue().split())
        raise InvalidDatasetError(f"{path} cannot be read by kiss-icp's loader ({said or 'it gave up'})") from None
    finally:
        for line in buf.getvalue().splitlines():
            if line.strip():
                logger.debug("kiss-icp: %s", line.strip())


@dataclass(frozen=True)
class DriveSequence:
    """One validated drive that is not in the KITTI layout, read as a sequence; it has what a
    :class:`~hapose.datasets.kitti.KittiSequence` has.

    Attributes:
        name: the two-digit name it is stored under.
        source: its format (``point-cloud-folder``, ``rosbag``).
        path: the drive.
        scans: the scan reader (:class:`ScanFiles` or :class:`BagScans`).
        frame_ids: ``(F,)`` int64 ``0 .. F - 1``, the scans' order.
        timestamps: ``(F,)`` float64 s.
        T_cam0_velo: ``(4, 4)`` from ``calib.txt``, or identity (recorded in ``assumed``).
        poses_velo: ``(F, 4, 4)`` GT ``T_velo0_veloi`` or None.
        bad_scans: index -> why (skipped with ``skip_bad_scans``).
        fingerprint: identity of the sources (names, sizes, side files).
        assumed: what was assumed for lack of a file (``T_cam0_velo``, ``timestamps``) -> how.
    """

    name: str
    source: str
    path: Path
    scans: ScanFiles | BagScans
    frame_ids: np.ndarray
    timestamps: np.ndarray
    T_cam0_velo: np.ndarray
    poses_velo: np.ndarray | None
    bad_scans: dict[int, str] = field(default_factory=dict)
    fingerprint: str = ""
    assumed: dict[str, str] = field(default_factory=dict)

    #: KITTI's vertical-angle fix belongs to KITTI's own data.
    kitti_correction = False

    def __len__(self) -> int:
        return len(self.frame_ids)

    @property
    def random_access(self) -> bool:
        """Whether scans read out of order cost no more than in order."""
        return self.scans.random_access

    def load_scan(self, index: int) -> np.ndarray:
        """Scan ``index`` (0-based) as ``(N, 4)`` float32 x y z reflectance in the LiDAR frame."""
        return self.scans.load(index)

    def scan_origin(self, index: int) -> str:
        """Where scan ``index`` comes from, for messages."""
        return self.scans.origin(index)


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
) -> list[KittiSequence | DriveSequence]:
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
        The sequences, each with ``name``, ``frame_ids``, ``timestamps``, ``T_cam0_velo``,
        ``poses_velo``, ``bad_scans``, ``fingerprint``, ``source``, ``assumed``,
        ``kitti_correction``, ``random_access``, ``load_scan(i)`` and ``scan_origin(i)``.

    Raises:
        ConfigError: an unknown format, or an option the format does not take.
        DatasetNotFoundError, InvalidDatasetError: a missing or malformed drive or side file; the
            message names the file and the rule.
    """
    path = Path(path).expanduser()
    fmt = format or detect_format(path)
    if fmt not in FORMATS:
        raise ConfigError(f"--format {fmt!r}: expected one of {', '.join(FORMATS)}")
    given = {"--name": name, "--topic": topic, "--timestamps": timestamps, "--gt": gt}
    takes = {"kitti": (), "folder": ("--name", "--timestamps", "--gt"), "rosbag": ("--name", "--topic", "--gt")}[fmt]
    for option, value in given.items():
        if value is not None and option not in takes:
            raise ConfigError(f"{option} does not apply to a {fmt} drive ({path})")
    if fmt == "kitti":
        return open_kitti(path, sequences, skip_bad_scans=skip_bad_scans)
    if sequences is not None:
        raise ConfigError(
            f"--sequences selects sequences of a KITTI root; {path} is a {fmt} drive, one sequence: name it with --name"
        )
    name = "00" if name is None else name
    if not _NAME.match(name):
        raise ConfigError(f"--name {name!r}: expected two digits, such as 00 or 07 (the store's sequence names)")
    if not path.exists():
        raise DatasetNotFoundError(f"{path} does not exist; expected {FORMATS[fmt]}")
    if fmt == "folder":
        return [_open_folder(path, name, timestamps, gt, skip_bad_scans)]
    return [_open_bag(path, name, topic, gt)]


def open_sequence(path: str | Path, sequence: str, **options) -> KittiSequence | DriveSequence:
    """One sequence of a drive of any format: sequence ``sequence`` of a KITTI root, or a drive of
    another format read as that sequence (``options``: :func:`open_drive`'s, ``format`` among them).

    Raises:
        ConfigError, DatasetNotFoundError, InvalidDatasetError: from :func:`open_drive`.
    """
    fmt = options.pop("format", None) or detect_format(path)
    if fmt == "kitti":
        (seq,) = open_drive(path, format=fmt, sequences=[sequence], **options)
    else:
        (seq,) = open_drive(path, format=fmt, name=sequence, **options)
    return seq


def _open_folder(folder: Path, name: str, timestamps, gt, skip_bad_scans: bool) -> DriveSequence:
    import natsort

    if not folder.is_dir():
        raise InvalidDatasetError(f"{folder} is not a folder; expected {FORMATS['folder']}")
    files = [p for p in folder.iterdir() if p.is_file() and p.suffix in SCAN_SUFFIXES]
    if not files:
        raise DatasetNotFoundError(f"{folder} holds no .bin, .ply or .pcd file; expected {FORMATS['folder']}")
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
    poses_velo, gt_times = _read_gt(gt_path, F, T_cam0_velo) if gt is not None or gt_path.is_file() else (None, None)
    if times is not None:
        side.append(times_path)
    elif gt_times is not None:
        times = gt_times
    else:
        times = np.arange(F) / DEFAULT_RATE_HZ
        assumed["timestamps"] = f"{DEFAULT_RATE_HZ:g} Hz from the file order: no timestamps file"
    if poses_velo is not None:
        side.append(gt_path)
    h = _hasher("point-cloud-folder", name, side)
    for p in files:
        h.update(f"{p.name}:{p.stat().st_size}\n".encode())
    return DriveSequence(
        name=name, source="point-cloud-folder", path=folder, scans=ScanFiles(folder, tuple(files)),
        frame_ids=np.arange(F, dtype=np.int64), timestamps=times, T_cam0_velo=T_cam0_velo, poses_velo=poses_velo,
        bad_scans=bad, fingerprint="sha256:" + h.hexdigest(), assumed=assumed,
    )


def _read_gt(path: Path, num_scans: int, T_cam0_velo: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
    T_world_i, times = read_pose_file(path, num_scans)
    # GT is of the camera when a calibration says where it is (KITTI's convention), else of the sensor
    return relative_to_first(change_frame(T_world_i, T_cam0_velo)), times


def _hasher(source: str, name: str, side: list[Path]):
    h = hashlib.sha256(f"{source}:{name}\n".encode())
    for p in side:
        h.update(p.name.encode() + b"\n" + p.read_bytes() + b"\n")
    return h


def _open_bag(path: Path, name: str, topic: str | None, gt) -> DriveSequence:
    try:
        from rosbags.highlevel import AnyReader
    except ModuleNotFoundError:
        raise ConfigError(f"{path} is a ROS bag; reading bags needs rosbags: pip install 'hapose[ros]'") from None

    if path.is_dir() and not (path / "metadata.yaml").is_file():
        bags = sorted(path.glob("*.bag"))
        if not bags:
            raise DatasetNotFoundError(f"{path} holds no .bag file and no metadata.yaml; expected {FORMATS['rosbag']}")
        paths = bags
    else:
        paths = [path]
    try:
        reader = AnyReader(paths)
        reader.open()
    except Exception as exc:  # rosbags raises its own errors for anything it cannot parse
        raise InvalidDatasetError(f"{path} cannot be opened as a ROS bag ({exc}); expected {FORMATS['rosbag']}") \
            from None
    try:
        clouds = sorted(t for t, info in reader.topics.items() if info.msgtype == POINT_CLOUD2)
        if not clouds:
            raise InvalidDatasetError(f"{path} holds no {POINT_CLOUD2} topic; hapose reads LiDAR scans from one")
        if topic is None:
            if len(clouds) > 1:
                raise ConfigError(f"{path} has {len(clouds)} {POINT_CLOUD2} topics ({', '.join(clouds)}); name one "
                                  "with --topic")
            topic = clouds[0]
        elif topic not in clouds:
            raise ConfigError(f"--topic {topic}: {path} has no such {POINT_CLOUD2} topic; it has {', '.join(clouds)}")
        connections = [c for c in reader.connections if c.topic == topic]
        # the receive time of each message, as kiss-icp records it (no message is decoded here)
        stamps = np.array([t for _, t, _ in reader.messages(connections=connections)], dtype=np.int64)
    finally:
        reader.close()
    F = len(stamps)
    if F == 0:
        raise InvalidDatasetError(f"{path} holds no message on {topic}")
    times = stamps / 1e9
    if np.any(np.diff(stamps) <= 0):
        k = int(np.flatnonzero(np.diff(stamps) <= 0)[0]) + 1
        raise InvalidDatasetError(
            f"{path}: message {k} of {topic} was received no later than the one before; hapose needs scans in "
            "strictly increasing time"
        )
    poses_velo = None
    side = []
    if gt is not None:
        poses_velo, _ = _read_gt(Path(gt), F, np.eye(4))
        side.append(Path(gt))
    h = _hasher("rosbag", name, side)
    h.update(f"{topic}:{F}:{stamps[0]}:{stamps[-1]}\n".encode())
    for p in paths:
        for f in sorted(p.iterdir()) if p.is_dir() else [p]:
            h.update(f"{f.name}:{f.stat().st_size}\n".encode())
    return DriveSequence(
        name=name, source="rosbag", path=path, scans=BagScans(path, topic, F),
        frame_ids=np.arange(F, dtype=np.int64), timestamps=times, T_cam0_velo=np.eye(4), poses_velo=poses_velo,
        fingerprint="sha256:" + h.hexdigest(),
        assumed={"T_cam0_velo": "identity: a bag carries no calibration here, the scans are taken as in the "
                                "sensor frame"},
    )
