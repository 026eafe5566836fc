"""``--drive-format folder`` (:mod:`hapose.datasets.formats.folder`): a simulated KITTI drive's
scans written as a folder of point clouds, read back and compared with the KITTI reader's scans,
times and GT."""

from __future__ import annotations

import shutil

import numpy as np
import pytest

from hapose.datasets import detect_format, open_drive
from hapose.datasets.sim.export import write_cloud_folder
from hapose.errors import InvalidDatasetError

FRAMES = 8  # the scans of the sim_root fixture (tests/datasets/conftest.py)


@pytest.mark.parametrize("suffix", [".bin", ".ply", ".pcd"])
def test_folder_scans_times_and_tum_gt_equal_the_kitti_drive(sim_root, kitti_seq, tmp_path, suffix):
    folder = write_cloud_folder(sim_root, tmp_path / "drive", suffix)
    assert detect_format(folder) == "folder"
    (seq,) = open_drive(folder)
    assert (seq.name, seq.source, len(seq)) == ("00", "point-cloud-folder", FRAMES)
    for i in (0, 3, FRAMES - 1):
        got, want = seq.load_scan(i), kitti_seq.load_scan(i)
        assert got.shape == want.shape and got.dtype == np.float32
        np.testing.assert_array_equal(got[:, :3], want[:, :3])
        # .bin keeps KITTI's reflectance; .ply/.pcd carry none and read 0
        np.testing.assert_array_equal(got[:, 3], want[:, 3] if suffix == ".bin" else 0.0)
    np.testing.assert_allclose(seq.timestamps, kitti_seq.timestamps, atol=1e-6)
    np.testing.assert_allclose(seq.poses_velo, kitti_seq.poses_velo, atol=1e-9)
    np.testing.assert_array_equal(seq.T_cam0_velo, np.eye(4))
    assert seq.assumed == {"T_cam0_velo": "identity: no calib.txt, the scans are taken as in the sensor frame"}
    # neither gets KITTI's fix: a folder is not KITTI's own data, and the KITTI layout here is a
    # simulated drive's (simulate/00.json says so), whose scans have no elevation error
    assert seq.kitti_correction is False and kitti_seq.kitti_correction is False and kitti_seq.simulated



def test_folder_with_calib_reads_camera_gt_in_kitti_rows(sim_root, kitti_seq, tmp_path):
    folder = write_cloud_folder(sim_root, tmp_path / "drive", ".bin", gt="kitti", calib=True)
    (seq,) = open_drive(folder, format="folder", name="07")
    assert seq.name == "07" and seq.assumed == {}
    np.testing.assert_allclose(seq.T_cam0_velo, kitti_seq.T_cam0_velo)
    np.testing.assert_allclose(seq.poses_velo, kitti_seq.poses_velo, atol=1e-9)



def test_folder_without_side_files_is_10_hz_in_the_sensor_frame_and_says_so(sim_root, tmp_path):
    folder = write_cloud_folder(sim_root, tmp_path / "drive", ".pcd", times=False, gt=None)
    (seq,) = open_drive(folder)
    np.testing.assert_allclose(seq.timestamps, np.arange(FRAMES) * 0.1)
    assert seq.poses_velo is None
    assert seq.assumed == {
        "T_cam0_velo": "identity: no calib.txt, the scans are taken as in the sensor frame",
        "timestamps": "10 Hz from the file order: no timestamps file",
    }



def test_folder_tum_gt_gives_the_timestamps_when_there_is_no_times_file(sim_root, kitti_seq, tmp_path):
    folder = write_cloud_folder(sim_root, tmp_path / "drive", ".bin", times=False)
    (seq,) = open_drive(folder)
    np.testing.assert_allclose(seq.timestamps, kitti_seq.timestamps, atol=1e-6)
    assert "timestamps" not in seq.assumed



def test_folder_files_sort_naturally(sim_root, kitti_seq, tmp_path):
    # scan_10 after scan_9, not after scan_1
    folder = tmp_path / "drive"
    folder.mkdir()
    for i in range(12):
        shutil.copy(kitti_seq.scan_paths[i % FRAMES], folder / f"scan_{i}.bin")
    (seq,) = open_drive(folder)
    assert [p.name for p in seq.scans.files][8:11] == ["scan_8.bin", "scan_9.bin", "scan_10.bin"]



def test_bad_folders_are_one_line(sim_root, tmp_path):
    folder = write_cloud_folder(sim_root, tmp_path / "drive", ".bin")
    (folder / "extra.pcd").write_bytes(b"")
    with pytest.raises(InvalidDatasetError) as e:
        open_drive(folder)
    assert str(e.value) == f"{folder} mixes .bin, .pcd files; a drive folder holds scans of one format (move the " \
                           "others out)"
    (folder / "extra.pcd").unlink()
    (folder / "times.txt").write_text("0.0\n0.1\n")
    with pytest.raises(InvalidDatasetError) as e:
        open_drive(folder)
    assert str(e.value) == (f"{folder / 'times.txt'} has 2 timestamps but the drive holds {FRAMES} scans; a "
                            "timestamps file needs one line per scan")
    (folder / "times.txt").unlink()
    lines = (folder / "poses.txt").read_text().splitlines()
    lines[3] = lines[3].rsplit(" ", 1)[0] + " 3.0"  # qw = 3: not a unit quaternion
    (folder / "poses.txt").write_text("\n".join(lines) + "\n")
    with pytest.raises(InvalidDatasetError, match=r"poses.txt:4 has a quaternion of norm [\d.]+; TUM rotations"):
        open_drive(folder)
