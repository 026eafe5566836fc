"""``hapose preprocess`` / ``hapose inspect`` through Typer's CliRunner: exit codes and exact lines."""

from __future__ import annotations

import numpy as np
from typer.testing import CliRunner

from hapose.cli.app import app
from hapose.datasets.kitti import read_scan_file
from hapose.preprocess import load_preprocess_config, preprocess_scan
from hapose.store import PoseStore

runner = CliRunner()


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args], catch_exceptions=False)


def test_help_lists_commands():
    r = invoke("--help")
    assert r.exit_code == 0
    assert "preprocess" in r.output and "inspect" in r.output


def test_corrupt_scan_is_one_line_and_exit_2(kitti_bad, tmp_path):
    root = kitti_bad / "corrupt_scan"
    r = invoke("preprocess", root, tmp_path / "s", "--config", "fast", "--quiet")
    assert r.exit_code == 2
    assert r.stderr == (
        f"error: {root}/sequences/00/velodyne/000000.bin has 1319228 bytes, not a multiple of 16 "
        "(float32 x, y, z, reflectance per point); re-extract it from the KITTI archive or skip it "
        "with --skip-bad-scans\n"
    )
    assert not (tmp_path / "s").exists()  # validation runs before anything is written


def test_calib_without_tr_is_one_line_and_exit_2(kitti_bad, tmp_path):
    root = kitti_bad / "calib_without_tr"
    r = invoke("preprocess", root, tmp_path / "s", "--config", "fast", "--quiet")
    assert r.exit_code == 2
    assert r.stderr == (
        f"error: {root}/sequences/00/calib.txt has no 'Tr:' line; use the calibration files of the "
        "KITTI odometry calib archive\n"
    )


def test_skip_bad_scans_records_the_scan_as_missing(kitti_bad, tmp_path):
    root = kitti_bad / "corrupt_scan"
    store = tmp_path / "s"
    r = invoke("preprocess", root, store, "--config", "fast", "--workers", "1", "--skip-bad-scans", "--quiet")
    assert r.exit_code == 0, r.output
    assert "sequence 00: 2 scans, written" in r.stdout
    seq = PoseStore(store).sequence("00")
    assert seq.entry["missing_frames"] == [0]
    assert seq.array("scan_ok").tolist() == [False, True]
    assert seq.num_points[0] == 0
    np.testing.assert_array_equal(seq.points[0], 0)
    cfg = load_preprocess_config("fast")
    good = preprocess_scan(read_scan_file(root / "sequences/00/velodyne/000001.bin"), 1, cfg)
    np.testing.assert_array_equal(seq.points[1], good.points)
    assert seq.poses_velo.shape == (2, 4, 4)  # the GT of the missing scan is kept
    r = invoke("inspect", store, "--verify", "--quiet")
    assert r.exit_code == 0
    assert "verified: 2 scans of 1 sequences match their checksums and fingerprints" in r.stdout


def test_preprocess_and_inspect_the_real_sample(kitti_sample, tmp_path):
    store = tmp_path / "sample.zarr"
    r = invoke(
        "preprocess", kitti_sample, store, "--sequences", "00,03,05,07", "--config", "fast", "--workers", "2", "--quiet"
    )
    assert r.exit_code == 0, r.output
    for name, n in [("00", 11), ("03", 10), ("05", 10), ("07", 10)]:
        assert f"sequence {name}: {n} scans, written" in r.stdout
    assert "wrote 41 scans to" in r.stdout and "2 workers" in r.stdout
    r = invoke("inspect", store, "--verify", "--quiet")
    assert r.exit_code == 0
    lines = r.stdout.splitlines()
    assert lines[1] == "channels  x y z nx ny nz reflectance"
    assert lines[2].startswith("config    crop 2.5-80.0 m | kitti angle fix on | voxel 0.4 m")
    assert "compression ratio" in lines[3]
    rows = {line.split()[0]: line.split() for line in lines[6:10]}
    assert [rows[n][1] for n in ("00", "03", "05", "07")] == ["11", "10", "10", "10"]
    assert all(rows[n][5] == "yes" for n in rows)
    assert lines[-1] == "verified: 41 scans of 4 sequences match their checksums and fingerprints"
    again = invoke("preprocess", kitti_sample, store, "--sequences", "00-07", "--config", "fast", "--quiet")
    assert again.exit_code == 2  # 01, 02, 04, 06 are not in the sample
    assert again.stderr.startswith(
        f"error: {kitti_sample}/sequences/01 does not exist or has no velodyne folder; "
        f"sequences available under {kitti_sample}: 00, 03, 05, 07"
    )
    again = invoke("preprocess", kitti_sample, store, "--sequences", "00,03,05,07", "--config", "fast", "--quiet")
    assert again.exit_code == 0
    assert f"nothing to do: {store} already holds every sequence asked" in again.stdout
    other = invoke("preprocess", kitti_sample, store, "--sequences", "00", "--config", "paper", "--quiet")
    assert other.exit_code == 2
    assert other.stderr.startswith(f"error: {store} was written with another preprocessing config (")


def test_inspect_missing_store(tmp_path):
    r = invoke("inspect", tmp_path / "nope")
    assert r.exit_code == 2
    assert r.stderr == f"error: {tmp_path / 'nope'} does not exist; create a store with 'hapose preprocess'\n"


