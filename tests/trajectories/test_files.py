"""Trajectory files in a folder: the names of hapose, evo and kiss-icp, which one is read, the messages."""

from __future__ import annotations

import numpy as np
import pytest
from drives import chain

from hapose.errors import ConfigError, DatasetNotFoundError
from hapose.trajectories import (
    find_trajectory_file,
    read_sequence_trajectory,
    read_trajectory,
    trajectory_file_name,
    trajectory_files,
    write_kitti_poses,
    write_tum_poses,
)
from hapose.trajectories.files import format_of

TIMES = np.arange(12) * 0.1036


def test_kiss_icp_output_is_found_and_kitti_preferred(tmp_path):
    """kiss-icp's own writers (its pipeline's static methods): ``XX_poses_kitti.txt`` and
    ``XX_poses_tum.txt``, the TUM one at 4 decimals."""
    pipeline = pytest.importorskip("kiss_icp.pipeline", reason="kiss-icp is not installed")
    T = chain(12, step_m=0.8, yaw_rad=0.02)
    T_tum = chain(12, step_m=0.9, yaw_rad=0.02)  # another drive, to tell which file was read
    pipeline.OdometryPipeline.save_poses_kitti_format(str(tmp_path / "07_poses"), T)
    pipeline.OdometryPipeline.save_poses_tum_format(str(tmp_path / "07_poses"), T_tum, TIMES)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["07_poses_kitti.txt", "07_poses_tum.txt"]

    assert trajectory_files(tmp_path) == {"07": tmp_path / "07_poses_kitti.txt"}
    assert trajectory_files(tmp_path, "kitti") == {"07": tmp_path / "07_poses_kitti.txt"}
    assert trajectory_files(tmp_path, "tum") == {"07": tmp_path / "07_poses_tum.txt"}
    poses, times = read_sequence_trajectory(tmp_path, "07")
    assert times is None
    np.testing.assert_allclose(poses, T, atol=1e-12)
    poses, times = read_sequence_trajectory(tmp_path, "07", prefer="tum")
    np.testing.assert_allclose(times, TIMES, atol=5e-5)
    np.testing.assert_allclose(poses[:, :3, 3], T_tum[:, :3, 3], atol=5e-5)
    np.testing.assert_allclose(poses[:, :3, :3], T_tum[:, :3, :3], atol=5e-4)


def test_evo_output_is_found(tmp_path):
    file_interface = pytest.importorskip("evo.tools.file_interface", reason="evo is not installed")
    from evo.core.trajectory import PosePath3D, PoseTrajectory3D

    T = chain(12, step_m=0.8, yaw_rad=0.02)
    file_interface.write_kitti_poses_file(str(tmp_path / "03.kitti"), PosePath3D(poses_se3=list(T)))
    file_interface.write_tum_trajectory_file(str(tmp_path / "05.tum"), PoseTrajectory3D(poses_se3=list(T),
                                                                                         timestamps=TIMES))
    assert trajectory_files(tmp_path) == {"03": tmp_path / "03.kitti", "05": tmp_path / "05.tum"}
    for seq in ("03", "05"):
        poses, times = read_sequence_trajectory(tmp_path, seq)
        np.testing.assert_allclose(poses, T, atol=1e-9)
        assert (times is None) == (seq == "03")
    np.testing.assert_allclose(read_sequence_trajectory(tmp_path, "05")[1], TIMES, atol=1e-9)


def test_order_of_preference_and_what_is_ignored(tmp_path):
    T = chain(3)
    for name in ("00_poses_kitti.txt", "00.kitti", "00.txt", "00.tum", "00_poses_tum.txt", "01_poses_tum.txt",
                 "01.tum", "02.kitti", "2.txt", "002.txt", "notes.txt", "03_poses.txt", "04.TXT"):
        if name.endswith(("tum", "_tum.txt")):
            write_tum_poses(tmp_path / name, [0.0, 0.1, 0.2], T)
        else:
            write_kitti_poses(tmp_path / name, T)
    (tmp_path / "05.txt").mkdir()  # a folder is no trajectory
    assert trajectory_files(tmp_path) == {"00": tmp_path / "00.txt", "01": tmp_path / "01.tum",
                                          "02": tmp_path / "02.kitti"}
    assert trajectory_files(tmp_path, "tum") == {"00": tmp_path / "00.tum", "01": tmp_path / "01.tum",
                                                 "02": tmp_path / "02.kitti"}
    assert find_trajectory_file(tmp_path, "01", "kitti") == tmp_path / "01.tum"  # a preference, not a filter


