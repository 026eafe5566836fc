"""A KITTI drive rewritten as a folder of point clouds or a ROS bag (hapose.datasets.sim.export).
What the written drives read back as, against the KITTI reader: tests/datasets/test_drives.py."""

from __future__ import annotations

import sys

import numpy as np
import pytest

from hapose.datasets import open_kitti
from hapose.datasets.sim.export import write_bag, write_cloud_folder
from hapose.errors import ConfigError, MissingDependencyError


def test_a_ply_folder_holds_the_scans_times_and_lidar_gt(tiny_kitti, tmp_path):
    import open3d as o3d

    (k,) = open_kitti(tiny_kitti, ["00"])
    out = write_cloud_folder(tiny_kitti, tmp_path / "drive", ".ply")
    assert out == tmp_path / "drive"
    assert sorted(p.name for p in out.iterdir()) == ["poses.txt", "scan_0.ply", "scan_1.ply", "scan_2.ply",
                                                      "times.txt"]
    for i in range(len(k)):
        pts = o3d.t.io.read_point_cloud(str(out / f"scan_{i}.ply")).point.positions.numpy()
        np.testing.assert_array_equal(pts, k.load_scan(i)[:, :3])
    np.testing.assert_allclose(np.loadtxt(out / "times.txt"), k.timestamps, atol=1e-6)
    lines = (out / "poses.txt").read_text().splitlines()
    assert lines[0] == "# GT: timestamp tx ty tz qx qy qz qw"
    tum = np.loadtxt(lines[1:])
    np.testing.assert_allclose(tum[:, 1:4], k.poses_velo[:, :3, 3], atol=1e-9)
    np.testing.assert_allclose(tum[:, 4:], np.tile([0, 0, 0, 1.0], (len(k), 1)), atol=1e-9)  # no turn


def test_with_calib_the_gt_is_the_cameras_kitti_rows(tiny_kitti, tmp_path):
    out = write_cloud_folder(tiny_kitti, tmp_path / "drive", ".bin", gt="kitti", calib=True, times=False)
    assert (out / "calib.txt").read_text() == (tiny_kitti / "sequences" / "00" / "calib.txt").read_text()
    assert not (out / "times.txt").exists()
    np.testing.assert_allclose(np.loadtxt(out / "poses.txt"), np.loadtxt(tiny_kitti / "poses" / "00.txt"), atol=1e-12)
    velodyne = tiny_kitti / "sequences" / "00" / "velodyne"
    assert (out / "scan_1.bin").read_bytes() == (velodyne / "000001.bin").read_bytes()


def test_a_sequence_without_gt_needs_gt_none(kitti_tree, tmp_path):
    root = kitti_tree("nogt", with_gt=False)
    with pytest.raises(ConfigError, match="has no ground truth to write; pass gt=None"):
        write_cloud_folder(root, tmp_path / "a", ".bin")
    assert not (write_cloud_folder(root, tmp_path / "b", ".bin", gt=None) / "poses.txt").exists()


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (lambda root, out: write_cloud_folder(root, out, ".las"),
         r"suffix '\.las': must be one of \.bin, \.ply, \.pcd"),
        (lambda root, out: write_cloud_folder(root, out, ".bin", gt="csv"), "ground truth format 'csv'"),
        (lambda root, out: write_bag(root, out, "ros3"),
         "bag kind 'ros3': must be one of ros1, ros2-sqlite, ros2-mcap"),
    ],
)
def test_an_unknown_format_is_refused_before_anything_is_written(tiny_kitti, tmp_path, call, message):
    with pytest.raises(ConfigError, match=message):
        call(tiny_kitti, tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_a_bag_without_rosbags_names_the_extra(tiny_kitti, tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "rosbags.typesys", None)  # import fails
    with pytest.raises(MissingDependencyError, match=r"pip install 'hapose\[ros\]'"):
        write_bag(tiny_kitti, tmp_path / "drive.bag", "ros1")
    assert not (tmp_path / "drive.bag").exists()
