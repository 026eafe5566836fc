"""Windows of a store as a torch Dataset, and the augmentations of a window."""

import numpy as np
import pytest

from hapose.model import ModelConfig
from hapose.pipelines.train import AugmentConfig, WindowDataset, WindowSpec, valid_starts
from hapose.store import PoseStore


def dataset(store, sequences, *, window, num_points, length=0, seed=0, specs=None, **augment):
    """A dataset for a model of ``window`` and ``num_points`` whose augmentations are ``augment``
    (none by default)."""
    model = ModelConfig.model_validate({"window": window, "sampling": {"num_points": num_points}, "encoder": {"k": 8}})
    return WindowDataset(str(store), sequences, model, augment=AugmentConfig.off().model_copy(update=augment),
                         length=length, seed=seed, specs=specs)


def cross_scan_model(window: int, reference_points: int) -> ModelConfig:
    """A model of 32 input points a scan with cross-scan edges to the previous scan's R points."""
    return ModelConfig.model_validate({"window": window, "sampling": {"num_points": 32}, "encoder": {"k": 8},
                                       "extensions": {"cross_scan": {"reference_points": reference_points}}})


def test_valid_starts_skip_missing_scans():
    ok = np.array([True, True, False, True, True, True, True])
    assert valid_starts(ok, 3, 1).tolist() == [3, 4]
    assert valid_starts(ok, 2, 2).tolist() == [1, 3, 4]  # (1,3), (3,5), (4,6); (0,2) and (2,4) miss 2
    assert valid_starts(ok, 8, 1).tolist() == []


@pytest.mark.kitti
def test_items_are_deterministic_and_relative_to_the_first_scan(sample_store):
    ds = dataset(sample_store, ["00", "03"], window=5, num_points=32, length=10, seed=3, strides=(1, 2))
    a, b = ds[4], ds[4]
    np.testing.assert_array_equal(a["scans"].points, b["scans"].points)
    assert a["scans"].points.shape == (5, 32, 6) and a["poses"].shape == (5, 4, 4)
    np.testing.assert_allclose(a["poses"][0], np.eye(4), atol=1e-6)
    from hapose.store import PoseStore

    P = PoseStore(sample_store).sequence(a["sequence"]).poses_velo
    idx = a["start"] + a["stride"] * np.arange(5)
    np.testing.assert_allclose(a["poses"], np.linalg.inv(P[idx[0]]) @ P[idx], atol=1e-5)
    assert {ds[i]["stride"] for i in range(10)} <= {1, 2}


