import numpy as np
import pytest

from hapose.preprocess.steps import (
    CHANNELS,
    correct_vertical_angle,
    crop_range,
    estimate_normals,
    fit_ground_plane,
    pad_points,
    remove_plane,
    scan_seed,
    voxel_downsample,
)


def test_crop_range_keeps_half_open_interval():
    pts = np.array([[1, 0, 0, 0.1], [3, 4, 0, 0.2], [0, 0, 10, 0.3], [80, 0, 0, 0.4]], dtype=np.float32)
    out = crop_range(pts, 2.0, 80.0)
    np.testing.assert_array_equal(out, pts[[1, 2]])
    np.testing.assert_array_equal(crop_range(pts, 0.0, None), pts)


def test_vertical_angle_correction_lifts_rays_and_keeps_range():
    pts = np.array([[10, 0, 0, 0.5], [0, -20, -2, 0.7], [0, 0, 5, 0.1]], dtype=np.float32)
    out = correct_vertical_angle(pts, 0.205)
    # A horizontal ray at 10 m rises by 10 sin(0.205 deg) = 3.58 cm.
    assert out[0, 2] == pytest.approx(10 * np.sin(np.deg2rad(0.205)), abs=1e-6)
    np.testing.assert_allclose(np.linalg.norm(out[:, :3], axis=1), np.linalg.norm(pts[:, :3], axis=1), rtol=1e-6)
    elev_in = np.degrees(np.arctan2(pts[1, 2], np.hypot(pts[1, 0], pts[1, 1])))
    elev_out = np.degrees(np.arctan2(out[1, 2], np.hypot(out[1, 0], out[1, 1])))
    assert elev_out - elev_in == pytest.approx(0.205, abs=1e-4)
    np.testing.assert_array_equal(out[2], pts[2])  # a vertical ray has no horizontal axis
    np.testing.assert_array_equal(out[:, 3], pts[:, 3])


def test_vertical_angle_correction_matches_kiss_icp():
    kiss = pytest.importorskip("kiss_icp.pybind.kiss_icp_pybind")
    rng = np.random.default_rng(1)
    xyz = rng.uniform(-50, 50, size=(1000, 3))
    xyz[:, 2] /= 10
    ref = np.asarray(kiss._correct_kitti_scan(kiss._Vector3dVector(xyz)))
    pts = np.hstack([xyz, np.zeros((1000, 1))]).astype(np.float32)
    ours = correct_vertical_angle(pts, 0.205)[:, :3]
    np.testing.assert_allclose(ours, ref, atol=2e-5)


def test_voxel_downsample_averages_each_voxel():
    pts = np.array(
        [[0.1, 0.1, 0.1, 0.2], [0.3, 0.3, 0.3, 0.4], [1.1, 0.1, 0.1, 1.0], [1.2, 0.2, 0.2, 0.0], [1.3, 0.3, 0.3, 0.5]],
        dtype=np.float32,
    )
    out = voxel_downsample(pts, 1.0)
    assert out.shape == (2, 4) and out.dtype == np.float32
    got = out[np.argsort(out[:, 0])]
    np.testing.assert_allclose(got[0], [0.2, 0.2, 0.2, 0.3], atol=1e-6)
    np.testing.assert_allclose(got[1], [1.2, 0.2, 0.2, 0.5], atol=1e-6)


def _street(rng, n_ground=4000, n_wall=2000):
    ground = np.column_stack(
        [rng.uniform(-30, 30, n_ground), rng.uniform(-8, 8, n_ground), -1.73 + rng.normal(0, 0.01, n_ground)]
    )
    wall = np.column_stack([rng.uniform(-30, 30, n_wall), np.full(n_wall, 8.0), rng.uniform(-1.7, 6, n_wall)])
    pts = np.vstack([ground, wall])
    return np.hstack([pts, rng.uniform(0, 1, (len(pts), 1))]).astype(np.float32)


def test_ground_plane_found_and_removed():
    rng = np.random.default_rng(0)
    pts = _street(rng)
    plane = fit_ground_plane(pts, distance_threshold=0.05, seed=3)
    assert plane is not None
    np.testing.assert_allclose(plane[:3], [0, 0, 1], atol=0.01)
    assert plane[3] == pytest.approx(1.73, abs=0.01)
    kept = remove_plane(pts, plane, 0.05)
    assert len(kept) == pytest.approx(2000, abs=60)  # the wall (its few rows near the road go too)
    assert np.all(np.abs(kept[:, 2] + 1.73) >= 0.05)
    # Seeded: the same seed gives the same plane.
    np.testing.assert_array_equal(plane, fit_ground_plane(pts, distance_threshold=0.05, seed=3))


def test_ground_plane_rejects_walls_and_empty_scans():
    rng = np.random.default_rng(0)
    wall = np.column_stack(
        [rng.uniform(-30, 30, 3000), np.full(3000, 5.0), rng.uniform(-6, -1.5, 3000), np.zeros(3000)]
    )
    assert fit_ground_plane(wall.astype(np.float32), distance_threshold=0.05) is None
    assert fit_ground_plane(np.zeros((0, 4), np.float32), distance_threshold=0.05) is None
    pts = _street(rng)
    assert remove_plane(pts, None, 0.05) is pts


def test_normals_on_plane_and_wall_face_the_sensor():
    rng = np.random.default_rng(0)
    pts = _street(rng)
    out = estimate_normals(pts, radius=1.0, max_nn=20)
    assert out.shape == (len(pts), len(CHANNELS)) and out.dtype == np.float32
    np.testing.assert_array_equal(out[:, [0, 1, 2, 6]], pts)
    ground_n = out[:4000, 3:6]
    wall_n = out[4000:, 3:6]
    inner = np.abs(pts[:4000, 0]) < 25  # away from the edges
    assert np.median(ground_n[inner, 2]) > 0.99  # up, towards the sensor above the road
    assert np.median(wall_n[:, 1]) < -0.99  # the wall at y=8 faces -y, towards the sensor
    np.testing.assert_allclose(np.linalg.norm(out[:, 3:6], axis=1), 1.0, atol=1e-5)


def test_pad_subsamples_deterministically_above_p_max():
    pts = np.arange(100 * 7, dtype=np.float32).reshape(100, 7)
    a, n = pad_points(pts, 40, scan_seed(5))
    b, _ = pad_points(pts, 40, scan_seed(5))
    c, _ = pad_points(pts, 40, scan_seed(6))
    assert n == 40 and a.shape == (40, 7)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    rows = a[:, 0] // 7
    assert np.all(np.diff(rows) > 0)  # a subset, in the original order
    np.testing.assert_array_equal(a, pts[rows.astype(int)])


def test_pad_zero_fills_below_p_max():
    pts = np.ones((3, 7), dtype=np.float32)
    out, n = pad_points(pts, 5, scan_seed(0))
    assert n == 3
    np.testing.assert_array_equal(out[:3], pts)
    np.testing.assert_array_equal(out[3:], 0)


def test_ground_plane_from_a_candidate_subset_matches_the_full_fit():
    rng = np.random.default_rng(2)
    pts = _street(rng, n_ground=40_000, n_wall=5_000)
    full = fit_ground_plane(pts, distance_threshold=0.05, seed=1)
    sub = fit_ground_plane(pts, distance_threshold=0.05, seed=1, max_candidates=2_000)
    np.testing.assert_allclose(sub[:3], full[:3], atol=0.005)
    assert sub[3] == pytest.approx(full[3], abs=0.01)
    np.testing.assert_array_equal(sub, fit_ground_plane(pts, distance_threshold=0.05, seed=1, max_candidates=2_000))
