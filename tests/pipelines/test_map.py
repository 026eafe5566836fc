"""``run_map``: scans moved into the first scan's LiDAR frame, voxel-merged, written atomically."""

from __future__ import annotations

import numpy as np
import pytest
from drives import TR, chain, write_kitti_tree

from hapose.datasets.kitti import open_kitti
from hapose.errors import InvalidDatasetError
from hapose.geometry import change_frame, inverse
from hapose.mapping import plane_spread
from hapose.pipelines import map as map_pipeline
from hapose.pipelines.map import MapDrive, run_map
from hapose.trajectories import write_kitti_poses

VOXEL = 0.2


def _o3d():
    return pytest.importorskip("open3d")


@pytest.fixture
def posed_drive(tmp_path):
    """A KITTI tree whose 6 scans all see the same world points from the poses of ``chain`` (a
    turning drive): world points at voxel centres, so every scan's copy lands in the same voxel."""
    root = write_kitti_tree(tmp_path / "kitti", num_scans=6)
    rng = np.random.default_rng(5)
    world = (rng.integers(-60, 60, size=(800, 3)) + 0.5) * VOXEL  # T_velo0 frame, within 12 m
    world = np.unique(world, axis=0)
    P = chain(6, step_m=0.9, yaw_rad=0.2)  # T_cam0_0_cam0_i
    T_velo0_veloi = change_frame(P, TR4)
    for i, T in enumerate(T_velo0_veloi):
        local = world @ inverse(T)[:3, :3].T + inverse(T)[:3, 3]
        scan = np.concatenate([local, np.full((len(world), 1), 0.25 * (i % 2))], axis=1)
        scan.astype(np.float32).tofile(root / "sequences" / "00" / "velodyne" / f"{i:06d}.bin")
    write_kitti_poses(root / "poses" / "00.txt", P)
    return root, world, T_velo0_veloi


TR4 = np.vstack([TR, [0.0, 0.0, 0.0, 1.0]])


def test_the_gt_map_is_the_world_in_the_first_scans_lidar_frame(posed_drive, tmp_path):
    o3d = _o3d()
    root, world, T_velo0_veloi = posed_drive
    r = run_map(root, root, "0", tmp_path / "out" / "map.ply", voxel=VOXEL, progress=False)
    assert (r.sequence, r.scans, r.num_scans, r.points) == ("00", 6, 6, 6 * len(world))
    assert r.voxels == len(world)  # every scan's copy of a point in one voxel
    cloud = o3d.t.io.read_point_cloud(str(tmp_path / "out" / "map.ply"))
    got = cloud.point.positions.numpy()
    order = np.lexsort(world.T[::-1])
    np.testing.assert_allclose(got, world[order], atol=1e-4)  # means of float32 copies, sorted by voxel
    np.testing.assert_allclose(cloud.point.intensity.numpy()[:, 0], 0.125)  # reflectance 0 and 0.25 alike

    lines = o3d.io.read_line_set(str(tmp_path / "out" / "map_trajectory.ply"))
    np.testing.assert_allclose(np.asarray(lines.points), T_velo0_veloi[:, :3, 3], atol=1e-9)
    np.testing.assert_array_equal(np.asarray(lines.lines), [[0, 1], [1, 2], [2, 3], [3, 4], [4, 5]])
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["map.ply", "map_trajectory.ply"]


def test_identity_poses_blur_the_same_drive(posed_drive, tmp_path):
    root, world, _ = posed_drive
    write_kitti_poses(tmp_path / "id" / "00.txt", np.tile(np.eye(4), (6, 1, 1)))
    r = run_map(root, tmp_path / "id", "00", tmp_path / "id.pcd", voxel=VOXEL, progress=False)
    assert r.voxels > 4 * len(world)  # six copies, mostly apart


def test_every_nth_scan_and_pcd(posed_drive, tmp_path):
    o3d = _o3d()
    root, world, T_velo0_veloi = posed_drive
    r = run_map(root, root, "00", tmp_path / "m.pcd", voxel=VOXEL, every=4, max_range=30.0, progress=False)
    assert (r.scans, r.points, r.voxels) == (2, 2 * len(world), len(world))
    assert len(o3d.t.io.read_point_cloud(str(tmp_path / "m.pcd")).point.positions) == len(world)
    lines = o3d.io.read_line_set(str(tmp_path / "m_trajectory.ply"))
    np.testing.assert_allclose(np.asarray(lines.points), T_velo0_veloi[[0, 4], :3, 3], atol=1e-9)