@pytest.mark.kitti
def test_rotation_about_z_moves_points_and_gt_alike(sample_store):
    kw = dict(window=4, num_points=64, seed=1, specs=[WindowSpec("07", 2, 2, 4)])
    plain = dataset(sample_store, ["07"], **kw)[0]
    rot = dataset(sample_store, ["07"], rotate_z=True, **kw)[0]
    p, q = plain["scans"].points.astype(np.float64), rot["scans"].points.astype(np.float64)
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
    from hapose.pipelines.train.augment import apply_yaw_rate

    rng = np.random.default_rng(0)
    world = rng.uniform(-20, 20, size=(50, 3))  # points in scan 1's frame
    normals = rng.normal(size=(50, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    poses = np.stack(
        [make_se3(rotation_about_axis(np.array([0, 0, 1.0]), 0.01 * k), [0.8 * k, 0.05 * k, 0.0]) for k in range(4)]
    )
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
    plain = dataset(sample_store, ["07"], **kw)[0]
    turned = dataset(sample_store, ["07"], yaw_rate=0.1, yaw_fraction=1.0, **kw)[0]
    np.testing.assert_array_equal(turned["scans"].points[0], plain["scans"].points[0])
    yaw = lambda T: np.arctan2(T[:, 1, 0], T[:, 0, 0])  # noqa: E731
    steps = np.diff(yaw(turned["poses"]) - yaw(plain["poses"]))
    assert abs(steps[0]) > 1e-3 and np.allclose(steps, steps[0], atol=1e-5) and abs(steps[0]) <= 0.1
    off = dataset(sample_store, ["07"], yaw_rate=0.1, yaw_fraction=0.0, **kw)[0]
    np.testing.assert_array_equal(off["poses"], plain["poses"])


@pytest.mark.kitti
def test_reversed_windows_play_the_scans_and_the_gt_backwards(sample_store):
    kw = dict(window=4, num_points=64, seed=1, specs=[WindowSpec("07", 1, 2, 4)])
    plain = dataset(sample_store, ["07"], **kw)[0]
    back = dataset(sample_store, ["07"], reverse=1.0, **kw)[0]
    # scan k of the reversed window is scan 3 - k of the plain one, in scan 3's frame
    np.testing.assert_allclose(back["poses"], np.linalg.inv(plain["poses"][3]) @ plain["poses"][::-1], atol=1e-5)
    assert back["poses"][3, 0, 3] < -0.3 < 0.3 < plain["poses"][3, 0, 3]  # 07 drives forward (+x)
    scan = lambda i: np.asarray(PoseStore(sample_store).root["07"]["points"][i])  # noqa: E731
    rows = lambda pts, i: {tuple(r) for r in np.round(scan(i)[:, :3], 4)} >= {tuple(r) for r in np.round(pts[:, :3], 4)}  # noqa: E731
    assert rows(back["scans"].points[0], 7) and rows(back["scans"].points[3], 1)
    never = dataset(sample_store, ["07"], reverse=0.0, **kw)[0]
    np.testing.assert_array_equal(never["scans"].points, plain["scans"].points)


@pytest.mark.kitti
def test_stride_zero_is_a_stopped_car(sample_store):
    ds = dataset(sample_store, ["07"], window=5, num_points=64, seed=2, length=3, strides=(0,))
    item = ds[0]
    np.testing.assert_allclose(item["poses"], np.broadcast_to(np.eye(4), (5, 4, 4)), atol=1e-12)
    # the same scan, sampled anew for each copy
    assert item["stride"] == 0 and not np.array_equal(item["scans"].points[0], item["scans"].points[1])


def test_synthetic_speed_moves_each_scan_and_keeps_the_window_consistent():
    from hapose.geometry import make_se3, rotation_about_axis
    from hapose.pipelines.train.augment import apply_speed

    rng = np.random.default_rng(1)
    world = rng.uniform(-20, 20, size=(40, 3))  # points in scan 1's frame
    poses = np.stack(
        [make_se3(rotation_about_axis(np.array([0, 0, 1.0]), 0.02 * k), [0.8 * k, 0.05 * k, 0.0]) for k in range(4)]
    )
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


def test_a_mirrored_window_is_the_mirrored_drive():
    from hapose.geometry import make_se3, rotation_about_axis
    from hapose.pipelines.train.augment import mirror_left_right

    rng = np.random.default_rng(2)
    world = rng.uniform(-20, 20, size=(30, 3))  # points in scan 1's frame
    normals = rng.normal(size=(30, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    # a left turn (+yaw) while drifting left (+y)
    poses = np.stack([make_se3(rotation_about_axis(np.array([0, 0, 1.0]), 0.03 * k), [0.9 * k, 0.1 * k, 0.02 * k])
                      for k in range(4)])
    scans = []
    for T in poses:
        Ti = np.linalg.inv(T)
        scans.append(np.hstack([world @ Ti[:3, :3].T + Ti[:3, 3], normals @ Ti[:3, :3].T, np.ones((30, 1))]))
    points = np.stack(scans).astype(np.float32)
    q, P = mirror_left_right(points, poses)
    mirrored_world, mirrored_normals = world * [1, -1, 1], normals * [1, -1, 1]
    for k in range(4):
        # every mirrored scan, moved by its new GT, lands on the mirrored points of scan 1
        np.testing.assert_allclose(q[k, :, :3].astype(np.float64) @ P[k, :3, :3].T + P[k, :3, 3], mirrored_world,
                                   atol=1e-4)
        np.testing.assert_allclose(q[k, :, 3:6].astype(np.float64) @ P[k, :3, :3].T, mirrored_normals, atol=1e-5)
        assert np.arctan2(P[k, 1, 0], P[k, 0, 0]) == pytest.approx(-0.03 * k, abs=1e-12)  # now a right turn
        np.testing.assert_allclose(P[k, :3, 3], [0.9 * k, -0.1 * k, 0.02 * k], atol=1e-12)
        assert np.linalg.det(P[k, :3, :3]) == pytest.approx(1.0)  # still a rotation
    np.testing.assert_array_equal(q[..., 6], points[..., 6])  # reflectance kept


@pytest.mark.kitti
def test_mirror_in_the_dataset(sample_store):
    kw = dict(window=4, num_points=64, seed=1, specs=[WindowSpec("07", 0, 1, 4)])
    plain = dataset(sample_store, ["07"], **kw)[0]
    mirrored = dataset(sample_store, ["07"], mirror=1.0, **kw)[0]
    M = np.diag([1.0, -1.0, 1.0, 1.0])
    np.testing.assert_allclose(mirrored["poses"], M @ plain["poses"] @ M, atol=1e-6)
    flip = np.array([1, -1, 1, 1, -1, 1], dtype=np.float32)
    np.testing.assert_array_equal(mirrored["scans"].points, plain["scans"].points * flip)
    never = dataset(sample_store, ["07"], mirror=0.0, **kw)[0]
    np.testing.assert_array_equal(never["scans"].points, plain["scans"].points)


@pytest.mark.kitti
def test_a_model_with_a_denser_cross_scan_reference_gets_its_rows(sample_store):
    mcfg = cross_scan_model(5, 128)
    item = WindowDataset(str(sample_store), ["00"], mcfg, length=2, seed=1)[0]
    assert item["scans"].points.shape == (5, 32, 6) and item["scans"].reference.shape == (5, 128, 6)
    np.testing.assert_array_equal(item["scans"].points, item["scans"].reference[:, :32])
    for scan in item["scans"].reference:
        assert len(np.unique(scan, axis=0)) == 128  # drawn without replacement, lead and rest apart
    plain = mcfg.model_copy(update={"extensions": mcfg.extensions.model_copy(update={"cross_scan": None})})
    assert WindowDataset(str(sample_store), ["00"], plain, length=2, seed=1)[0]["scans"].reference is None


@pytest.mark.kitti
def test_augmentations_move_the_reference_rows_with_the_points(sample_store):
    mcfg = cross_scan_model(4, 64)
    aug = AugmentConfig(strides=(1,), rotate_z=True, yaw_rate=0.1, yaw_fraction=1.0, speed=0.5)
    item = WindowDataset(str(sample_store), ["07"], mcfg, augment=aug, length=1, seed=4)[0]
    np.testing.assert_array_equal(item["scans"].points, item["scans"].reference[:, :32])
