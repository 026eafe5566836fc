import numpy as np
import pytest

from hapose.datasets.kitti import open_kitti, parse_sequences, read_scan_file
from hapose.errors import CorruptScanError, DatasetNotFoundError, InvalidDatasetError


def test_parse_sequences_lists_and_ranges():
    assert parse_sequences("00,07") == ["00", "07"]
    assert parse_sequences("00-03, 7,02") == ["00", "01", "02", "03", "07"]
    assert parse_sequences(" ") is None
    assert parse_sequences(None) is None


@pytest.mark.parametrize(
    "spec, message",
    [
        (
            "00,x",
            (
                "sequence selection '00,x': 'x' is not a sequence number or range; "
                "use a list and ranges of KITTI sequence numbers such as 00,07 or 00-10"
            ),
        ),
        ("07-03", "sequence selection '07-03': range '07-03' runs backwards; write it as 03-07"),
    ],
)
def test_parse_sequences_rejects(spec, message):
    with pytest.raises(InvalidDatasetError) as exc:
        parse_sequences(spec)
    assert str(exc.value) == message


def _gt_lidar(root, seq):
    """LiDAR GT computed independently from the text files: inv(Tr) @ P_i @ Tr, re-anchored."""
    calib = {}
    for line in (root / "sequences" / seq / "calib.txt").read_text().splitlines():
        k, v = line.split(":", 1)
        calib[k] = np.array(v.split(), dtype=float)
    Tr = np.vstack([calib["Tr"].reshape(3, 4), [0, 0, 0, 1]])
    rows = np.loadtxt(root / "poses" / f"{seq}.txt").reshape(-1, 3, 4)
    P = np.concatenate([rows, np.tile([[[0, 0, 0, 1.0]]], (len(rows), 1, 1))], axis=1)
    T = np.linalg.inv(Tr) @ P @ Tr
    return Tr, np.linalg.inv(T[0]) @ T


@pytest.mark.kitti
def test_open_real_sample(kitti_sample):
    seqs = open_kitti(kitti_sample, "00,03,05,07")
    assert [s.name for s in seqs] == ["00", "03", "05", "07"]
    assert [len(s) for s in seqs] == [11, 10, 10, 10]
    for s in seqs:
        Tr, gt = _gt_lidar(kitti_sample, s.name)
        np.testing.assert_allclose(s.T_cam0_velo, Tr, atol=1e-12)
        np.testing.assert_allclose(s.poses_velo, gt, atol=1e-9)
        np.testing.assert_allclose(s.poses_velo[0], np.eye(4), atol=1e-12)
        assert s.frame_ids.tolist() == list(range(len(s)))
        assert s.timestamps[0] == 0.0 and np.all(np.diff(s.timestamps) > 0.09)
        assert s.fingerprint.startswith("sha256:")
    # Seq 00 drives forward along the LiDAR's x axis, 0.86 m per frame by the GT.
    step = seqs[0].poses_velo[1][:3, 3]
    assert step[0] == pytest.approx(0.859, abs=0.01)
    assert abs(step[1]) < 0.1 and abs(step[2]) < 0.1


@pytest.mark.kitti
def test_all_sequences_by_default_and_scan_reading(kitti_sample):
    seqs = open_kitti(kitti_sample)
    assert [s.name for s in seqs] == ["00", "03", "05", "07"]
    scan = seqs[0].load_scan(0)
    assert scan.dtype == np.float32 and scan.shape[1] == 4
    assert 120_000 <= len(scan) <= 127_000
    assert np.linalg.norm(scan[:, :3], axis=1).max() < 130


def test_missing_root(tmp_path):
    with pytest.raises(DatasetNotFoundError) as exc:
        open_kitti(tmp_path / "nope")
    assert str(exc.value) == (
        f"{tmp_path / 'nope'} does not exist; expected a KITTI odometry root holding sequences/XX/velodyne/*.bin"
    )


