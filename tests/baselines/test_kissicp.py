"""kiss-icp: the config handed to kiss-icp, hapose's KITTI correction applied exactly once, point
times for deskewing, and the real sample."""

from __future__ import annotations

import numpy as np
import pytest

from hapose.baselines import KissICPBaseline, KissICPConfig
from hapose.baselines.kissicp import kitti_point_times
from hapose.eval.metrics import window_ape
from hapose.preprocess.steps import correct_vertical_angle
from hapose.trajectories import velo_to_kitti_camera


def test_kiss_config_mirrors_ours():
    kiss = KissICPBaseline().kiss_config()
    assert kiss.mapping.voxel_size == 1.0  # kiss-icp's rule: max_range / 100
    assert (kiss.data.max_range, kiss.data.min_range, kiss.data.deskew) == (100.0, 0.0, False)
    tuned = KissICPBaseline(KissICPConfig(voxel_size=0.5, deskew=True, max_num_threads=1)).kiss_config()
    assert (tuned.mapping.voxel_size, tuned.data.deskew, tuned.registration.max_num_threads) == (0.5, True, 1)
    assert kiss.data.deskew is False  # the sections are not shared between configs


def test_point_times_follow_the_sweep():
    pts = np.array([[-10, 1e-9, 0], [0, 10, 0], [10, 0, 0], [0, -10, 0], [-10, -1e-9, 0]], dtype=np.float64)
    # Clockwise from behind: left side first, straight ahead half-way, right side last.
    assert np.allclose(kitti_point_times(pts), [0.0, 0.25, 0.5, 0.75, 1.0], atol=1e-9)
    t = kitti_point_times(np.random.default_rng(0).normal(size=(1000, 3)))
    assert t.min() >= 0.0 and t.max() <= 1.0


def test_correction_is_applied_once():
    """register_frame gets hapose's corrected points and hands them back unchanged (no deskew,
    nothing out of range): kiss-icp does not correct them a second time."""
    from kiss_icp.kiss_icp import KissICP
    from kiss_icp.pybind import kiss_icp_pybind

    rng = np.random.default_rng(0)
    raw = np.c_[rng.uniform(-60, 60, (4000, 2)), rng.uniform(-3, 3, 4000), rng.uniform(0, 1, 4000)].astype(np.float32)
    base = KissICPBaseline()
    xyz, times = base.frame_input(raw)
    assert times.shape == (0,)
    assert np.allclose(xyz, correct_vertical_angle(raw)[:, :3], atol=1e-6)
    frame, _ = KissICP(base.kiss_config()).register_frame(xyz, times)

    def order(a):
        return a[np.lexsort(a.T)]

    assert np.allclose(order(np.asarray(frame)), order(xyz), atol=1e-9)
    # ... and hapose's correction is kiss-icp's own (which its KITTI loader would have applied).
    kiss = np.asarray(
        kiss_icp_pybind._correct_kitti_scan(kiss_icp_pybind._Vector3dVector(raw[:, :3].astype(np.float64)))
    )
    assert np.abs(kiss - xyz).max() < 1e-4
    assert not np.allclose(KissICPBaseline(KissICPConfig(kitti_correction=False)).frame_input(raw)[0], xyz, atol=1e-3)


def test_deskew_passes_point_times():
    raw = np.random.default_rng(1).normal(size=(100, 4)).astype(np.float32) * 10
    xyz, times = KissICPBaseline(KissICPConfig(deskew=True)).frame_input(raw)
    assert np.array_equal(times, kitti_point_times(xyz))


@pytest.mark.kitti
@pytest.mark.parametrize("deskew, t_bound, r_bound", [(False, 0.08, 0.005), (True, 0.08, 0.012)])
def test_real_sequence_07(kitti_sample, deskew, t_bound, r_bound):
    from hapose.datasets import open_kitti

    (seq,) = open_kitti(kitti_sample, "07")
    result = KissICPBaseline(KissICPConfig(deskew=deskew, max_num_threads=1)).estimate(seq)
    assert np.array_equal(result.poses_velo[0], np.eye(4)) and result.windows == 1
    t, r = window_ape(
        velo_to_kitti_camera(result.poses_velo, seq.T_cam0_velo), velo_to_kitti_camera(seq.poses_velo, seq.T_cam0_velo)
    )
    # Measured: 0.045 m / 0.0025 rad without deskewing, 0.039 m / 0.0063 rad with (GT moves 1.1 m);
    # docs/baselines.md says why deskewing does not help on KITTI's odometry scans.
    assert t < t_bound and r < r_bound


def test_a_scan_needs_usable_points_in_the_methods_range():
    from hapose.baselines.base import MIN_USABLE_POINTS, unusable_reason
    from hapose.baselines.multiway import MultiwayConfig

    rng = np.random.default_rng(0)
    kiss = KissICPConfig(min_range=2.0).usable_range
    assert kiss == (2.0, 100.0) and MultiwayConfig().usable_range == (0.0, 10_000.0)
    pts = rng.uniform(-50, 50, size=(200, 4)).astype(np.float32)
    pts[:, 2] = 0.0
    assert unusable_reason(pts, kiss, "kiss-icp") is None
    assert unusable_reason(np.full((9, 4), np.nan, np.float32), kiss, "kiss-icp") == (
        "keeps 0 points kiss-icp can register, fewer than 32 (all 9 are NaN or inf)")
    assert unusable_reason(np.zeros((0, 4), np.float32), kiss, "kiss-icp") == (
        "keeps 0 points kiss-icp can register, fewer than 32 (the file holds no point)")
    near = np.c_[rng.uniform(-1, 1, size=(100, 3)) / 2, np.zeros(100)].astype(np.float32)  # within 2 m: cropped
    assert unusable_reason(near, kiss, "kiss-icp") == (
        "keeps 0 points kiss-icp can register, fewer than 32 (none of its 100 finite points lies in the range "
        "2-100 m)")
    # kiss-icp's own rule: strictly inside the range; a point at 100 m, an inf or a 1e30 one is out
    few = np.vstack([pts[: MIN_USABLE_POINTS - 1], [[100, 0, 0, 0], [np.inf, 0, 0, 0], [1e30, 0, 0, 0]]])
    few = few.astype(np.float32)
    assert np.all(np.linalg.norm(pts[: MIN_USABLE_POINTS - 1, :3], axis=1) > 2.0)
    assert unusable_reason(few, kiss, "kiss-icp") == (
        "keeps 31 points kiss-icp can register, fewer than 32 (31 of its 34 points are finite and within 2-100 m)")
    assert unusable_reason(np.vstack([few, pts[40:41]]), kiss, "kiss-icp") is None
