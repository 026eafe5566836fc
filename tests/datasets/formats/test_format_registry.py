"""The registry of drive formats (:mod:`hapose.datasets.formats.registry`): what ``--drive-format``
names, what :func:`~hapose.datasets.detect_format` tries (by priority) and what messages list (in
registration order), a newly registered format included."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hapose.datasets import FORMATS, DriveSequence, detect_format, open_drive, open_sequence
from hapose.datasets.formats import registry
from hapose.datasets.formats.registry import DriveFormat, by_priority, lookup, register, registered
from hapose.errors import ConfigError, InvalidDatasetError


class _Scans:
    random_access = True

    def load(self, i: int) -> np.ndarray:
        return np.zeros((1, 4), dtype=np.float32)

    def origin(self, i: int) -> str:
        return f"scan {i}"


def _open_las(path: Path, *, name: str, topic: str | None = None, skip_bad_scans: bool = False) -> list[DriveSequence]:
    return [DriveSequence(name=name, source=f"las:{topic}", path=path, scans=_Scans(), frame_ids=np.arange(2),
                          timestamps=np.arange(2.0), T_cam0_velo=np.eye(4), poses_velo=None)]


LAS = DriveFormat(name="las", description="a folder of .las files", options=("name", "topic"),
                  detect=lambda p: p.is_dir() and any(p.glob("*.las")), open=_open_las, priority=5)


@pytest.fixture
def with_las(monkeypatch):
    """The registry with one more format, ``las``, for this test only."""
    monkeypatch.setattr(registry, "_REGISTRY", dict(registry._REGISTRY))
    register(LAS)


def test_the_formats_hapose_ships_in_their_order():
    assert [f.name for f in registered()] == ["kitti", "folder", "rosbag"] == list(FORMATS)
    # a layout told by a marker file (sequences/, metadata.yaml, .bag) before any point cloud file
    assert [f.name for f in by_priority()] == ["kitti", "rosbag", "folder"]
    assert FORMATS["folder"] == "a folder of point clouds, one .bin, .ply or .pcd file a scan"
    assert lookup("kitti").options == ("sequences",) and lookup("las") is None


def test_a_registered_format_is_detected_opened_and_listed(with_las, tmp_path):
    (tmp_path / "a.las").write_bytes(b"")
    assert detect_format(tmp_path) == "las"
    (seq,) = open_drive(tmp_path, topic="/points")
    assert (seq.name, seq.source, len(seq)) == ("00", "las:/points", 2)
    assert open_sequence(tmp_path, "04").name == "04"
    with pytest.raises(ConfigError) as e:
        open_drive(tmp_path, gt="poses.txt")
    assert str(e.value) == f"--gt does not apply to a las drive ({tmp_path})"
    assert list(FORMATS) == ["kitti", "folder", "rosbag", "las"]
    with pytest.raises(ConfigError) as e:
        open_drive(tmp_path, format="ply")
    assert str(e.value) == "--drive-format 'ply': expected one of kitti, folder, rosbag, las"


def test_an_unknown_layout_lists_every_registered_format(with_las, tmp_path):
    (tmp_path / "notes.txt").write_text("hello\n")
    with pytest.raises(InvalidDatasetError) as e:
        detect_format(tmp_path)
    assert str(e.value) == (
        f"{tmp_path} is not a drive hapose reads; it reads kitti (the KITTI odometry layout, "
        "ROOT/sequences/XX/velodyne/NNNNNN.bin); folder (a folder of point clouds, one .bin, .ply or .pcd file a "
        "scan); rosbag (a ROS 1 .bag file or a ROS 2 bag folder (metadata.yaml with .db3 or .mcap) with PointCloud2 "
        "messages); las (a folder of .las files); name the format with --drive-format"
    )


def test_a_name_is_registered_once(with_las):
    with pytest.raises(ValueError, match="a drive format named 'las' is registered already"):
        register(LAS)


def test_a_format_takes_sequences_or_a_name_and_known_options():
    for options in [(), ("sequences", "name"), ("name", "colour")]:
        with pytest.raises(ValueError, match="must hold 'sequences' or 'name'"):
            DriveFormat(name="x", description="x", options=options, detect=lambda p: False, open=_open_las)
