"""``--drive-format rosbag`` (:mod:`hapose.datasets.formats.rosbag`): a simulated KITTI drive's
scans written as ROS 1 and ROS 2 bags, read back and compared with the KITTI reader's scans and
times."""

from __future__ import annotations

import numpy as np
import pytest

from hapose.datasets import detect_format, open_drive
from hapose.datasets.sim.export import write_bag, write_cloud_folder
from hapose.errors import ConfigError

FRAMES = 8  # the scans of the sim_root fixture (tests/datasets/conftest.py)


@pytest.mark.parametrize("kind", ["ros1", "ros2-sqlite", "ros2-mcap"])
def test_bag_scans_and_times_equal_the_kitti_drive(sim_root, kitti_seq, tmp_path, kind):
    bag = write_bag(sim_root, tmp_path / ("drive.bag" if kind == "ros1" else "drive"), kind)
    assert detect_format(bag) == "rosbag"
    (seq,) = open_drive(bag)
    assert (seq.source, len(seq), seq.random_access) == ("rosbag", FRAMES, False)
    np.testing.assert_allclose(seq.timestamps - seq.timestamps[0], np.arange(FRAMES) * 0.1, atol=1e-6)
    assert seq.timestamps[0] == pytest.approx(1.7e9)
    # in order, out of order (reopens the bag) and a re-read of a recent scan (kept)
    for i in (0, 1, 5, 2, 5, FRAMES - 1):
        np.testing.assert_array_equal(seq.load_scan(i)[:, :3], kitti_seq.load_scan(i)[:, :3])
    assert seq.poses_velo is None
    assert seq.assumed == {"T_cam0_velo": "identity: a bag carries no calibration here, the scans are taken as in "
                                          "the sensor frame"}



def test_bag_topic_is_asked_for_when_several_and_checked(sim_root, tmp_path):
    bag = write_bag(sim_root, tmp_path / "two.bag", "ros1", topics=("/lidar_front", "/lidar_top"))
    with pytest.raises(ConfigError) as e:
        open_drive(bag)
    assert str(e.value) == (f"{bag} has 2 sensor_msgs/msg/PointCloud2 topics (/lidar_front, /lidar_top); name one "
                            "with --topic")
    with pytest.raises(ConfigError) as e:
        open_drive(bag, topic="/points")
    assert str(e.value) == (f"--topic /points: {bag} has no such sensor_msgs/msg/PointCloud2 topic; it has "
                            "/lidar_front, /lidar_top")
    (seq,) = open_drive(bag, topic="/lidar_top")
    assert len(seq) == FRAMES



def test_bag_with_gt_file(sim_root, kitti_seq, tmp_path):
    bag = write_bag(sim_root, tmp_path / "drive.bag", "ros1")
    gt = write_cloud_folder(sim_root, tmp_path / "side", ".bin") / "poses.txt"
    (seq,) = open_drive(bag, gt=gt)
    np.testing.assert_allclose(seq.poses_velo, kitti_seq.poses_velo, atol=1e-9)
