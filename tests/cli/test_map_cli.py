"""``hapose map`` through CliRunner: the summary, the files it writes, one exact line and exit 2 for bad input."""

from __future__ import annotations

import numpy as np
import pytest
from typer.testing import CliRunner

from hapose.cli.app import app
from hapose.trajectories import write_kitti_poses

runner = CliRunner()


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args], catch_exceptions=False)


def test_help_lists_map():
    r = invoke("--help")
    assert r.exit_code == 0 and "map" in r.output


def test_writes_a_ply_open3d_reads(kitti_tree, tmp_path):
    o3d = pytest.importorskip("open3d")
    root = kitti_tree(num_scans=4, points_per_scan=400)
    identity = tmp_path / "identity"
    write_kitti_poses(identity / "00.txt", np.tile(np.eye(4), (4, 1, 1)))
    out = tmp_path / "maps" / "m.ply"
    r = invoke("map", root, identity, "--sequence", "00", "--out", out, "--voxel", "0.5", "--max-range", "25")
    assert r.exit_code == 0, r.output

    # identity poses leave every scan in its own frame: the map's voxels are the scans' voxels
    scans = [np.fromfile(root / "sequences" / "00" / "velodyne" / f"{i:06d}.bin", np.float32).reshape(-1, 4)
             for i in range(4)]
    pts = np.concatenate([s[:, :3] for s in scans]).astype(np.float64)
    pts = pts[np.linalg.norm(pts, axis=1) <= 25]
    voxels = len(np.unique(np.floor(pts / 0.5), axis=0))
    assert 0 < voxels < len(pts)
    cloud = o3d.io.read_point_cloud(str(out))
    assert len(cloud.points) == voxels
    assert len(o3d.io.read_line_set(str(tmp_path / "maps" / "m_trajectory.ply")).lines) == 3

    assert r.stdout.startswith(
        f"sequence 00: 4 of 4 scans, {len(pts):,} points in {voxels:,} voxels of 0.5 m, "
    )
    assert r.stdout.endswith(f"scans/s) -> {out}, {tmp_path / 'maps' / 'm_trajectory.ply'}\n")
    assert "map 00" in r.stderr and "4/4" in r.stderr and "scan/s" in r.stderr  # the progress bar


def test_quiet_and_sharpness(kitti_tree, tmp_path):
    root = kitti_tree(num_scans=3)
    r = invoke("map", root, root, "-s", "00", "-o", tmp_path / "m.pcd", "--every", "2", "--sharpness", "--quiet")
    assert r.exit_code == 0, r.output
    assert r.stderr == ""
    lines = r.stdout.splitlines()
    assert lines[0].startswith("sequence 00: 2 of 3 scans, ")
    assert lines[1].startswith("sharpness: ") and lines[1].endswith(" m mean point-to-plane spread (lower is sharper)")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["kitti", "m.pcd", "m_trajectory.ply"]


def test_unknown_extension(tmp_path):
    # checked before the drive is opened: this one does not exist
    r = invoke("map", tmp_path / "nowhere", tmp_path / "nowhere", "-s", "00", "-o", tmp_path / "map.xyz")
    assert r.exit_code == 2
    assert r.stderr == (
        f"error: --out {tmp_path / 'map.xyz'}: a map is written as .ply or .pcd (chosen by the extension); "
        "name it e.g. map.ply\n"
    )
    assert not list(tmp_path.iterdir())


def test_sequence_missing_in_the_drive(kitti_tree, tmp_path):
    root = kitti_tree()
    r = invoke("map", root, root, "-s", "05", "-o", tmp_path / "m.ply")
    assert r.exit_code == 2
    assert r.stderr == (
        f"error: {root / 'sequences' / '05'} does not exist or has no velodyne folder; "
        f"sequences available under {root}: 00\n"
    )


def test_sequence_missing_in_the_trajectory(kitti_tree, tmp_path):
    root = kitti_tree()
    kitti_tree(seq="01", with_gt=False)  # the same root: 01 has scans but no poses/01.txt
    r = invoke("map", root, root, "-s", "01", "-o", tmp_path / "m.ply")
    assert r.exit_code == 2
    assert r.stderr == (
        f"error: {root / 'poses'} holds no trajectory of sequence 01 (01.txt, 01.kitti, 01_poses_kitti.txt, 01.tum "
        "or 01_poses_tum.txt); it holds sequences 00; give --sequence one of those, or the folder of sequence 01's "
        "trajectory\n"
    )
    r = invoke("map", root, tmp_path / "none", "-s", "00", "-o", tmp_path / "m.ply")
    assert r.exit_code == 2
    assert r.stderr == (
        f"error: {tmp_path / 'none'} does not exist or is not a folder; POSES_DIR must be a folder of trajectory "
        "files (KITTI XX.txt or TUM XX.tum, as 'hapose predict' writes; kiss-icp's and evo's names too) or a KITTI "
        "root holding poses/XX.txt\n"
    )
    assert not (tmp_path / "m.ply").exists()


def test_length_mismatch(kitti_tree, tmp_path):
    root = kitti_tree(num_scans=3)
    write_kitti_poses(tmp_path / "est" / "00.txt", np.tile(np.eye(4), (2, 1, 1)))
    r = invoke("map", root, tmp_path / "est", "-s", "00", "-o", tmp_path / "m.ply")
    assert r.exit_code == 2
    assert r.stderr == (
        f"error: {tmp_path / 'est' / '00.txt'} has 2 poses but {root / 'sequences' / '00' / 'velodyne'} holds "
        "3 scans; a trajectory needs one pose per scan (line i for scan i)\n"
    )
    assert sorted(p.name for p in tmp_path.iterdir()) == ["est", "kitti"]


@pytest.mark.parametrize(
    "args, line",
    [
        (("--voxel", "0"), "error: --voxel 0: a voxel edge must be a positive length in metres, e.g. 0.2"),
        (("--max-range", "-1"),
         "error: --max-range -1: the range limit must be a positive distance in metres, e.g. 50"),
        (("--every", "0"), "error: --every 0: take every Nth scan with N at least 1 (1: every scan)"),
        (("-s", "00,01"), "error: --sequence '00,01': a map is made of one sequence; give one, e.g. 07"),
        (("--voxel", "0.0001", "--max-range", "200"),
         "error: --voxel 0.0001: {poses} reaches 206 m from its first scan (with --max-range 200), beyond the "
         "105 m a 0.0001 m voxel grid spans; use a larger --voxel"),
    ],
)
def test_bad_options(kitti_tree, tmp_path, args, line):
    root = kitti_tree(num_scans=8)  # GT 0.8 m a scan: the last scan 5.6 m from the first
    base = ["map", root, root, "-s", "00", "-o", tmp_path / "m.ply"]
    r = invoke(*base, *args)
    assert r.exit_code == 2
    assert r.stderr == line.format(poses=root / "poses" / "00.txt") + "\n"
    assert not (tmp_path / "m.ply").exists()


def test_out_is_a_folder(kitti_tree, tmp_path):
    root = kitti_tree()
    (tmp_path / "m.ply").mkdir()
    r = invoke("map", root, root, "-s", "00", "-o", tmp_path / "m.ply")
    assert r.exit_code == 2
    assert r.stderr == (
        f"error: {tmp_path / 'm.ply'} is a folder; --out names the map's file, e.g. {tmp_path / 'm.ply' / 'map.ply'}\n"
    )
