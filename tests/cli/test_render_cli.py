"""``hapose render`` through CliRunner: the alignment figure of sample seq 07 frames 0-9, and one
exact line with exit 2 for bad input."""

from __future__ import annotations

import numpy as np
import pytest
from typer.testing import CliRunner

from hapose.cli.app import app
from hapose.eval.metrics import window_ape
from hapose.trajectories import read_kitti_poses, write_kitti_poses

runner = CliRunner()


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args], catch_exceptions=False)


@pytest.fixture
def drifting(kitti_sample, tmp_path):
    """The GT of seq 07 with every step 5% too long: a folder as `hapose baseline` writes."""
    gt = read_kitti_poses(kitti_sample / "poses" / "07.txt")
    steps = np.linalg.inv(gt[:-1]) @ gt[1:]
    steps[:, :3, 3] *= 1.05
    est = [gt[0]]
    for S in steps:
        est.append(est[-1] @ S)
    write_kitti_poses(tmp_path / "drift" / "07.txt", np.stack(est))
    return tmp_path / "drift", gt, np.stack(est)


@pytest.mark.kitti
def test_render_window(kitti_sample, drifting, tmp_path):
    from PIL import Image

    folder, gt, est = drifting
    out = tmp_path / "fig" / "07.png"
    r = invoke("render", kitti_sample, "--sequence", "07", "--start", 0, "--poses", f"drift={folder}", "--out", out)
    assert r.exit_code == 0, r.output
    t, rot = window_ape(est[:10], gt[:10])
    assert t > 0.01  # 5% of the 1.1 m the window drives
    assert r.stdout.splitlines() == [
        f"drift: window APE {t:.4f} m, {rot:.5f} rad",
        (
            f"wrote {out} (3 panels: unaligned (each scan in its own frame); "
            f"drift: APE {t:.3f} m, {rot:.4f} rad; ground truth)"
        ),
    ]
    with Image.open(out) as im:
        assert im.format == "PNG" and im.size == (3 * 600, 600)  # three 600 px panels side by side
        pixels = np.asarray(im.convert("RGB"))
    # Every panel holds drawn points, not just axes: many pixels that are neither white nor grey.
    coloured = np.ptp(pixels.astype(int), axis=2) > 60
    for k in range(3):
        assert coloured[:, k * 600 : (k + 1) * 600].sum() > 5000


@pytest.mark.kitti
def test_a_folder_drive_renders_as_its_kitti_sequence(kitti_sample, tmp_path):
    """The scans and GT of seq 07 as a folder drive (LiDAR-frame TUM GT, no calibration): the same
    window APE as the KITTI root's figure, the GT panel from the folder's poses.txt."""
    from hapose.datasets.sim.export import write_cloud_folder

    folder = write_cloud_folder(kitti_sample, tmp_path / "drive", ".bin", seq="07")
    gt = read_kitti_poses(kitti_sample / "poses" / "07.txt")
    steps = np.linalg.inv(gt[:-1]) @ gt[1:]
    steps[:, :3, 3] *= 1.05
    est = [np.eye(4)]
    for S in steps:
        est.append(est[-1] @ S)
    # hapose's trajectory of the folder drive, read as sequence 00: its frame is the LiDAR's
    from hapose.datasets import open_kitti
    from hapose.trajectories import kitti_camera_to_velo

    (k,) = open_kitti(kitti_sample, ["07"])
    write_kitti_poses(tmp_path / "drift" / "00.txt", kitti_camera_to_velo(np.stack(est), k.T_cam0_velo))
    out = tmp_path / "folder.png"
    r = invoke("render", folder, "-s", "00", "--start", 0, "--poses", f"drift={tmp_path / 'drift'}", "--out", out)
    assert r.exit_code == 0, r.output
    t, rot = window_ape(np.stack(est)[:10], gt[:10])
    lines = r.stdout.splitlines()
    assert lines[0] == f"drift: window APE {t:.4f} m, {rot:.5f} rad"
    assert lines[1].endswith(f"drift: APE {t:.3f} m, {rot:.4f} rad; ground truth)")
    assert out.stat().st_size > 10_000
    r = invoke("render", folder, "-s", "00", "--start", 0, "--topic", "/points", "--out", tmp_path / "x.png")
    assert (r.exit_code, r.stderr) == (2, f"error: --topic does not apply to a folder drive ({folder})\n")
    no_bag = (f"error: {folder} holds no .bag file and no metadata.yaml; expected a ROS 1 .bag file or a ROS 2 bag "
              "folder (metadata.yaml with .db3 or .mcap) with PointCloud2 messages\n")
    r = invoke("render", folder, "-s", "00", "--start", 0, "--drive-format", "rosbag", "--out", tmp_path / "x.png")
    assert (r.exit_code, r.stderr) == (2, no_bag)
    r = invoke("render", folder, "-s", "00", "--start", 0, "--format", "rosbag", "--out", tmp_path / "x.png")
    assert (r.exit_code, r.stderr) == (
        2, "warning: --format is deprecated for the drive layout; use --drive-format\n" + no_bag
    )
    assert not (tmp_path / "x.png").exists()


