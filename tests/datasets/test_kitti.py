import numpy as np
import pytest

from hapose.datasets.kitti import load_scan, open_kitti, parse_sequences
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
        load_scan(path)
    seq = open_kitti(root, skip_bad_scans=True)[0]
    assert seq.bad_scans == {0: message}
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
