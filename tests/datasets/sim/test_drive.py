"""Whole simulated drives: KITTI layout, GT round trips, realism against the real sample, ICP,
argument checks and interrupted runs."""

from __future__ import annotations

import contextlib
import io

import numpy as np
import pytest

from hapose.datasets import sim
from hapose.datasets.kitti import open_kitti, read_scan_file
from hapose.errors import ConfigError
from hapose.geometry import inverse, is_rigid

QUANTILES = (10, 25, 50, 75, 90)
SIM_FRAMES = 30  # the sim_drive fixture's length (conftest.py)


def _range_elev(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    r = np.linalg.norm(points[:, :3], axis=1)
    el = np.degrees(np.arcsin(points[:, 2] / r))
    return np.percentile(r, QUANTILES), np.percentile(el, QUANTILES)


def _all_points(paths) -> np.ndarray:
    return np.concatenate([read_scan_file(p) for p in paths])


# --- the KITTI layout --------------------------------------------------------------------------


def test_writes_exactly_the_kitti_layout(sim_drive):
    assert sim_drive.result.num_frames == SIM_FRAMES
    root = sim_drive.root
    seq = root / "sequences" / "00"
    names = sorted(p.name for p in (seq / "velodyne").iterdir())
    assert names == [f"{k:06d}.bin" for k in range(SIM_FRAMES)]
    assert sorted(p.name for p in seq.iterdir()) == ["calib.txt", "times.txt", "velodyne"]
    assert sorted(p.name for p in (root / "sequences").iterdir()) == ["00"]  # no partial left
    assert sorted(p.name for p in (root / "poses").iterdir()) == ["00.txt"]

    calib = (seq / "calib.txt").read_text().splitlines()
    assert [line.split(":")[0] for line in calib] == ["P0", "P1", "P2", "P3", "Tr"]
    assert all(len(line.split(":")[1].split()) == 12 for line in calib)

    times = (seq / "times.txt").read_text().splitlines()
    assert times[:3] == ["0.000000e+00", "1.000000e-01", "2.000000e-01"]
    np.testing.assert_allclose([float(t) for t in times], np.arange(SIM_FRAMES) * 0.1, atol=1e-9)

    rows = np.loadtxt(root / "poses" / "00.txt")
    assert rows.shape == (SIM_FRAMES, 12)
    np.testing.assert_array_equal(rows[0], np.eye(4)[:3].ravel())  # pose 0 is exactly identity

    for p in sorted((seq / "velodyne").glob("*.bin"))[::7]:
        assert p.stat().st_size % 16 == 0
        pts = np.fromfile(p, dtype=np.float32).reshape(-1, 4)
        assert np.isfinite(pts).all()
        assert pts[:, 3].min() >= 0.0 and pts[:, 3].max() <= 1.0
        r = np.linalg.norm(pts[:, :3], axis=1)
        assert r.max() <= 120.0 + 0.2


def test_tr_is_a_realistic_kitti_extrinsic():
    Tr = sim.T_CAM0_VELO
    assert is_rigid(Tr, atol=1e-12)
    # velodyne x forward -> camera z; velodyne y left -> camera -x; velodyne z up -> camera -y
    np.testing.assert_allclose(Tr[:3, :3], [[0, -1, 0], [0, 0, -1], [1, 0, 0]], atol=0.01)
    assert np.abs(Tr[:3, 3]).max() < 0.5


def test_points_per_scan_are_kitti_like(sim_drive):
    counts = sim_drive.result.points_per_scan
    assert counts.min() >= 80_000 and counts.max() <= 130_000, counts


# --- readers -----------------------------------------------------------------------------------


def test_open_kitti_gives_back_the_simulator_poses(sim_drive):
    (seq,) = open_kitti(sim_drive.root, "00")
    assert len(seq) == SIM_FRAMES
    np.testing.assert_allclose(seq.poses_velo, sim_drive.result.poses_velo, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(seq.T_cam0_velo, sim.T_CAM0_VELO)
    np.testing.assert_allclose(seq.timestamps, np.arange(SIM_FRAMES) * 0.1, atol=1e-9)
    np.testing.assert_allclose(seq.poses_velo[0], np.eye(4), rtol=0, atol=1e-15)
    assert seq.load_scan(0).shape[0] == sim_drive.result.points_per_scan[0]


def test_pykitti_reads_the_drive(sim_drive):
    import pykitti

    with contextlib.redirect_stdout(io.StringIO()):
        drive = pykitti.odometry(str(sim_drive.root), "00")
    assert len(drive.poses) == SIM_FRAMES and len(drive.timestamps) == SIM_FRAMES
    Tr = np.asarray(drive.calib.T_cam0_velo)
    np.testing.assert_array_equal(Tr, sim.T_CAM0_VELO)
    P = np.stack([np.asarray(p) for p in drive.poses])
    poses_velo = inverse(Tr) @ P @ Tr
    np.testing.assert_allclose(poses_velo, sim_drive.result.poses_velo, rtol=0, atol=1e-9)
    scan = drive.get_velo(3)
    assert scan.shape == (sim_drive.result.points_per_scan[3], 4) and scan.dtype == np.float32


# --- realism -----------------------------------------------------------------------------------


def test_range_and_elevation_quantiles_match_real_kitti(sim_drive, kitti_sample):
    """Quantiles (10/25/50/75/90 %) of range and of elevation angle, sim vs the real sample.

    Measured (seed 28 drive vs the 41 real scans): range 5.0/6.1/9.1/15.5/26.4 m vs
    4.9/5.9/9.1/14.8/23.1 m, elevation -19.5/-15.3/-8.1/-2.8/+0.4 deg vs -19.4/-14.6/-7.3/-2.3/+0.8.
    Tolerances: range within 25 % (the 90 % quantile of the real sequences alone spans 19.8-26.6
    m), elevation within 1.5 deg (the beams are 1/3-1/2 deg apart). A simulator with no ground,
    a wrong beam span, no laser mounting offsets, one range for every point or no ego-car
    occlusion fails one of them.
    """
    real = open_kitti(kitti_sample)
    real_r, real_el = _range_elev(_all_points([p for s in real for p in s.scan_paths]))
    sim_r, sim_el = _range_elev(_all_points(open_kitti(sim_drive.root, "00")[0].scan_paths))
    msg = f"range sim {sim_r.round(2)} real {real_r.round(2)}; elevation sim {sim_el.round(2)} real {real_el.round(2)}"
    assert np.all(np.abs(sim_r - real_r) <= 0.25 * real_r), msg
    assert np.all(np.abs(sim_el - real_el) <= 1.5), msg


def _icp(source: np.ndarray, target: np.ndarray, voxel: float = 0.25) -> np.ndarray:
    """Point-to-plane ICP from the identity, coarse to fine (1.5, 0.5, 0.2 m correspondences)."""
    import open3d as o3d

    def cloud(x):
        pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(x[:, :3].astype(np.float64)))
        pc = pc.voxel_down_sample(voxel)
        pc.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=3 * voxel, max_nn=30))
        return pc

    src, tgt = cloud(source), cloud(target)
    T = np.eye(4)
    for dist, iters in ((1.5, 30), (0.5, 30), (0.2, 50)):
        T = o3d.pipelines.registration.registration_icp(
            src, tgt, dist, T,
            o3d.pipelines.registration.TransformationEstimationPointToPlane(),
            o3d.pipelines.registration.ICPConvergenceCriteria(max_iteration=iters),
        ).transformation
    return T


