"""TUM trajectory files: round trip, the lines evo reads, the rules the reader enforces (exact lines)."""

from __future__ import annotations

import copy

import numpy as np
import pytest
from drives import chain, random_se3

from hapose.errors import ConfigError, DatasetNotFoundError, InvalidDatasetError, OutputError
from hapose.eval import evaluate_sequence
from hapose.trajectories import read_kitti_poses, read_tum_poses, write_kitti_poses, write_tum_poses
from hapose.trajectories.tum_format import tum_line_number

ROW = "TUM trajectory files must have 8 entries per row (timestamp tx ty tz qx qy qz qw)"


def random_poses(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.stack([random_se3(rng, scale=500.0) for _ in range(n)])


def test_round_trip_to_1e_9_and_no_temporary_left(tmp_path):
    T = random_poses(50)
    times = np.cumsum(np.random.default_rng(1).uniform(0.09, 0.11, 50)) + 1000.0
    path = write_tum_poses(tmp_path / "out" / "00.tum", times, T)
    back_times, back = read_tum_poses(path)
    np.testing.assert_allclose(back, T, rtol=0, atol=1e-9)
    np.testing.assert_allclose(back_times, times, rtol=0, atol=1e-9)
    assert [p.name for p in path.parent.iterdir()] == ["00.tum"]
    rows = [line.split(" ") for line in path.read_text().splitlines()]
    assert {len(r) for r in rows} == {8}  # single spaces, as evo's reader splits
    assert all(float(r[7]) >= 0 for r in rows)  # qw >= 0: one of q and -q
    assert rows[0][0] == f"{times[0]:.9f}"


def test_writer_refuses_what_it_cannot_write(tmp_path):
    T = np.tile(np.eye(4), (3, 1, 1))
    with pytest.raises(ValueError, match="must increase strictly"):
        write_tum_poses(tmp_path / "a.tum", [0.0, 0.1, 0.1], T)
    with pytest.raises(ValueError, match=r"expected \(F,\) timestamps and \(F, 4, 4\) poses"):
        write_tum_poses(tmp_path / "a.tum", [0.0, 0.1], T)
    assert not (tmp_path / "a.tum").exists()


def test_evo_reads_our_files_as_we_do(tmp_path):
    file_interface = pytest.importorskip("evo.tools.file_interface", reason="evo is not installed")
    T = random_poses(40, seed=2)
    times = np.arange(40) * 0.1037
    path = write_tum_poses(tmp_path / "07.tum", times, T)
    theirs = file_interface.read_tum_trajectory_file(str(path))
    ours_times, ours = read_tum_poses(path)
    np.testing.assert_allclose(np.asarray(theirs.poses_se3), ours, rtol=0, atol=1e-9)
    np.testing.assert_allclose(theirs.timestamps, ours_times, rtol=0, atol=1e-9)
    np.testing.assert_allclose(ours, T, rtol=0, atol=1e-9)
    # and we read what evo writes (np.savetxt, %.18e, w moved last)
    file_interface.write_tum_trajectory_file(str(tmp_path / "evo.tum"), theirs)
    again_times, again = read_tum_poses(tmp_path / "evo.tum")
    np.testing.assert_allclose(again, T, rtol=0, atol=1e-9)
    np.testing.assert_allclose(again_times, times, rtol=0, atol=1e-9)


def test_evo_ape_on_our_tum_files_equals_ours(tmp_path):
    pytest.importorskip("evo.core.metrics", reason="evo is not installed")
    from evo.core.metrics import APE, PoseRelation, StatisticsType
    from evo.tools import file_interface

    rng = np.random.default_rng(3)
    gt = chain(300, step_m=1.0, yaw_rad=0.01)
    est = chain(300, step_m=1.03, yaw_rad=0.0104)
    est[:, :3, 3] += rng.normal(scale=0.05, size=(300, 3))
    times = np.arange(300) * 0.1
    gt_path = write_tum_poses(tmp_path / "gt" / "00.tum", times, gt)
    est_path = write_tum_poses(tmp_path / "est" / "00.tum", times, est)

    ours = evaluate_sequence("00", read_tum_poses(gt_path)[1], read_tum_poses(est_path)[1], protocol="sequence")
    ref = file_interface.read_tum_trajectory_file(str(gt_path))
    traj = file_interface.read_tum_trajectory_file(str(est_path))
    anchored = copy.deepcopy(traj)
    anchored.align_origin(ref)
    aligned = copy.deepcopy(traj)
    aligned.align(ref, correct_scale=False)
    checked = 0
    for part, theirs in (("ape_anchored", anchored), ("ape_aligned", aligned)):
        for key, relation in (("translation_m", PoseRelation.translation_part),
                              ("rotation_rad", PoseRelation.rotation_angle_rad)):
            metric = APE(relation)
            metric.process_data((ref, theirs))
            for stat in ("rmse", "mean", "median", "max"):
                want = float(metric.get_statistic(StatisticsType[stat]))
                got = getattr(getattr(getattr(ours, part), key), stat)
                assert got == pytest.approx(want, rel=1e-9, abs=1e-12), f"{part} {key} {stat}: {got} vs evo {want}"
                checked += 1
    assert checked == 16 and ours.ape_aligned.translation_m.rmse > 0.01  # a real error was compared


def test_comments_trailing_blanks_and_near_unit_quaternions_are_read(tmp_path):
    p = tmp_path / "00.tum"
    # kiss-icp writes 4 decimals: |q| = 1.0002 here; read as the normalised quaternion
    p.write_text(
        "# timestamp tx ty tz qx qy qz qw\n"
        "0.0 0 0 0 0 0 0 1\n"
        "#  a comment between poses\n"
        "0.1036 1.5 -2 3 0.0 0.7072 0.0 0.7072\n"
        "\n  \n"
    )
    times, T = read_tum_poses(p)
    np.testing.assert_array_equal(times, [0.0, 0.1036])
    np.testing.assert_allclose(T[1][:3, :3], [[0, 0, 1], [0, 1, 0], [-1, 0, 0]], atol=1e-12)
    np.testing.assert_array_equal(T[1][:3, 3], [1.5, -2, 3])
    np.testing.assert_allclose(T[1][:3, :3] @ T[1][:3, :3].T, np.eye(3), atol=1e-12)
    assert tum_line_number(p, 0) == 2 and tum_line_number(p, 1) == 4


@pytest.mark.parametrize(
    "text, line",
    [
        ("0 0 0 0 0 0 0 1\n0.1 0 0 0 0 0 1\n", "{p}:2 has 7 numbers; " + ROW),
        ("0 0 0 0 0 0 0 1\n0.1 0 0 0 0 0 0 1 5\n", "{p}:2 has 9 numbers; " + ROW),
        ("0 0 0 0 0 0 0 1\n\n0.1 0 0 0 0 0 0 1\n", "{p}:2 is empty; " + ROW),
        ("0 0 0 0 0 0 0 1\n0.1 0 0 x 0 0 0 1\n", "{p}:2 has a value that is not a number"),
        ("0 0 0 0 0 0 0 1\n0.1 nan 0 0 0 0 0 inf\n",
         "{p}:2 has non-finite values (nan, inf); TUM rows hold 8 finite numbers"),
        ("0 0 0 0 0 0 0 1\n0.1 0 0 0 0 0 0 1.5\n",
         "{p}:2 has a quaternion of norm 1.5; TUM rotations are unit quaternions qx qy qz qw (norm 1 within 0.001)"),
        ("0 0 0 0 0 0 0 1\n0.1 0 0 0 0 0 0 0\n",
         "{p}:2 has a quaternion of norm 0; TUM rotations are unit quaternions qx qy qz qw (norm 1 within 0.001)"),
        ("0.1 0 0 0 0 0 0 1\n# c\n0.1 0 0 0 0 0 0 1\n",
         "{p}:3 does not increase (timestamp 0.1 after 0.1); TUM timestamps must increase strictly"),
        ("0.2 0 0 0 0 0 0 1\n0.1 0 0 0 0 0 0 1\n",
         "{p}:2 does not increase (timestamp 0.1 after 0.2); TUM timestamps must increase strictly"),
        ("# only a comment\n\n", "{p} holds no pose; TUM trajectory files have one line per pose"),
        ("1 0 0 0 0 1 0 0 0 0 1 0\n",
         "{p}:1 has 12 numbers; " + ROW + " (this looks like a KITTI pose file: name it 00.txt)"),
    ],
)
def test_malformed_lines_are_named(tmp_path, text, line):
    p = tmp_path / "00_poses_tum.txt"
    p.write_text(text)
    with pytest.raises(InvalidDatasetError) as exc:
        read_tum_poses(p)
    assert str(exc.value) == line.format(p=p)


def test_missing_file_and_a_directory(tmp_path):
    with pytest.raises(DatasetNotFoundError) as exc:
        read_tum_poses(tmp_path / "00.tum")
    assert str(exc.value) == (
        f"{tmp_path / '00.tum'} does not exist; expected a TUM trajectory file (timestamp tx ty tz qx qy qz qw per "
        "line)"
    )
    (tmp_path / "01.tum").mkdir()
    with pytest.raises(InvalidDatasetError, match="is a directory, not a file; expected a TUM trajectory file"):
        read_tum_poses(tmp_path / "01.tum")


def test_a_tum_file_named_as_kitti_says_so(tmp_path):
    p = write_tum_poses(tmp_path / "x.tum", [0.0, 0.1], np.tile(np.eye(4), (2, 1, 1)))
    for name, stem in (("03.txt", "03"), ("03_poses_kitti.txt", "03"), ("est.txt", "est")):
        q = tmp_path / name
        q.write_text(p.read_text())
        with pytest.raises(InvalidDatasetError) as exc:
            read_kitti_poses(q)
        assert str(exc.value) == (
            f"{q}:1 has 8 numbers; KITTI pose files must have 12 entries per row (this looks like a TUM file: "
            f"name it {stem}.tum)"
        )
    # only the first pose line: 8 numbers further down is a damaged KITTI file, not a TUM one
    k = write_kitti_poses(tmp_path / "04.txt", np.tile(np.eye(4), (2, 1, 1)))
    k.write_text(k.read_text() + "0 0 0 0 0 0 0 1\n")
    with pytest.raises(InvalidDatasetError) as exc:
        read_kitti_poses(k)
    assert str(exc.value) == f"{k}:3 has 8 numbers; KITTI pose files must have 12 entries per row"


def test_trajectory_run_writes_tum_with_the_scan_times(tmp_path):
    import json

    from hapose.trajectories import TrajectoryRun
    from hapose.trajectories.stitch import drive_trajectory

    poses_velo = chain(5, step_m=0.7, yaw_rad=0.03)
    valid = np.array([True, True, False, True, True])
    times = np.array([0.0, 0.1036, 0.2073, 0.3109, 0.4145])
    T_cam0_velo = random_se3(np.random.default_rng(4), scale=0.3)
    run = TrajectoryRun(tmp_path / "run", "test")
    run.write_sequence("00", poses_velo[valid], valid, times, T_cam0_velo, {})
    assert (tmp_path / "run" / "00.txt").is_file()
    run = TrajectoryRun(tmp_path / "run", "test", "tum")
    path = run.write_sequence("00", poses_velo[valid], valid, times, T_cam0_velo, {"windows": 1})
    run.finish(parameters={}, sources={}, seconds=1.0)
    assert path == tmp_path / "run" / "00.tum" and run.paths == {"00": path}
    # the earlier run's 00.txt stays (nothing is deleted); run.json says which one this run wrote
    assert sorted(p.name for p in (tmp_path / "run").iterdir()) == ["00.tum", "00.txt", "run.json"]
    got_times, got = read_tum_poses(path)
    np.testing.assert_allclose(got_times, times, rtol=0, atol=1e-9)
    np.testing.assert_allclose(got, drive_trajectory(poses_velo[valid], valid, times, T_cam0_velo), rtol=0, atol=1e-9)
    assert json.loads((tmp_path / "run" / "run.json").read_text())["format"] == "tum"
    with pytest.raises(ConfigError) as exc:
        TrajectoryRun(tmp_path / "other", "test", "csv")
    assert str(exc.value) == "--pose-format 'csv': expected kitti or tum"
    assert not (tmp_path / "other").exists()
    with pytest.raises(OutputError) as exc:
        TrajectoryRun(tmp_path / "run" / "00.tum", "test", "tum")
    assert str(exc.value) == (
        f"{tmp_path / 'run' / '00.tum'} is a file; expected a folder for XX.tum and run.json: choose another OUT_DIR"
    )