def test_unknown_preset_and_bad_sequences(tiny_kitti, tmp_path):
    r = invoke("preprocess", tiny_kitti, tmp_path / "s", "--config", "nosuch")
    assert r.exit_code == 2
    assert r.stderr == (
        "error: nosuch is neither a YAML file nor a preprocessing preset; preprocessing presets: fast, paper, sim\n"
    )
    r = invoke("preprocess", tiny_kitti, tmp_path / "s", "--config", "cpu-paper")
    assert r.exit_code == 2
    assert r.stderr == (
        "error: cpu-paper is a training preset ('hapose train --preset cpu-paper'), not a preprocessing one; "
        "preprocessing presets: fast, paper, sim\n"
    )
    r = invoke("preprocess", tiny_kitti, tmp_path / "s", "--sequences", "0x")
    assert r.exit_code == 2
    assert r.stderr == (
        "error: sequence selection '0x': '0x' is not a sequence number or range; use a list and ranges "
        "of KITTI sequence numbers such as 00,07 or 00-10\n"
    )


def test_missing_kitti_root(tmp_path):
    r = invoke("preprocess", tmp_path / "nokitti", tmp_path / "s")
    assert r.exit_code == 2
    assert r.stderr == (
        f"error: {tmp_path / 'nokitti'} does not exist; expected a drive: kitti (the KITTI odometry layout, "
        "ROOT/sequences/XX/velodyne/NNNNNN.bin); folder (a folder of point clouds, one .bin, .ply or .pcd file a "
        "scan); rosbag (a ROS 1 .bag file or a ROS 2 bag folder (metadata.yaml with .db3 or .mcap) with PointCloud2 "
        "messages)\n"
    )


def _store_of(tmp_path):
    return tmp_path / "s.zarr"


def test_scan_without_usable_points_is_an_error_then_missing_with_skip(tiny_kitti, tmp_path):
    root = tiny_kitti
    scan = root / "sequences" / "00" / "velodyne" / "000001.bin"
    np.full((500, 4), np.nan, dtype=np.float32).tofile(scan)
    store = _store_of(tmp_path)
    reason = (
        f"{scan} keeps 0 points after preprocessing, fewer than padding.min_points 256 "
        "(all 500 are NaN, inf or farther than 10000 m)"
    )
    r = invoke("preprocess", root, store, "--config", "fast", "--workers", "1", "--quiet")
    assert r.exit_code == 2
    assert r.stderr == (
        f"error: {reason}; check the scan against the KITTI archive, or pass --skip-bad-scans to record it as missing\n"
    )
    ps = PoseStore(store)
    assert ps.complete_sequences == []  # nothing claimed complete
    assert not ps.sequence("00", require_complete=False).array("shard_done").any()

    r = invoke("preprocess", root, store, "--config", "fast", "--workers", "1", "--quiet", "--skip-bad-scans")
    assert r.exit_code == 0, r.output
    assert "sequence 00: 3 scans, resumed" in r.stdout
    seq = PoseStore(store).sequence("00")
    assert seq.array("scan_ok").tolist() == [True, False, True]
    assert seq.num_points[1] == 0 and seq.num_points[[0, 2]].min() >= 256
    assert seq.entry["missing_frames"] == [1]
    assert seq.entry["missing_reasons"] == {"1": reason}
    r = invoke("inspect", store, "--verify", "--quiet")
    assert r.exit_code == 0
    assert f"missing   00 frame 000001: {reason}" in r.stdout.splitlines()
    assert r.stdout.splitlines()[-1] == "verified: 3 scans of 1 sequences match their checksums and fingerprints"


def test_gap_in_scan_numbering_is_one_line(kitti_tree, tmp_path):
    root = kitti_tree("kitti", num_scans=4)
    velo = root / "sequences" / "00" / "velodyne"
    (velo / "000002.bin").unlink()
    r = invoke("preprocess", root, _store_of(tmp_path), "--config", "fast", "--quiet")
    assert r.exit_code == 2
    assert r.stderr == (
        f"error: {velo / '000002.bin'} is missing, a gap in scans 000000 to 000003: KITTI pairs line i of times.txt "
        "and poses/00.txt with scan i, so every later scan would take another scan's time and pose; restore the "
        "scan, or pass --skip-bad-scans to record it as missing\n"
    )
    assert not _store_of(tmp_path).exists()


def test_kitti_root_that_is_a_file(tmp_path):
    root = tmp_path / "odometry.zip"
    root.write_bytes(b"PK")
    r = invoke("preprocess", root, _store_of(tmp_path))
    assert r.exit_code == 2
    assert r.stderr.startswith(f"error: {root} is a file, not a drive hapose reads; it reads kitti (the KITTI ")
    assert r.stderr.endswith("; name the format with --drive-format\n") and r.stderr.count("\n") == 1


def test_workers_above_the_cores_are_capped_with_one_warning(tiny_kitti, tmp_path, monkeypatch):
    import hapose.pipelines.cluster as cluster

    monkeypatch.setattr(cluster, "default_workers", lambda: 1)
    r = invoke("preprocess", tiny_kitti, _store_of(tmp_path), "--config", "fast", "--workers", "64", "--quiet")
    assert r.exit_code == 0, r.output
    assert r.stderr == (
        "WARNING hapose.pipelines.cluster: --workers 64 exceeds the 1 core this process may use; capped at 1\n"
    )
    assert r.stdout.splitlines()[-1].endswith(", 1 workers)")
