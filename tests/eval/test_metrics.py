"""APE, RPE and the KITTI devkit's t_rel / r_rel on synthetic drives with known errors."""

from __future__ import annotations

import numpy as np
import pytest
from drives import chain

from hapose.eval import (
    KITTI_SEGMENT_LENGTHS,
    ErrorStats,
    align_origin,
    ape_errors,
    kitti_segment_errors,
    rpe_errors,
    trajectory_distances,
    window_ape,
)
from hapose.geometry import make_se3, rotation_about_axis


def test_identity_estimate_of_a_straight_drive_has_the_travelled_distance_as_error():
    gt = chain(50, step_m=1.0)
    est = np.tile(np.eye(4), (50, 1, 1))
    t, r = ape_errors(align_origin(est, gt), gt)
    np.testing.assert_allclose(t, np.arange(50.0), atol=1e-12)
    np.testing.assert_allclose(r, 0.0, atol=1e-12)
    stats = ErrorStats.of(t)
    assert stats.rmse == pytest.approx(np.sqrt(np.mean(np.arange(50.0) ** 2)))
    assert (stats.mean, stats.median, stats.max, stats.count) == (24.5, 24.5, 49.0, 50)


def test_identity_estimate_of_a_turning_drive_has_the_heading_as_rotation_error():
    gt = chain(40, step_m=0.5, yaw_rad=0.01)
    est = np.tile(np.eye(4), (40, 1, 1))
    _, r = ape_errors(align_origin(est, gt), gt)
    np.testing.assert_allclose(r, 0.01 * np.arange(40), atol=1e-12)


def test_window_ape_of_an_identity_estimate():
    gt = chain(10, step_m=0.8)
    t, r = window_ape(np.tile(np.eye(4), (10, 1, 1)), gt)
    assert t == pytest.approx(0.8 * np.sqrt(np.mean(np.arange(10.0) ** 2)))
    assert r == pytest.approx(0.0, abs=1e-12)


def test_anchoring_ignores_the_estimate_world_frame():
    gt = chain(30, step_m=1.0, yaw_rad=0.02)
    T = chain(2, step_m=5.0, yaw_rad=1.0)[1]
    t, r = ape_errors(align_origin(T @ gt, gt), gt)
    np.testing.assert_allclose(t, 0.0, atol=1e-9)
    np.testing.assert_allclose(r, 0.0, atol=1e-7)


def test_rpe_of_a_scale_drift_is_the_per_scan_excess():
    gt = chain(20, step_m=1.0, yaw_rad=0.05)
    est = chain(20, step_m=1.02, yaw_rad=0.05)
    t, r = rpe_errors(est, gt)
    assert t.shape == (19,)
    np.testing.assert_allclose(t, 0.02, atol=1e-12)
    np.testing.assert_allclose(r, 0.0, atol=1e-7)


def test_rpe_of_a_yaw_drift_is_the_per_scan_yaw():
    gt = chain(20, step_m=1.0)
    est = chain(20, step_m=1.0, yaw_rad=0.003)
    t, r = rpe_errors(est, gt)
    np.testing.assert_allclose(r, 0.003, atol=1e-12)
    np.testing.assert_allclose(t, 0.0, atol=1e-12)  # the turn comes after the step


def test_trajectory_distances():
    np.testing.assert_allclose(trajectory_distances(chain(5, step_m=2.0)), [0, 2, 4, 6, 8])


# KITTI devkit, on a straight GT at exactly 1 m per scan (so cumulative distances are exact): a
# segment of L m from `first` ends at the first scan with dist > dist[first] + L, i.e. first + L + 1,
# so each segment spans n = L + 1 steps; first frames every 10 scans, segments past the end skipped.
F = 1000


