"""open3d-multiway: the seed paper's recipe (ICP stages, graph edges, optimisation options),
poses recovered on a synthetic street, parallel == serial, and the real sample."""

from __future__ import annotations

import numpy as np
import pytest

from hapose.baselines import ArrayScans, MultiwayConfig, Open3DMultiway
from hapose.baselines.multiway import (
    build_pose_graph,
    optimize_pose_graph,
    prepare_cloud,
    register_pair,
    single_threaded_open3d,
    window_pairs,
)
from hapose.eval.metrics import rotation_angle, window_ape
from hapose.trajectories import velo_to_kitti_camera

VOXEL = 0.2  # coarse ICP reaches 3 m, fine 0.3 m: the synthetic drive moves 1.2 m in a window


def pose_errors(est, gt):
    t = np.linalg.norm(est[:, :3, 3] - gt[:, :3, 3], axis=1)
    r = rotation_angle(np.linalg.inv(gt[:, :3, :3]) @ est[:, :3, :3])
    return t, np.degrees(r)


def test_defaults_are_the_seed_papers():
    c = MultiwayConfig()
    assert (c.voxel_size, c.window, c.edge_prune_threshold, c.kitti_correction) == (0.05, 10, 0.25, False)
    assert c.coarse_distance == pytest.approx(0.75) and c.fine_distance == pytest.approx(0.075)


def test_recovers_known_poses(street_window):
    T, scans = street_window
    result = Open3DMultiway(MultiwayConfig(voxel_size=VOXEL, window=5)).estimate(scans)
    t, r = pose_errors(result.poses_velo, T)
    # Measured: at most 4 mm and 0.025 deg on a drive of 1.2 m and 6.9 deg.
    assert t.max() < 0.01 and r.max() < 0.1
    assert np.array_equal(result.poses_velo[0], np.eye(4))
    assert result.windows == 1
    assert result.details["window_graphs"] == [{"start": 0, "edges": 10, "edges_kept": 10}]


def test_pose_graph_has_the_papers_edges(street_window):
    T, scans = street_window
    cfg = MultiwayConfig(voxel_size=VOXEL, window=5)
    W = len(scans)
    with single_threaded_open3d():
        clouds = [prepare_cloud(scans.load_scan(k), cfg) for k in range(W)]
        pairs = {(i, j): register_pair(clouds[i], clouds[j], cfg) for i, j in window_pairs(W)}
    graph = build_pose_graph(pairs, W)
    assert len(graph.edges) == W * (W - 1) // 2 == 10
    edges = {(e.source_node_id, e.target_node_id): e for e in graph.edges}
    assert sorted(edges) == window_pairs(W)
    for (i, j), e in edges.items():
        assert e.uncertain == (j != i + 1)  # odometry consecutive, loop closures uncertain
        assert np.array_equal(np.asarray(e.transformation), pairs[(i, j)].transformation)
        info = np.asarray(e.information)
        assert np.allclose(info, info.T) and np.linalg.eigvalsh(info).min() > 0
        # The edge maps scan i into scan j: T_j_i = inv(T_0_j) T_0_i.
        assert np.allclose(e.transformation, np.linalg.inv(T[j]) @ T[i], atol=0.02)
    # Nodes start at the chained odometry, T_0_k.
    nodes = np.stack([np.asarray(n.pose) for n in graph.nodes])
    assert np.allclose(nodes[0], np.eye(4)) and np.abs(nodes - T).max() < 0.02
    poses, kept = optimize_pose_graph(graph, cfg)
    assert kept == 10 and np.abs(poses - T).max() < 0.01


def test_icp_and_optimisation_options(street_window, monkeypatch):
    """Spy on Open3D: two point-to-plane ICPs per pair (15x then 1.5x voxel, the second from
    the first's result), and one Levenberg-Marquardt optimisation with prune 0.25, reference 0."""
    import open3d as o3d

    reg = o3d.pipelines.registration
    icp_calls, opt_calls = [], []
    real_icp, real_opt = reg.registration_icp, reg.global_optimization

    def icp(src, tgt, dist, init, method, *a):
        out = real_icp(src, tgt, dist, init, method, *a)
        icp_calls.append((dist, np.asarray(init).copy(), type(method).__name__, np.asarray(out.transformation).copy()))
        return out

    def opt(graph, method, criteria, option):
        opt_calls.append((type(method).__name__, option.max_correspondence_distance, option.edge_prune_threshold,
                          option.reference_node, len(graph.edges)))
        return real_opt(graph, method, criteria, option)

    monkeypatch.setattr(reg, "registration_icp", icp)
    monkeypatch.setattr(reg, "global_optimization", opt)
    _, scans = street_window
    Open3DMultiway(MultiwayConfig(voxel_size=VOXEL, window=3)).estimate(ArrayScans(scans.scans[:3]))
    assert len(icp_calls) == 2 * 3
    for coarse, fine in zip(icp_calls[0::2], icp_calls[1::2]):
        assert coarse[0] == pytest.approx(15 * VOXEL) and fine[0] == pytest.approx(1.5 * VOXEL)
        assert np.array_equal(coarse[1], np.eye(4)) and np.array_equal(fine[1], coarse[3])
        assert coarse[2] == fine[2] == "TransformationEstimationPointToPlane"
    assert opt_calls == [("GlobalOptimizationLevenbergMarquardt", pytest.approx(1.5 * VOXEL), 0.25, 0, 3)]


def test_short_sequence_is_one_shorter_window(street_window):
    T, scans = street_window
    result = Open3DMultiway(MultiwayConfig(voxel_size=VOXEL, window=10)).estimate(ArrayScans(scans.scans[:3]))
    assert result.windows == 1 and result.details["window_graphs"][0]["edges"] == 3
    assert np.abs(result.poses_velo - T[:3]).max() < 0.01


def test_parallel_equals_serial(street_drive, dask_client):
    T, scans = street_drive
    cfg = MultiwayConfig(voxel_size=VOXEL, window=4)
    serial = Open3DMultiway(cfg).estimate(scans)
    parallel = Open3DMultiway(cfg, client=dask_client).estimate(scans)
    assert serial.windows == parallel.windows == 2  # windows at scans 0 and 3, chained through scan 3
    assert np.array_equal(serial.poses_velo, parallel.poses_velo)
    assert serial.details == parallel.details
    assert np.abs(serial.poses_velo - T).max() < 0.02
    assert parallel.worker_seconds > 0


@pytest.mark.kitti
def test_real_sequence_07(kitti_sample):
    from hapose.datasets import open_kitti

    (seq,) = open_kitti(kitti_sample, "07")
    result = Open3DMultiway(MultiwayConfig(voxel_size=1.0)).estimate(seq)
    est = velo_to_kitti_camera(result.poses_velo, seq.T_cam0_velo)
    gt = velo_to_kitti_camera(seq.poses_velo, seq.T_cam0_velo)
    t, r = window_ape(est, gt)
    # Measured at 1.0 m voxels: 0.080 m and 0.0011 rad over the 10 scans (GT moves 1.1 m).
    assert t < 0.15 and r < 0.005
    assert result.details["window_graphs"][0]["edges"] == 45
