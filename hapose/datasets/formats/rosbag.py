"""``--drive-format rosbag``: a ROS 1 ``.bag`` (or a folder of split ``.bag`` files) or a ROS 2 bag
folder (``metadata.yaml`` beside its ``.db3`` or ``.mcap`` file); the ``sensor_msgs/PointCloud2``
topic named by ``--topic`` (needed only when the bag has several).

Timestamps are the bag's receive time of each message, as kiss-icp records them, read in one pass
before any scan is decoded; the scans are read in order through kiss-icp's ``rosbag`` loader. A
bag carries no calibration here: the scans are taken as in the sensor frame (recorded in
``assumed``).
"""

from __future__ import annotations

from collections import OrderedDict
from pathlib import Path
from typing import Any

import numpy as np

from hapose.datasets.drive import DriveSequence, source_fingerprint
from hapose.datasets.formats.kiss_loaders import kiss_dataset, quiet, with_reflectance
from hapose.datasets.formats.registry import DriveFormat
from hapose.datasets.side_files import read_gt
from hapose.errors import ConfigError, CorruptScanError, DatasetNotFoundError, InvalidDatasetError

DESCRIPTION = ("a ROS 1 .bag file or a ROS 2 bag folder (metadata.yaml with .db3 or .mcap) with PointCloud2 "
               "messages")
POINT_CLOUD2 = "sensor_msgs/msg/PointCloud2"


class BagScans:
    """The messages of one PointCloud2 topic of a bag, read in order through kiss-icp's rosbag
    loader (which reads sequentially): a read behind the cursor reopens the bag, and the last few
    scans are kept, so windows that overlap by a scan or two read each message once."""

    random_access = False
    KEEP = 16

    def __init__(self, path: Path, topic: str, num_scans: int):
        self.path, self.topic, self.num_scans = path, topic, num_scans
        self._dataset: Any = None
        self._next = 0
        self._recent: OrderedDict[int, np.ndarray] = OrderedDict()

    def __getstate__(self) -> dict[str, Any]:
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
            self._dataset = quiet(lambda: kiss_dataset("rosbag", self.path, topic=self.topic), self.path)
            self._next = 0
        while self._next <= i:
            try:
                xyz, _ = self._dataset[self._next]
            except StopIteration:
                raise CorruptScanError(
                    f"{self.path} ends after {self._next} messages of {self.topic}, its index says {self.num_scans}; "
                    "the bag is truncated: re-record or reindex it"
                ) from None
            self._recent[self._next] = with_reflectance(xyz)
            if len(self._recent) > self.KEEP:
                self._recent.popitem(last=False)
            self._next += 1
        return self._recent[i]


def detect(path: Path) -> bool:
    """A ``.bag`` file, or a folder with a ``metadata.yaml`` (ROS 2) or ``.bag`` files (a split ROS 1 bag).

    Raises:
        InvalidDatasetError: the ``.db3``/``.mcap`` storage file of a ROS 2 bag, not its folder.
    """
    if path.is_file():
        if path.suffix in (".mcap", ".db3") and (path.parent / "metadata.yaml").is_file():
            raise InvalidDatasetError(
                f"{path} is the storage file of the ROS 2 bag {path.parent}; give the bag's folder (with "
                "metadata.yaml) as the drive"
            )
        return path.suffix == ".bag"
    return (path / "metadata.yaml").is_file() or any(path.glob("*.bag"))


def open_bag(
    path: Path, *, name: str, topic: str | None = None, gt: str | Path | None = None, skip_bad_scans: bool = False
) -> list[DriveSequence]:
    """Validate and open a ROS bag's PointCloud2 topic as sequence ``name`` (``skip_bad_scans``:
    nothing to skip yet, a broken message is found when it is read).

    Raises:
        ConfigError: rosbags is not installed, or the topic is ambiguous or not in the bag.
        DatasetNotFoundError: a folder without a bag.
        InvalidDatasetError: not a bag, no PointCloud2 topic or message, times that do not increase,
            a malformed GT file.
    """
    try:
        from rosbags.highlevel import AnyReader
    except ModuleNotFoundError:
        raise ConfigError(f"{path} is a ROS bag; reading bags needs rosbags: pip install 'hapose[ros]'") from None

    if path.is_dir() and not (path / "metadata.yaml").is_file():
        bags = sorted(path.glob("*.bag"))
        if not bags:
            raise DatasetNotFoundError(f"{path} holds no .bag file and no metadata.yaml; expected {DESCRIPTION}")
        paths = bags
    else:
        paths = [path]
    try:
        reader = AnyReader(paths)
        reader.open()
    except Exception as exc:  # rosbags raises its own errors for anything it cannot parse
        raise InvalidDatasetError(f"{path} cannot be opened as a ROS bag ({exc}); expected {DESCRIPTION}") \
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
        poses_velo, _ = read_gt(Path(gt), F, np.eye(4))
        side.append(Path(gt))
    lines = [f"{topic}:{F}:{stamps[0]}:{stamps[-1]}\n"]
    for p in paths:
        for f in sorted(p.iterdir()) if p.is_dir() else [p]:
            lines.append(f"{f.name}:{f.stat().st_size}\n")
    return [DriveSequence(
        name=name, source="rosbag", path=path, scans=BagScans(path, topic, F),
        frame_ids=np.arange(F, dtype=np.int64), timestamps=times, T_cam0_velo=np.eye(4), poses_velo=poses_velo,
        fingerprint=source_fingerprint("rosbag", name, side, lines),
        assumed={"T_cam0_velo": "identity: a bag carries no calibration here, the scans are taken as in the "
                                "sensor frame"},
    )]


FORMAT = DriveFormat(
    name="rosbag", description=DESCRIPTION, options=("name", "topic", "gt"), detect=detect, open=open_bag,
    priority=20,
)