def _segment_counts() -> dict[float, int]:
    return {L: (F - 1 - int(L) - 1) // 10 + 1 for L in KITTI_SEGMENT_LENGTHS}


def test_kitti_segments_of_a_scale_drift():
    s = 0.01
    seg = kitti_segment_errors(chain(F, step_m=1.0 + s), chain(F, step_m=1.0))
    counts = _segment_counts()
    assert len(seg) == sum(counts.values())
    assert {L: int(np.sum(seg.length == L)) for L in counts} == counts
    np.testing.assert_array_equal(seg.last_frame - seg.first_frame, seg.length + 1)
    # t_err = s (L + 1) / L per segment, no rotation.
    expected = sum(c * s * (L + 1) / L for L, c in counts.items()) / sum(counts.values())
    assert seg.t_rel_percent == pytest.approx(100 * expected, rel=1e-9)
    assert seg.r_rel_deg_per_100m == pytest.approx(0.0, abs=1e-9)


def test_kitti_segments_of_a_constant_yaw_drift():
    w = 1e-3  # rad per scan
    seg = kitti_segment_errors(chain(F, step_m=1.0, yaw_rad=w), chain(F, step_m=1.0))
    counts = _segment_counts()
    t_sum = r_sum = 0.0
    for L, c in counts.items():
        n = int(L) + 1
        # The estimate's displacement over n steps: sum_k R_y(k w) e_z = (sum sin kw, 0, sum cos kw);
        # the GT's is (0, 0, n). Closed-form geometric sums:
        k = n * w / 2
        sx = np.sin(k) * np.sin((n - 1) * w / 2) / np.sin(w / 2)
        sz = np.sin(k) * np.cos((n - 1) * w / 2) / np.sin(w / 2)
        t_sum += c * np.hypot(sx, sz - n) / L
        r_sum += c * n * w / L
    total = sum(counts.values())
    assert seg.t_rel_percent == pytest.approx(100 * t_sum / total, rel=1e-9)
    assert seg.r_rel_deg_per_100m == pytest.approx(np.degrees(r_sum / total) * 100, rel=1e-9)
    # About 5.7 deg/100 m of heading drift, as 1 mrad per metre should be.
    assert seg.r_rel_deg_per_100m == pytest.approx(np.degrees(w) * 100, rel=0.01)


def test_kitti_skips_lengths_longer_than_the_sequence():
    seg = kitti_segment_errors(chain(350, step_m=1.0), chain(350, step_m=1.0))
    assert set(np.unique(seg.length)) == {100.0, 200.0, 300.0}
    short = kitti_segment_errors(chain(60, step_m=1.0), chain(60, step_m=1.0))
    assert len(short) == 0
    assert short.t_rel_percent is None and short.r_rel_deg_per_100m is None


def test_kitti_segments_ignore_the_estimate_world_frame():
    gt = chain(400, step_m=1.0, yaw_rad=0.004)
    est = chain(400, step_m=1.01, yaw_rad=0.0045)
    T = chain(2, step_m=7.0, yaw_rad=0.5)[1]
    a = kitti_segment_errors(est, gt)
    b = kitti_segment_errors(T @ est, gt)
    assert a.t_rel_percent == pytest.approx(b.t_rel_percent, rel=1e-9)
    assert a.r_rel_deg_per_100m == pytest.approx(b.r_rel_deg_per_100m, rel=1e-9)


def _devkit_port(est: np.ndarray, gt: np.ndarray) -> tuple[float, float]:
    """A literal port of the devkit's calcSequenceErrors loop (float64), to check the vectorised one."""
    dist = [0.0]
    for i in range(1, len(gt)):
        dist.append(dist[-1] + float(np.linalg.norm(gt[i - 1, :3, 3] - gt[i, :3, 3])))
    t_errs, r_errs = [], []
    for first in range(0, len(gt), 10):
        for L in KITTI_SEGMENT_LENGTHS:
            last = next((i for i in range(first, len(dist)) if dist[i] > dist[first] + L), -1)
            if last == -1:
                continue
            d_gt = np.linalg.inv(gt[first]) @ gt[last]
            d_est = np.linalg.inv(est[first]) @ est[last]
            E = np.linalg.inv(d_est) @ d_gt
            r = np.arccos(max(min(0.5 * (np.trace(E[:3, :3]) - 1.0), 1.0), -1.0))
            t_errs.append(np.linalg.norm(E[:3, 3]) / L)
            r_errs.append(r / L)
    return 100 * float(np.mean(t_errs)), 100 * float(np.degrees(np.mean(r_errs)))


def test_kitti_segments_match_a_literal_port_of_the_devkit():
    rng = np.random.default_rng(3)
    steps = [make_se3(rotation_about_axis(np.array([0.0, 1.0, 0.0]), np.array(y)), np.array([0.0, 0.0, s]))
             for y, s in zip(rng.normal(0, 0.02, 1000), rng.uniform(0.5, 1.2, 1000))]
    noise = [
        make_se3(rotation_about_axis(rng.normal(size=3), np.array(0.002)), rng.normal(0, 0.01, 3)) for _ in range(1000)
    ]
    gt, est = [np.eye(4)], [np.eye(4)]
    for S, N in zip(steps[:-1], noise):
        gt.append(gt[-1] @ S)
        est.append(est[-1] @ S @ N)
    gt, est = np.stack(gt), np.stack(est)
    seg = kitti_segment_errors(est, gt)
    t_ref, r_ref = _devkit_port(est, gt)
    assert seg.t_rel_percent == pytest.approx(t_ref, rel=1e-9)
    assert seg.r_rel_deg_per_100m == pytest.approx(r_ref, rel=1e-7)