def test_names_and_formats():
    assert trajectory_file_name("07") == "07.txt" and trajectory_file_name("07", "tum") == "07.tum"
    assert [format_of(n) for n in ("00.txt", "00.kitti", "00_poses_kitti.txt", "00.tum", "00_poses_tum.txt",
                                   "est.txt", "est_tum.txt")] == ["kitti", "kitti", "kitti", "tum", "tum", "kitti",
                                                                  "tum"]
    with pytest.raises(ConfigError) as exc:
        trajectory_file_name("07", "csv")
    assert str(exc.value) == "--pose-format 'csv': expected kitti or tum"
    with pytest.raises(ConfigError) as exc:
        trajectory_files(".", "csv")
    assert str(exc.value) == "--pose-format 'csv': expected auto, kitti or tum"


def test_read_trajectory_by_name_or_by_format(tmp_path):
    T = chain(4, yaw_rad=0.1)
    tum = write_tum_poses(tmp_path / "run_tum.txt", [0.0, 0.1, 0.2, 0.3], T)
    poses, times = read_trajectory(tum)
    np.testing.assert_allclose(poses, T, atol=1e-12)
    np.testing.assert_array_equal(times, [0.0, 0.1, 0.2, 0.3])
    other = tmp_path / "other.dat"
    other.write_text(tum.read_text())
    assert read_trajectory(other, "tum")[1] is not None


def test_not_found_lists_names_and_sequences(tmp_path):
    with pytest.raises(DatasetNotFoundError) as exc:
        find_trajectory_file(tmp_path / "nope", "07")
    assert str(exc.value) == (
        f"{tmp_path / 'nope'} does not exist or is not a folder; expected trajectory files (KITTI XX.txt, XX.kitti "
        "or XX_poses_kitti.txt, TUM XX.tum or XX_poses_tum.txt)"
    )
    with pytest.raises(DatasetNotFoundError) as exc:
        find_trajectory_file(tmp_path, "07")
    assert str(exc.value) == (
        f"{tmp_path} holds no trajectory of sequence 07 (07.txt, 07.kitti, 07_poses_kitti.txt, 07.tum or "
        "07_poses_tum.txt); it holds no trajectory file"
    )
    write_kitti_poses(tmp_path / "00.txt", chain(2))
    write_tum_poses(tmp_path / "03.tum", [0.0, 1.0], chain(2))
    with pytest.raises(DatasetNotFoundError, match="; it holds sequences 00, 03$"):
        find_trajectory_file(tmp_path, "07")


def test_a_run_in_the_other_format_deletes_nothing_and_evaluate_reads_its_format(tmp_path):
    import json

    import numpy as np

    from hapose.trajectories import TrajectoryRun
    from hapose.trajectories.files import trajectory_files

    user_file = tmp_path / "00.txt"
    user_file.write_text("the user's own notes, named like a KITTI pose file\n")
    run = TrajectoryRun(tmp_path, "hapose", "tum")
    run.write_sequence("00", np.tile(np.eye(4), (3, 1, 1)), np.ones(3, bool), np.arange(3) * 0.1, np.eye(4), {})
    run.finish(parameters={}, sources={}, seconds=1.0)
    assert user_file.read_text() == "the user's own notes, named like a KITTI pose file\n"
    assert json.loads((tmp_path / "run.json").read_text())["format"] == "tum"
    assert trajectory_files(tmp_path) == {"00": tmp_path / "00.tum"}
    assert trajectory_files(tmp_path, "kitti") == {"00": user_file}


def test_a_run_folder_never_replaces_trajectories_hapose_did_not_write(tmp_path):
    import json

    from hapose.errors import OutputError
    from hapose.trajectories import TrajectoryRun

    gt = tmp_path / "poses"
    gt.mkdir()
    (gt / "07.txt").write_text("1 0 0 0 0 1 0 0 0 0 1 0\n")
    with pytest.raises(OutputError) as exc:
        TrajectoryRun(gt, "hapose")
    assert str(exc.value) == (
        f"{gt / '07.txt'} was not written by hapose ({gt} holds no run.json of a hapose run), and a trajectory file "
        "hapose did not write is never replaced; choose another OUT_DIR"
    )
    (gt / "run.json").write_text(json.dumps({"method": "orb-slam"}))  # someone else's record
    with pytest.raises(OutputError):
        TrajectoryRun(gt, "hapose")
    (gt / "00.tum").write_text("")
    with pytest.raises(OutputError, match="00.tum was not written by hapose"):
        TrajectoryRun(gt, "hapose", "tum")
    assert (gt / "07.txt").read_text() == "1 0 0 0 0 1 0 0 0 0 1 0\n"
    # kiss-icp's own names are never written over by hapose, and hapose's own run may be redone
    other = tmp_path / "kiss"
    other.mkdir()
    (other / "07_poses_kitti.txt").write_text("")
    TrajectoryRun(other, "hapose")
    run = TrajectoryRun(tmp_path / "ours", "hapose")
    run.write_sequence("07", np.tile(np.eye(4), (2, 1, 1)), np.ones(2, bool), np.arange(2) * 0.1, np.eye(4), {})
    run.finish(parameters={}, sources={}, seconds=1.0)
    TrajectoryRun(tmp_path / "ours", "hapose")