def _errors(T: np.ndarray, T_gt: np.ndarray) -> tuple[float, float]:
    E = inverse(T_gt) @ T
    angle = np.degrees(np.arccos(np.clip((np.trace(E[:3, :3]) - 1.0) / 2.0, -1.0, 1.0)))
    return float(np.linalg.norm(E[:3, 3])), float(angle)


def test_icp_recovers_gt_motion_on_straight_and_turning_stretches(sim_drive):
    poses = sim_drive.result.poses_velo
    rel = inverse(poses[:-1]) @ poses[1:]  # scan i+1 in scan i's frame
    yaw = np.degrees(np.abs(np.arctan2(rel[:, 1, 0], rel[:, 0, 0])))
    step = np.linalg.norm(rel[:, :3, 3], axis=1)
    straight = np.flatnonzero((yaw < 0.02) & (step > 0.5))
    turning = np.flatnonzero(yaw > 1.5)
    assert straight.size and turning.size, f"drive has no straight or no turning pair: yaw/scan {yaw.round(2)}"
    (seq,) = open_kitti(sim_drive.root, "00")
    for label, i in (("straight", straight[straight.size // 2]), ("turning", turning[-1])):
        T = _icp(seq.load_scan(i + 1), seq.load_scan(i))
        dt, dr = _errors(T, rel[i])
        assert dt < 0.03 and dr < 0.2, (
            f"{label} pair {i}->{i + 1} (yaw {yaw[i]:.2f} deg): ICP off by {dt:.4f} m, {dr:.4f} deg"
        )


def test_rejects_bad_arguments_before_writing(tmp_path):
    with pytest.raises(ConfigError, match="a drive needs at least one scan"):
        sim.simulate_drive(tmp_path / "a", "00", 0, progress=False)
    with pytest.raises(ConfigError, match="seeds are non-negative integers"):
        sim.simulate_drive(tmp_path / "a", "00", 3, seed=-2, progress=False)
    with pytest.raises(ConfigError, match="the number of revisits is a non-negative integer"):
        sim.simulate_drive(tmp_path / "a", "00", 3, progress=False, revisits=-1)
    too_few = "--revisits 1 needs at least 664 frames for sequence 00 with seed 39, not 600"
    with pytest.raises(ConfigError, match=too_few):
        sim.simulate_drive(tmp_path / "a", "00", 600, seed=39, progress=False, revisits=1)
    with pytest.raises(ConfigError, match=too_few):
        sim.simulate_sequence(tmp_path / "a", "00", num_frames=600, seed=39, revisits=1)  # unchecked, but not this
    assert not (tmp_path / "a").exists()


def test_interrupted_run_leaves_no_sequence_and_is_cleaned_up(tmp_path, monkeypatch):
    root = tmp_path / "kitti"
    calls = {"n": 0}

    def boom(n):
        calls["n"] += 1
        if calls["n"] == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        sim.simulate_drive(root, "00", 3, progress=boom)
    assert not (root / "sequences" / "00").exists()  # never a half-written sequence
    assert (root / "sequences" / ".00.partial").is_dir()
    (res,) = sim.simulate_drive(root, "00", 3, progress=False)
    assert sorted(p.name for p in (root / "sequences").iterdir()) == ["00"]
    assert res.num_frames == 3 and len(open_kitti(root, "00")[0]) == 3
