import numpy as np
import pytest

from hapose.eval.protocol import evenly_spaced_windows
from hapose.pipelines.windows import WindowDataset, WindowSpec, farthest_point_indices, sample_points, sample_scans, valid_starts, voxel_sample
from hapose.store import PoseStore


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


def test_farthest_point_indices_on_a_line():
    # x = 0, 1, ..., 10: from 0 the farthest is 10, then the middle 5, then 2 or 3 (ties: the first)
    line = np.zeros((2, 11, 3), np.float32)
    line[:, :, 0] = np.arange(11)
    idx = farthest_point_indices(line, 4, np.array([0, 10]))
    assert idx.tolist() == [[0, 10, 5, 2], [10, 0, 5, 2]]


def test_farthest_sampling_keeps_isolated_objects_that_random_draws_miss():
    rng = np.random.default_rng(0)
    # a 20 m facade of 2,000 points and 4 poles of 3 points each, 8 to 20 m away from it
    facade = np.c_[rng.uniform(0, 20, 2000), np.zeros(2000), rng.uniform(0, 5, 2000)]
    poles = np.repeat(np.array([[0.0, 8, 0], [7, 12, 0], [14, 16, 0], [20, 20, 0]]), 3, axis=0)
    poles[:, 2] = np.tile([0.5, 1.5, 2.5], 4)
    scan = np.c_[np.r_[facade, poles], np.zeros((2012, 3))].astype(np.float32)
    is_pole = lambda pts: pts[:, 1] > 1  # noqa: E731
    far = sample_points(scan, 32, rng, method="farthest", pool=100)
    assert far.shape == (32, 6) and len(np.unique(far, axis=0)) == 32
    assert {tuple(p) for p in far[is_pole(far), :2]} == {(0.0, 8.0), (7.0, 12.0), (14.0, 16.0), (20.0, 20.0)}
    # random draws of 32 of 2,012 rows take a pole point 0.2 times in a scan on average
    assert np.mean([is_pole(sample_points(scan, 32, rng)).sum() for _ in range(200)]) < 0.5


def test_voxel_sampling_takes_cell_means():
    # cell (0, 0, 0) of a 3 m grid: three points; cell (3, 0, 0): one point
    pts = np.array([[0.5, 0.5, 0.5, 0, 0, 1], [1.5, 1.5, 0.5, 0, 1, 0], [2.5, 0.5, 2.0, 0, 0, 1],
                    [10.0, 1.0, 1.0, 1, 0, 0]], np.float32)
    out = voxel_sample(pts, 4, 3.0)
    np.testing.assert_allclose(out[0], [1.5, 2.5 / 3, 1.0, 0, 1 / np.sqrt(5), 2 / np.sqrt(5)], atol=1e-6)
    np.testing.assert_allclose(out[1], pts[3], atol=1e-6)
    np.testing.assert_array_equal(out[2:], out[:2])  # fewer cells than M: they repeat


def test_voxel_sampling_keeps_the_same_cells_as_the_scan_changes():
    rng = np.random.default_rng(4)
    pts = np.c_[rng.uniform(-60, 60, (400, 2)), rng.uniform(0, 3, 400), np.tile([0, 0, 1.0], (400, 1))].astype(np.float32)
    kept = voxel_sample(pts, 64, 3.0)
    np.testing.assert_array_equal(voxel_sample(pts, 64, 3.0), kept)  # no randomness
    cells = lambda q: {tuple(c) for c in np.floor(q[:, :3] / 3.0).astype(int)}  # noqa: E731
    assert len(cells(kept)) == 64
    # rows of cells that were not kept can come and go: the kept cells stay the same
    gone = ~np.isin(np.floor(pts[:, :3] / 3.0).astype(int).view([("", int)] * 3).ravel(),
                    np.array(sorted(cells(kept))).view([("", int)] * 3).ravel())
    assert gone.sum() > 100
    np.testing.assert_array_equal(voxel_sample(pts[~gone | (np.arange(400) % 2 == 0)], 64, 3.0), kept)
    assert cells(sample_points(pts, 64, rng, method="voxel", voxel=3.0)) == cells(kept)


def test_farthest_sampling_of_small_scans_and_unknown_methods():
    rng = np.random.default_rng(1)
    pts = np.c_[np.arange(40.0), np.zeros((40, 5))].astype(np.float32)
    # fewer rows than the pool (40 < 4 * 16): pooled with repeats, still 16 distinct rows
    out = sample_scans([pts, pts[:10], pts[:0]], 16, rng, method="farthest")
    assert len(np.unique(out[0][:, 0])) == 16 and {0.0, 39.0} <= set(out[0][:, 0])
    assert out[1].shape == (16, 6) and set(out[1][:, 0]) <= set(range(10))  # M or fewer: drawn with replacement
    assert not out[2].any()
    with pytest.raises(ValueError, match="unknown sampling method 'grid'; expected random, farthest or voxel"):
        sample_points(pts, 4, rng, method="grid")


