"""``hapose baseline`` through CliRunner: the files ``hapose evaluate`` scores, and one exact
line with exit 2 for bad input."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from typer.testing import CliRunner

from hapose.cli.app import app

runner = CliRunner()


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args], catch_exceptions=False)


def rows(path):
    return np.array([[float(x) for x in line.split()] for line in path.read_text().splitlines()])


@pytest.mark.kitti
def test_kiss_icp_then_evaluate(kitti_sample, tmp_path):
    out = tmp_path / "kiss"
    r = invoke("baseline", "kiss-icp", kitti_sample, out, "--sequences", "07", "--workers", 1, "--quiet")
    assert r.exit_code == 0, r.output
    lines = r.stdout.splitlines()
    assert lines[0].startswith("sequence 07: 10 scans, 1 windows of 10, ")
    assert lines[0].endswith(f" s/window -> {out / '07.txt'}")
    assert lines[1].startswith("kiss-icp: 10 scans in ") and lines[1].endswith(f"; {out / 'run.json'}")
    T = rows(out / "07.txt")
    assert T.shape == (10, 12)
    assert np.array_equal(T[0], np.eye(4)[:3].ravel())
    run = json.loads((out / "run.json").read_text())
    assert run["method"] == "kiss-icp" and run["method_version"].startswith("kiss-icp ")
    assert run["parameters"]["kitti_correction"] is True and run["parameters"]["deskew"] is False
    assert run["parameters"]["voxel_size"] is None and run["parameters"]["max_num_threads"] == 1
    seq = run["sequences"]["07"]
    assert seq["num_scans"] == 10 and seq["windows"] == 1 and seq["missing_frames"] == []
    assert seq["seconds_per_window"] > 0
    assert sorted(p.name for p in out.iterdir()) == ["07.txt", "run.json"]

    report = tmp_path / "eval.json"
    r = invoke("evaluate", kitti_sample, out, "--json", report)
    assert r.exit_code == 0, r.output
    row = r.stdout.splitlines()[3].split()
    assert row[:3] == ["07", "10", "1"]
    assert float(row[3]) < 0.08  # measured 0.0446 m
    assert float(row[5]) == pytest.approx(seq["seconds_per_window"], abs=1e-4)
    d = json.loads(report.read_text())
    assert d["method"] == "kiss-icp" and d["method_parameters"]["kitti_correction"] is True
    assert d["sequences"][0]["seconds_per_window"] == seq["seconds_per_window"]


@pytest.mark.kitti
def test_open3d_multiway_at_a_large_voxel(kitti_sample, tmp_path):
    out = tmp_path / "mw"
    r = invoke("baseline", "open3d-multiway", kitti_sample, out, "-s", "07", "--voxel-size", 1.0, "--workers", 1, "-q")
    assert r.exit_code == 0, r.output
    assert rows(out / "07.txt").shape == (10, 12)
    run = json.loads((out / "run.json").read_text())
    assert run["method"] == "open3d-multiway" and run["parameters"]["voxel_size"] == 1.0
    assert run["parameters"]["kitti_correction"] is False and run["parameters"]["workers"] == 1
    seq = run["sequences"]["07"]
    assert seq["windows"] == 1 and seq["window_graphs"] == [{"start": 0, "edges": 45, "edges_kept": 45}]


@pytest.mark.kitti
def test_broken_scan_is_skipped_and_interpolated(kitti_sample, tmp_path):
    root = tmp_path / "kitti"
    src, dst = kitti_sample / "sequences" / "07", root / "sequences" / "07"
    (dst / "velodyne").mkdir(parents=True)
    for name in ("calib.txt", "times.txt"):
        shutil.copy(src / name, dst / name)
    (root / "poses").mkdir()
    shutil.copy(kitti_sample / "poses" / "07.txt", root / "poses" / "07.txt")
    for scan in sorted((src / "velodyne").glob("*.bin")):
        (dst / "velodyne" / scan.name).symlink_to(scan)
    bad = dst / "velodyne" / "000004.bin"
    bad.unlink()
    bad.write_bytes((src / "velodyne" / "000004.bin").read_bytes()[:1003])

    out = tmp_path / "kiss"
    r = invoke("baseline", "kiss-icp", root, out, "-q")
    assert r.exit_code == 2
    assert r.stderr == (
        f"error: {bad} has 1003 bytes, not a multiple of 16 (float32 x, y, z, reflectance per point); "
        "re-extract it from the KITTI archive or skip it with --skip-bad-scans\n"
    )
    r = invoke("baseline", "kiss-icp", root, out, "--skip-bad-scans", "-q")
    assert r.exit_code == 0, r.output
    assert json.loads((out / "run.json").read_text())["sequences"]["07"]["missing_frames"] == [4]
    T = rows(out / "07.txt")
    assert T.shape == (10, 12)
    # Frame 4's position lies between its neighbours'.
    assert np.all((T[4, [3, 7, 11]] - T[3, [3, 7, 11]]) * (T[5, [3, 7, 11]] - T[4, [3, 7, 11]]) >= -1e-9)


@pytest.mark.parametrize("method, xyz, why", [
    ("kiss-icp", np.nan, "all 500 are NaN or inf"),
    # all at the sensor's origin (a zeroed file): nothing in the range of either method
    ("open3d-multiway", 0.0, "none of its 500 finite points lies in the range 0-10000 m"),
])
def test_a_scan_without_usable_points_is_an_error_then_missing_with_skip(kitti_tree, tmp_path, method, xyz, why):
    root = kitti_tree(num_scans=4)  # of 500 points
    scan = root / "sequences" / "00" / "velodyne" / "000002.bin"
    points = np.fromfile(scan, dtype=np.float32).reshape(-1, 4)
    points[:, :3] = xyz
    points.tofile(scan)
    out = tmp_path / "out"
    reason = f"{scan} keeps 0 points {method} can register, fewer than 32 ({why})"
    r = invoke("baseline", method, root, out, "--workers", 1, "-q")
    assert (r.exit_code, r.stderr) == (
        2, f"error: {reason}; check the scan against the KITTI archive, or pass --skip-bad-scans to record it as "
        "missing\n")
    assert not out.exists()
    r = invoke("baseline", method, root, out, "--workers", 1, "-q", "--skip-bad-scans")
    assert r.exit_code == 0, r.output
    assert f"skipping bad scan: {reason}" in r.stderr
    assert json.loads((out / "run.json").read_text())["sequences"]["00"]["missing_frames"] == [2]
    from drives import TR

    from hapose.trajectories import kitti_camera_to_velo

    T = rows(out / "00.txt")
    assert T.shape == (4, 12)
    T_cam = np.tile(np.eye(4), (len(T), 1, 1))
    T_cam[:, :3] = T.reshape(-1, 3, 4)
    t = kitti_camera_to_velo(T_cam, np.vstack([TR, [0, 0, 0, 1]]))[:, :3, 3]  # the tree's calib.txt Tr
    # interpolated in time (in the LiDAR frame) between its neighbours, 0.1 s either side: the midpoint
    np.testing.assert_allclose(t[2], (t[1] + t[3]) / 2, atol=1e-6)
    assert np.abs(t[2] - t[1]).max() > 1e-3  # not a copy of a neighbour


def test_help_lists_the_comparison_commands():
    r = invoke("--help")
    assert r.exit_code == 0
    assert all(f" {name} " in r.stdout for name in ("baseline", "report", "render"))
    for name in ("baseline", "report", "render"):
        assert invoke(name, "--help").exit_code == 0


def test_unknown_method(tmp_path):
    r = invoke("baseline", "icp", tmp_path, tmp_path / "out")
    assert r.exit_code == 2
    assert r.stderr == "error: unknown baseline 'icp'; baselines: open3d-multiway, kiss-icp\n"


def test_missing_kitti_root(tmp_path):
    r = invoke("baseline", "kiss-icp", tmp_path / "nope", tmp_path / "out")
    assert r.exit_code == 2
    assert r.stderr == (
        f"error: {tmp_path / 'nope'} does not exist; expected a drive: kitti (the KITTI odometry layout, "
        "ROOT/sequences/XX/velodyne/NNNNNN.bin); folder (a folder of point clouds, one .bin, .ply or .pcd file a "
        "scan); rosbag (a ROS 1 .bag file or a ROS 2 bag folder (metadata.yaml with .db3 or .mcap) with PointCloud2 "
        "messages)\n"
    )
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("value", ["0", "-0.5", "nan"])
def test_bad_voxel_size(tmp_path, value):
    r = invoke("baseline", "open3d-multiway", tmp_path, tmp_path / "out", "--voxel-size", value)
    assert r.exit_code == 2
    shown = f"{float(value):g}"
    assert r.stderr == (
        f"error: --voxel-size {shown}: a voxel edge must be a positive length in metres "
        "(open3d-multiway's default is 0.05, kiss-icp's max_range / 100 = 1.0)\n"
    )


def test_bad_window_workers_and_deskew(tmp_path):
    r = invoke("baseline", "open3d-multiway", tmp_path, tmp_path / "out", "--window", 1)
    assert (r.exit_code, r.stderr) == (
        2,
        "error: --window 1: a window needs at least 2 scans (the seed paper's is 10)\n",
    )
    r = invoke("baseline", "open3d-multiway", tmp_path, tmp_path / "out", "--workers", 0)
    assert (r.exit_code, r.stderr) == (2, "error: --workers 0: use at least 1 process\n")
    r = invoke("baseline", "open3d-multiway", tmp_path, tmp_path / "out", "--deskew")
    assert (r.exit_code, r.stderr) == (
        2,
        "error: --deskew: open3d-multiway registers scans as they are; deskewing is a kiss-icp option\n",
    )


@pytest.mark.kitti
def test_missing_sequence_lists_what_exists(kitti_sample, tmp_path):
    r = invoke("baseline", "kiss-icp", kitti_sample, tmp_path / "out", "--sequences", "09")
    assert r.exit_code == 2
    assert r.stderr == (
        f"error: {kitti_sample / 'sequences' / '09'} does not exist or has no velodyne folder; "
        f"sequences available under {kitti_sample}: 00, 03, 05, 07\n"
    )


def test_out_dir_that_is_a_file_and_a_window_of_0(tiny_kitti, tmp_path):
    (tmp_path / "out.txt").write_text("mine\n")
    r = invoke("baseline", "kiss-icp", tiny_kitti, tmp_path / "out.txt", "-q")
    assert r.exit_code == 2
    assert r.stderr == (
        f"error: {tmp_path / 'out.txt'} is a file; expected a folder for XX.txt and run.json: choose another OUT_DIR\n"
    )
    assert (tmp_path / "out.txt").read_text() == "mine\n"
    r = invoke("baseline", "kiss-icp", tiny_kitti, tmp_path / "out", "-W", 0)
    assert (r.exit_code, r.stderr) == (
        2,
        "error: --window 0: a window needs at least 2 scans (the seed paper's is 10)\n",
    )
    assert not (tmp_path / "out").exists()


def test_format_tum_writes_xx_tum_with_the_scan_times(kitti_tree, tmp_path):
    root = kitti_tree(num_scans=4)
    kitti, tum = tmp_path / "kitti", tmp_path / "tum"
    assert invoke("baseline", "kiss-icp", root, kitti, "--workers", 1, "-q").exit_code == 0
    r = invoke("baseline", "kiss-icp", root, tum, "--pose-format", "tum", "--workers", 1, "-q")
    assert r.exit_code == 0, r.output
    assert r.stdout.splitlines()[0].endswith(f" s/window -> {tum / '00.tum'}")
    assert sorted(p.name for p in tum.iterdir()) == ["00.tum", "run.json"]
    T = rows(tum / "00.tum")
    assert T.shape == (4, 8)
    np.testing.assert_allclose(T[:, 0], [0.0, 0.1, 0.2, 0.3], rtol=0, atol=1e-9)  # times.txt's
    assert np.array_equal(T[0, 1:], [0, 0, 0, 0, 0, 0, 1])  # identity first
    assert json.loads((tum / "run.json").read_text())["format"] == "tum"
    assert json.loads((kitti / "run.json").read_text())["format"] == "kitti"
    # the same poses in both files (KITTI's 10 digits apart)
    from hapose.trajectories import read_kitti_poses, read_tum_poses

    np.testing.assert_allclose(read_tum_poses(tum / "00.tum")[1], read_kitti_poses(kitti / "00.txt"), atol=1e-8)
    r = invoke("evaluate", root, tum, "--json", "-")
    assert r.exit_code == 0, r.output
    assert json.loads(r.stdout)["sequences"][0]["est_path"] == str(tum / "00.tum")

    r = invoke("baseline", "kiss-icp", root, tmp_path / "other", "--pose-format", "csv")
    assert (r.exit_code, r.stderr) == (2, "error: --pose-format 'csv': expected kitti or tum\n")
    assert not (tmp_path / "other").exists()


@pytest.mark.kitti
@pytest.mark.slow
def test_open3d_multiway_on_a_dask_cluster_equals_the_local_run(kitti_sample, dask_cluster, tmp_path):
    """Two windows of 07 (6 scans each, sharing scan 4), the pairs on a scheduler and two workers."""
    from cluster import baseline_args

    local, remote = tmp_path / "local", tmp_path / "cluster"
    before = sum(dask_cluster.executed().values())
    r = invoke(*baseline_args(kitti_sample, local), "--workers", 1)
    assert r.exit_code == 0, r.output
    r = invoke(*baseline_args(kitti_sample, remote), "--scheduler", dask_cluster.address)
    assert r.exit_code == 0, r.output
    assert r.stdout.splitlines()[0].startswith("sequence 07: 10 scans, 2 windows of 6, ")
    assert (remote / "07.txt").read_bytes() == (local / "07.txt").read_bytes()
    run = json.loads((remote / "run.json").read_text())
    assert run["parameters"]["workers"] == 2
    assert run["sequences"]["07"]["window_graphs"] == json.loads((local / "run.json").read_text())[
        "sequences"]["07"]["window_graphs"]
    # 10 scans prepared (and their times read) and 2 x 15 pairs registered, all on the cluster
    assert sum(dask_cluster.executed().values()) - before == 10 + 10 + 30


def free_port() -> int:
    """A loopback port nothing listens on (just released by the OS)."""
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_scheduler_that_does_not_answer_and_kiss_icp_on_a_cluster(tiny_kitti, tmp_path):
    address = f"tcp://127.0.0.1:{free_port()}"
    r = invoke("baseline", "open3d-multiway", tiny_kitti, tmp_path / "out", "--scheduler", address)
    assert (r.exit_code, r.stderr) == (
        2,
        f"error: --scheduler {address}: no dask scheduler answers there (Connection refused); start one with "
        "'dask scheduler' (docs/scale-out.md) or give the address it printed\n",
    )
    r = invoke("baseline", "open3d-multiway", tiny_kitti, tmp_path / "out", "--scheduler", "localhost")
    assert (r.exit_code, r.stderr) == (
        2,
        "error: --scheduler localhost: missing port number in address 'localhost'; give the scheduler's address, "
        "tcp://HOST:PORT\n",
    )
    r = invoke("baseline", "kiss-icp", tiny_kitti, tmp_path / "out", "--scheduler", address)
    assert (r.exit_code, r.stderr) == (
        2,
        "error: --scheduler: kiss-icp runs in this process, one scan after the other; a dask cluster runs "
        "open3d-multiway's pairs (drop --scheduler, or use --workers for kiss-icp's threads)\n",
    )
    assert not (tmp_path / "out").exists()