def test_max_range_drops_far_points(posed_drive, tmp_path):
    root, world, _ = posed_drive
    r = run_map(root, root, "00", tmp_path / "m.ply", voxel=VOXEL, max_range=5.0, every=10, progress=False)
    assert r.points == int((np.linalg.norm(world, axis=1) <= 5.0).sum())
    with pytest.raises(InvalidDatasetError, match="holds no finite point within --max-range 0.01 m"):
        run_map(root, root, "00", tmp_path / "m.ply", voxel=VOXEL, max_range=0.01, progress=False)


def test_ctrl_c_leaves_the_old_outputs_and_no_temporary_file(posed_drive, tmp_path, monkeypatch):
    root, _, _ = posed_drive
    out = tmp_path / "o" / "map.ply"
    out.parent.mkdir()
    out.write_text("old map")
    (tmp_path / "o" / "map_trajectory.ply").write_text("old trajectory")
    seq = open_kitti(root, ["00"])[0]

    def load_scan(i):
        if i == 3:
            raise KeyboardInterrupt
        return seq.load_scan(i)

    # the drive goes through open_drive alone, so a stand-in for it is the whole drive
    monkeypatch.setattr(map_pipeline, "open_drive", lambda drive, name, options=None: MapDrive(
        name=name, num_scans=len(seq), T_cam0_velo=seq.T_cam0_velo, scans="stand-in", load_scan=load_scan))
    with pytest.raises(KeyboardInterrupt):
        run_map(root, root, "00", out, progress=False)

    def fail_writing(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(map_pipeline, "open_drive", lambda drive, name, options=None: MapDrive(
        name=name, num_scans=len(seq), T_cam0_velo=seq.T_cam0_velo, scans="stand-in", load_scan=seq.load_scan))
    monkeypatch.setattr(map_pipeline.os, "replace", fail_writing)  # Ctrl-C once both temporaries exist
    with pytest.raises(KeyboardInterrupt):
        run_map(root, root, "00", out, progress=False)
    assert out.read_text() == "old map"
    assert (tmp_path / "o" / "map_trajectory.ply").read_text() == "old trajectory"
    assert sorted(p.name for p in out.parent.iterdir()) == ["map.ply", "map_trajectory.ply"]


@pytest.fixture(scope="module")
def sim_root(tmp_path_factory):
    """A 30-scan simulated drive (seed 28: straight, then a right turn), GT in poses/00.txt."""
    from hapose.datasets.sim import simulate_drive

    root = tmp_path_factory.mktemp("sim") / "kitti"
    simulate_drive(root, "00", 30, 28, progress=False)
    return root


@pytest.mark.slow
def test_gt_poses_make_a_sharper_map_than_identity_poses(sim_root, tmp_path):
    o3d = _o3d()
    write_kitti_poses(tmp_path / "identity" / "00.txt", np.tile(np.eye(4), (30, 1, 1)))
    gt = run_map(sim_root, sim_root, "00", tmp_path / "gt.ply", sharpness=True, progress=False)
    ident = run_map(sim_root, tmp_path / "identity", "00", tmp_path / "id.ply", sharpness=True, progress=False)
    assert gt.points == ident.points  # the same scans, only moved otherwise
    # measured (0.2 m voxels, k = 20): GT 0.019 m, identity 0.095 m, 4.9x; the identity map also
    # needs 3.2x the voxels for the same points
    assert gt.sharpness < 0.03
    assert ident.sharpness > 3 * gt.sharpness
    assert ident.voxels > 2.5 * gt.voxels
    # the figure the result reports is the one of the written map
    pts = o3d.t.io.read_point_cloud(str(tmp_path / "gt.ply")).point.positions.numpy()
    assert len(pts) == gt.voxels
    assert plane_spread(pts) == pytest.approx(gt.sharpness, rel=1e-3)