def test_a_lead_keeps_the_first_rows_a_sample_of_their_own():
    rng = np.random.default_rng(5)
    pts = np.c_[np.arange(1000.0), rng.uniform(-60, 60, (1000, 2)), np.tile([0, 0, 1.0], (1000, 1))].astype(np.float32)
    # random: 400 distinct rows; the first 100 drawn first, in row order, spread over the whole scan
    out = sample_points(pts, 400, rng, lead=100)
    assert len(np.unique(out[:, 0])) == 400
    assert (np.diff(out[:100, 0]) > 0).all() and (np.diff(out[100:, 0]) > 0).all()
    assert out[:100, 0].max() > 800 and out[:100, 0].min() < 200
    # voxel: the first 16 are exactly the 16-cell sample, the rest the next cells by priority
    xyz = np.c_[pts[:, 1:3], np.zeros(1000), pts[:, 3:]].astype(np.float32)
    dense = voxel_sample(xyz, 64, 10.0, lead=16)
    np.testing.assert_array_equal(dense[:16], voxel_sample(xyz, 16, 10.0))
    cells = lambda q: {tuple(c) for c in np.floor(q[:, :3] / 10.0).astype(int)}  # noqa: E731
    assert cells(dense) == cells(voxel_sample(xyz, 64, 10.0)) and len(cells(dense)) == 64
    # farthest: the first 8 taken are spread like a farthest-point sample of 8 (from a pool of 4 x 32)
    line = np.c_[np.arange(1000.0), np.zeros((1000, 5))].astype(np.float32)
    far = sample_points(line, 32, rng, method="farthest", lead=8)
    assert np.diff(np.sort(far[:8, 0])).min() > 60 and len(np.unique(far[:, 0])) == 32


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


@pytest.mark.kitti
def test_reversed_windows_play_the_scans_and_the_gt_backwards(sample_store):
    kw = dict(window=4, num_points=64, seed=1, specs=[WindowSpec("07", 1, 2, 4)])
    plain = WindowDataset(str(sample_store), ["07"], **kw)[0]
    back = WindowDataset(str(sample_store), ["07"], reverse=1.0, **kw)[0]
    # scan k of the reversed window is scan 3 - k of the plain one, in scan 3's frame
    np.testing.assert_allclose(back["poses"], np.linalg.inv(plain["poses"][3]) @ plain["poses"][::-1], atol=1e-5)
    assert back["poses"][3, 0, 3] < -0.3 < 0.3 < plain["poses"][3, 0, 3]  # 07 drives forward (+x)
    scan = lambda i: np.asarray(PoseStore(sample_store).root["07"]["points"][i])  # noqa: E731
    rows = lambda pts, i: {tuple(r) for r in np.round(scan(i)[:, :3], 4)} >= {tuple(r) for r in np.round(pts[:, :3], 4)}  # noqa: E731
    assert rows(back["points"][0], 7) and rows(back["points"][3], 1)
    never = WindowDataset(str(sample_store), ["07"], reverse=0.0, **kw)[0]
    np.testing.assert_array_equal(never["points"], plain["points"])


@pytest.mark.kitti
def test_stride_zero_is_a_stopped_car(sample_store):
    ds = WindowDataset(str(sample_store), ["07"], window=5, num_points=64, seed=2, length=3, strides=(0,))
    item = ds[0]
    np.testing.assert_allclose(item["poses"], np.broadcast_to(np.eye(4), (5, 4, 4)), atol=1e-12)
    # the same scan, sampled anew for each copy
    assert item["stride"] == 0 and not np.array_equal(item["points"][0], item["points"][1])


def test_synthetic_speed_moves_each_scan_and_keeps_the_window_consistent():
    from hapose.geometry import make_se3, rotation_about_axis
    from hapose.pipelines.windows import apply_speed

    rng = np.random.default_rng(1)
    world = rng.uniform(-20, 20, size=(40, 3))  # points in scan 1's frame
    poses = np.stack([make_se3(rotation_about_axis(np.array([0, 0, 1.0]), 0.02 * k), [0.8 * k, 0.05 * k, 0.0]) for k in range(4)])
    scans = []
    for T in poses:
        Ti = np.linalg.inv(T)
        scans.append(np.hstack([world @ Ti[:3, :3].T + Ti[:3, 3], np.tile([0.0, 0.0, 1.0], (40, 1))]))
    points = np.stack(scans).astype(np.float32)
    q, P = apply_speed(points, poses, np.array([0.3, 0.0, 0.0]))
    np.testing.assert_array_equal(q[0], points[0])
    np.testing.assert_array_equal(q[..., 3:], points[..., 3:])
    for k in range(4):
        np.testing.assert_allclose(q[k, :, :3].astype(np.float64) @ P[k, :3, :3].T + P[k, :3, 3], world, atol=1e-4)
        np.testing.assert_allclose(P[k, :3, :3], poses[k, :3, :3], atol=0)
    # scan k's origin moved 0.3 m a scan along its own x axis
    np.testing.assert_allclose(P[3, :3, 3], poses[3, :3, 3] + poses[3, :3, :3] @ [0.9, 0, 0], atol=1e-12)


@pytest.mark.kitti
def test_a_model_with_a_denser_cross_scan_reference_gets_its_rows(sample_store):
    from hapose.model import ModelConfig
    from hapose.pipelines.windows import sampling_kwargs

    mcfg = ModelConfig(num_points=32, window=5, dgcnn_k=8, cross_scan="previous", cross_points=128)
    assert sampling_kwargs(mcfg)["lead"] == 32 and sampling_kwargs(ModelConfig(num_points=32, dgcnn_k=8))["lead"] == 0
    item = WindowDataset.for_model(str(sample_store), ["00"], mcfg, length=2, seed=1)[0]
    assert item["points"].shape == (5, 128, 6)
    for scan in item["points"]:
        assert len(np.unique(scan, axis=0)) == 128  # drawn without replacement, lead and rest apart
