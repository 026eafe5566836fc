import numpy as np
import pytest

from hapose.eval.protocol import evenly_spaced_windows
from hapose.pipelines.windows import WindowDataset, WindowSpec, sample_points, valid_starts


def test_valid_starts_skip_missing_scans():
    ok = np.array([True, True, False, True, True, True, True])
    assert valid_starts(ok, 3, 1).tolist() == [3, 4]
    assert valid_starts(ok, 2, 2).tolist() == [1, 3, 4]  # (1,3), (3,5), (4,6); (0,2) and (2,4) miss 2
    assert valid_starts(ok, 8, 1).tolist() == []


def test_evenly_spaced_windows():
    assert evenly_spaced_windows(100, 10, 4) == [0, 30, 60, 90]
    assert evenly_spaced_windows(12, 10, 100) == [0, 1, 2]
    assert evenly_spaced_windows(10, 10, 5) == [0]
    assert evenly_spaced_windows(9, 10, 5) == []


def test_sample_points_with_and_without_replacement():
    rng = np.random.default_rng(0)
    pts = np.arange(20, dtype=np.float32).reshape(10, 2)
    few = sample_points(pts, 4, rng)
    assert len(np.unique(few[:, 0])) == 4
    many = sample_points(pts, 25, rng)
    assert many.shape == (25, 2) and set(many[:, 0]) <= set(pts[:, 0])
    assert sample_points(pts[:0], 3, rng).shape == (3, 2)


def test_sample_points_within_a_range():
    rng = np.random.default_rng(0)
    # points 1, 2, ..., 10 m out along x, then the normal columns
    pts = np.zeros((10, 6), np.float32)
    pts[:, 0] = np.arange(1, 11)
    near = sample_points(pts, 4, rng, max_range=6.0)  # 5 points lie nearer than 6 m
    assert len(np.unique(near[:, 0])) == 4 and near[:, 0].max() < 6.0
    # fewer than M within range: the M nearest
    assert sample_points(pts, 4, rng, max_range=2.5)[:, 0].tolist() == [1.0, 2.0, 3.0, 4.0]
    # a scan of M points or fewer is returned whole whatever the range
    assert sorted(sample_points(pts[:3], 3, rng, max_range=1.5)[:, 0]) == [1.0, 2.0, 3.0]


@pytest.mark.kitti
def test_items_are_deterministic_and_relative_to_the_first_scan(sample_store):
    ds = WindowDataset(str(sample_store), ["00", "03"], window=5, num_points=32, length=10, seed=3, strides=(1, 2))
    a, b = ds[4], ds[4]
    np.testing.assert_array_equal(a["points"], b["points"])
    assert a["points"].shape == (5, 32, 6) and a["poses"].shape == (5, 4, 4)
    np.testing.assert_allclose(a["poses"][0], np.eye(4), atol=1e-6)
    from hapose.store import PoseStore

    P = PoseStore(sample_store).sequence(a["sequence"]).poses
    idx = a["start"] + a["stride"] * np.arange(5)
    np.testing.assert_allclose(a["poses"], np.linalg.inv(P[idx[0]]) @ P[idx], atol=1e-5)
    assert {ds[i]["stride"] for i in range(10)} <= {1, 2}


@pytest.mark.kitti
def test_rotation_about_z_moves_points_and_gt_alike(sample_store):
    kw = dict(window=4, num_points=64, seed=1, specs=[WindowSpec("07", 2, 2, 4)])
    plain = WindowDataset(str(sample_store), ["07"], **kw)[0]
    rot = WindowDataset(str(sample_store), ["07"], rotate_z=True, **kw)[0]
    p, q = plain["points"].astype(np.float64), rot["points"].astype(np.float64)
    np.testing.assert_allclose(q[..., 2], p[..., 2], atol=1e-5)  # about z: heights unchanged
    # Recover the rotation from the points, then check the GT was conjugated by it.
    H = p[0, :, :2].T @ q[0, :, :2]
    U, _, Vt = np.linalg.svd(H)
    R2 = (U @ Vt).T
    R = np.eye(4)
    R[:2, :2] = R2
    np.testing.assert_allclose(q[1, :, :3], p[1, :, :3] @ R[:3, :3].T, atol=1e-4)
    np.testing.assert_allclose(rot["poses"], R @ plain["poses"] @ R.T, atol=1e-5)
    assert abs(np.arctan2(R2[1, 0], R2[0, 0])) > 1e-3


def test_yaw_rate_turns_each_scan_and_keeps_the_window_consistent():
    from hapose.geometry import make_se3, rotation_about_axis
    from hapose.pipelines.windows import apply_yaw_rate

    rng = np.random.default_rng(0)
    world = rng.uniform(-20, 20, size=(50, 3))  # points in scan 1's frame
    normals = rng.normal(size=(50, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    poses = np.stack([make_se3(rotation_about_axis(np.array([0, 0, 1.0]), 0.01 * k), [0.8 * k, 0.05 * k, 0.0]) for k in range(4)])
    scans = []
    for T in poses:
        Ti = np.linalg.inv(T)
        scans.append(np.hstack([world @ Ti[:3, :3].T + Ti[:3, 3], normals @ Ti[:3, :3].T]))
    points = np.stack(scans).astype(np.float32)
    q, P = apply_yaw_rate(points, poses, 0.1)
    np.testing.assert_array_equal(q[0], points[0])
    np.testing.assert_array_equal(P[0], poses[0])
    for k in range(4):
        # Every augmented scan, moved by its augmented GT, lands on the same points of scan 1.
        np.testing.assert_allclose(q[k, :, :3].astype(np.float64) @ P[k, :3, :3].T + P[k, :3, 3], world, atol=1e-4)
        np.testing.assert_allclose(q[k, :, 3:6].astype(np.float64) @ P[k, :3, :3].T, normals, atol=1e-5)
        yaw = np.arctan2(P[k, 1, 0], P[k, 0, 0])
        assert yaw == pytest.approx(0.01 * k - 0.1 * k, abs=1e-9)
        np.testing.assert_allclose(P[k, :3, 3], poses[k, :3, 3], atol=1e-12)  # the path itself is unchanged


@pytest.mark.kitti
def test_yaw_rate_in_the_dataset(sample_store):
    kw = dict(window=4, num_points=64, seed=1, specs=[WindowSpec("07", 0, 1, 4)])
    plain = WindowDataset(str(sample_store), ["07"], **kw)[0]
    turned = WindowDataset(str(sample_store), ["07"], yaw_rate=0.1, yaw_fraction=1.0, **kw)[0]
    np.testing.assert_array_equal(turned["points"][0], plain["points"][0])
    yaw = lambda T: np.arctan2(T[:, 1, 0], T[:, 0, 0])  # noqa: E731
    steps = np.diff(yaw(turned["poses"]) - yaw(plain["poses"]))
    assert abs(steps[0]) > 1e-3 and np.allclose(steps, steps[0], atol=1e-5) and abs(steps[0]) <= 0.1
    off = WindowDataset(str(sample_store), ["07"], yaw_rate=0.1, yaw_fraction=0.0, **kw)[0]
    np.testing.assert_array_equal(off["poses"], plain["poses"])
