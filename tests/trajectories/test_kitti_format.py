import numpy as np
import pytest

from hapose.errors import DatasetNotFoundError, InvalidDatasetError
from hapose.geometry import make_se3, rotation_about_axis
from hapose.trajectories import read_kitti_poses, write_kitti_poses


def test_round_trip_and_no_temporary_left(tmp_path):
    rng = np.random.default_rng(0)
    T = np.stack(
        [
            make_se3(rotation_about_axis(rng.normal(size=3), rng.uniform(-3, 3)), rng.normal(size=3) * 50)
            for _ in range(5)
        ]
    )
    path = write_kitti_poses(tmp_path / "out" / "00.txt", T)
    back = read_kitti_poses(path)
    np.testing.assert_allclose(back, T, atol=1e-7)
    assert [p.name for p in path.parent.iterdir()] == ["00.txt"]
    assert len(path.read_text().splitlines()[0].split()) == 12


def test_real_gt_reads(kitti_sample):
    T = read_kitti_poses(kitti_sample / "poses" / "00.txt")
    assert T.shape == (11, 4, 4)
    np.testing.assert_allclose(T[0], np.eye(4), atol=1e-6)


def test_errors_name_file_and_line(tmp_path):
    p = tmp_path / "x.txt"
    with pytest.raises(DatasetNotFoundError):
        read_kitti_poses(p)
    p.write_text("1 0 0 0 0 1 0 0 0 0 1 0\n1 0 0 0 0 1 0 0 0 0 1\n")
    with pytest.raises(InvalidDatasetError) as exc:
        read_kitti_poses(p)
    assert str(exc.value) == f"{p}:2 has 11 numbers; KITTI pose files must have 12 entries per row"
    p.write_text("1 0 0 0 0 1 0 0 0 0 1 0\n1 0 0 0 0 1 0 0 0 0 x 0\n")
    with pytest.raises(InvalidDatasetError) as exc:
        read_kitti_poses(p)
    assert str(exc.value) == f"{p}:2 has a value that is not a number"
    p.write_text("1 0 0 0 0 1 0 0 0 0 1 0\n2 0 0 0 0 1 0 0 0 0 1 0\n")
    with pytest.raises(InvalidDatasetError) as exc:
        read_kitti_poses(p)
    assert str(exc.value) == f"{p}:2 is not a rigid transform (rotation not orthonormal)"
    p.write_text("")
    with pytest.raises(InvalidDatasetError) as exc:
        read_kitti_poses(p)
    assert str(exc.value) == f"{p} holds no pose; KITTI pose files have one line per scan"


def test_written_files_take_the_umask_and_a_file_is_no_out_dir(tmp_path, umask_027):
    import stat

    from hapose.errors import OutputError
    from hapose.trajectories import TrajectoryRun

    run = TrajectoryRun(tmp_path / "run", "test")
    run.write_sequence("00", np.tile(np.eye(4), (3, 1, 1)), np.ones(3, bool), np.arange(3) * 0.1, np.eye(4), {})
    run.finish(parameters={}, sources={}, seconds=1.0)
    assert sorted(p.name for p in (tmp_path / "run").iterdir()) == ["00.txt", "run.json"]
    for name in ("00.txt", "run.json"):
        assert stat.S_IMODE((tmp_path / "run" / name).stat().st_mode) == umask_027 == 0o640, name

    (tmp_path / "file").write_text("mine\n")
    for out, line in (
        (tmp_path / "file", f"{tmp_path / 'file'} is a file; expected a folder for XX.txt and run.json: "
                            "choose another OUT_DIR"),
        (tmp_path / "file" / "sub", f"{tmp_path / 'file'} is a file (in {tmp_path / 'file' / 'sub'}); expected a "
                                    "folder for XX.txt and run.json: choose another OUT_DIR"),
    ):
        with pytest.raises(OutputError) as exc:
            TrajectoryRun(out, "test")
        assert str(exc.value) == line and isinstance(exc.value, OSError)
    assert (tmp_path / "file").read_text() == "mine\n"


def test_trailing_blank_lines_are_accepted_and_blank_lines_inside_refused(tmp_path):
    T = np.stack([np.eye(4), np.eye(4)])
    T[1, 0, 3] = 0.86
    p = write_kitti_poses(tmp_path / "00.txt", T)
    p.write_text(p.read_text() + "\n \n")
    np.testing.assert_array_equal(read_kitti_poses(p), read_kitti_poses(write_kitti_poses(tmp_path / "b.txt", T)))
    rows = p.read_text().splitlines()
    p.write_text("\n".join([rows[0], "", rows[1]]) + "\n")
    with pytest.raises(InvalidDatasetError) as exc:
        read_kitti_poses(p)
    assert str(exc.value) == f"{p}:2 is empty; KITTI pose files must have 12 entries per row"


def test_non_finite_values_and_a_directory_are_named(tmp_path):
    p = tmp_path / "00.txt"
    p.write_text("1 0 0 0 0 1 0 0 0 0 1 0\n1 0 0 nan 0 1 0 inf 0 0 1 nan\n")
    with pytest.raises(InvalidDatasetError) as exc:
        read_kitti_poses(p)
    assert str(exc.value) == f"{p}:2 has non-finite values (nan, inf); KITTI pose rows hold 12 finite numbers"
    d = tmp_path / "01.txt"
    d.mkdir()
    with pytest.raises(InvalidDatasetError) as exc:
        read_kitti_poses(d)
    assert str(exc.value) == f"{d} is a directory, not a file; expected a KITTI pose file (12 numbers per line)"