def test_unknown_sequence_lists_available(tiny_kitti):
    with pytest.raises(DatasetNotFoundError) as exc:
        open_kitti(tiny_kitti, "08")
    assert str(exc.value) == (
        f"{tiny_kitti / 'sequences' / '08'} does not exist or has no velodyne folder; "
        f"sequences available under {tiny_kitti}: 00"
    )


def test_calib_without_tr_real(kitti_bad):
    root = kitti_bad / "calib_without_tr"
    with pytest.raises(InvalidDatasetError) as exc:
        open_kitti(root)
    assert str(exc.value) == (
        f"{root}/sequences/00/calib.txt has no 'Tr:' line; "
        "use the calibration files of the KITTI odometry calib archive"
    )


def test_corrupt_scan_real(kitti_bad):
    root = kitti_bad / "corrupt_scan"
    path = root / "sequences" / "00" / "velodyne" / "000000.bin"
    message = (
        f"{path} has 1319228 bytes, not a multiple of 16 (float32 x, y, z, reflectance per point); "
        "re-extract it from the KITTI archive or skip it with --skip-bad-scans"
    )
    with pytest.raises(CorruptScanError) as exc:
        open_kitti(root)
    assert str(exc.value) == message
    with pytest.raises(CorruptScanError):
        read_scan_file(path)
    seq = open_kitti(root, skip_bad_scans=True)[0]
    # the reason kept for the store: what is wrong, without the advice to skip it
    assert seq.bad_scans == {
        0: f"{path} has 1319228 bytes, not a multiple of 16 (float32 x, y, z, reflectance per point)"
    }
    assert len(seq) == 2 and seq.load_scan(1).shape == (1993680 // 16, 4)


def test_times_line_count(tiny_kitti):
    times = tiny_kitti / "sequences" / "00" / "times.txt"
    times.write_text("0.0\n0.1\n")
    with pytest.raises(InvalidDatasetError) as exc:
        open_kitti(tiny_kitti)
    assert str(exc.value) == (
        f"{times} has 2 lines but {times.parent / 'velodyne'} holds 3 scans; times.txt needs one line per scan"
    )


def test_missing_times(tiny_kitti):
    times = tiny_kitti / "sequences" / "00" / "times.txt"
    times.unlink()
    with pytest.raises(DatasetNotFoundError) as exc:
        open_kitti(tiny_kitti)
    assert str(exc.value) == f"{times} does not exist; expected one timestamp (s) per scan"


def test_pose_row_with_wrong_count_names_line(tiny_kitti):
    poses = tiny_kitti / "poses" / "00.txt"
    lines = poses.read_text().splitlines()
    lines[1] = " ".join(lines[1].split()[:11])
    poses.write_text("\n".join(lines) + "\n")
    with pytest.raises(InvalidDatasetError) as exc:
        open_kitti(tiny_kitti)
    assert str(exc.value) == f"{poses}:2 has 11 numbers; KITTI pose files must have 12 entries per row"


def test_pose_not_rigid(tiny_kitti):
    poses = tiny_kitti / "poses" / "00.txt"
    lines = poses.read_text().splitlines()
    lines[2] = "2 0 0 0 0 1 0 0 0 0 1 0"
    poses.write_text("\n".join(lines) + "\n")
    with pytest.raises(InvalidDatasetError) as exc:
        open_kitti(tiny_kitti)
    assert str(exc.value) == f"{poses}:3 is not a rigid transform (rotation not orthonormal)"


def test_poses_optional(tiny_kitti):
    (tiny_kitti / "poses" / "00.txt").unlink()
    seq = open_kitti(tiny_kitti)[0]
    assert seq.poses_velo is None and len(seq) == 3


def test_calib_with_short_row(tiny_kitti):
    calib = tiny_kitti / "sequences" / "00" / "calib.txt"
    lines = calib.read_text().splitlines()
    lines[4] = "Tr: 1 0 0 0 0 1 0 0 0 0 1"
    calib.write_text("\n".join(lines) + "\n")
    with pytest.raises(InvalidDatasetError) as exc:
        open_kitti(tiny_kitti)
    assert str(exc.value) == f"{calib}: 'Tr:' has 11 numbers, expected 12 (a row-major 3x4 matrix)"


def test_calib_with_a_reflection_says_so(tiny_kitti):
    calib = tiny_kitti / "sequences" / "00" / "calib.txt"
    lines = calib.read_text().splitlines()
    lines[4] = "Tr: 1 0 0 0 0 1 0 0 0 0 -1 0"  # orthonormal, but a mirror
    calib.write_text("\n".join(lines) + "\n")
    with pytest.raises(InvalidDatasetError) as exc:
        open_kitti(tiny_kitti)
    assert str(exc.value) == (f"{calib}: Tr is not a rigid transform (a reflection: its rotation part has "
                              "determinant -1); use the calibration files of the KITTI odometry calib archive")


def test_empty_velodyne(tiny_kitti):
    velo = tiny_kitti / "sequences" / "00" / "velodyne"
    for p in velo.iterdir():
        p.unlink()
    with pytest.raises(DatasetNotFoundError) as exc:
        open_kitti(tiny_kitti)
    # An empty velodyne folder is no sequence at all: the catalog says what exists.
    assert "holds no sequence" in str(exc.value) or "holds no .bin scans" in str(exc.value)


def test_gt_converted_to_lidar_frame(tiny_kitti):
    # The camera moves 0.8 m along its z (forward) per frame; in the LiDAR frame that is ~x.
    seq = open_kitti(tiny_kitti)[0]
    np.testing.assert_allclose(seq.poses_velo[2][:3, 3], [1.6, 0.0, 0.0], atol=0.02)


def test_root_that_is_a_file(tmp_path):
    root = tmp_path / "kitti.tar"
    root.write_bytes(b"x")
    with pytest.raises(InvalidDatasetError) as exc:
        open_kitti(root)
    assert str(exc.value) == (
        f"{root} is a file; expected the KITTI odometry root folder holding sequences/XX/velodyne/*.bin"
    )


def _velo(root):
    return root / "sequences" / "00" / "velodyne"


def test_gap_in_scan_numbering_names_the_first_missing_frame(kitti_tree):
    root = kitti_tree("kitti", num_scans=6)
    (_velo(root) / "000002.bin").unlink()
    (_velo(root) / "000004.bin").unlink()
    with pytest.raises(InvalidDatasetError) as exc:
        open_kitti(root)
    assert str(exc.value) == (
        f"{_velo(root) / '000002.bin'} is missing (and 1 more), a gap in scans 000000 to 000005: KITTI pairs "
        "line i of times.txt and poses/00.txt with scan i, so every later scan would take another scan's time and "
        "pose; restore the scan, or pass --skip-bad-scans to record it as missing"
    )
    # Skipped, the removed scans are missing frames and every other scan keeps its own time and pose.
    full = kitti_tree("full", num_scans=6)
    whole = open_kitti(full)[0]
    seq = open_kitti(root, skip_bad_scans=True)[0]
    assert len(seq) == 6 and seq.frame_ids.tolist() == [0, 1, 2, 3, 4, 5]
    assert seq.bad_scans == {
        2: f"{_velo(root) / '000002.bin'} is missing (a gap in the scan numbering)",
        4: f"{_velo(root) / '000004.bin'} is missing (a gap in the scan numbering)",
    }
    np.testing.assert_array_equal(seq.timestamps, whole.timestamps)
    np.testing.assert_array_equal(seq.poses_velo, whole.poses_velo)
    assert seq.scan_paths[5].name == "000005.bin" and seq.load_scan(5).shape == (500, 4)


def test_gap_at_the_start(tiny_kitti):
    root = tiny_kitti
    (_velo(root) / "000000.bin").unlink()
    with pytest.raises(InvalidDatasetError) as exc:
        open_kitti(root)
    assert str(exc.value).startswith(f"{_velo(root) / '000000.bin'} is missing, a gap in scans 000000 to 000002: ")


def test_removed_last_scan_is_named(tiny_kitti):
    (_velo(tiny_kitti) / "000002.bin").unlink()
    times = tiny_kitti / "sequences" / "00" / "times.txt"
    with pytest.raises(InvalidDatasetError) as exc:
        open_kitti(tiny_kitti)
    assert str(exc.value) == (
        f"{times} has 3 lines but {_velo(tiny_kitti)} holds 2 scans (000000.bin to 000001.bin); times.txt needs "
        "one line per scan: restore the scans after 000001.bin, or cut times.txt (and poses/00.txt) to 2 lines"
    )


def test_two_files_for_one_frame(tiny_kitti):
    velo = _velo(tiny_kitti)
    (velo / "0000001.bin").write_bytes((velo / "000001.bin").read_bytes())
    with pytest.raises(InvalidDatasetError) as exc:
        open_kitti(tiny_kitti)
    assert str(exc.value) == (
        f"{velo / '0000001.bin'} and {velo / '000001.bin'} are both scan 1; keep one of them "
        "(KITTI names each scan by its frame number, NNNNNN.bin)"
    )


@pytest.mark.parametrize("value, line", [("nan", 2), ("inf", 3), ("-inf", 3)])
def test_non_finite_timestamp(tiny_kitti, value, line):
    times = tiny_kitti / "sequences" / "00" / "times.txt"
    rows = times.read_text().splitlines()
    rows[line - 1] = value
    times.write_text("\n".join(rows) + "\n")
    with pytest.raises(InvalidDatasetError) as exc:
        open_kitti(tiny_kitti)
    assert str(exc.value) == (
        f"{times}:{line} is {value}, not a finite number; times.txt holds one timestamp (s) per scan"
    )


def test_poses_file_that_is_a_directory(tiny_kitti):
    poses = tiny_kitti / "poses" / "00.txt"
    poses.unlink()
    poses.mkdir()
    with pytest.raises(InvalidDatasetError) as exc:
        open_kitti(tiny_kitti)
    assert str(exc.value) == (
        f"{poses} is a directory, not a file; expected the sequence's KITTI ground truth, 12 numbers per line"
    )


def test_nan_in_a_pose_translation_is_named_as_such(tiny_kitti):
    poses = tiny_kitti / "poses" / "00.txt"
    rows = poses.read_text().splitlines()
    parts = rows[1].split()
    parts[3] = "nan"
    rows[1] = " ".join(parts)
    poses.write_text("\n".join(rows) + "\n")
    with pytest.raises(InvalidDatasetError) as exc:
        open_kitti(tiny_kitti)
    assert str(exc.value) == f"{poses}:2 has non-finite values (nan); KITTI pose rows hold 12 finite numbers"


def test_trailing_blank_lines_are_accepted(tiny_kitti):
    before = open_kitti(tiny_kitti)[0]
    seq_dir = tiny_kitti / "sequences" / "00"
    for path in (seq_dir / "times.txt", seq_dir / "calib.txt", tiny_kitti / "poses" / "00.txt"):
        path.write_text(path.read_text() + "\n  \n\n")
    after = open_kitti(tiny_kitti)[0]
    np.testing.assert_array_equal(after.timestamps, before.timestamps)
    np.testing.assert_array_equal(after.poses_velo, before.poses_velo)
    np.testing.assert_array_equal(after.T_cam0_velo, before.T_cam0_velo)


def test_blank_lines_in_the_middle_are_refused(tiny_kitti):
    times = tiny_kitti / "sequences" / "00" / "times.txt"
    rows = times.read_text().splitlines()
    times.write_text("\n".join([rows[0], "", *rows[1:]]) + "\n")
    with pytest.raises(InvalidDatasetError) as exc:
        open_kitti(tiny_kitti)
    assert str(exc.value) == (
        f"{times}:2 is empty; times.txt holds one timestamp (s) per scan (blank lines only at the end)"
    )
    times.write_text("\n".join(rows) + "\n")
    poses = tiny_kitti / "poses" / "00.txt"
    rows = poses.read_text().splitlines()
    poses.write_text("\n".join([*rows[:2], "", rows[2]]) + "\n")
    with pytest.raises(InvalidDatasetError) as exc:
        open_kitti(tiny_kitti)
    assert str(exc.value) == f"{poses}:3 has 0 numbers; KITTI pose files must have 12 entries per row"