@pytest.mark.kitti
def test_tum_folders_and_files_are_read_as_evaluate_reads_them(kitti_sample, drifting, tmp_path):
    from hapose.trajectories import write_tum_poses

    folder, gt, est = drifting
    times = np.arange(len(est)) * 0.1
    write_tum_poses(tmp_path / "kiss" / "07_poses_tum.txt", times, est)
    write_tum_poses(tmp_path / "one.tum", times, est)
    r = invoke("render", kitti_sample, "-s", "07", "--start", 0, "--poses", f"kitti={folder}",
               "--poses", f"kiss={tmp_path / 'kiss'}", "--poses", f"file={tmp_path / 'one.tum'}",
               "--out", tmp_path / "x.png")
    assert r.exit_code == 0, r.output
    t, rot = window_ape(est[:10], gt[:10])
    assert r.stdout.splitlines()[:3] == [f"{name}: window APE {t:.4f} m, {rot:.5f} rad"
                                         for name in ("kitti", "kiss", "file")]
    r = invoke("render", kitti_sample, "-s", "07", "--start", 0, "--poses", f"none={tmp_path}", "--out",
               tmp_path / "y.png")
    assert (r.exit_code, r.stderr) == (
        2,
        f"error: {tmp_path} holds no trajectory of sequence 07 (07.txt, 07.kitti, 07_poses_kitti.txt, 07.tum or "
        "07_poses_tum.txt); it holds no trajectory file\n",
    )


@pytest.mark.kitti
def test_bad_window_and_pose_file(kitti_sample, drifting, tmp_path):
    folder, gt, _ = drifting
    out = tmp_path / "x.png"
    r = invoke("render", kitti_sample, "-s", "07", "--start", 5, "--out", out)
    assert (r.exit_code, r.stderr) == (
        2,
        "error: --start 5: a window of 10 scans must lie inside sequence 07's 10 scans; use --start 0 to 0\n",
    )
    write_kitti_poses(folder / "07.txt", gt[:9])
    r = invoke("render", kitti_sample, "-s", "07", "--start", 0, "--poses", f"drift={folder}", "--out", out)
    assert (r.exit_code, r.stderr) == (
        2,
        (
            f"error: {folder / '07.txt'} has 9 poses but sequence 07 holds 10 scans; "
            "a trajectory needs one pose per scan (line i for scan i)\n"
        ),
    )
    r = invoke("render", kitti_sample, "-s", "07", "--start", 0, "--poses", f"gone={tmp_path / 'gone'}", "--out", out)
    assert (r.exit_code, r.stderr) == (
        2,
        f"error: {tmp_path / 'gone'} does not exist; expected a KITTI pose file (12 numbers per line)\n",
    )
    assert not out.exists()


@pytest.mark.parametrize("spec", ["kiss", "=runs/kiss", "kiss="])
def test_bad_poses_spec(tmp_path, spec):
    r = invoke("render", tmp_path, "-s", "07", "--start", 0, "--poses", spec, "--out", tmp_path / "x.png")
    assert r.exit_code == 2
    assert r.stderr == (
        f"error: --poses {spec!r}: expected NAME=DIR, a panel name and a folder of trajectory files XX.txt or "
        "XX.tum (or one pose file)\n"
    )


def test_duplicate_poses_name(tmp_path):
    r = invoke(
        "render", tmp_path, "-s", "07", "--start", 0, "--poses", "a=x", "--poses", "a=y", "--out", tmp_path / "x.png"
    )
    assert (r.exit_code, r.stderr) == (
        2,
        "error: --poses: the name 'a' is given twice; give each trajectory its own name\n",
    )
