"""The one door to every drive format (:mod:`hapose.datasets.drives`): :func:`detect_format` tells
each registered format from its layout, :func:`open_drive` checks the options against the format's
and gives :class:`~hapose.datasets.drive.Drive` sequences; what a format reads is tested beside its
module (``formats/``)."""

from __future__ import annotations

import shutil

import pytest

from hapose.datasets import Drive, DriveSequence, KittiSequence, detect_format, open_drive, open_sequence
from hapose.datasets.sim.export import write_bag, write_cloud_folder
from hapose.errors import ConfigError, DatasetNotFoundError, InvalidDatasetError


def test_detect_picks_each_registered_format(sim_root, tmp_path):
    folder = write_cloud_folder(sim_root, tmp_path / "drive", ".pcd")
    bag = write_bag(sim_root, tmp_path / "drive.bag", "ros1")
    ros2 = write_bag(sim_root, tmp_path / "ros2", "ros2-sqlite")
    split = tmp_path / "split"
    split.mkdir()
    shutil.copy(bag, split / "part_0.bag")
    shutil.copy(folder / "scan_0.pcd", split / "scan_0.pcd")  # a bag beside point clouds is a bag
    assert [detect_format(p) for p in (sim_root, folder, bag, ros2, split)] == [
        "kitti", "folder", "rosbag", "rosbag", "rosbag"
    ]


def test_a_ros2_storage_file_names_its_bag_folder(sim_root, tmp_path):
    ros2 = write_bag(sim_root, tmp_path / "ros2", "ros2-sqlite")
    (storage,) = ros2.glob("*.db3")
    with pytest.raises(InvalidDatasetError) as e:
        detect_format(storage)
    assert str(e.value) == (f"{storage} is the storage file of the ROS 2 bag {ros2}; give the bag's folder (with "
                            "metadata.yaml) as the drive")


def test_every_format_gives_a_drive(sim_root, tmp_path):
    folder = write_cloud_folder(sim_root, tmp_path / "drive", ".bin")
    bag = write_bag(sim_root, tmp_path / "drive.bag", "ros1")
    drives = [*open_drive(sim_root), *open_drive(folder), *open_drive(bag)]
    assert [type(d) for d in drives] == [KittiSequence, DriveSequence, DriveSequence]
    assert all(isinstance(d, Drive) for d in drives)
    assert [d.source for d in drives] == ["kitti-odometry", "point-cloud-folder", "rosbag"]
    # one sequence of each: a KITTI root's by --sequences, any other drive read as that sequence
    assert [open_sequence(p, "03").name for p in (folder, bag)] == ["03", "03"]
    assert open_sequence(sim_root, "00", format="kitti").fingerprint == drives[0].fingerprint


def test_a_file_that_is_no_drive_lists_the_formats(tmp_path):
    path = tmp_path / "odometry.zip"
    path.write_bytes(b"PK")
    with pytest.raises(InvalidDatasetError) as e:
        detect_format(path)
    assert str(e.value) == (
        f"{path} is a file, not a drive hapose reads; it reads kitti (the KITTI odometry layout, "
        "ROOT/sequences/XX/velodyne/NNNNNN.bin); folder (a folder of point clouds, one .bin, .ply or .pcd file a "
        "scan); rosbag (a ROS 1 .bag file or a ROS 2 bag folder (metadata.yaml with .db3 or .mcap) with PointCloud2 "
        "messages); name the format with --drive-format"
    )


def test_unknown_layout_lists_the_formats(tmp_path):
    (tmp_path / "notes.txt").write_text("hello\n")
    with pytest.raises(InvalidDatasetError) as e:
        open_drive(tmp_path)
    assert str(e.value) == (
        f"{tmp_path} is not a drive hapose reads; it reads kitti (the KITTI odometry layout, "
        "ROOT/sequences/XX/velodyne/NNNNNN.bin); folder (a folder of point clouds, one .bin, .ply or .pcd file a "
        "scan); rosbag (a ROS 1 .bag file or a ROS 2 bag folder (metadata.yaml with .db3 or .mcap) with PointCloud2 "
        "messages); name the format with --drive-format"
    )
    with pytest.raises(DatasetNotFoundError, match="does not exist; expected a drive"):
        open_drive(tmp_path / "nope")



def test_options_that_do_not_fit_the_format(sim_root, tmp_path):
    with pytest.raises(ConfigError) as e:
        open_drive(sim_root, topic="/points")
    assert str(e.value) == f"--topic does not apply to a kitti drive ({sim_root})"
    folder = write_cloud_folder(sim_root, tmp_path / "drive", ".bin")
    with pytest.raises(ConfigError) as e:
        open_drive(folder, sequences="00")
    assert str(e.value) == (f"--sequences selects sequences of a KITTI root; {folder} is a folder drive, one "
                            "sequence: name it with --name")
    with pytest.raises(ConfigError, match=r"--name 'seven': expected two digits"):
        open_drive(folder, name="seven")
    with pytest.raises(ConfigError) as e:
        open_drive(folder, format="las")
    assert str(e.value) == "--drive-format 'las': expected one of kitti, folder, rosbag"
